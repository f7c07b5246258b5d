"""The rig's nodes, in process, as Given/When/Then tests: a fresh rclpy.Context per test (see conftest.py for the domain)."""

import ast
import math
import re
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64, Float64MultiArray, MultiArrayDimension

from flexarm_ros import arm_model, design_record, simulation, vision
from flexarm_ros.nodes import common
from flexarm_ros.nodes.controller import Controller
from flexarm_ros.parameters import preset

ROOT = Path(__file__).resolve().parent.parent
RIG = preset("rig")
MODEL = arm_model.build(RIG)
GOOD_GAIN = [2.0, -4.0]  # V/rad, V/m
OTHER_GAIN = [1.0, -4.0]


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

    def __init__(self, rig, **parameters):
        parameters.setdefault("watchdog_rate_hz", 1.0)  # so no watchdog 0 V comes between a sample and its command
        overrides = [Parameter(k, value=v) for k, v in parameters.items()]
        self.rig = rig
        self.node = rig.add(Controller(context=rig.context, parameter_overrides=overrides))
        self.volts = rig.listen(Float64, "motor/voltage", common.COMMAND_QOS)
        p = rig.probe
        self.encoder = p.create_publisher(JointState, "hub/joint_states", common.SENSOR_QOS)
        self.tip = p.create_publisher(PointStamped, "tip/deflection", common.SENSOR_QOS)
        self.setpoint = p.create_publisher(Float64, "controller/setpoint", common.LATCHED_QOS)
        self.gain = p.create_publisher(Float64MultiArray, "controller/gain", common.LATCHED_QOS)
        rig.spin_until(lambda: self.encoder.get_subscription_count() and self.volts is not None
                       and self.gain.get_subscription_count(), 3.0)

    def send_gain(self, msg_or_values):
        msg = msg_or_values if isinstance(msg_or_values, Float64MultiArray) else common.gain_to_msg(msg_or_values)
        self.gain.publish(msg)
        self.rig.spin_for(0.1)

    def send_setpoint(self, rad):
        self.setpoint.publish(Float64(data=rad))
        self.rig.spin_for(0.05)

    def send_tip(self, w):
        msg = PointStamped()
        msg.header.stamp = self.rig.now().to_msg()
        msg.header.frame_id = "hub"
        msg.point.y = w
        self.tip.publish(msg)
        self.rig.spin_for(0.02)

    def send_encoder(self, theta):
        """Publish one sample; return the voltages that arrived after it (the first: its command)."""
        start = len(self.volts)
        msg = JointState(name=["hub"], position=[theta])
        msg.header.stamp = self.rig.now().to_msg()
        self.encoder.publish(msg)
        self.rig.spin_until(lambda: len(self.volts) > start, 0.3)
        return [m.data for _, m in self.volts[start:]]

    def report(self):
        """The controller's diagnostics values, as published (strings)."""
        return {kv.key: kv.value for kv in self.node._diagnostics.publish().values}


def test_given_no_gain_when_encoder_samples_arrive_then_the_controller_commands_zero_volts_and_says_why(rig):
    bench = ControllerBench(rig)
    volts = []
    for theta in (0.3, -0.4, 1.0):
        bench.send_tip(0.0)
        volts += bench.send_encoder(theta)
    assert volts and all(v == 0.0 for v in volts)
    report = bench.report()
    assert (report["state"], report["reason"]) == ("safe", "no valid gain")


def test_given_a_gain_and_samples_then_the_voltage_is_minus_k_times_the_error_saturated(rig):
    bench = ControllerBench(rig)
    bench.send_gain(GOOD_GAIN)
    bench.send_setpoint(0.5)
    bench.send_tip(0.01)
    # v = -(K_theta (theta - ref) + K_w w) = -(2 (0.3 - 0.5) - 4 * 0.01) = 0.44 V
    assert bench.send_encoder(0.3)[0] == pytest.approx(0.44, abs=1e-12)
    bench.send_tip(0.01)
    # -(2 (-10 - 0.5) - 0.04) = 21.04 V -> the rig motor's 12 V
    assert bench.send_encoder(-10.0)[0] == 12.0
    assert bench.node.set_parameters([Parameter("max_voltage_v", value=5.0)])[0].successful
    bench.send_tip(0.01)
    assert bench.send_encoder(10.0)[0] == -5.0
    assert bench.report()["state"] == "running"


def test_given_a_running_loop_when_the_encoder_stops_then_zero_volts_follow_within_the_timeout(rig):
    bench = ControllerBench(rig, watchdog_rate_hz=50.0)
    bench.send_gain(GOOD_GAIN)
    bench.send_tip(0.0)
    assert pytest.approx(-0.6) in bench.send_encoder(0.3)
    last_sample = time.monotonic() - 0.03
    rig.spin_until(lambda: bench.volts[-1][1].data == 0.0, 1.0)
    zero_at = bench.volts[-1][0]
    # encoder_timeout_s 0.05 + one 50 Hz watchdog period, with slack for this machine's stalls
    assert bench.volts[-1][1].data == 0.0
    assert zero_at - last_sample < 0.05 + 0.02 + 0.05
    assert bench.report()["reason"] == "encoder sample stale"


