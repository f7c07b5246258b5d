"""Bryson's rule (``flexarm_ros.weights``), without ROS.

The documented Q and R: each weighted quantity costs 1 at its largest
acceptable value, R = 1 / v_max^2, and the modal term is constant along a free
oscillation of its mode. Expectations are computed here from the outputs
y = C x and y' = C A x of states built for the purpose, not from the module's
own formulas.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexarm_ros import arm_model, parameters, performance_index
from flexarm_ros.weights import BrysonLimits, bryson_weights, modal_basis, modal_energy_weight, weights_for


@pytest.fixture(scope="module")
def rig():
    return arm_model.build(parameters.preset("rig"), n=6)


def test_bryson_costs_one_at_each_limit(rig):
    # Given limits of 0.01 rad, 2 mm, 12 V, 1 rad/s and 0.1 m/s
    limits = BrysonLimits(0.01, 0.002, 12.0, hub_rate_rad_per_s=1.0, tip_rate_m_per_s=0.1)
    # When Bryson's weights are formed
    q, r = bryson_weights(rig, limits)
    # Then R = 1/12^2 and Q is symmetric positive semi-definite
    assert r.shape == (1, 1) and r[0, 0] == pytest.approx(1 / 144)
    assert np.allclose(q, q.T) and np.linalg.eigvalsh(q).min() > -1e-9 * np.abs(q).max()
    ss = rig.physical
    h = ss.A.shape[0] // 2
    c_pos = ss.C[:, :h]
    # and a state whose only non-zero output is theta = 0.01 rad costs 1 (positions by least squares on C)
    for y, expect in (([0.01, 0.0], 1.0), ([0.0, 0.002], 1.0), ([0.01, 0.002], 2.0), ([0.005, 0.0], 0.25)):
        x = np.zeros(2 * h)
        x[:h] = np.linalg.lstsq(c_pos, np.array(y), rcond=None)[0]
        assert ss.C @ x == pytest.approx(np.array(y), abs=1e-12)
        assert x @ q @ x == pytest.approx(expect, rel=1e-9)
    # and so does a state whose only non-zero output rate is theta' = 1 rad/s or w' = 0.1 m/s (y' = C A x)
    for yd in ([1.0, 0.0], [0.0, 0.1]):
        x = np.zeros(2 * h)
        x[h:] = np.linalg.lstsq(c_pos, np.array(yd), rcond=None)[0]
        assert ss.C @ ss.A @ x == pytest.approx(np.array(yd), abs=1e-12) and ss.C @ x == pytest.approx([0, 0])
        assert x @ q @ x == pytest.approx(1.0, rel=1e-9)


def test_modal_weight_is_the_tip_amplitude_along_a_free_oscillation(rig):
    # Given the first flexible mode of the undamped arm oscillating freely with a tip amplitude of 3 mm
    omega, phi = modal_basis(rig)
    h = phi.shape[0]
    c_w = rig.physical.C[1, :h]
    shape = phi[:, 1] * 0.003 / float(c_w @ phi[:, 1])
    q = modal_energy_weight(rig, n_modes=2, tip_amplitude_m=0.001)
    for t in np.linspace(0.0, 2 * np.pi / omega[1], 7):
        x = np.concatenate((shape * np.cos(omega[1] * t), -shape * omega[1] * np.sin(omega[1] * t)))
        # Then at every phase it costs (3 mm / 1 mm)^2 = 9
        assert x @ q @ x == pytest.approx(9.0, rel=1e-8)
    # and the rigid rotation costs nothing
    rigid = np.concatenate((phi[:, 0], np.zeros(h)))
    assert abs(rigid @ q @ rigid) < 1e-9 * np.abs(q).max()


def test_paper_preset_keeps_its_dimensionless_weighting():
    # Given the paper preset and no Bryson limits
    config = parameters.preset("paper")
    model = arm_model.build(config)
    # When the design weights are asked for, Then they are performance_index's (q_scale I, literal X)
    got = weights_for(config, model)
    d = config.design
    expect = performance_index.weights(model, d.q_scale, d.r_scale, d.initial_state, d.state_weight)
    for a, b in zip(got, expect):
        assert np.array_equal(a, b)
    assert np.array_equal(got[0], d.q_scale * np.eye(got[0].shape[0]))


def test_limits_are_validated():
    with pytest.raises(ValueError, match="tip_deflection_m"):
        BrysonLimits(0.01, 0.0, 12.0)
    with pytest.raises(ValueError, match="modal_tip_m"):
        BrysonLimits(0.01, 0.002, 12.0, n_modes=2)
