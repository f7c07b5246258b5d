"""controller: v = sat(-K (y - y_ref)) on every encoder sample, 0 V whenever it cannot stand behind a command.

A lifecycle node (the ROS convention for an actuator-facing node) that configures
and activates itself unless ``autostart`` is false. See docs/interface.md.

Safe state (0 V, with the reason in the log and the diagnostics): not active; no
valid gain; the last encoder sample older than ``encoder_timeout_s``; the last tip
deflection older than ``tip_timeout_s`` while K_w != 0; an encoder that reads the
same count for ``frozen_encoder_timeout_s`` while the command has pushed one way
with at least ``frozen_check_voltage_v`` all that time (a live hub must move:
on the rig 0.3 V turns it by ~25 counts in 0.5 s), latched until the reading
changes. Non-finite samples, and joint states without a joint named ``hub``, are
ignored (and so go stale). A 50 Hz watchdog publishes the 0 V when samples stop.

A gain is taken only if the model's loop sampled at ``check_rate_hz`` decays at
least at ``min_decay_rate_per_s`` (common.SampledLoop); a setpoint only if it is
finite and within +-``max_setpoint_rad``. Otherwise the previous one is kept.
"""

from __future__ import annotations

import math
from functools import partial

import numpy as np
from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rclpy.lifecycle import Node as LifecycleNode
from rclpy.lifecycle import State, TransitionCallbackReturn
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from . import common

HUB_JOINT = "hub"
FINAL_ZERO_ACK_S = 0.2  # how long the last 0 V waits to be acknowledged before the publisher goes
LOG_THROTTLE_S = 2.0

# reasons for the safe state (the diagnostics' `reason`; details go to the log)
NOT_ACTIVE = "not active"
NO_GAIN = "no valid gain"
NO_ENCODER = "no encoder sample yet"
ENCODER_STALE = "encoder sample stale"
NO_TIP = "no tip deflection yet"
TIP_STALE = "tip deflection stale"
ENCODER_FROZEN = "encoder frozen"


