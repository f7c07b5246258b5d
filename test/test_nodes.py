"""The rig's nodes, in process, as Given/When/Then tests: a fresh rclpy.Context per test
(see conftest.py for the domain)."""

import ast
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from flexarm_ros import arm_model, design_record, gain_check, vision
from flexarm_ros.nodes import common
from flexarm_ros.nodes.controller import Controller
from flexarm_ros.parameters import preset

ROOT = Path(__file__).resolve().parent.parent
DEEP_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)  # a probe that loses no sample
RIG = preset("rig")
MODEL = arm_model.build(RIG)
GOOD_GAIN = [2.0, -4.0]  # V/rad, V/m
OTHER_GAIN = [1.0, -4.0]
DEMO_GAIN = [1.0242, -5.2809]  # the rig demo's designed gain
LOOP = gain_check.SampledLoop(MODEL.physical, 200.0, 0.05)  # the controller's default check


class Rig:
    """A context, an executor, the nodes under test and a probe node that plays the rest of the rig."""

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = []
        self.probe = self.add(Node("probe", context=self.context))
        self.received = {}

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def listen(self, msg_type, topic, qos=common.SENSOR_QOS):
        log = self.received.setdefault(topic, [])
        self.probe.create_subscription(msg_type, topic, lambda m: log.append((time.monotonic(), m)), qos)
        return log

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.005)

    def spin_until(self, predicate, timeout=3.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.005)
        return predicate()

    def now(self):
        return self.probe.get_clock().now()

    def close(self):
        for node in reversed(self.nodes):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()
        self.context.try_shutdown()


@pytest.fixture
def rig():
    r = Rig()
    try:
        yield r
    finally:
        r.close()


# --------------------------------------------------------------------------- controller


class ControllerBench:
    """A controller with a probe that feeds it encoder, tip, setpoint and gain, and records its voltages."""

    def __init__(self, rig, gain=None, **parameters):
        parameters.setdefault("watchdog_rate_hz", 1.0)  # so no watchdog 0 V comes between a sample and its command
        parameters.setdefault("frozen_encoder_timeout_s", 0.0)  # the probe repeats readings; tested on its own below
        parameters.setdefault("resume_hold_s", 0.0)  # a sample's command at once; the hold is test_safety's
        # sensor timeouts far above this process's stalls on a loaded machine; the tests of a timeout set it
        parameters.setdefault("encoder_timeout_s", 1.0)
        parameters.setdefault("tip_timeout_s", 1.0)
        overrides = [Parameter(k, value=v) for k, v in parameters.items()]
        self.rig = rig
        self.node = rig.add(Controller(context=rig.context, parameter_overrides=overrides))
        self.volts = rig.listen(Float64, "motor/voltage", common.COMMAND_QOS)
        p = rig.probe
        self.encoder = p.create_publisher(JointState, "hub/joint_states", common.SENSOR_QOS)
        self.tip = p.create_publisher(PointStamped, "tip/deflection", common.SENSOR_QOS)
        self.setpoint = p.create_publisher(Float64, "controller/setpoint", common.LATCHED_QOS)
        self.gain = p.create_publisher(Float64MultiArray, "controller/gain", common.LATCHED_QOS)
        if parameters.get("autostart", True):
            rig.spin_until(lambda: self.encoder.get_subscription_count() and self.gain.get_subscription_count(), 3.0)
        if gain is not None:
            self.send_gain(gain)

    def send_gain(self, msg_or_values):
        """Publish a gain; wait until the controller has taken it or refused it (a deadline, not a fixed time)."""
        msg = msg_or_values if isinstance(msg_or_values, Float64MultiArray) else common.gain_to_msg(msg_or_values)
        node, rejected = self.node, self.node._rejected_gains
        try:
            wanted = tuple(common.gain_from_msg(msg).tolist())
        except gain_check.GainError:
            wanted = None
        self.gain.publish(msg)
        self.rig.spin_until(
            lambda: node._rejected_gains > rejected or (wanted is not None and node._gain == wanted), 3.0)

    def send_setpoint(self, rad):
        self.setpoint.publish(Float64(data=rad))
        self.rig.spin_for(0.05)

    def send_tip(self, w, age_s=0.0):
        msg = PointStamped()
        msg.header.stamp = (self.rig.now() - Duration(nanoseconds=int(age_s * 1e9))).to_msg()
        msg.header.frame_id = "hub"
        msg.point.y = w
        self.tip.publish(msg)
        self.rig.spin_for(0.02)

    def send_encoder(self, theta, names=("hub",)):
        """Publish one sample; return the voltages that arrived after it, its command among them.

        Waits until every voltage the controller published meanwhile has arrived (a late 0 V from
        start-up or from the watchdog may come first, so tests look for the command *in* the list).
        """
        start = len(self.volts)
        positions = [theta] if len(names) <= 1 else [theta] * len(names)
        msg = JointState(name=list(names), position=positions)
        msg.header.stamp = self.rig.now().to_msg()
        node, ignored = self.node, self.node._ignored_encoder
        published_before = node._commands + node._safe_commands
        self.encoder.publish(msg)
        self.rig.spin_until(lambda: node._encoder_ns == common.stamp_ns(msg.header.stamp)
                            or node._ignored_encoder > ignored, 1.0)  # the controller has taken it
        self.rig.spin_until(
            lambda: len(self.volts) - start >= node._commands + node._safe_commands - published_before, 1.0)
        self.rig.spin_for(0.01)
        return [m.data for _, m in self.volts[start:]]

    def report(self):
        """The controller's diagnostics values, as published (strings)."""
        return {kv.key: kv.value for kv in self.node._diagnostics.publish().values}


def only_zeros(volts) -> bool:
    """Commands arrived, and every one was 0 V (an empty list would prove nothing)."""
    return bool(volts) and all(v == 0.0 for v in volts)


