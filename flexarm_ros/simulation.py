"""Time-domain simulation of the arm in physical units: exact zero-order hold and step metrics.

The controller runs at a fixed rate and holds its voltage between samples,
so the sampled loop is simulated exactly with the ZOH discretisation

    x[k+1] = Ad x[k] + Bd v[k],   [Ad Bd; 0 I] = expm([A B; 0 0] dt).

The emulator uses the same ``zoh`` with the measured wall-clock step.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import scipy.linalg as sla

from .arm_model import ArmModel


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of x' = A x + B u for an input held over ``dt`` seconds."""
    if not dt > 0:
        raise ValueError(f"time step must be positive, got {dt}")
    n, m = B.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = A
    block[:n, n:] = B
    phi = sla.expm(block * dt)
    return phi[:n, :n], phi[:n, n:]


@dataclass(frozen=True)
class Trajectory:
    t: np.ndarray  # s
    theta: np.ndarray  # rad
    tip: np.ndarray  # m
    voltage: np.ndarray  # V, held from t[k] to t[k+1]


def simulate_step(model: ArmModel, gain_si, reference_rad: float, duration_s: float, rate_hz: float,
                  max_voltage_v: float, x0=None) -> Trajectory:
    """The sampled loop v = sat(-K (y - [ref, 0])) from rest (or x0), in physical units."""
    gain_si = np.asarray(gain_si, dtype=float).reshape(2)
    ss = model.physical
    dt = 1.0 / rate_hz
    ad, bd = zoh(ss.A, ss.B, dt)
    steps = int(round(duration_s * rate_hz)) + 1
    x = np.zeros(ss.A.shape[0]) if x0 is None else np.asarray(x0, dtype=float).copy()
    y_ref = np.array([reference_rad, 0.0])
    t = np.arange(steps) * dt
    y_log = np.zeros((steps, 2))
    v_log = np.zeros(steps)
    for k in range(steps):
        y = ss.C @ x
        v = float(np.clip(-gain_si @ (y - y_ref), -max_voltage_v, max_voltage_v))
        y_log[k], v_log[k] = y, v
        x = ad @ x + bd[:, 0] * v
    return Trajectory(t=t, theta=y_log[:, 0], tip=y_log[:, 1], voltage=v_log)


@dataclass(frozen=True)
class StepMetrics:
    rise_time_s: float  # 10 % to 90 % of the step
    settling_time_s: float  # last time outside +-2 % of the step
    overshoot_percent: float
    final_error_rad: float  # at the end of the record
    residual_tip_vibration_m: float  # peak |tip| over the last 20 % of the record
    peak_tip_m: float
    peak_voltage_v: float

    def as_dict(self) -> dict:
        return asdict(self)


def step_metrics(t, theta, tip, voltage, reference_rad: float, start_rad: float = 0.0) -> StepMetrics:
    t, theta, tip, voltage = (np.asarray(a, dtype=float) for a in (t, theta, tip, voltage))
    span = reference_rad - start_rad
    progress = (theta - start_rad) / span

    def first_time(level):
        idx = np.flatnonzero(progress >= level)
        return float(t[idx[0]]) if idx.size else float("nan")

    outside = np.flatnonzero(np.abs(progress - 1.0) > 0.02)
    if outside.size == 0:
        settling = float(t[0])
    elif outside[-1] == len(t) - 1:
        settling = float("nan")  # never settled within the record
    else:
        settling = float(t[outside[-1] + 1])
    tail = t >= t[0] + 0.8 * (t[-1] - t[0])
    return StepMetrics(
        rise_time_s=first_time(0.9) - first_time(0.1),
        settling_time_s=settling - float(t[0]),
        overshoot_percent=float(max(0.0, 100 * (np.max(progress) - 1.0))),
        final_error_rad=float(reference_rad - theta[-1]),
        residual_tip_vibration_m=float(np.max(np.abs(tip[tail]))),
        peak_tip_m=float(np.max(np.abs(tip))),
        peak_voltage_v=float(np.max(np.abs(voltage))),
    )