class Controller(LifecycleNode):
    def __init__(self, **kwargs):
        super().__init__("controller", **kwargs)
        config_file = common.declare(self, "config_file", "", "arm config (YAML path or preset name; '' = rig "
                                     "preset) whose model judges whether a gain is stabilising", read_only=True)
        self._config = common.load_config(config_file)
        common.declare(self, "n_segments", self._config.design.n_segments,
                       "segments of the model used to check gains", read_only=True, range=(4, 128))
        common.declare(self, "discretization", self._config.design.discretization,
                       "'fd' or 'fe', discretisation of that model", read_only=True)
        common.declare(self, "design_file", "", "design record whose beam widths that model takes ('' = uniform "
                       "beam), so a gain is judged on the arm it was designed for", read_only=True)
        vmax = self._config.motor.max_voltage_v
        self._vmax = common.declare(self, "max_voltage_v", vmax, "saturation of the commanded voltage, V "
                                    "(at most the motor's rating)", range=(0.0, vmax))
        self._encoder_timeout = common.declare(self, "encoder_timeout_s", 0.05, "an encoder sample older than "
                                               "this, s, commands 0 V", range=(0.001, 1.0))
        self._tip_timeout = common.declare(self, "tip_timeout_s", 0.15, "a tip deflection older than this, s, "
                                           "commands 0 V when K_w != 0 (camera 30 Hz + 10 ms latency)",
                                           range=(0.001, 2.0))
        self._frozen_timeout = common.declare(
            self, "frozen_encoder_timeout_s", 0.5, "an encoder reading unchanged this long, s, while the command "
            "pushes one way with at least frozen_check_voltage_v, is a frozen sensor: 0 V (0 = never)",
            range=(0.0, 10.0))
        self._frozen_voltage = common.declare(
            self, "frozen_check_voltage_v", 0.3, "command magnitude, V, under which the frozen-encoder check rests",
            range=(0.0, vmax))
        common.declare(self, "check_rate_hz", 200.0, "a gain must stabilise the model's loop sampled at this "
                       "rate, Hz: the slowest encoder rate the controller is meant to run at", read_only=True,
                       range=(1.0, 100000.0))
        common.declare(self, "min_decay_rate_per_s", 0.05, "every mode of that sampled loop must decay at least "
                       "this fast, 1/s: spectral radius < exp(-min_decay_rate_per_s / check_rate_hz)",
                       read_only=True, range=(0.0, 1000.0))
        self._max_setpoint = common.declare(self, "max_setpoint_rad", 3.14159, "a setpoint beyond +- this, rad, "
                                            "is rejected (the previous one kept)", range=(0.0, 100.0))
        common.declare(self, "watchdog_rate_hz", 50.0, "rate of the watchdog that commands 0 V when samples "
                       "stop, Hz", read_only=True, range=(1.0, 1000.0))
        common.declare(self, "gain_v_per_rad", math.nan, "initial K_theta, V/rad, validated at configure "
                       "(NaN: none, wait for controller/gain)", read_only=True)
        common.declare(self, "gain_v_per_m", math.nan, "initial K_w, V/m (NaN: 0 when gain_v_per_rad is set)",
                       read_only=True)
        common.declare(self, "latency_window", 500, "samples in the rolling latency/rate window", read_only=True,
                       range=(10, 100000))
        autostart = common.declare(self, "autostart", True, "configure and activate at start-up", read_only=True)
        self.add_post_set_parameters_callback(self._on_parameters_set)

        self._active = False
        self._loop = None
        self._pub = None
        self._entities = []
        self._diagnostics = None
        self._reset_state()
        if autostart:
            if self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
                self.trigger_activate()

    # ------------------------------------------------------------------ state

    def _reset_state(self):
        self._gain = None  # (K_theta, K_w) floats, the last good gain
        self._k_theta = self._k_w = 0.0
        self._setpoint = 0.0
        self._theta = 0.0
        self._encoder_ns = None
        self._w = 0.0
        self._tip_ns = None
        self._moved_ns = None  # when the encoder reading last changed
        self._push_ns = None  # since when the command has pushed one way with at least frozen_check_voltage_v
        self._push_positive = True
        self._frozen = False
        self._reason = NOT_ACTIVE
        self._running = False
        self._commands = 0
        self._safe_commands = 0
        self._rejected_gains = 0
        self._ignored_encoder = 0
        self._ignored_tip = 0
        self._ignored_setpoints = 0
        window = self.get_parameter("latency_window").value
        self._latency_s = np.full(window, np.nan)
        self._latency_i = 0
        self._rate_mark = (0, None)  # (commands, ns) at the last diagnostics report
        self._rate_hz = 0.0

    # run-time parameters and the attribute each one sets
    _LIVE_PARAMETERS = {
        "max_voltage_v": "_vmax",
        "encoder_timeout_s": "_encoder_timeout",
        "tip_timeout_s": "_tip_timeout",
        "frozen_encoder_timeout_s": "_frozen_timeout",
        "frozen_check_voltage_v": "_frozen_voltage",
        "max_setpoint_rad": "_max_setpoint",
    }

    def _on_parameters_set(self, parameters):
        for p in parameters:
            if p.name in self._LIVE_PARAMETERS:
                setattr(self, self._LIVE_PARAMETERS[p.name], p.value)

    # ------------------------------------------------------------------ lifecycle

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        try:
            model = common.arm_model_for(self, self._config, self.get_parameter("n_segments").value,
                                         self.get_parameter("discretization").value,
                                         self.get_parameter("design_file").value)
            self._loop = common.SampledLoop(model.physical, self.get_parameter("check_rate_hz").value,
                                            self.get_parameter("min_decay_rate_per_s").value)
        except Exception as err:  # noqa: BLE001 - rclpy would swallow it; say why configure failed
            self.get_logger().error(f"configure failed: cannot build the rig model: {err}")
            return TransitionCallbackReturn.FAILURE
        self._reset_state()
        self._pub = self.create_publisher(Float64, "motor/voltage", common.COMMAND_QOS)
        self._msg = Float64()
        self._entities = [
            self.create_subscription(JointState, "hub/joint_states", self._on_encoder, common.SENSOR_QOS),
            self.create_subscription(PointStamped, "tip/deflection", self._on_tip, common.SENSOR_QOS),
            self.create_subscription(Float64, "controller/setpoint", self._on_setpoint, common.LATCHED_QOS),
            self.create_subscription(Float64MultiArray, "controller/gain", self._on_gain, common.LATCHED_QOS),
        ]
        self._watchdog = self.create_timer(1.0 / self.get_parameter("watchdog_rate_hz").value, self._on_watchdog)
        self._diagnostics = common.Diagnostics(self, self._report)
        k_theta = self.get_parameter("gain_v_per_rad").value
        k_w = self.get_parameter("gain_v_per_m").value
        if math.isfinite(k_theta) or math.isfinite(k_w):
            self._offer_gain([k_theta, 0.0 if math.isnan(k_w) else k_w], "parameters gain_v_per_rad/gain_v_per_m")
        self._publish_zero()
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        self._active = True
        self._reason = None
        self.get_logger().info("active")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        self._active = False
        self._go_safe(NOT_ACTIVE, "deactivated")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: State) -> TransitionCallbackReturn:
        self._teardown()
        return TransitionCallbackReturn.SUCCESS

    def on_exit(self):
        """Called by main() before the node is destroyed: leave the motor at 0 V."""
        self._active = False
        self._publish_final_zero()

    def _teardown(self):
        self._active = False
        if self._pub is None:
            return
        self._publish_final_zero()
        for sub in self._entities:
            self.destroy_subscription(sub)
        self.destroy_timer(self._watchdog)
        self._diagnostics.destroy()
        self.destroy_publisher(self._pub)
        self._entities, self._pub, self._diagnostics = [], None, None

    # ------------------------------------------------------------------ inputs

    def _on_encoder(self, msg: JointState):
        position = msg.position
        names = list(msg.name)
        if HUB_JOINT not in names:  # never guess which joint is the hub
            self._ignored_encoder += 1
            self.get_logger().warning(f"ignored joint state without a {HUB_JOINT!r} joint (joints {names})",
                                      throttle_duration_sec=LOG_THROTTLE_S)
            return
        index = names.index(HUB_JOINT)
        if len(position) <= index or not math.isfinite(position[index]):
            self._ignored_encoder += 1
            return
        stamp_ns = common.stamp_ns(msg.header.stamp)
        if position[index] != self._theta or self._moved_ns is None:
            self._moved_ns = stamp_ns
            self._frozen = False
        self._theta = position[index]
        self._encoder_ns = stamp_ns
        self._command()

    def _on_tip(self, msg: PointStamped):
        w = msg.point.y
        if not math.isfinite(w):
            self._ignored_tip += 1
            return
        self._w = w
        self._tip_ns = common.stamp_ns(msg.header.stamp)

    def _on_setpoint(self, msg: Float64):
        if not math.isfinite(msg.data):
            self._ignored_setpoints += 1
            self.get_logger().warning(f"ignored non-finite setpoint {msg.data}; keeping {self._setpoint} rad")
            return
        if abs(msg.data) > self._max_setpoint:
            self._ignored_setpoints += 1
            self.get_logger().error(f"rejected setpoint {msg.data} rad beyond max_setpoint_rad +-{self._max_setpoint} "
                                    f"rad; keeping {self._setpoint} rad")
            return
        self._setpoint = msg.data

    def _on_gain(self, msg: Float64MultiArray):
        try:
            gain = common.gain_from_msg(msg)
        except common.GainError as err:
            self._reject_gain(str(err))
            return
        self._offer_gain(gain, "controller/gain")

    def _offer_gain(self, values, source: str) -> bool:
        try:
            gain = common.check_stabilising(self._loop, values)
        except common.GainError as err:
            self._reject_gain(f"{err} (from {source})")
            return False
        self._gain = (float(gain[0]), float(gain[1]))
        self._k_theta, self._k_w = self._gain
        self.get_logger().info(f"gain accepted from {source}: K_theta={gain[0]:.6g} V/rad, K_w={gain[1]:.6g} V/m")
        return True

    def _reject_gain(self, reason: str):
        self._rejected_gains += 1
        kept = "none" if self._gain is None else f"[{self._gain[0]:.6g}, {self._gain[1]:.6g}]"
        self.get_logger().error(f"rejected gain: {reason}; keeping the last good gain {kept}")

    # ------------------------------------------------------------------ output

    def _unsafe(self, now_ns: int):
        """The first reason to command 0 V now, or None."""
        reasons = self._all_unsafe(now_ns)
        return reasons[0] if reasons else None

    def _all_unsafe(self, now_ns: int) -> list:
        """Every reason for 0 V that holds now."""
        reasons = []
        if not self._active:
            reasons.append(NOT_ACTIVE)
        if self._gain is None:
            reasons.append(NO_GAIN)
        if self._encoder_ns is None:
            reasons.append(NO_ENCODER)
        elif abs(now_ns - self._encoder_ns) > self._encoder_timeout * 1e9:
            reasons.append(ENCODER_STALE)
        if self._frozen:
            reasons.append(ENCODER_FROZEN)
        if self._k_w != 0.0:
            if self._tip_ns is None:
                reasons.append(NO_TIP)
            elif abs(now_ns - self._tip_ns) > self._tip_timeout * 1e9:
                reasons.append(TIP_STALE)
        return reasons

    def _command(self):
        now_ns = self.get_clock().now().nanoseconds
        reason = self._unsafe(now_ns)
        if reason is not None:
            self._go_safe(reason, self._detail(reason, now_ns))
            return
        v = -(self._k_theta * (self._theta - self._setpoint) + self._k_w * self._w)
        if self._encoder_frozen(v, now_ns):
            self._frozen = True
            self._go_safe(ENCODER_FROZEN, self._detail(ENCODER_FROZEN, now_ns))
            return
        vmax = self._vmax
        self._msg.data = vmax if v > vmax else (-vmax if v < -vmax else v)
        self._pub.publish(self._msg)
        self._latency_s[self._latency_i % self._latency_s.size] = (
            self.get_clock().now().nanoseconds - self._encoder_ns) * 1e-9
        self._latency_i += 1
        self._commands += 1
        if not self._running:
            self._running = True
            self._reason = None
            self.get_logger().info("running: commanding from fresh samples")

    def _encoder_frozen(self, v: float, now_ns: int) -> bool:
        if abs(v) < self._frozen_voltage or self._frozen_timeout == 0.0:
            self._push_ns = None
            return False
        if self._push_ns is None or (v > 0) != self._push_positive:
            self._push_ns, self._push_positive = now_ns, v > 0
        still_since = max(self._push_ns, self._moved_ns)
        return now_ns - still_since > self._frozen_timeout * 1e9

    def _on_watchdog(self):
        now_ns = self.get_clock().now().nanoseconds
        reason = self._unsafe(now_ns)
        if reason is not None:
            self._go_safe(reason, self._detail(reason, now_ns))

    def _go_safe(self, reason: str, detail: str):
        self._publish_zero()
        self._safe_commands += 1
        if self._running or reason != self._reason:
            self.get_logger().warning(f"commanding 0 V: {detail}")
        self._running = False
        self._reason = reason

    def _publish_zero(self):
        if self._pub is not None:
            self._msg.data = 0.0
            self._pub.publish(self._msg)

    def _publish_final_zero(self):
        """The last 0 V before the publisher goes: wait (briefly) until the subscribers have it."""
        if self._pub is not None:
            self._publish_zero()
            if not self._pub.wait_for_all_acked(Duration(seconds=FINAL_ZERO_ACK_S)):
                self.get_logger().warning(f"the last 0 V was not acknowledged within {FINAL_ZERO_ACK_S} s")

    def _detail(self, reason: str, now_ns: int) -> str:
        if reason == ENCODER_STALE:
            return f"{reason} ({(now_ns - self._encoder_ns) * 1e-9:.3f} s old > encoder_timeout_s {self._encoder_timeout} s)"
        if reason == ENCODER_FROZEN:
            return (f"{reason} (reading {self._theta} rad unchanged for {(now_ns - self._moved_ns) * 1e-9:.3f} s "
                    f"while commanding at least {self._frozen_voltage} V one way; latched until it changes)")
        if reason == TIP_STALE:
            return f"{reason} ({(now_ns - self._tip_ns) * 1e-9:.3f} s old > tip_timeout_s {self._tip_timeout} s)"
        return reason

    # ------------------------------------------------------------------ diagnostics

    def _report(self):
        now_ns = self.get_clock().now().nanoseconds
        marked, mark_ns = self._rate_mark
        if mark_ns is not None and now_ns > mark_ns:
            self._rate_hz = (self._commands - marked) / ((now_ns - mark_ns) * 1e-9)
        self._rate_mark = (self._commands, now_ns)
        lat = self._latency_s[np.isfinite(self._latency_s)]
        median, p95 = (np.percentile(lat, [50, 95]) * 1e3) if lat.size else (math.nan, math.nan)
        # state: the last command's decision; reason: all causes that hold now (else the decision's)
        reason = None if self._running else ("; ".join(self._all_unsafe(now_ns)) or self._reason or NOT_ACTIVE)
        k = self._gain or (math.nan, math.nan)
        values = {
            "state": "safe" if reason else "running",
            "reason": reason or "",
            "gain_v_per_rad": k[0],
            "gain_v_per_m": k[1],
            "control_rate_hz": self._rate_hz,
            "latency_median_ms": float(median),
            "latency_p95_ms": float(p95),
            "commands": self._commands,
            "rejected_gains": self._rejected_gains,
            "zero_commands": self._safe_commands,
            "ignored_encoder_samples": self._ignored_encoder,
            "ignored_tip_samples": self._ignored_tip,
            "ignored_setpoints": self._ignored_setpoints,
            "setpoint_rad": self._setpoint,
            "max_voltage_v": self._vmax,
            "max_setpoint_rad": self._max_setpoint,
        }
        if reason:
            return common.WARN, f"commanding 0 V: {reason}", values
        return common.OK, "running", values


main = partial(common.run, Controller)  # console script entry point: main(args=None) -> exit code


if __name__ == "__main__":
    raise SystemExit(main())