def test_given_no_gain_when_encoder_samples_arrive_then_the_controller_commands_zero_volts_and_says_why(rig):
    bench = ControllerBench(rig)
    volts = []
    for theta in (0.3, -0.4, 1.0):
        bench.send_tip(0.0)
        volts += bench.send_encoder(theta)
    assert volts and all(v == 0.0 for v in volts)
    report = bench.report()
    assert report["state"] == "safe" and "no valid gain" in report["reason"]


def test_given_a_gain_and_samples_then_the_voltage_is_minus_k_times_the_error_saturated(rig):
    bench = ControllerBench(rig, GOOD_GAIN)
    bench.send_setpoint(0.5)
    bench.send_tip(0.01)
    # v = -(K_theta (theta - ref) + K_w w) = -(2 (0.3 - 0.5) - 4 * 0.01) = 0.44 V
    assert pytest.approx(0.44, abs=1e-12) in bench.send_encoder(0.3)
    bench.send_tip(0.01)
    # -(2 (-10 - 0.5) - 0.04) = 21.04 V -> the rig motor's 12 V
    assert 12.0 in bench.send_encoder(-10.0)
    assert bench.node.set_parameters([Parameter("max_voltage_v", value=5.0)])[0].successful
    bench.send_tip(0.01)
    assert -5.0 in bench.send_encoder(10.0)
    assert bench.report()["state"] == "running"


def test_given_a_running_loop_when_the_encoder_stops_then_zero_volts_follow_within_the_timeout(rig):
    bench = ControllerBench(rig, GOOD_GAIN, watchdog_rate_hz=50.0, encoder_timeout_s=0.05)
    bench.send_tip(0.0)
    assert pytest.approx(-0.6) in bench.send_encoder(0.3)
    last_sample = time.monotonic() - 0.03
    rig.spin_until(lambda: bench.volts[-1][1].data == 0.0, 1.0)
    zero_at = bench.volts[-1][0]
    # encoder_timeout_s 0.05 + one 50 Hz watchdog period, with slack for this machine's stalls
    assert bench.volts[-1][1].data == 0.0
    assert zero_at - last_sample < 0.05 + 0.02 + 0.05
    assert "encoder sample stale" in bench.report()["reason"]


def test_given_a_tip_gain_when_the_tip_deflection_is_stale_then_zero_volts(rig):
    bench = ControllerBench(rig, GOOD_GAIN, tip_timeout_s=0.05)
    bench.send_tip(0.0)
    assert any(v != 0.0 for v in bench.send_encoder(0.1))
    rig.spin_for(0.1)
    assert only_zeros(bench.send_encoder(0.1))
    assert "tip deflection stale" in bench.report()["reason"]


def test_given_non_finite_samples_then_they_are_ignored_counted_and_go_stale(rig):
    bench = ControllerBench(rig, GOOD_GAIN, watchdog_rate_hz=50.0, encoder_timeout_s=0.05)
    bench.send_tip(0.0)
    assert pytest.approx(-0.4) in bench.send_encoder(0.2)
    assert all(v == 0.0 for v in bench.send_encoder(math.nan))  # no command computed from it
    bench.send_tip(math.inf)
    bench.send_encoder(-math.inf)
    assert rig.spin_until(lambda: bench.node._ignored_encoder == 2, 1.0)
    report = bench.report()
    assert (report["ignored_encoder_samples"], report["ignored_tip_samples"]) == ("2", "1")
    rig.spin_for(0.12)
    assert bench.volts[-1][1].data == 0.0 and bench.report()["state"] == "safe"


@pytest.mark.parametrize("names", [("wrist",), (), ("wrist", "elbow")])
def test_given_a_joint_state_without_a_hub_joint_then_it_is_ignored_counted_and_commands_nothing(rig, names):
    # Given: a running loop on the hub at 0.2 rad
    bench = ControllerBench(rig, GOOD_GAIN)
    bench.send_tip(0.0)
    assert pytest.approx(-0.4) in bench.send_encoder(0.2)
    # When: a joint state of another joint (or of none) arrives
    volts = bench.send_encoder(0.7, names=names)
    # Then: it is not taken as the hub: no command from it, counted, the hub angle kept
    assert all(v == 0.0 for v in volts)
    assert bench.node._theta == 0.2 and bench.report()["ignored_encoder_samples"] == "1"
    bench.send_tip(0.0)
    assert pytest.approx(-0.6) in bench.send_encoder(0.3, names=("wrist", "hub"))  # the hub found by name


def test_given_a_setpoint_beyond_max_setpoint_rad_then_it_is_rejected_and_the_previous_one_kept(rig):
    # Given: a running loop at setpoint 0.5 rad
    bench = ControllerBench(rig, GOOD_GAIN)
    assert bench.node.get_parameter("max_setpoint_rad").value == pytest.approx(3.14159)
    bench.send_setpoint(0.5)
    # When: setpoints beyond +-3.14159 rad arrive
    bench.send_setpoint(4.0)
    bench.send_setpoint(-100.0)
    # Then: both rejected and counted; the command still follows 0.5 rad
    assert bench.node._setpoint == 0.5 and bench.report()["ignored_setpoints"] == "2"
    bench.send_tip(0.0)
    assert pytest.approx(1.0) in bench.send_encoder(0.0)
    # ... and one within the limit (which can be narrowed at run time) is taken
    assert bench.node.set_parameters([Parameter("max_setpoint_rad", value=1.0)])[0].successful
    bench.send_setpoint(1.5)
    bench.send_setpoint(-0.9)
    assert bench.node._setpoint == -0.9 and bench.report()["ignored_setpoints"] == "3"


