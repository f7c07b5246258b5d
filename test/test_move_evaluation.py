"""The emulated loop for any controller and the move's metrics (``flexarm_ros.move_evaluation``), without ROS.

The loop must be the lockstep rig's: with today's static controller and no
warm-up it reproduces ``emulated_loop.simulate_lockstep`` sample for sample. The
settling time needs both the hub (2 %) and the tip (2 mm) inside their bands
for good, checked on a record built by hand.
"""

from __future__ import annotations

import numpy as np

from flexarm_ros import arm_model, emulated_loop, parameters, shaping
from flexarm_ros import move_evaluation as me


def test_static_controller_reproduces_the_lockstep_loop():
    # Given the arm, today's kind of static gain and one noise seed
    config = parameters.preset("rig")
    model = arm_model.build(config, n=6)
    gain = np.array([0.95, -4.66])
    # When both loops run a 0.5 rad step for 2 s
    expect = emulated_loop.simulate_lockstep(model, config, gain, 0.5, 2.0, 200.0, seed=3)
    got = me.simulate_move(model, config, me.StaticController(gain, config.motor.max_voltage_v,
                                                              me.latency_steps(config, 200.0)),
                           shaping.step_reference(0.5, 200.0, 2.0), seed=3, warmup_s=0.0)
    # Then every recorded signal agrees to rounding
    for name in ("t", "theta", "tip", "encoder", "tip_measured", "voltage"):
        assert np.allclose(getattr(got, name), getattr(expect, name), rtol=0, atol=1e-12, equal_nan=True), name


def test_settled_needs_hub_and_tip_inside_their_bands_for_good():
    # Given a record whose hub is within 2 % from 1 s and whose tip leaves the 2 mm band once more at 2 s
    t = np.arange(0.0, 4.0, 0.01)
    theta = np.where(t >= 1.0, 0.5 + 0.009, 0.0)
    tip = np.where(np.isclose(t, 2.0), 0.0025, 0.001)
    # Then it settles just after 2 s; hub alone from 1 s; a tip inside the band throughout leaves 1 s
    assert me.settled_since(t, theta, tip, 0.5) == t[201]
    assert me.settled_since(t, theta, np.zeros_like(t), 0.5) == 1.0
    # and a record still outside at its end never settled
    assert np.isnan(me.settled_since(t, np.where(t < 3.99, 0.5, 0.0), tip * 0, 0.5))
