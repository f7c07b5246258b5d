"""Rendering of a rig run: the text report of a summary and the step-response figure."""

from __future__ import annotations

import os
from pathlib import Path


def plot(path: Path, traj: dict, offline, step_rad: float, title: str,
         offline_label: str = "offline (ideal sampled loop)") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    series = (("theta [rad]", traj["theta"], offline.theta), ("tip w [mm]", traj["tip"] * 1e3, offline.tip * 1e3))
    for ax, (label, emu, off) in zip(axes, series):
        ax.plot(offline.t, off, "k--", lw=1.2, label=offline_label)
        ax.plot(traj["t"], emu, "C0", lw=1.0, label="emulated rig (4 processes)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].axhline(step_rad, color="grey", lw=0.6)
    axes[2].step(offline.t, offline.voltage, "k--", where="post", lw=1.2, label="offline")
    axes[2].step(traj["voltage_t"], traj["voltage_v"], "C1", where="post", lw=1.0, label="emulated commands")
    axes[2].set_ylabel("voltage [V]")
    axes[2].set_xlabel("time since the step [s]")
    axes[2].grid(alpha=0.3)
    axes[0].legend(loc="lower right")
    axes[2].legend(loc="upper right")
    fig.suptitle(title)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def report(summary: dict) -> str:
    def fmt(v, scale=1.0, unit=""):
        return "n/a" if v is None else f"{v * scale:.4g}{unit}"

    lines = [f"hub step {summary['step_rad']} rad, {summary['duration_s']} s, control at "
             f"{summary['control_rate_hz_nominal']:g} Hz nominal, ROS domain {summary['ros_domain_id']}",
             f"{'metric':28s} {'emulated':>12s} {'offline':>12s} {'diff':>12s} {'tolerance':>12s}  ok"]
    for k, r in summary["agreement"].items():
        lines.append(f"{k:28s} {fmt(r['emulated']):>12s} {fmt(r['offline']):>12s} {fmt(r['difference']):>12s} "
                     f"{fmt(r['tolerance']):>12s}  {'yes' if r['agrees'] else 'NO'}")
    if summary.get("clock") == "sim":
        samples = summary["samples_agreement"]
        worst = ", ".join(f"{k} {r['max_abs_difference']:.3g}" for k, r in samples["samples"].items())
        timeouts = {k: v for k, v in summary["plant_diagnostics"].items() if k.startswith("lockstep_timeouts")}
        lines += [
            f"clock: lockstep (simulated time); {summary['duration_s']} s simulated in "
            f"{fmt(summary['lockstep_wall_time_s'], unit=' s')} of wall time "
            f"({fmt(summary['real_time_factor'], unit='x')} real time); plant timeouts {timeouts}",
            f"sample by sample against the one-process replica: {samples['steps_recorded']} of "
            f"{samples['steps_expected']} steps recorded, largest differences {worst}",
        ]
    else:
        cc = summary["recorder_cross_check"]
        lines += [
            "clock: wall (real time)",
            f"achieved control rate: {fmt(summary['achieved_control_rate_hz'], unit=' Hz')} (controller), "
            f"{fmt(cc.get('command_rate_hz'), unit=' Hz')} (commands seen at the recorder)",
            f"sensor-to-command latency: median {fmt(summary['latency_median_ms'], unit=' ms')}, p95 "
            f"{fmt(summary['latency_p95_ms'], unit=' ms')} (controller); median "
            f"{fmt(cc.get('latency_median_ms'), unit=' ms')} at the recorder (upper estimate)",
        ]
    lines += [
        f"safe-state (0 V) commands during the record: {summary['safe_state_during_record']['zero_commands']} of "
        f"{summary['safe_state_during_record']['commands']} in {summary['safe_state_during_record']['episodes']} "
        f"episode(s) {summary['safe_state_during_record']['reasons_in_diagnostics'] or ''}",
        f"agrees with offline: {summary['agrees_with_offline']}",
        f"files: {summary['files']['plot']}, {Path(summary['files']['plot']).with_name('summary.json')}, "
        f"{summary['files']['csv']}, logs in {summary['files']['logs']}",
    ]
    return "\n".join(lines)