@pytest.mark.parametrize("leave", ["on_exit", "shutdown"])
def test_given_a_running_loop_when_the_controller_exits_then_the_last_voltage_received_is_zero(rig, leave):
    # Given: the loop commands a non-zero voltage
    bench = ControllerBench(rig, GOOD_GAIN)
    bench.send_tip(0.0)
    assert pytest.approx(-0.6) in bench.send_encoder(0.3)
    # When: main() calls on_exit, or the node is shut down (teardown destroys the publisher)
    if leave == "on_exit":
        bench.node.on_exit()
    else:
        assert bench.node.trigger_shutdown() == TransitionCallbackReturn.SUCCESS
        assert bench.node._pub is None
    # Then: the subscriber has a 0 V as the last command
    assert rig.spin_until(lambda: bench.volts[-1][1].data == 0.0, 1.0)


def _message(values, dims=common.GAIN_LAYOUT):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=0) for label, size in dims]
    msg.data = [float(v) for v in values]
    return msg


def _continuous_abscissa(gain):
    ss = MODEL.physical
    return max(np.linalg.eigvals(ss.A - ss.B @ np.reshape(gain, (1, -1)) @ ss.C).real)


def test_given_negative_k_theta_then_it_really_destabilises_the_rig_model():
    assert LOOP.spectral_radius([-1.0, 0.0]) > 1.001
    assert LOOP.spectral_radius(GOOD_GAIN) < LOOP.bound


@pytest.mark.parametrize("gain, why", [
    ([1e4, 0.0], "diverges sampled at 200 Hz although the continuous loop is stable"),
    ([1e-6, 0.0], "decays at 3.5e-7 /s: no margin"),
])
def test_given_a_gain_only_the_continuous_loop_accepts_when_checked_then_the_sampled_check_refuses_it(gain, why):
    # Given: the continuous-time loop calls it stable (the old check accepted it)
    assert _continuous_abscissa(gain) < 0
    # When: it is checked as the controller does, sampled at 200 Hz with a 0.05 /s decay margin
    with pytest.raises(gain_check.GainError, match=r"spectral radius .* >= 0\.9997500\d* = exp\(-0\.05 /s / 200 Hz\)"):
        gain_check.check_stabilising(LOOP, gain)
    # Then: refused, and rightly so
    radius = LOOP.spectral_radius(gain)
    assert radius == pytest.approx(2.0149, abs=1e-3) if gain[0] == 1e4 else radius > LOOP.bound


@pytest.mark.parametrize("gain", [GOOD_GAIN, DEMO_GAIN, [5.0, 0.0]])
def test_given_a_gain_with_margin_then_the_sampled_check_accepts_it_at_200_and_500_hz(gain):
    for rate in (200.0, 500.0):
        loop = gain_check.SampledLoop(MODEL.physical, rate, 0.05)
        assert gain_check.check_stabilising(loop, gain).tolist() == gain
        assert -math.log(loop.spectral_radius(gain)) * rate == pytest.approx(-_continuous_abscissa(gain), rel=5e-3)


@pytest.mark.parametrize("bad, why", [
    (_message([math.nan, 0.0]), "non-finite"),
    (_message([1.0, 0.0, 3.0]), "data must hold 2"),
    (_message([1.0, 0.0, 3.0], (("input", 1), ("output", 3))), "layout dims"),
    (_message([1.0], (("input", 1), ("output", 2))), "data must hold 2"),
    (_message([-1.0, 0.0]), "does not stabilise"),
    (_message([1e4, 0.0]), "does not stabilise"),
    (_message([1e-6, 0.0]), "does not stabilise"),
])
def test_given_a_good_gain_when_a_bad_one_arrives_then_it_is_rejected_and_the_good_one_stays(rig, bad, why):
    bench = ControllerBench(rig, GOOD_GAIN)
    with pytest.raises(gain_check.GainError, match=why):
        common.gain_from_msg(bad) if why != "does not stabilise" else gain_check.check_stabilising(
            LOOP, common.gain_from_msg(bad))
    bench.send_gain(bad)
    report = bench.report()
    assert report["rejected_gains"] == "1"
    assert (float(report["gain_v_per_rad"]), float(report["gain_v_per_m"])) == tuple(GOOD_GAIN)
    bench.send_tip(0.0)
    assert pytest.approx(-0.5) in bench.send_encoder(0.25)  # still -2 * 0.25
    bench.send_gain(OTHER_GAIN)  # and a later good gain is still taken
    bench.send_tip(0.0)
    assert pytest.approx(-0.25) in bench.send_encoder(0.25)


def test_given_an_out_of_range_or_read_only_parameter_then_it_is_refused_with_a_reason_and_the_node_lives(rig):
    bench = ControllerBench(rig, GOOD_GAIN)
    for name, value in (("max_voltage_v", 100.0), ("encoder_timeout_s", -1.0), ("tip_timeout_s", 10.0)):
        result = bench.node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and "out of range" in result.reason
    result = bench.node.set_parameters([Parameter("config_file", value="paper")])[0]
    assert not result.successful and "read-only" in result.reason
    assert bench.node.get_parameter("max_voltage_v").value == 12.0
    bench.send_tip(0.0)
    assert pytest.approx(-0.2) in bench.send_encoder(0.1)


def test_given_autostart_false_then_it_waits_unconfigured_and_publishes_zero_on_deactivate(rig):
    bench = ControllerBench(rig, autostart=False, gain_v_per_rad=2.0)
    assert bench.node._pub is None
    assert bench.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert bench.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    rig.spin_for(0.1)
    bench.send_tip(0.0)
    assert pytest.approx(-0.2) in bench.send_encoder(0.1)  # initial gain from parameters, K_w = 0
    bench.node.trigger_deactivate()
    rig.spin_for(0.05)
    assert bench.volts[-1][1].data == 0.0
    assert only_zeros(bench.send_encoder(0.1))
    assert "not active" in bench.report()["reason"]


