"""Exact zero-order hold and step metrics, against closed forms."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from flexarm_ros import arm_model, simulation
from flexarm_ros.parameters import preset


def test_given_a_held_input_when_discretised_then_zoh_matches_the_integrated_ode():
    a = np.array([[0.0, 1.0], [-4.0, -0.4]])
    b = np.array([[0.0], [1.0]])
    x0, u, dt = np.array([0.3, -0.1]), 0.7, 0.25
    ad, bd = simulation.zoh(a, b, dt)
    exact = solve_ivp(lambda t, x: a @ x + b[:, 0] * u, (0, dt), x0, rtol=1e-12, atol=1e-14).y[:, -1]
    np.testing.assert_allclose(ad @ x0 + bd[:, 0] * u, exact, rtol=1e-9)


def test_given_a_first_order_response_when_measured_then_rise_and_settling_are_the_textbook_values():
    tau = 0.5
    t = np.linspace(0, 10, 100001)
    theta = 1 - np.exp(-t / tau)
    m = simulation.step_metrics(t, theta, np.zeros_like(t), np.zeros_like(t), reference_rad=1.0)
    assert m.rise_time_s == pytest.approx(tau * np.log(9), abs=1e-3)  # 10 % -> 90 %
    assert m.settling_time_s == pytest.approx(tau * np.log(50), abs=1e-3)  # within 2 %
    assert m.overshoot_percent == 0.0


def test_given_the_rig_and_a_stabilising_gain_when_stepped_then_the_hub_reaches_the_reference_without_error():
    """The rigid rotation integrates the motor torque, so a proportional hub loop has no steady-state error."""
    model = arm_model.build(preset("rig"), n=6)
    run = simulation.simulate_step(model, [1.0, -3.0], reference_rad=0.5, duration_s=30.0, rate_hz=200,
                                   max_voltage_v=12)
    assert run.theta[-1] == pytest.approx(0.5, abs=1e-4)
    assert abs(run.tip[-1]) < 1e-5 and abs(run.voltage[-1]) < 1e-3


def test_given_a_tiny_voltage_limit_when_stepped_then_the_command_never_exceeds_it():
    model = arm_model.build(preset("rig"), n=4)
    run = simulation.simulate_step(model, [5.0, 0.0], reference_rad=1.0, duration_s=2.0, rate_hz=100, max_voltage_v=0.2)
    assert np.max(np.abs(run.voltage)) == pytest.approx(0.2)
