"""Whether a gain may reach the motor: finite, of the right shape, and stabilising the loop as it is sampled.

No ROS here; the controller node asks, and says why when the answer is no.
"""

from __future__ import annotations

import math

import numpy as np

from .arm_model import OUTPUTS, StateSpace
from .control_law import Compensator
from .simulation import zoh


class GainError(ValueError):
    """A gain message or value that must not reach the motor; the message names the problem."""


def check_finite_gain(values) -> np.ndarray:
    """[K_theta V/rad, K_w V/m] as a float array; GainError if it is not two finite numbers."""
    gain = np.array(values, dtype=float).reshape(-1)
    if gain.size != len(OUTPUTS):
        raise GainError(f"gain must have {len(OUTPUTS)} entries [V/rad, V/m], got {gain.size}")
    if not np.all(np.isfinite(gain)):
        raise GainError(f"gain has non-finite entries {gain.tolist()}")
    return gain


class SampledLoop:
    """The model's loop v = -K y sampled at ``rate_hz`` (ZOH), and the decay a gain must give it.

    Ad, Bd are computed once here (a matrix exponential), not per gain. A gain is
    accepted when the spectral radius of Ad - Bd K C is below exp(-min_decay_rate_per_s
    / rate_hz): every mode of the sampled loop decays at least that fast. The
    continuous-time loop is not enough: a large gain that stabilises it can make the
    sampled one diverge, and a tiny one leaves it decaying over days.
    """

    def __init__(self, ss: StateSpace, rate_hz: float, min_decay_rate_per_s: float):
        if not (rate_hz > 0 and min_decay_rate_per_s >= 0):
            raise ValueError(f"need rate_hz > 0 and min_decay_rate_per_s >= 0, got {rate_hz}, {min_decay_rate_per_s}")
        self.Ad, self.Bd = zoh(ss.A, ss.B, 1.0 / rate_hz)
        self.C = ss.C
        self.rate_hz = rate_hz
        self.min_decay_rate_per_s = min_decay_rate_per_s
        self.bound = math.exp(-min_decay_rate_per_s / rate_hz)

    def spectral_radius(self, gain_si) -> float:
        """max |eig(Ad - Bd K C)| under v = -K y."""
        k = np.asarray(gain_si, dtype=float).reshape(1, -1)
        return float(np.max(np.abs(np.linalg.eigvals(self.Ad - self.Bd @ k @ self.C))))

    def compensator_radius(self, compensator: Compensator) -> float:
        """max |eig| of the plant sampled here in closed loop with a compensator discrete at this rate.

        Plant x+ = Ad x + Bd u, y = C x; compensator z+ = A z + B y, u = -(Cc z + D y)::

            [x; z]+ = [[Ad - Bd D C, -Bd Cc], [B C, A]] [x; z]
        """
        c = compensator
        if c.order == 0:
            return self.spectral_radius(c.d)
        closed = np.block([[self.Ad - self.Bd @ c.d @ self.C, -self.Bd @ c.c], [c.b @ self.C, c.a]])
        return float(np.max(np.abs(np.linalg.eigvals(closed))))


def check_compensator(loop: SampledLoop, compensator: Compensator) -> Compensator:
    """The compensator if the sampled loop with it decays fast enough, else GainError naming the radius and bound.

    Parameters
    ----------
    loop : SampledLoop
        The model's loop sampled at the controller's check rate (the compensator's own rate).
    compensator : Compensator
        Order k >= 0; order 0 is the static gain, checked exactly as ``check_stabilising`` does.

    Returns
    -------
    Compensator
        The compensator, checked.
    """
    if compensator.order == 0:
        check_stabilising(loop, compensator.d)
        return compensator
    radius = loop.compensator_radius(compensator)
    if not radius < loop.bound:
        raise GainError(
            f"order-{compensator.order} compensator does not stabilise the rig model sampled at {loop.rate_hz:g} Hz "
            f"with margin: spectral radius of the closed loop = {radius:.8g} >= {loop.bound:.8g} = "
            f"exp(-{loop.min_decay_rate_per_s:g} /s / {loop.rate_hz:g} Hz)"
        )
    return compensator


def check_stabilising(loop: SampledLoop, gain_si) -> np.ndarray:
    """The finite gain if the sampled loop decays fast enough, else GainError naming the radius and the bound.

    Parameters
    ----------
    loop : SampledLoop
        The model's loop sampled at the controller's check rate.
    gain_si : array_like
        [K_theta V/rad, K_w V/m] under v = -K y.

    Returns
    -------
    numpy.ndarray
        The gain, checked.
    """
    gain = check_finite_gain(gain_si)
    radius = loop.spectral_radius(gain)
    if not radius < loop.bound:
        raise GainError(
            f"gain {gain.tolist()} does not stabilise the rig model sampled at {loop.rate_hz:g} Hz with margin: "
            f"spectral radius of Ad - Bd K C = {radius:.8g} >= {loop.bound:.8g} = "
            f"exp(-{loop.min_decay_rate_per_s:g} /s / {loop.rate_hz:g} Hz)"
        )
    return gain