def test_given_a_destabilising_initial_gain_parameter_then_it_is_refused_and_no_gain_is_in_force(rig):
    bench = ControllerBench(rig, gain_v_per_rad=-1.0)
    assert bench.report()["rejected_gains"] == "1"
    bench.send_tip(0.0)
    assert only_zeros(bench.send_encoder(0.1))


def test_given_a_running_loop_then_diagnostics_report_rate_and_latency(rig):
    bench = ControllerBench(rig)
    diagnostics = rig.listen(__import__("diagnostic_msgs.msg", fromlist=["DiagnosticArray"]).DiagnosticArray,
                             "/diagnostics", common.DIAGNOSTICS_QOS)
    bench.send_gain(GOOD_GAIN)
    for _ in range(20):
        bench.send_tip(0.0)
        bench.send_encoder(0.1)
    assert rig.spin_until(lambda: any(s.name == "flexarm/controller" for _, d in diagnostics for s in d.status), 2.5)
    report = bench.report()
    assert int(report["commands"]) >= 20
    assert 0 < float(report["latency_median_ms"]) <= float(report["latency_p95_ms"]) < 50
    keys = {"state", "reason", "gain_v_per_rad", "gain_v_per_m", "control_rate_hz", "latency_median_ms",
            "latency_p95_ms", "commands", "rejected_gains"}
    assert keys <= set(report)


# --------------------------------------------------------------------------- plant


class ControllerProbe:
    """Plays the controller to a lockstep plant: answers every encoder sample with an echo of ``volts``."""

    ECHO_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)  # the contract's, typed out

    def __init__(self, rig, volts):
        self.volts, self.answering, self.answered = volts, True, 0
        self.echo = rig.probe.create_publisher(JointState, "controller/command", self.ECHO_QOS)
        rig.probe.create_subscription(JointState, "hub/joint_states", self._on_sample, common.SENSOR_QOS)

    def _on_sample(self, msg):
        if self.answering:
            echo = JointState(name=["hub", "tip"], position=[msg.position[0], 0.0], effort=[self.volts, 0.0])
            echo.header.stamp = msg.header.stamp
            self.echo.publish(echo)
            self.answered += 1


def _lockstep_plant(rig, **parameters):
    from flexarm_ros.nodes.plant import Plant

    overrides = [Parameter("lockstep", value=True), Parameter("physics_rate_hz", value=200.0)]
    overrides += [Parameter(k, value=v) for k, v in parameters.items()]
    return rig.add(Plant(context=rig.context, parameter_overrides=overrides))


def _seconds(msg):
    return common.stamp_ns(msg.header.stamp) * 1e-9


