"""Emulated vs offline: the step response from a recording, the agreement bound per metric, the comparison.

The figures come from ``simulation.step_metrics``; this module only feeds and compares them.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..simulation import Trajectory
from ..vision import marker_distance_m
from .errors import RigError


def _hold(times, t_values, values, before=0.0):
    """Zero-order hold of (t_values, values) sampled at ``times`` (``before`` until the first value)."""
    if len(t_values) == 0:
        return np.full(len(times), before)
    idx = np.searchsorted(t_values, times, side="right") - 1
    return np.where(idx >= 0, np.asarray(values)[np.clip(idx, 0, None)], before)


def emulated_trajectory(data: dict, t0_ns: int) -> dict:
    """Ground truth from the step on, with the commanded voltage held at the ground-truth times."""
    gt, volt = data["gt"], data["volt"]
    if len(gt) < 10:
        raise RigError(f"only {len(gt)} ground-truth samples recorded: is the plant publishing plant/ground_truth?")
    order = np.argsort(gt[:, 0])
    gt = gt[order]
    before = gt[gt[:, 0] < t0_ns]
    gt = gt[gt[:, 0] >= t0_ns]
    t = (gt[:, 0] - t0_ns) * 1e-9
    tv = (volt[:, 0] - t0_ns) * 1e-9
    return {
        "t": t, "theta": gt[:, 2], "tip": gt[:, 3],
        "voltage": _hold(t, tv, volt[:, 1]),
        "start_rad": float(before[-1, 2]) if len(before) else float(gt[0, 2]),
        "voltage_t": tv[tv >= 0], "voltage_v": volt[tv >= 0, 1],
    }


def trajectory_of(recorded: dict) -> Trajectory:
    """The step response of a recorded trajectory (``emulated_trajectory``, ``lockstep_trajectory``).

    Parameters
    ----------
    recorded : dict
        With arrays ``t``, ``theta``, ``tip`` and ``voltage``.

    Returns
    -------
    Trajectory
        Those four arrays, for ``simulation.step_metrics``.
    """
    return Trajectory(t=recorded["t"], theta=recorded["theta"], tip=recorded["tip"], voltage=recorded["voltage"])


def lockstep_trajectory(data: dict) -> dict:
    """A lockstep recording as one row per physics step: the truth and the voltage held over the step.

    The plant's ground truth at t[k+1] carries the voltage it held over [t[k], t[k+1]) (``effort[0]``),
    so the last row, whose voltage is not recorded, is dropped.
    """
    gt = data["gt"]
    if len(gt) < 10:
        raise RigError(f"only {len(gt)} ground-truth samples recorded: is the plant publishing plant/ground_truth?")
    gt = gt[np.argsort(gt[:, 0], kind="stable")]
    stamps = gt[:-1, 0].astype(np.int64)
    voltage = gt[1:, 6]
    t = stamps * 1e-9
    return {"t": t, "theta": gt[:-1, 2], "tip": gt[:-1, 3], "voltage": voltage, "start_rad": 0.0,
            "voltage_t": t, "voltage_v": voltage, "stamps_ns": stamps}


def lockstep_agreement(traj: dict, replica) -> dict:
    """Sample-by-sample difference of a lockstep recording from the one-process replica of the same loop.

    Both run the same arithmetic on the same inputs, so they agree to the last bit unless a message was
    lost or taken out of order; the bound allows rounding only (1e-9 of each signal's range).
    """
    n = min(len(traj["t"]), len(replica.t))
    steps_expected = len(replica.t)
    missing = int(steps_expected - len(traj["t"]))
    rows = {}
    for key, emu, off in (("theta_rad", traj["theta"], replica.theta), ("tip_m", traj["tip"], replica.tip),
                          ("voltage_v", traj["voltage"], replica.voltage)):
        diff = float(np.max(np.abs(emu[:n] - off[:n]))) if n else math.nan
        scale = float(np.max(np.abs(off))) or 1.0
        rows[key] = {"max_abs_difference": diff, "tolerance": 1e-9 * scale,
                     "agrees": bool(math.isfinite(diff) and diff <= 1e-9 * scale)}
    times_ok = n > 0 and np.allclose(traj["t"][:n], replica.t[:n], rtol=0, atol=0.5e-9)
    return {"samples": rows, "steps_recorded": int(len(traj["t"])), "steps_expected": steps_expected,
            "steps_missing": missing, "same_times": bool(times_ok),
            "agrees": bool(missing == 0 and times_ok and all(r["agrees"] for r in rows.values())),
            "why": "The replica (flexarm_ros.emulated_loop) runs the same arm, encoder, camera schedule and noise, "
                   "tracker and safety rules in one process; in lockstep nothing else differs, so the bound is "
                   "rounding only: a larger difference means a message was lost, late or taken out of order."}


def safe_episodes(data: dict, diag_events, t0_ns: int) -> dict:
    """How often the controller fell back to 0 V during the record, and why (from its diagnostics)."""
    volt = data["volt"]
    after = volt[volt[:, 0] >= t0_ns]
    zeros = after[:, 1] == 0.0
    reasons: dict[str, int] = {}
    for recv_ns, name, _level, _message, values in diag_events:
        if recv_ns >= t0_ns and name.endswith("controller") and values.get("state") == "safe":
            reasons[values.get("reason", "")] = reasons.get(values.get("reason", ""), 0) + 1
    starts = int(np.sum(np.diff(zeros.astype(int)) == 1) + (1 if zeros.size and zeros[0] else 0))
    return {"zero_commands": int(zeros.sum()), "commands": int(after.shape[0]), "episodes": starts,
            "reasons_in_diagnostics": reasons}


def recorder_latency(data: dict) -> dict:
    """Cross-check at the recorder: command arrival minus the stamp of the latest encoder sample seen before it.

    The recorder receives both messages over DDS as the controller does, so this includes one extra delivery
    (sample to recorder) compared with the controller's own figure; it is an upper estimate.
    """
    enc, volt = data["enc"], data["volt"]
    if len(enc) < 2 or len(volt) < 2:
        return {}
    enc = enc[np.argsort(enc[:, 1])]
    idx = np.searchsorted(enc[:, 1], volt[:, 0], side="right") - 1
    ok = idx >= 0
    lat_ms = (volt[ok, 0] - enc[idx[ok], 0]) * 1e-6
    span_s = (volt[-1, 0] - volt[0, 0]) * 1e-9
    gaps_ms = np.diff(volt[:, 0]) * 1e-6
    enc_gaps = np.diff(np.sort(enc[:, 0])) * 1e-6
    return {
        "latency_median_ms": float(np.median(lat_ms)), "latency_p95_ms": float(np.percentile(lat_ms, 95)),
        "latency_max_ms": float(np.max(lat_ms)),
        "command_rate_hz": float((len(volt) - 1) / span_s) if span_s > 0 else math.nan,
        "encoder_rate_hz": float(1e3 / np.mean(enc_gaps)) if len(enc_gaps) else math.nan,
        "command_interval_std_ms": float(np.std(gaps_ms)), "command_interval_p99_ms": float(np.percentile(gaps_ms, 99)),
    }


METRIC_KEYS = ("rise_time_s", "settling_time_s", "overshoot_percent", "final_error_rad", "residual_tip_vibration_m",
               "peak_voltage_v")


def agreement_tolerance(config, gain_si, offline, offline_camera_rate, reference_rad, rate_hz, latency_s, traj) -> dict:
    """Per-metric bound on |emulated - offline|, from what the emulated loop has and the ideal sampled loop lacks.

    * w is sampled by a camera at ``camera.rate_hz`` and arrives ``latency_s`` + tracking + transport late: its
      effect is estimated by the offline loop run at the camera rate (``offline_camera_rate``), doubled to cover a
      delay of the same order as the camera period;
    * theta is quantised to encoder counts q = 2 pi / counts: a level crossing moves by q / |dtheta/dt| there;
    * the step's time origin is known to about two control periods plus the sensor-to-command latency;
    * the tracker's noise, sigma_w = noise / (gain of the tracker) ~ (metres per pixel) * 0.02 px, drives K_w sigma_w;
    * a relative floor for wall-clock jitter of the emulator's step (2 % of each figure).
    """
    t, theta = traj.t, traj.theta
    q = 2 * math.pi / config.encoder.counts_per_rev if config.encoder else 0.0
    cam = config.camera
    metres_per_px = marker_distance_m(config) / cam.focal_length_px if cam else 0.0
    sigma_w = 0.02 * metres_per_px  # sub-pixel tracker error at the rig's noise (bench/bench_tracker.py: 0.018 px)
    dt_origin = 2.0 / rate_hz + latency_s
    slope = np.abs(np.gradient(theta, t))

    def shift_at(time_s):  # time shift of a crossing of theta at time_s by one count
        if not math.isfinite(time_s) or q == 0:
            return 0.0
        return q / max(float(np.interp(time_s, t, slope)), 1e-3 * abs(reference_rad))

    off = offline.as_dict()
    cam_d = {k: abs(v - offline_camera_rate.as_dict()[k]) for k, v in off.items()}
    progress = lambda level: (float(t[np.flatnonzero((theta / reference_rad) >= level)[0]])  # noqa: E731
                              if np.any(theta / reference_rad >= level) else math.nan)
    tol = {
        "rise_time_s": 2 * cam_d["rise_time_s"] + 2 * dt_origin + shift_at(progress(0.1)) + shift_at(progress(0.9))
        + 0.02 * off["rise_time_s"],
        "settling_time_s": 2 * cam_d["settling_time_s"] + 2 * dt_origin + shift_at(off["settling_time_s"])
        + 0.02 * off["settling_time_s"],
        "overshoot_percent": 2 * cam_d["overshoot_percent"] + 100 * q / abs(reference_rad) + 0.5,
        "final_error_rad": 2 * cam_d["final_error_rad"] + q + 0.02 * abs(off["final_error_rad"]),
        "residual_tip_vibration_m": 2 * cam_d["residual_tip_vibration_m"] + 3 * sigma_w
        + 0.5 * off["residual_tip_vibration_m"],
        "peak_voltage_v": 2 * cam_d["peak_voltage_v"] + abs(gain_si[0]) * q + abs(gain_si[1]) * 3 * sigma_w
        + 0.02 * off["peak_voltage_v"],
    }
    why = (
        f"The offline loop is an ideal sampled loop at {rate_hz:g} Hz with y=[theta, w] exact and instant. "
        "The emulated "
        f"one measures w with a {cam.rate_hz if cam else 0:g} Hz camera ({(cam.latency_s if cam else 0) * 1e3:g} ms "
        "exposure-to-image latency, then tracking and transport), theta with a "
        f"{config.encoder.counts_per_rev if config.encoder else 0}"
        f"-count encoder (q = {q * 1e3:.3g} mrad), runs on wall-clock time, and knows the step's origin to "
        f"~{dt_origin * 1e3:.3g} ms. Bound per metric = 2 x (offline at {rate_hz:g} Hz vs offline at the camera rate: "
        f"the sample-and-hold effect, doubled for a delay of the same order) + the crossing shift of one encoder count "
        f"(q / |dtheta/dt| at that crossing) + 2 x the origin uncertainty (times) + 3 sigma of the tracker's noise "
        f"({sigma_w * 1e6:.3g} um) through K_w (tip, voltage) + a 2 % floor for timing jitter. "
        "The settling time has the "
        f"widest bound: the 2 % band is crossed on a slow tail where one count moves the crossing most."
    )
    return {"tolerance": tol, "why": why, "encoder_quantum_rad": q, "origin_uncertainty_s": dt_origin,
            "tracker_noise_m": sigma_w}


def compare(emulated: dict, offline: dict, tolerance: dict) -> dict:
    rows = {}
    for k in METRIC_KEYS:
        e, o, tol = emulated[k], offline[k], tolerance[k]
        diff = e - o
        ok = (math.isnan(e) and math.isnan(o)) or (math.isfinite(diff) and abs(diff) <= tol)
        rows[k] = {"emulated": e, "offline": o, "difference": diff, "tolerance": tol, "agrees": bool(ok)}
    return rows


def save_recording(out_dir: Path, data: dict, traj: dict, t0_ns: int) -> dict:
    npz = out_dir / "recording.npz"
    np.savez_compressed(npz, t0_ns=t0_ns, ground_truth=data["gt"], encoder=data["enc"], tip=data["tip"],
                        voltage=data["volt"], command=data["cmd"],
                        columns=np.array([
                            "gt: stamp_ns recv_ns theta tip theta_dot tip_dot voltage_held_over_the_step_before",
                            "enc: stamp_ns recv_ns theta",
                            "tip: stamp_ns recv_ns w", "voltage: recv_ns v",
                            "command: sample_stamp_ns recv_ns theta w v"]))
    csv = out_dir / "step_response.csv"
    np.savetxt(csv, np.column_stack((traj["t"], traj["theta"], traj["tip"], traj["voltage"])), delimiter=",",
               header="t_s,theta_rad,tip_m,voltage_v", comments="", fmt="%.9g")
    return {"npz": str(npz), "csv": str(csv)}