def test_given_a_tip_gain_when_the_tip_deflection_is_stale_then_zero_volts(rig):
    bench = ControllerBench(rig, tip_timeout_s=0.05)
    bench.send_gain(GOOD_GAIN)
    bench.send_tip(0.0)
    assert bench.send_encoder(0.1)[0] != 0.0
    rig.spin_for(0.1)
    assert bench.send_encoder(0.1)[0] == 0.0
    assert bench.report()["reason"] == "tip deflection stale"


def test_given_non_finite_samples_then_they_are_ignored_counted_and_go_stale(rig):
    bench = ControllerBench(rig, watchdog_rate_hz=50.0)
    bench.send_gain(GOOD_GAIN)
    bench.send_tip(0.0)
    assert pytest.approx(-0.4) in bench.send_encoder(0.2)
    assert all(v == 0.0 for v in bench.send_encoder(math.nan))  # no command computed from it
    bench.send_tip(math.inf)
    bench.send_encoder(-math.inf)
    report = bench.report()
    assert (report["ignored_encoder_samples"], report["ignored_tip_samples"]) == ("2", "1")
    rig.spin_for(0.12)
    assert bench.volts[-1][1].data == 0.0 and bench.report()["state"] == "safe"


def _message(values, dims=common.GAIN_LAYOUT):
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=0) for label, size in dims]
    msg.data = [float(v) for v in values]
    return msg


def test_given_negative_k_theta_then_it_really_destabilises_the_rig_model():
    assert common.closed_loop_abscissa(MODEL.physical, [-1.0, 0.0]) > 0.1
    assert common.closed_loop_abscissa(MODEL.physical, GOOD_GAIN) < 0


@pytest.mark.parametrize("bad, why", [
    (_message([math.nan, 0.0]), "non-finite"),
    (_message([1.0, 0.0, 3.0]), "data must hold 2"),
    (_message([1.0, 0.0, 3.0], (("input", 1), ("output", 3))), "layout dims"),
    (_message([1.0], (("input", 1), ("output", 2))), "data must hold 2"),
    (_message([-1.0, 0.0]), "does not stabilise"),
])
def test_given_a_good_gain_when_a_bad_one_arrives_then_it_is_rejected_and_the_good_one_stays(rig, bad, why):
    bench = ControllerBench(rig)
    bench.send_gain(GOOD_GAIN)
    with pytest.raises(common.GainError, match=why):
        common.gain_from_msg(bad) if why != "does not stabilise" else common.check_stabilising(
            MODEL.physical, common.gain_from_msg(bad))
    bench.send_gain(bad)
    report = bench.report()
    assert report["rejected_gains"] == "1"
    assert (float(report["gain_v_per_rad"]), float(report["gain_v_per_m"])) == tuple(GOOD_GAIN)
    bench.send_tip(0.0)
    assert bench.send_encoder(0.25)[0] == pytest.approx(-0.5)  # still -2 * 0.25
    bench.send_gain(OTHER_GAIN)  # and a later good gain is still taken
    bench.send_tip(0.0)
    assert bench.send_encoder(0.25)[0] == pytest.approx(-0.25)


def test_given_an_out_of_range_or_read_only_parameter_then_it_is_refused_with_a_reason_and_the_node_lives(rig):
    bench = ControllerBench(rig)
    bench.send_gain(GOOD_GAIN)
    for name, value in (("max_voltage_v", 100.0), ("encoder_timeout_s", -1.0), ("tip_timeout_s", 10.0)):
        result = bench.node.set_parameters([Parameter(name, value=value)])[0]
        assert not result.successful and "out of range" in result.reason
    result = bench.node.set_parameters([Parameter("config_file", value="paper")])[0]
    assert not result.successful and "read-only" in result.reason
    assert bench.node.get_parameter("max_voltage_v").value == 12.0
    bench.send_tip(0.0)
    assert bench.send_encoder(0.1)[0] == pytest.approx(-0.2)


def test_given_autostart_false_then_it_waits_unconfigured_and_publishes_zero_on_deactivate(rig):
    bench = ControllerBench(rig, autostart=False, gain_v_per_rad=2.0)
    assert bench.node._pub is None
    assert bench.node.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert bench.node.trigger_activate() == TransitionCallbackReturn.SUCCESS
    rig.spin_for(0.1)
    bench.send_tip(0.0)
    assert bench.send_encoder(0.1)[0] == pytest.approx(-0.2)  # initial gain from parameters, K_w = 0
    bench.node.trigger_deactivate()
    rig.spin_for(0.05)
    assert bench.volts[-1][1].data == 0.0
    assert bench.send_encoder(0.1)[0] == 0.0
    assert bench.report()["reason"] == "not active"


def test_given_a_destabilising_initial_gain_parameter_then_it_is_refused_and_no_gain_is_in_force(rig):
    bench = ControllerBench(rig, gain_v_per_rad=-1.0)
    assert bench.report()["rejected_gains"] == "1"
    bench.send_tip(0.0)
    assert bench.send_encoder(0.1)[0] == 0.0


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