def test_given_a_constant_voltage_in_lockstep_then_the_plant_follows_the_exact_physics_and_plays_its_sensors(rig):
    from scipy.integrate import solve_ivp

    # Given: a lockstep plant and a controller (the probe) answering every sample with 2 V from t = 0
    plant = _lockstep_plant(rig, paused=True)
    truth = rig.listen(JointState, "plant/ground_truth", DEEP_QOS)
    encoder = rig.listen(JointState, "hub/joint_states", DEEP_QOS)
    images = rig.listen(Image, "camera/image_raw", DEEP_QOS)
    infos = rig.listen(CameraInfo, "camera/camera_info", DEEP_QOS)
    probe = ControllerProbe(rig, 2.0)
    assert rig.spin_until(lambda: probe.echo.get_subscription_count() and plant._encoder_pub.get_subscription_count()
                          >= 2, 5.0)
    # When: simulated time runs for 1.2 s
    assert plant.set_parameters([Parameter("paused", value=False)])[0].successful
    assert rig.spin_until(lambda: truth and _seconds(truth[-1][1]) >= 1.2, 30.0)
    plant.set_parameters([Parameter("paused", value=True)])
    # Then: fixed steps of 5 ms from t = 0, each sample answered (no timeout), every sample delivered
    stamps = [_seconds(m) for _, m in truth]
    np.testing.assert_allclose(stamps, np.arange(len(stamps)) * 0.005, atol=1e-12)
    assert plant._gate.timeouts == {"controller": 0, "tip_tracker": 0}
    # ... the state is x' = A x + B 2 V from rest, integrated here independently of the plant's ZOH
    ss = MODEL.physical
    last = truth[-1][1]
    t_end = _seconds(last)
    sol = solve_ivp(lambda t, x: ss.A @ x + ss.B[:, 0] * 2.0, (0.0, t_end), np.zeros(ss.A.shape[0]),
                    method="DOP853", rtol=1e-11, atol=1e-14)
    x = sol.y[:, -1]
    m = ss.A.shape[0] // 2
    np.testing.assert_allclose(last.position, ss.C @ x, rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(last.velocity, ss.C[:, :m] @ x[m:], rtol=1e-6, atol=1e-10)
    # ... and the hub turns at about the motor's steady speed r K_m V / (R B_m + K_m K_b) (beam sways around it)
    motor = RIG.motor
    steady = motor.gear_ratio * motor.torque_constant_n_m_per_a * 2.0 / (
        motor.resistance_ohm * motor.friction_n_m_s_per_rad
        + motor.torque_constant_n_m_per_a * motor.back_emf_v_s_per_rad)
    late = [msg.velocity[0] for _, msg in truth if _seconds(msg) > t_end - 0.5]
    assert np.mean(late) == pytest.approx(steady, rel=0.2)

    # the encoder: every step, quantised to 4096 counts, within half a count of the truth at the same stamp
    count = 2 * math.pi / RIG.encoder.counts_per_rev
    by_stamp = {_seconds(msg): msg.position[0] for _, msg in truth}
    samples = [(_seconds(msg), msg.position[0]) for _, msg in encoder if _seconds(msg) in by_stamp]
    assert len(samples) >= len(by_stamp) - 2  # (the last sample or two may still be on their way)
    for t, theta in samples:
        assert theta / count == pytest.approx(round(theta / count), abs=1e-9)
        assert abs(theta - by_stamp[t]) <= count / 2 + 1e-12

    # the camera: captured on the first step at or after each 1/30 s, stamped at capture, marker at the truth
    expected = [math.ceil(j / 30.0 / 0.005 - 1e-9) * 0.005 for j in range(40)]
    captured = sorted({_seconds(msg) for _, msg in images})
    assert len(captured) >= 30
    np.testing.assert_allclose(captured, expected[:len(captured)], atol=1e-12)
    frame = images[-1][1]
    assert (frame.encoding, frame.width, frame.height, frame.step) == ("mono8", 640, 480, 640)
    info = infos[-1][1]
    f, cx, cy = RIG.camera.focal_length_px, 319.5, 239.5
    assert info.k.tolist() == [f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0]
    camera = vision.CameraModel.from_config(RIG.camera, vision.marker_distance_m(RIG))
    seen = vision.track_marker(vision.image_from_buffer("mono8", 480, 640, 640, frame.data), camera)
    assert seen is not None
    tip_at = {_seconds(msg): msg.position[1] for _, msg in truth}
    assert seen.deflection_m == pytest.approx(tip_at[_seconds(frame)], abs=2e-4)


def test_given_a_stalled_controller_in_lockstep_then_the_plant_waits_then_times_out_and_says_so(rig):
    # Given: a lockstep plant whose controller answers, then stops answering
    plant = _lockstep_plant(rig, lockstep_timeout_s=0.5)
    truth = rig.listen(JointState, "plant/ground_truth", DEEP_QOS)
    probe = ControllerProbe(rig, 1.0)
    assert rig.spin_until(lambda: truth and _seconds(truth[-1][1]) >= 0.2, 30.0)
    probe.answering = False
    # When: the plant has published a sample that is not answered
    assert rig.spin_until(lambda: plant._gate.awaited_sample() is not None, 5.0)
    held_at = plant._sim_ns
    waited_from = time.monotonic()
    # Then: simulated time holds for lockstep_timeout_s, then goes on, counted, reported, not waited for again
    assert rig.spin_until(lambda: plant._sim_ns > held_at, 10.0)
    assert time.monotonic() - waited_from >= 0.5 - 0.15  # the re-sent sample went unanswered too
    assert plant._gate.timeouts["controller"] == 1 and "controller" in plant._gate.given_up
    status = plant._diagnostics.publish()
    values = {kv.key: kv.value for kv in status.values}
    assert status.level == common.WARN and "not waiting for ['controller']" in status.message
    assert (values["lockstep_timeouts_controller"], values["given_up_on"]) == ("1", "controller")
    # ... and the input falls to 0 V once the last command is older than command_timeout_s (simulated)
    assert rig.spin_until(lambda: plant._sim_ns > held_at + 0.2e9, 10.0)
    assert plant._applied_v == 0.0
    # ... until the controller answers again: then it is waited for once more
    probe.answering = True
    assert rig.spin_until(lambda: "controller" not in plant._gate.given_up, 5.0)


def test_given_a_frozen_encoder_fault_then_the_plant_repeats_the_last_value_with_fresh_stamps(rig):
    from flexarm_ros.nodes.plant import Plant

    plant = rig.add(Plant(context=rig.context, parameter_overrides=[
        Parameter("initial_angle_rad", value=0.3), Parameter("encoder_frozen", value=True)]))
    encoder = rig.listen(JointState, "hub/joint_states", DEEP_QOS)
    truth = rig.listen(JointState, "plant/ground_truth", DEEP_QOS)
    volts = rig.probe.create_publisher(Float64, "motor/voltage", common.COMMAND_QOS)
    rig.spin_until(lambda: len(encoder) > 5 and volts.get_subscription_count(), 3.0)
    assert truth[-1][1].position[0] == pytest.approx(0.3)  # starts at rest at initial_angle_rad
    commands = rig.probe.create_timer(0.02, lambda: volts.publish(Float64(data=5.0)))
    rig.spin_for(0.4)
    assert abs(truth[-1][1].position[0] - 0.3) > 0.05  # the arm moves...
    assert len({m.position[0] for _, m in encoder}) == 1  # ... the frozen encoder does not
    rig.probe.destroy_timer(commands)  # commands stop: 0 V after command_timeout_s 0.1
    assert plant._input_v(plant.get_clock().now().nanoseconds) == 5.0
    rig.spin_for(0.15)
    assert plant._input_v(plant.get_clock().now().nanoseconds) == 0.0
    assert common.stamp_ns(encoder[-1][1].header.stamp) > common.stamp_ns(encoder[0][1].header.stamp)
    assert plant.set_parameters([Parameter("added_latency_s", value=5.0)])[0].successful is False


def test_given_a_command_during_a_step_then_the_plant_holds_the_previous_voltage_over_it(rig):
    from flexarm_ros.nodes.plant import Plant

    # Given: a plant at rest, stepped by hand (not spun), its clock started
    plant = Plant(context=rig.context, parameter_overrides=[Parameter("command_timeout_s", value=10.0)])
    try:
        plant._wall_step()
        # When: 2 V arrives during the first step
        plant._on_voltage(Float64(data=2.0))
        time.sleep(0.005)
        plant._wall_step()
        # Then: that step integrated the 0 V applied at its start; the 2 V drives the next one
        assert not np.any(plant._arm.x) and plant._applied_v == 2.0
        time.sleep(0.005)
        plant._wall_step()
        assert plant._arm.C[0] @ plant._arm.x > 0
    finally:
        plant.destroy_node()


def test_given_a_non_finite_command_then_the_plant_commands_zero_volts_and_counts_it(rig):
    from flexarm_ros.nodes.plant import Plant

    # Given: a plant driven at 5 V
    plant = Plant(context=rig.context)
    try:
        plant._on_voltage(Float64(data=5.0))
        first_ns = plant._command_ns
        assert plant._input_v(plant.get_clock().now().nanoseconds) == 5.0
        # When: NaN, then inf, arrive
        for bad in (math.nan, math.inf):
            plant._on_voltage(Float64(data=bad))
        # Then: a fresh command of 0 V (not the previous 5 V, not "no command"), counted in the diagnostics
        assert plant._command_ns >= first_ns and plant._voltage == 0.0
        assert plant._input_v(plant.get_clock().now().nanoseconds) == 0.0
        values = {kv.key: kv.value for kv in plant._diagnostics.publish().values}
        assert (values["nonfinite_commands"], values["commanded"]) == ("2", "True")
    finally:
        plant.destroy_node()


# --------------------------------------------------------------------------- tip tracker


def _image(frame, encoding="mono8", truncate=0):
    msg = Image(height=frame.shape[0], width=frame.shape[1], encoding=encoding, step=frame.shape[1])
    msg.data = frame.tobytes()[: frame.size - truncate]
    return msg


def test_given_rendered_frames_then_the_tracker_publishes_the_deflection_and_nothing_for_bad_images(rig):
    from flexarm_ros.nodes.tip_tracker import TipTracker

    tracker = rig.add(TipTracker(context=rig.context))
    # the default marker_distance_m 0 derives it from the config: the marker is on the beam's end face
    assert tracker.get_parameter("marker_distance_m").value == 0.0
    assert tracker._distance_m == vision.marker_distance_m(RIG) == RIG.beam.length_m
    tips = rig.listen(PointStamped, "tip/deflection")
    images = rig.probe.create_publisher(Image, "camera/image_raw", common.SENSOR_QOS)
    rig.spin_until(lambda: images.get_subscription_count(), 3.0)
    rig.spin_for(0.1)
    camera = vision.CameraModel.from_config(RIG.camera, vision.marker_distance_m(RIG))
    rng = np.random.default_rng(5)
    w = 0.0123
    good = _image(vision.render_marker(camera, w, RIG.camera.noise_std, rng))
    good.header.stamp.sec, good.header.stamp.nanosec = 12, 345
    images.publish(good)
    assert rig.spin_until(lambda: tips, 2.0)
    tip = tips[-1][1]
    assert tip.header.frame_id == "hub" and (tip.header.stamp.sec, tip.header.stamp.nanosec) == (12, 345)
    assert tip.point.y == pytest.approx(w, abs=1e-4)  # sub-pixel: 1 px is 1.9 mm here

    bad = [_image(vision.render_marker(camera, w, 0.0, None), truncate=640),
           _image(vision.render_marker(camera, w, 0.0, None), encoding="rgb8"),
           _image(np.full((480, 640), 20, dtype=np.uint8))]  # no marker
    for msg in bad:
        images.publish(msg)
    rig.spin_for(0.3)
    assert len(tips) == 1  # never a made-up value
    values = {kv.key: kv.value for kv in tracker._diagnostics.publish().values}
    assert (values["bad_images"], values["no_detection"], values["published"]) == ("2", "1", "1")
    assert "no marker" in values["last_problem"]


@pytest.mark.parametrize("u_sign", [1, -1])
def test_given_camera_info_then_the_tracker_uses_its_focal_length_and_keeps_the_configured_image_sign(
        rig, tmp_path, u_sign):
    from flexarm_ros.nodes.tip_tracker import TipTracker

    # Given: a tracker whose config mounts the camera with image sign u_sign
    config = tmp_path / "rig.yaml"
    config.write_text((ROOT / "config" / "rig.yaml").read_text().replace("\ncamera:\n",
                                                                         f"\ncamera:\n  u_axis_sign: {u_sign}\n"))
    rig.add(TipTracker(context=rig.context, parameter_overrides=[Parameter("config_file", value=str(config))]))
    tips = rig.listen(PointStamped, "tip/deflection")
    images = rig.probe.create_publisher(Image, "camera/image_raw", common.SENSOR_QOS)
    infos = rig.probe.create_publisher(CameraInfo, "camera/camera_info", common.SENSOR_QOS)
    rig.spin_until(lambda: images.get_subscription_count() and infos.get_subscription_count(), 3.0)
    rig.spin_for(0.1)
    f, cx = 800.0, 300.0
    camera = vision.CameraModel(640, 480, f, vision.marker_distance_m(RIG), RIG.camera.marker_radius_m, cx, 239.5,
                                u_sign=u_sign)
    # When: camera_info (which says nothing of the mounting) arrives, then a frame
    infos.publish(CameraInfo(width=640, height=480, k=[f, 0.0, cx, 0.0, f, 239.5, 0.0, 0.0, 1.0]))
    rig.spin_for(0.1)
    images.publish(_image(vision.render_marker(camera, -0.02, 0.0, None)))
    assert rig.spin_until(lambda: tips, 2.0)
    # Then: its focal length and principal point are used, with the configured sign
    assert tips[-1][1].point.y == pytest.approx(-0.02, abs=1e-4)


# --------------------------------------------------------------------------- designer


def _redesign(rig, node):
    from std_srvs.srv import Trigger

    client = rig.probe.create_client(Trigger, "designer/redesign")
    assert rig.spin_until(client.service_is_ready, 3.0)
    future = client.call_async(Trigger.Request())
    assert rig.spin_until(future.done, 10.0)
    return future.result()


def _late_gain(rig):
    """What a subscriber that joins now receives on controller/gain."""
    got = []
    sub = rig.probe.create_subscription(Float64MultiArray, "controller/gain", got.append, common.LATCHED_QOS)
    rig.spin_until(lambda: got, 3.0)
    rig.probe.destroy_subscription(sub)
    return [common.gain_from_msg(m).tolist() for m in got]


def test_given_the_designer_then_a_late_subscriber_gets_the_designed_gain_and_a_failed_redesign_keeps_it(rig, tmp_path):
    from flexarm_ros.nodes.designer import Designer

    path = tmp_path / "design.json"
    previous = tmp_path / "design.previous.json"
    assert design_record.previous_path(path) == previous
    path.write_text("an older design\n")  # a start-up design replaces it, and keeps it
    designer = rig.add(Designer(context=rig.context, parameter_overrides=[Parameter("design_file", value=str(path))]))
    rig.spin_for(0.2)
    record = design_record.load(path)  # written atomically before the gain went out
    assert previous.read_text() == "an older design\n"
    assert _late_gain(rig) == [pytest.approx(record["gain_si"])]
    gain_check.check_stabilising(LOOP, record["gain_si"])

    files = {path: path.read_bytes(), previous: previous.read_bytes()}
    assert designer.set_parameters([Parameter("load_design", value=str(tmp_path / "missing.json"))])[0].successful
    response = _redesign(rig, designer)
    assert not response.success and "cannot read design" in response.message
    assert _late_gain(rig) == [pytest.approx(record["gain_si"])]
    designer.set_parameters([Parameter("load_design", value=""),
                             Parameter("config_file", value=str(tmp_path / "missing.yaml"))])
    assert not _redesign(rig, designer).success  # a computed design that fails
    assert {f: f.read_bytes() for f in files} == files  # failures touch neither file
    designer.set_parameters([Parameter("config_file", value="")])

    refused = designer.set_parameters([Parameter("shape", value="random")])[0]
    assert not refused.successful and "shape must be one of" in refused.reason
    designer.set_parameters([Parameter("load_design", value=""), Parameter("shape", value="uniform"),
                             Parameter("feedback", value="theta")])
    response = _redesign(rig, designer)
    assert response.success, response.message
    k_theta, k_w = _late_gain(rig)[0]
    assert k_w == 0.0 and k_theta > 0 and design_record.load(path)["shape_optimizer"] == "uniform"
    assert previous.read_bytes() == files[path]  # the good record it replaced


def test_given_an_invalid_design_file_to_load_then_the_designer_publishes_nothing(rig, tmp_path):
    from flexarm_ros.nodes.designer import Designer

    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "flexarm_ros/design/1", "gain_si": [1.0, "x"]}')
    designer = rig.add(Designer(context=rig.context, parameter_overrides=[Parameter("load_design", value=str(bad))]))
    got = rig.listen(Float64MultiArray, "controller/gain", common.LATCHED_QOS)
    # the designer's gain publisher and the probe have matched, so a latched gain would be delivered now;
    # an absence can only be shown over a window: 0.3 s, against sub-millisecond delivery in process
    assert rig.spin_until(lambda: designer._pub.get_subscription_count() >= 1, 3.0)
    rig.spin_for(0.3)
    assert got == []
    status = designer._diagnostics.publish()
    assert status.level == common.ERROR and "gain_si must be" in status.message


