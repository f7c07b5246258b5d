"""The controller's law: a compensator stepped by the samples, a shaped reference, restart after the safe state."""

import numpy as np
import pytest

from flexarm_ros.control_law import Compensator, ControlLaw, LawError
from flexarm_ros.shaping import Shaper, ShaperError

NS = 1_000_000_000
DT_NS = 5_000_000  # 200 Hz


def test_given_the_static_gain_then_the_law_is_v_equals_minus_k_times_the_error_to_the_last_bit():
    law = ControlLaw(Compensator.static([2.0, -4.0]), max_voltage_v=12.0)
    law.set_setpoint(0.5, 0)
    theta, w = 0.1234, 0.0071
    assert law.on_sample(theta, w, DT_NS) == -(2.0 * (theta - 0.5) + -4.0 * w)


def test_given_a_first_order_compensator_then_its_state_follows_the_difference_equation():
    # x+ = a x + b y, u = -(c x + d y): an independent recursion, written out by hand
    a, b, c, d = 0.9, np.array([0.5, 0.0]), 2.0, np.array([1.0, 0.0])
    law = ControlLaw(Compensator.from_packed([[a, *b], [c, *d]]))
    law.set_setpoint(1.0, 0)
    x, y_prev = 0.0, None
    for k, theta in enumerate([0.0, 0.1, 0.3, 0.6, 0.8]):
        if y_prev is not None:
            x = a * x + b @ y_prev
        y = np.array([theta - 1.0, 0.0])
        expected = -(c * x + d @ y)
        assert law.on_sample(theta, 0.0, k * DT_NS) == pytest.approx(expected, rel=1e-15, abs=1e-15)
        y_prev = y


def test_given_a_deflection_between_samples_then_the_voltage_changes_through_d_and_the_state_does_not():
    law = ControlLaw(Compensator.from_packed([[0.5, 1.0, 1.0], [1.0, 1.0, 10.0]]))
    law.on_sample(0.2, 0.0, 0)
    law.on_sample(0.2, 0.0, DT_NS)  # x = 0.5*0 + [1, 1] . [0.2, 0] = 0.2
    v = law.output(0.2, 0.01, DT_NS + 1)  # a fresh w: only D acts
    assert v == pytest.approx(-(0.2 + 0.2 + 10.0 * 0.01))
    # the next sample integrates the error in force since then, the fresh w included: x = 0.5*0.2 + 0.2 + 0.01
    assert law.on_sample(0.2, 0.01, 2 * DT_NS) == pytest.approx(-(0.31 + 0.2 + 0.1))


def test_given_a_saturated_voltage_then_the_compensator_state_holds_and_resumes_below_the_limit():
    integrator = Compensator.from_packed([[1.0, 1.0, 0.0], [1.0, 0.0, 0.0]])  # u = -sum of past errors
    law = ControlLaw(integrator, max_voltage_v=1.5)
    volts = [law.on_sample(-1.0, 0.0, k * DT_NS) for k in range(6)]
    assert volts == [0.0, 1.0, 1.5, 1.5, 1.5, 1.5]
    # the error reverses: the state, held at -2 (not wound to -6), is under the limit one sample later
    back = [law.on_sample(1.0, 0.0, k * DT_NS) for k in (6, 7, 8)]
    assert back == pytest.approx([1.5, 1.0, 0.0])


def test_given_a_restart_after_the_safe_state_then_the_state_is_zero_and_the_move_starts_at_the_measured_angle():
    shaper = Shaper((0.0, 0.5), (0.5, 0.5))
    law = ControlLaw(Compensator.from_packed([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0]]), shaper)
    law.set_setpoint(0.0, 0)
    for k in range(10):
        law.on_sample(0.3, 0.0, k * DT_NS)
    law.set_setpoint(1.0, 10 * DT_NS)
    law.restart(0.4, 20 * DT_NS)  # back from the safe state with the hub at 0.4 rad
    assert law.reference_rad(20 * DT_NS) == pytest.approx(0.4 + 0.5 * 0.6)
    assert law.on_sample(0.4, 0.0, 20 * DT_NS) == pytest.approx(-(0.4 - 0.7))  # no state carried over
    assert law.reference_rad(20 * DT_NS + NS // 2) == pytest.approx(1.0)


def test_given_a_zv_like_shaper_then_the_reference_is_a_staircase_reaching_the_setpoint_at_its_duration():
    law = ControlLaw(Compensator.static([1.0, 0.0]), Shaper((0.0, 0.25, 0.5), (0.25, 0.5, 0.25)))
    law.set_setpoint(2.0, NS)
    at = [law.reference_rad(NS + int(s * NS)) for s in (0.0, 0.2, 0.25, 0.49, 0.5, 3.0)]
    assert at == pytest.approx([0.5, 0.5, 1.5, 1.5, 2.0, 2.0])
    assert law.reference_rad(NS - 1) == 0.0  # not before the step


@pytest.mark.parametrize("packed, problem", [
    ([[1.0, 2.0, 3.0]], "shape"),
    ([1.0, 2.0], "shape"),
    ([[0.5, 1.0, 1.0], [1.0, 1.0]], "shape"),
    ([[np.nan, 1.0]], "non-finite"),
    ([[0.5, 1.0, np.inf], [1.0, 1.0, 1.0]], "non-finite"),
])
def test_given_a_malformed_compensator_then_it_is_refused_naming_what_is_wrong(packed, problem):
    with pytest.raises(LawError, match=problem):
        Compensator.from_packed(packed)


@pytest.mark.parametrize("times, amplitudes, problem", [
    ((0.0, 0.3), (0.5,), "as many"),
    ((0.1, 0.3), (0.5, 0.5), "start at 0"),
    ((0.0, 0.0), (0.5, 0.5), "increase"),
    ((0.0, 0.3), (0.5, 0.6), "sum to 1"),
    ((0.0, np.nan), (0.5, 0.5), "finite"),
])
def test_given_a_shaper_that_would_leave_an_error_or_run_backwards_then_it_is_refused(times, amplitudes, problem):
    with pytest.raises(ShaperError, match=problem):
        Shaper(times, amplitudes)


def test_given_a_packed_compensator_then_packing_it_again_gives_the_same_matrix():
    m = np.arange(12.0).reshape(3, 4)
    assert np.array_equal(Compensator.from_packed(m).packed(), m)
    assert Compensator.static([3.0, -1.0]).order == 0


def test_given_a_feedforward_then_it_adds_to_the_law_and_the_whole_saturates_and_holds_the_state():
    # static: u = u_ff - K e to the last bit
    law = ControlLaw(Compensator.static([2.0, -4.0]), max_voltage_v=12.0)
    assert law.on_sample(0.1, 0.01, 0, feedforward_v=3.0) == 3.0 - (2.0 * 0.1 + -4.0 * 0.01)
    # an integrator under a feedforward: the sum is what saturates; held there, its state does not wind up
    law = ControlLaw(Compensator.from_packed([[1.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), max_voltage_v=1.5)
    volts = [law.on_sample(-1.0, 0.0, k * DT_NS, feedforward_v=1.0) for k in range(5)]
    assert volts == [1.0, 1.5, 1.5, 1.5, 1.5]  # u_ff 1 + 1 (state -1) reaches the limit; the state stays at -1
    assert law.on_sample(-1.0, 0.0, 5 * DT_NS, feedforward_v=0.0) == 1.0  # without the feedforward: 0 - (-1)
