"""The lockstep rig's loop in one process: the same arm, sensors, tracker and safety rules, no DDS.

What the four nodes do in lockstep (docs/interface.md), step by step at the
physics rate: the plant publishes the encoder's reading and, when due, a camera
frame delivered ``latency_s`` after its capture; the tracker measures the marker;
the controller runs its law (``control_law``: compensator and shaped reference) on
the newest reading and deflection, under ``safety.SafetyMonitor``, restarting the law
when it leaves the safe state; the plant holds that voltage over the next step.
The emulated rig must reproduce this trajectory: a difference means a message was
lost, taken late or handled out of order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import vision
from .arm_model import ArmModel
from .control_law import Compensator, ControlLaw, Shaper
from .emulation import STEP_GRID_NS, CameraSchedule, EmulatedArm
from .parameters import ArmConfig
from .safety import SafetyLimits, SafetyMonitor


@dataclass(frozen=True)
class LoopRecord:
    """Per physics step k at t[k]: true outputs, what the sensors said, and the voltage held over [t[k], t[k+1])."""

    t: np.ndarray  # s
    theta: np.ndarray  # rad, true
    tip: np.ndarray  # m, true
    encoder: np.ndarray  # rad, the reading
    tip_measured: np.ndarray  # m, the controller's newest deflection (NaN before the first)
    voltage: np.ndarray  # V


def simulate_lockstep(model: ArmModel, config: ArmConfig, gain_si, setpoint_rad: float, duration_s: float,
                      rate_hz: float, seed: int = 0, limits: SafetyLimits | None = None,
                      max_voltage_v: float | None = None, shaper: Shaper = Shaper()) -> LoopRecord:
    """The lockstep loop from rest at 0 rad, the setpoint in force from t = 0.

    Parameters
    ----------
    model, config : ArmModel, ArmConfig
        The emulated arm and its encoder and camera.
    gain_si : array_like or Compensator
        [K_theta V/rad, K_w V/m], or a compensator discrete at ``rate_hz``.
    setpoint_rad, duration_s, rate_hz : float
        Hub reference, simulated time, physics (= encoder) rate.
    seed : int
        The plant's noise seed.
    limits : SafetyLimits, optional
        The controller's safety parameters (default: its defaults).
    max_voltage_v : float, optional
        Saturation (default: the motor's).
    shaper : Shaper, optional
        The controller's reference shaper (default: none).

    Returns
    -------
    LoopRecord
    """
    compensator = gain_si if isinstance(gain_si, Compensator) else Compensator.static(gain_si)
    vmax = config.motor.max_voltage_v if max_voltage_v is None else max_voltage_v
    law = ControlLaw(compensator, shaper, vmax)
    law.setpoint_rad = setpoint_rad
    arm = EmulatedArm(model, config, np.random.default_rng(seed))
    schedule = CameraSchedule(config.camera.rate_hz, 0)
    ticks = max(1, int(round(1e9 / rate_hz)) // STEP_GRID_NS)
    monitor = SafetyMonitor(limits or SafetyLimits())
    monitor.active, monitor.has_gain = True, True
    monitor.uses_tip = bool(compensator.d[0, 1] != 0.0 or np.any(compensator.b[:, 1] != 0.0))
    safe = [True]  # whether the last command was the safe state's 0 V
    camera = arm.camera
    previous_u = None
    w_measured = 0.0
    steps = int(round(duration_s * rate_hz)) + 1
    rows = np.full((steps, 6), np.nan)

    def command(theta: float, now_ns: int, from_encoder: bool) -> float:  # as the controller node's _command
        v = (law.on_sample if from_encoder else law.output)(theta, w_measured, now_ns)
        if monitor.decide(now_ns, v).safe:
            safe[0] = True
            return 0.0
        if safe[0]:
            law.restart(theta, now_ns)
            v = law.output(theta, w_measured, now_ns)
            safe[0] = False
        return v

    for k in range(steps):
        t_ns = k * ticks * STEP_GRID_NS
        theta, w = arm.outputs()
        reading = arm.encoder_reading(theta)
        monitor.encoder(reading, t_ns)
        v = command(reading, t_ns, True)
        if schedule.capture_due(t_ns):
            schedule.deliver_later(t_ns, config.camera.latency_s, (t_ns, arm.frame(w)))
        for capture_ns, frame in schedule.delivered(t_ns):
            found = vision.track_marker(frame, camera, previous_u)
            previous_u = None if found is None else found.u_px
            if found is not None:
                w_measured = found.deflection_m
                monitor.tip(capture_ns)
                v = command(reading, t_ns, False)  # the controller re-commands on a fresh deflection
        rows[k] = (t_ns * 1e-9, theta, w, reading, w_measured if monitor.tip_ns is not None else np.nan, v)
        arm.advance(ticks, min(max(v, -vmax), vmax))
    return LoopRecord(*(rows[:, i].copy() for i in range(6)))