# --------------------------------------------------------------------------- launch and parameters files


def _console_scripts():
    return dict(re.findall(r'"(\w+) = flexarm_ros\.nodes\.(\w+):main"', (ROOT / "setup.py").read_text()))


def test_given_the_launch_file_then_it_parses_and_names_the_four_executables_and_an_existing_params_file():
    tree = ast.parse((ROOT / "launch" / "rig.launch.py").read_text())
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    names = {"designer", "controller", "plant", "tip_tracker"}
    assert names <= strings and names <= set(_console_scripts())
    assert {"flexarm_ros", "rig_params.yaml", "config"} <= strings
    assert (ROOT / "config" / "rig_params.yaml").is_file()
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)]
    declared = {c.args[0].value: {k.arg: k.value.value for k in c.keywords if k.arg == "default_value"}
                for c in calls if c.func.id == "DeclareLaunchArgument"}
    assert declared == {"design": {"default_value": ""}, "namespace": {"default_value": ""},
                        "clock": {"default_value": "sim"}}
    used = {c.args[0].value for c in calls if c.func.id == "LaunchConfiguration"}
    assert used == {"design", "namespace", "clock"}
    # every Node is namespaced; the design reaches designer load_design and plant/controller design_file
    (node,) = [c for c in calls if c.func.id == "Node"]
    namespace = {k.arg: k.value for k in node.keywords}["namespace"]
    assert ast.unparse(namespace) == "LaunchConfiguration('namespace')"
    (mapping,) = [n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "DESIGN_PARAMETER"]
    assert ast.literal_eval(mapping) == {"designer": "load_design", "controller": "design_file",
                                         "plant": "design_file"}
    (clock,) = [n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "CLOCK_PARAMETER"]
    assert ast.literal_eval(clock) == {"designer": "use_sim_time", "controller": "use_sim_time",
                                       "tip_tracker": "use_sim_time", "plant": "lockstep"}


