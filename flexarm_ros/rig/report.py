"""The text report of a rig run's summary (its figure: ``plotting.rig_step_figure``)."""

from __future__ import annotations

from pathlib import Path


def _fmt(v, scale=1.0, unit=""):
    return "n/a" if v is None else f"{v * scale:.4g}{unit}"


def _metric_lines(summary: dict) -> list[str]:
    """The header and the emulated-vs-offline table, one line per metric."""
    lines = [f"hub step {summary['step_rad']} rad, {summary['duration_s']} s, control at "
             f"{summary['control_rate_hz_nominal']:g} Hz nominal, ROS domain {summary['ros_domain_id']}",
             f"{'metric':28s} {'emulated':>12s} {'offline':>12s} {'diff':>12s} {'tolerance':>12s}  ok"]
    for k, r in summary["agreement"].items():
        lines.append(f"{k:28s} {_fmt(r['emulated']):>12s} {_fmt(r['offline']):>12s} {_fmt(r['difference']):>12s} "
                     f"{_fmt(r['tolerance']):>12s}  {'yes' if r['agrees'] else 'NO'}")
    return lines


def _step_at(summary: dict) -> str:
    step_at = summary.get("step_at_s") or 0.0
    return f" (the step at {step_at:g} s, on the running loop; the record from it)" if step_at else ""


def _lockstep_lines(summary: dict) -> list[str]:
    """Lockstep: simulated against wall time, and the sample-by-sample comparison with the replica."""
    samples = summary["samples_agreement"]
    worst = ", ".join(f"{k} {r['max_abs_difference']:.3g}" for k, r in samples["samples"].items())
    timeouts = {k: v for k, v in summary["plant_diagnostics"].items() if k.startswith("lockstep_timeouts")}
    return [
        f"clock: lockstep (simulated time); {summary.get('simulated_s') or summary['duration_s']:g} s simulated"
        f"{_step_at(summary)} in "
        f"{_fmt(summary['lockstep_wall_time_s'], unit=' s')} of wall time "
        f"({_fmt(summary['real_time_factor'], unit='x')} real time); plant timeouts {timeouts}",
        f"sample by sample against the one-process replica: {samples['steps_recorded']} of "
        f"{samples['steps_expected']} steps recorded, largest differences {worst}",
    ]


def _wall_lines(summary: dict) -> list[str]:
    """Wall clock: the achieved control rate and the sensor-to-command latency."""
    cc = summary["recorder_cross_check"]
    return [
        "clock: wall (real time)",
        f"achieved control rate: {_fmt(summary['achieved_control_rate_hz'], unit=' Hz')} (controller), "
        f"{_fmt(cc.get('command_rate_hz'), unit=' Hz')} (commands seen at the recorder)",
        f"sensor-to-command latency: median {_fmt(summary['latency_median_ms'], unit=' ms')}, p95 "
        f"{_fmt(summary['latency_p95_ms'], unit=' ms')} (controller); median "
        f"{_fmt(cc.get('latency_median_ms'), unit=' ms')} at the recorder (upper estimate)",
    ]


def _static_lines(summary: dict) -> list[str]:
    """The static design's figures beside the run's (the demo runs its best design and keeps those)."""
    static = summary.get("static_design")
    if not static:
        return []
    ran, m = summary["emulated"], static["metrics"]
    keys = ("settling_time_s", "rise_time_s", "peak_voltage_v", "residual_tip_vibration_m")
    return [f"static design (gain_si {[round(float(g), 4) for g in static['gain_si']]}), same loop in one process: "
            + ", ".join(f"{k} {_fmt(m.get(k))} (this run {_fmt(ran.get(k))})" for k in keys)]


def _first_command_lines(summary: dict) -> list[str]:
    """Lockstep: the move starts at the controller's first command (its resume hold at start-up), not at t = 0."""
    first = summary.get("from_first_command") or {}
    if first.get("first_command_s") is None:
        return []
    return [f"the controller's first command at {first['first_command_s']:.3f} s (0 V until its samples were fresh "
            f"for its resume hold); settled {_fmt(first.get('settling_time_s'), unit=' s')} after it"]


def report(summary: dict) -> str:
    """The summary of a rig run as text: the metric table, the clock's figures, the safe state, the files.

    Parameters
    ----------
    summary : dict
        ``rig.run``'s summary (as in summary.json).

    Returns
    -------
    str
        Lines for a terminal.
    """
    safe = summary["safe_state_during_record"]
    lines = _metric_lines(summary) + (_lockstep_lines if summary.get("clock") == "sim" else _wall_lines)(summary)
    lines += [
        f"safe-state (0 V) commands during the record: {safe['zero_commands']} of {safe['commands']} in "
        f"{safe['episodes']} episode(s) {safe['reasons_in_diagnostics'] or ''}",
        f"agrees with offline: {summary['agrees_with_offline']}",
        *_first_command_lines(summary),
        *_static_lines(summary),
        f"files: {summary['files']['plot']}, {Path(summary['files']['plot']).with_name('summary.json')}, "
        f"{summary['files']['csv']}, logs in {summary['files']['logs']}",
    ]
    return "\n".join(lines)
