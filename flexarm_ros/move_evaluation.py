"""Offline evaluation of a hub move on the emulated, sampled, saturated loop, for any discrete controller.

The loop is ``emulated_loop.simulate_lockstep``'s (the same ``EmulatedArm``,
``CameraSchedule``, ``vision.track_marker`` and ``SafetyMonitor``, at the
control rate), with the command v = sat(-K (y - y_ref)) replaced by a
controller object, so a dynamic compensator or an observer can be judged on
what the rig's controller node would see: the encoder's quantised reading every
step, the camera's tracked deflection when a frame is delivered (``latency_s``
after its capture), the voltage held over the step and clipped to the motor's
limit. The move starts after ``warmup_s`` at 0 rad (the safety monitor's
resume hold passes first); times are measured from the move's start.

A controller has ``reset()`` and ``command(k, encoder_rad, tip_m, reference)``
-> V (k < 0 during the warm-up, ``tip_m`` None when no frame arrived this step),
and, if it has states, ``applied(v)``, told the voltage that went out (clipped,
or 0 V while the safety rules hold); one with ``uses_true_state`` gets the true
state in ``.state`` before each call.

``move_metrics`` adds to ``simulation.step_metrics`` the settling time the issue
asks for: hub within 2 % of the step AND tip within 2 mm, for good.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from . import vision
from .arm_model import ArmModel
from .emulated_loop import LoopRecord
from .emulation import STEP_GRID_NS, CameraSchedule, EmulatedArm
from .parameters import ArmConfig
from .safety import SafetyLimits, SafetyMonitor
from .shaping import Reference
from .simulation import step_metrics


def output_error(k: int, encoder_rad: float, tip_m: float | None, reference: Reference, held_tip_error: float,
                 camera_latency_steps: int) -> tuple[np.ndarray, float, float]:
    """(e, u_ff, tip error to hold) at step k: e = [theta - theta_ref[k], w - w_ref[capture step]].

    A frame arriving at step k was captured ``camera_latency_steps`` earlier, so its deflection
    is compared with the reference of that step (a planned move's w_ref changes fast: compared
    with the current one, the camera's latency alone would be an error); the error is held
    until the next frame. Before the move (k < 0) the references are 0.
    """
    def at(series, i):
        return float(series[min(i, reference.steps - 1)]) if i >= 0 else 0.0

    if tip_m is not None:
        held_tip_error = tip_m - at(reference.tip_m, k - camera_latency_steps)
    return (np.array([encoder_rad - at(reference.theta_rad, k), held_tip_error]), at(reference.voltage_v, k),
            held_tip_error)


class StaticController:
    """Today's controller: v = u_ff - K (y - y_ref), y = [encoder, newest tip deflection], saturated.

    With a planned move the tip's reference is that of the frame's capture (``output_error``).
    """

    def __init__(self, gain_si, max_voltage_v: float, camera_latency_steps: int = 0, name: str = "static"):
        self.K = np.asarray(gain_si, dtype=float).reshape(2)
        self.vmax = max_voltage_v
        self.latency = camera_latency_steps
        self.name = name
        self._e_w = 0.0

    def reset(self) -> None:
        self._e_w = 0.0

    def command(self, k: int, encoder_rad: float, tip_m: float | None, reference: Reference) -> float:
        e, u_ff, self._e_w = output_error(k, encoder_rad, tip_m, reference, self._e_w, self.latency)
        v = u_ff - float(self.K @ e)
        return min(max(v, -self.vmax), self.vmax)


def latency_steps(config: ArmConfig, rate_hz: float) -> int:
    """The camera's latency in whole control steps (a frame is delivered on the first step at or after it)."""
    return int(np.ceil(config.camera.latency_s * rate_hz - 1e-9))


def simulate_move(model: ArmModel, config: ArmConfig, controller, reference: Reference, seed: int = 0,
                  warmup_s: float = 0.3, limits: SafetyLimits | None = None, plant: ArmModel | None = None
                  ) -> LoopRecord:
    """The emulated loop under ``controller`` following ``reference`` (module docstring).

    Parameters
    ----------
    model : ArmModel
        The arm the controller was designed for (the plant too unless ``plant``).
    config : ArmConfig
        Motor limit, encoder and camera.
    controller
        See the module docstring.
    reference : Reference
        Sampled at the control rate, ``reference.rate_hz``.
    seed : int
        Noise seed of the emulated sensors.
    warmup_s : float
        Time at 0 rad before the move.
    limits : SafetyLimits, optional
        The controller's safety rules (default: the node's defaults).
    plant : ArmModel, optional
        A different arm to emulate (model error).

    Returns
    -------
    LoopRecord
        From the move's start (t = 0) to the end of the reference.
    """
    rate_hz = reference.rate_hz
    vmax = config.motor.max_voltage_v
    arm = EmulatedArm(plant or model, config, np.random.default_rng(seed))
    schedule = CameraSchedule(config.camera.rate_hz, 0)
    ticks = max(1, int(round(1e9 / rate_hz)) // STEP_GRID_NS)
    monitor = SafetyMonitor(limits or SafetyLimits())
    monitor.active, monitor.has_gain, monitor.uses_tip = True, True, True
    camera = arm.camera
    previous_u = None
    warm = int(round(warmup_s * rate_hz))
    rows = np.full((warm + reference.steps, 6), np.nan)
    w_measured = np.nan
    controller.reset()
    true_state = getattr(controller, "uses_true_state", False)
    for i in range(rows.shape[0]):
        k = i - warm
        t_ns = i * ticks * STEP_GRID_NS
        theta, w = arm.outputs()
        reading = arm.encoder_reading(theta)
        monitor.encoder(reading, t_ns)
        if schedule.capture_due(t_ns):
            schedule.deliver_later(t_ns, config.camera.latency_s, (t_ns, arm.frame(w)))
        fresh = None
        for capture_ns, frame in schedule.delivered(t_ns):
            found = vision.track_marker(frame, camera, previous_u)
            previous_u = None if found is None else found.u_px
            if found is not None:
                fresh = w_measured = found.deflection_m
                monitor.tip(capture_ns)
        if true_state:
            controller.state = arm.x.copy()
        v = controller.command(k, reading, fresh, reference)
        if monitor.decide(t_ns, v).safe:
            v = 0.0
        v = min(max(v, -vmax), vmax)
        if hasattr(controller, "applied"):
            controller.applied(v)
        rows[i] = (k / rate_hz, theta, w, reading, w_measured, v)
        arm.advance(ticks, v)
    rows = rows[warm:]
    return LoopRecord(*(rows[:, j].copy() for j in range(6)))


@dataclass(frozen=True)
class MoveMetrics:
    """How a move went; times from the move's start [s], deflections [m], voltages [V]."""

    settling_time_s: float  # hub within hub_band of the step AND |tip| <= tip_band_m, for good (NaN: never)
    hub_settling_time_s: float  # hub alone, within hub_band (simulation.step_metrics)
    rise_time_s: float  # 10 % to 90 %
    overshoot_percent: float
    peak_voltage_v: float
    peak_tip_m: float
    residual_tip_m: float  # max |tip| over the last 20 % of the record (simulation.step_metrics)

    def as_dict(self) -> dict:
        return asdict(self)


def settled_since(t, theta, tip, target_rad: float, hub_band: float = 0.02, tip_band_m: float = 0.002,
                  start_rad: float = 0.0) -> float:
    """The first time after which |theta - target| <= hub_band |target - start| and |tip| <= tip_band_m hold."""
    t, theta, tip = (np.asarray(a, dtype=float) for a in (t, theta, tip))
    ok = (np.abs(theta - target_rad) <= hub_band * abs(target_rad - start_rad)) & (np.abs(tip) <= tip_band_m)
    bad = np.flatnonzero(~ok)
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == t.size - 1:
        return float("nan")
    return float(t[bad[-1] + 1])


def move_metrics(record: LoopRecord, target_rad: float, hub_band: float = 0.02, tip_band_m: float = 0.002
                 ) -> MoveMetrics:
    """``MoveMetrics`` of a record from the move's start (true hub angle and tip deflection)."""
    base = step_metrics(record.t, record.theta, record.tip, record.voltage, target_rad)
    settle = settled_since(record.t, record.theta, record.tip, target_rad, hub_band, tip_band_m)
    return MoveMetrics(
        settling_time_s=settle - float(record.t[0]),
        hub_settling_time_s=base.settling_time_s,
        rise_time_s=base.rise_time_s,
        overshoot_percent=base.overshoot_percent,
        peak_voltage_v=base.peak_voltage_v,
        peak_tip_m=base.peak_tip_m,
        residual_tip_m=base.residual_tip_vibration_m,
    )