def test_given_the_rig_params_file_then_it_lists_every_node_parameter_at_its_default(tmp_path, monkeypatch):
    import yaml

    from flexarm_ros.nodes.designer import Designer
    from flexarm_ros.nodes.plant import Plant
    from flexarm_ros.nodes.tip_tracker import TipTracker

    monkeypatch.chdir(tmp_path)  # the designer writes flexarm_design.json here
    params_file = ROOT / "config" / "rig_params.yaml"
    listed = yaml.safe_load(params_file.read_text())
    for node_type in (Controller, Plant, TipTracker, Designer):
        for args, namespace in (([], ""), (["--ros-args", "--params-file", str(params_file)], ""),
                                (["--ros-args", "--params-file", str(params_file)], "rig")):
            context = rclpy.Context()
            rclpy.init(args=args, context=context)
            try:
                node = node_type(context=context, namespace=namespace)
                node_name = node.get_name()
                declared = {name: p.value for name, p in node._parameters.items()
                            if name not in ("use_sim_time", "start_type_description_service")}
                from_file = set(node._parameter_overrides)
                node.destroy_node()
            finally:
                context.try_shutdown()
            file_values = listed[f"/**/{node_name}"]["ros__parameters"]
            assert set(declared) == set(file_values), node_name
            if args:  # the file's keys reach the node in any namespace (rig.launch.py namespace:=...)
                assert set(file_values) <= from_file, (node_name, namespace)
            for name, value in file_values.items():
                same = value == declared[name] or (isinstance(value, float) and math.isnan(value)
                                                   and math.isnan(declared[name]))
                assert same or value == pytest.approx(declared[name]), (node_name, name, value, declared[name])


def test_given_a_pushing_command_when_the_encoder_reading_freezes_then_zero_volts_until_it_changes(rig):
    """A live hub under 1 V moves many counts in 0.3 s; an unchanged reading is a frozen sensor."""
    bench = ControllerBench(rig, GOOD_GAIN, frozen_encoder_timeout_s=0.3, tip_timeout_s=2.0)
    bench.send_setpoint(0.5)
    bench.send_tip(0.0)
    volts = []
    end = time.monotonic() + 0.8
    while time.monotonic() < end:
        volts += bench.send_encoder(0.0)  # v = -2 (0 - 0.5) = 1 V, but the reading never changes
    pushing = [v for v in volts if v != 0.0]  # (a late 0 V from start-up may come first)
    assert pushing and all(v == pytest.approx(1.0) for v in pushing) and volts[-1] == 0.0
    assert "encoder frozen" in bench.report()["reason"]
    assert only_zeros(bench.send_encoder(0.0))  # latched while the reading stays put
    assert pytest.approx(0.98) in bench.send_encoder(0.01)  # a changed reading clears it


# --------------------------------------------------------------------------- gain message, echo, hold

def test_given_a_gain_with_an_empty_layout_then_it_is_taken_and_a_contradicting_layout_is_not(rig):
    # Given: a running loop, then what a `ros2 topic pub` user types: data only, no layout
    bench = ControllerBench(rig, GOOD_GAIN)
    bench.send_gain(Float64MultiArray(data=OTHER_GAIN))
    # Then: taken (data holds exactly [K_theta, K_w])
    assert bench.report()["rejected_gains"] == "0"
    bench.send_tip(0.0)
    assert pytest.approx(-0.25) in bench.send_encoder(0.25)  # -1.0 * 0.25
    # ... but an empty layout with three numbers, or a layout of three outputs, is refused; the gain stays
    for bad in (Float64MultiArray(data=[1.0, 0.0, 0.0]), _message([1.0, 0.0, 0.0], (("input", 1), ("output", 3)))):
        with pytest.raises(gain_check.GainError):
            common.gain_from_msg(bad)
        bench.send_gain(bad)
    assert bench.report()["rejected_gains"] == "2"
    bench.send_tip(0.0)
    assert pytest.approx(-0.25) in bench.send_encoder(0.25)


def test_given_a_good_and_a_bad_latched_gain_on_the_topic_then_a_late_controller_takes_the_good_one(rig):
    # Given: two latched publishers on controller/gain, the designer's good gain and a bad one typed by hand
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    good = rig.probe.create_publisher(Float64MultiArray, "controller/gain", latched)
    bad = rig.probe.create_publisher(Float64MultiArray, "controller/gain", latched)
    good.publish(common.gain_to_msg(GOOD_GAIN))
    bad.publish(common.gain_to_msg([-1.0, 0.0]))  # destabilising, and newer
    # When: a controller starts late, several times over (the delivery order may differ)
    for _ in range(3):
        node = rig.add(Controller(context=rig.context))
        # Then: it runs on the good gain whichever arrived last, and refused the bad one
        assert rig.spin_until(lambda: node._gain is not None and node._rejected_gains == 1, 5.0)
        assert node._gain == tuple(GOOD_GAIN)
        rig.executor.remove_node(node)
        rig.nodes.remove(node)
        node.destroy_node()


def test_given_a_sample_then_the_controller_echoes_its_command_stamped_with_that_sample(rig):
    bench = ControllerBench(rig, GOOD_GAIN)
    # the contract's QoS, typed out: best effort, volatile, depth 100
    echoes = rig.listen(JointState, "controller/command",
                        QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert rig.spin_until(lambda: bench.node._echo_pub.get_subscription_count() >= 1, 3.0)
    bench.send_tip(0.01)
    bench.send_encoder(0.3)
    assert rig.spin_until(lambda: echoes, 2.0)
    echo = echoes[-1][1]
    assert common.stamp_ns(echo.header.stamp) == bench.node._encoder_ns
    assert list(echo.name) == ["hub", "tip"] and echo.position.tolist() == [0.3, 0.01]
    assert echo.effort[0] == pytest.approx(-(2.0 * 0.3 - 4.0 * 0.01))


@pytest.mark.parametrize("hold_s", [0.0, 10.0])
def test_given_a_stale_tip_when_a_fresh_one_comes_then_the_motor_waits_for_the_resume_hold(rig, hold_s):
    # Given: a running loop (tip timeout 1 s)
    bench = ControllerBench(rig, GOOD_GAIN, resume_hold_s=hold_s)
    bench.send_tip(0.0)
    assert pytest.approx(-0.2) in bench.send_encoder(0.1) or hold_s > 0
    # When: the tip goes stale (a deflection 2 s old), then a fresh one comes
    bench.send_tip(0.0, age_s=2.0)
    assert only_zeros(bench.send_encoder(0.1))
    assert "tip deflection stale" in bench.report()["reason"]
    bench.send_tip(0.0)
    volts = bench.send_encoder(0.1)
    # Then: with a hold, 0 V until the rules have held for resume_hold_s; without one, the command at once
    if hold_s:
        assert only_zeros(volts) and "resuming" in bench.report()["reason"]
    else:
        assert pytest.approx(-0.2) in volts and bench.report()["state"] == "running"
