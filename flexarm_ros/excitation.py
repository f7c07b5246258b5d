"""Open-loop excitation for commissioning: a bounded chirp or PRBS voltage under a hub-angle guard. No ROS here.

The voltage drives the motor with no feedback, so the hub integrates it: below the hub's corner
(tens of Hz on the rig, the motor's back-EMF damping over the hub's inertia) its rate follows the
voltage, about 0.35 rad/s per V, and its angle is the voltage's running integral. A signal with a
DC part, or long stretches of one sign, walks the hub out of any bound. So both signals are
zero-mean by construction and start their band above the drift:

* ``Chirp``: a logarithmic sweep ``band_hz[0]`` -> ``band_hz[1]``, amplitude ``amplitude_v``, in cosine
  phase (its running integral swings about zero, where a sine's stays on one side) and faded in and out
  by raised-cosine ramps (no voltage step at either end);
* ``Prbs``: an inverse-repeat maximum-length sequence (the sequence, then its negation: zero mean over
  each period and no even harmonics), ``+-amplitude_v``, its bit time placing the spectrum's half-power
  point at ``band_hz[1]`` and its period at or beyond ``1 / band_hz[0]``; ``seed`` picks the register's
  start.

Both are bounded by construction (|v| <= amplitude_v, checked against the motor's rating) and take
the time since the excitation started, in integer ns. ``predicted_outputs`` runs a signal through
the nominal model open loop, and ``preflight`` refuses one that would take the hub past half the
guard there, or the tip past half of what the camera tracks (the real arm's constants can be off by
tens of percent), or leave the hub still.

``ExcitationLaw`` is the signal as the controller's law (``control_law.safe_command`` runs it under
the safety monitor as it runs a compensator): it starts when the monitor first lets a command
through and stops for good (0 V, latched) on the guard (``guard_violation``: the hub beyond
+-guard_rad, a non-finite reading, a reading unchanged much longer than on the nominal model,
the end of the signal) or on any safe state the monitor declares
while it runs (a stale or frozen encoder, the node deactivated): an open-loop signal must never
resume on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.signal

from . import vision
from .simulation import zoh

SIGNALS = ("chirp", "prbs")
# the defaults (controller parameters excitation_*, flexarm rig --excitation): on the rig preset's nominal model
# the 20 s chirp swings the hub by 0.08 rad and the tip by 0.25 m (the first mode, 0.26 Hz with the motor's
# back-EMF damping, rings up about sevenfold); the band covers it and the second (2.0 Hz)
DEFAULT_AMPLITUDE_V = 0.3
DEFAULT_BAND_HZ = (0.1, 10.0)
DEFAULT_DURATION_S = 20.0
DEFAULT_GUARD_RAD = 0.5
PRBS_HALF_POWER = 0.443  # a PRBS of bit time T has half its low-frequency power at 0.443 / T (sinc^2)
MAX_PRBS_ORDER = 16
RAMP_FRACTION = 0.05  # the chirp fades in and out over this fraction of its duration, each end
PREFLIGHT_GUARD_FRACTION = 0.5  # the nominal model's hub must stay within this fraction of the guard
PREFLIGHT_MIN_COUNTS = 20  # ... and move at least this many encoder counts
# a reading unchanged this many times longer than on the nominal model (and at least MIN_STILL_S) stops the
# excitation: the safety monitor's frozen-encoder rule needs a push one way for 0.5 s, which these signals never
# make (the PRBS's longest run of bits is ~0.3 s, the chirp reverses faster than that above 1 Hz)
STILL_MARGIN = 2.0
MIN_STILL_S = 0.5
NS_PER_S = 1_000_000_000

# why an excitation stopped
END = "end of the excitation"
HUB_OUT = "hub angle beyond the guard"
STILL = "encoder reading unchanged"
NONFINITE = "hub angle reading not finite"
SAFE_STATE = "the controller's safe state"


class ExcitationError(ValueError):
    """An excitation that must not run; the message names what is wrong."""


@dataclass(frozen=True)
class Chirp:
    """v(t) = A r(t) cos(phi(t)): a log sweep f0 -> f1 over the duration, faded in and out (r: ramps)."""

    amplitude_v: float
    band_hz: tuple[float, float]
    duration_s: float

    def value(self, elapsed_ns: int) -> float:
        """The voltage ``elapsed_ns`` after the start [V] (0 outside the signal)."""
        t, T = elapsed_ns * 1e-9, self.duration_s
        if not 0.0 <= t <= T:
            return 0.0
        f0, f1 = self.band_hz
        k = math.log(f1 / f0)
        phase = 2.0 * math.pi * f0 * T / k * math.expm1(k * t / T)  # integral of 2 pi f0 (f1/f0)^(t/T)
        ramp = RAMP_FRACTION * T
        edge = min(t, T - t)
        fade = 1.0 if edge >= ramp else 0.5 - 0.5 * math.cos(math.pi * edge / ramp)
        return self.amplitude_v * fade * math.cos(phase)


@dataclass(frozen=True)
class Prbs:
    """v = +-A: an inverse-repeat maximum-length sequence ``bits`` (+-1), one bit every ``bit_ns``, repeated."""

    amplitude_v: float
    band_hz: tuple[float, float]
    duration_s: float
    bits: tuple[int, ...]
    bit_ns: int

    def value(self, elapsed_ns: int) -> float:
        """The voltage ``elapsed_ns`` after the start [V] (0 outside the signal)."""
        if not 0 <= elapsed_ns <= self.duration_s * NS_PER_S:
            return 0.0
        return self.amplitude_v * self.bits[(elapsed_ns // self.bit_ns) % len(self.bits)]


def make_signal(kind: str, amplitude_v: float, band_hz, duration_s: float, max_voltage_v: float,
                rate_hz: float, seed: int = 0):
    """A chirp or PRBS, checked; ExcitationError naming the first bad value.

    Parameters
    ----------
    kind : str
        ``"chirp"`` or ``"prbs"``.
    amplitude_v : float
        Bound of |v|, 0 < amplitude_v <= max_voltage_v.
    band_hz : sequence of two floats
        (f_low, f_high), 0 < f_low < f_high <= rate_hz / 5 (five samples a period at least).
    duration_s : float
        Length of the signal, positive.
    max_voltage_v : float
        The motor's rating.
    rate_hz : float
        The control (encoder) rate the signal is sampled at.
    seed : int
        PRBS only: picks the shift register's start (any integer >= 0).

    Returns
    -------
    Chirp or Prbs
    """
    if kind not in SIGNALS:
        raise ExcitationError(f"excitation must be one of {SIGNALS}, got {kind!r}")
    if not (math.isfinite(amplitude_v) and 0.0 < amplitude_v <= max_voltage_v):
        raise ExcitationError(f"excitation amplitude {amplitude_v} V must be in (0, {max_voltage_v:g}] V "
                              f"(the motor's max_voltage_v)")
    try:
        f0, f1 = (float(f) for f in band_hz)
    except (TypeError, ValueError):
        raise ExcitationError(f"excitation band must be two frequencies [Hz], got {band_hz!r}") from None
    if not (math.isfinite(f0) and math.isfinite(f1) and 0.0 < f0 < f1 <= rate_hz / 5.0):
        raise ExcitationError(f"excitation band {f0:g}-{f1:g} Hz must have 0 < low < high <= {rate_hz / 5.0:g} Hz "
                              f"(a fifth of the {rate_hz:g} Hz control rate)")
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ExcitationError(f"excitation duration {duration_s} s must be positive")
    if kind == "chirp":
        return Chirp(float(amplitude_v), (f0, f1), float(duration_s))
    if int(seed) != seed or seed < 0:
        raise ExcitationError(f"excitation seed must be an integer >= 0, got {seed!r}")
    bit_ns = int(round(PRBS_HALF_POWER / f1 * NS_PER_S))
    order = next((n for n in range(2, MAX_PRBS_ORDER + 1) if 2 * (2**n - 1) * bit_ns >= NS_PER_S / f0), None)
    if order is None:
        raise ExcitationError(f"excitation band {f0:g}-{f1:g} Hz is too wide for a PRBS of order "
                              f"{MAX_PRBS_ORDER}: raise the low edge")
    state = np.random.default_rng(int(seed)).integers(0, 2, order)
    state[0] = 1  # never the all-zero register
    sequence = 2 * scipy.signal.max_len_seq(order, state=state)[0].astype(int) - 1
    bits = tuple(int(b) for b in np.concatenate([sequence, -sequence]))  # inverse repeat: zero mean
    return Prbs(float(amplitude_v), (f0, f1), float(duration_s), bits, bit_ns)


def samples(signal, rate_hz: float, start_ns: int = 0) -> np.ndarray:
    """The signal at the control samples k / rate_hz from ``start_ns`` until its end [V]."""
    step_ns = int(round(NS_PER_S / rate_hz))
    n = int(signal.duration_s * NS_PER_S) // step_ns + 1
    return np.array([signal.value(start_ns + k * step_ns) for k in range(n)])


# --------------------------------------------------------------------------- the guard


def guard_violation(theta_rad: float, elapsed_ns: int, guard_rad: float, duration_s: float, still_ns: int = 0,
                    still_limit_s: float = math.inf):
    """Why the excitation must stop at this sample (None: it may go on).

    Parameters
    ----------
    theta_rad : float
        The hub reading.
    elapsed_ns : int
        Time since the excitation started.
    guard_rad : float
        The bound on |theta|.
    duration_s : float
        The signal's length.
    still_ns : int
        How long the reading has not changed (a frozen encoder, a seized joint: the guard would be blind).
    still_limit_s : float
        More than this is a fault (``still_limit_s``).

    Returns
    -------
    str or None
        The reason, starting with ``NONFINITE``, ``HUB_OUT``, ``STILL`` or ``END``.
    """
    if not math.isfinite(theta_rad):
        return f"{NONFINITE} ({theta_rad})"
    if abs(theta_rad) > guard_rad:
        return f"{HUB_OUT} ({theta_rad:.6g} rad, guard +-{guard_rad:g} rad)"
    if still_ns > still_limit_s * NS_PER_S:
        return f"{STILL} for {still_ns * 1e-9:.3f} s (limit {still_limit_s:.3g} s): a frozen encoder or a stuck hub"
    if elapsed_ns >= duration_s * NS_PER_S:
        return f"{END} ({duration_s:g} s)"
    return None


class ExcitationLaw:
    """The signal as the controller's law (``ControlLaw``'s interface), under the guard; latched stop.

    Parameters
    ----------
    signal : Chirp or Prbs
    guard_rad : float
        0 V for good once |theta| exceeds this (positive).
    max_voltage_v : float
        Saturation (the controller's, live: a lowered one clips the signal).
    still_limit_s : float
        0 V for good once the reading has not changed for longer than this (``still_limit_s`` of the
        preflight; inf: no such rule).
    """

    def __init__(self, signal, guard_rad: float, max_voltage_v: float = math.inf, still_limit_s: float = math.inf):
        if not (math.isfinite(guard_rad) and guard_rad > 0.0):
            raise ExcitationError(f"excitation guard {guard_rad} rad must be positive")
        self.signal, self.guard_rad, self.max_voltage_v = signal, float(guard_rad), max_voltage_v
        self.still_limit_s = still_limit_s
        self._reading = None  # (the last reading, since when it has not changed)
        self.start_ns = None
        self.stop_ns = None
        self.stop_reason = None

    @property
    def state(self) -> str:
        """``waiting`` (for the safety rules to let it start), ``running`` or ``stopped``."""
        return "waiting" if self.start_ns is None else ("running" if self.stop_reason is None else "stopped")

    @property
    def guard_tripped(self) -> bool:
        """Stopped for another reason than the end of the signal."""
        return self.stop_reason is not None and not self.stop_reason.startswith(END)

    def stop(self, reason: str, now_ns: int) -> None:
        """0 V from now on, for good (the first reason is kept)."""
        if self.stop_reason is None:
            self.stop_reason, self.stop_ns = reason, now_ns

    def restart(self, theta_rad: float, now_ns: int) -> None:
        """The monitor lets commands through: the first time the signal starts; never again (a stop)."""
        if self.start_ns is None:
            self.start_ns = now_ns
        else:
            self.stop(SAFE_STATE, now_ns)

    def on_safe_state(self, decision, now_ns: int) -> None:
        """The monitor sent 0 V instead of a command: a running excitation stops for good."""
        if self.state == "running":
            self.stop(f"{SAFE_STATE}: {decision.reason}", now_ns)

    def on_sample(self, theta_rad: float, w_m: float, now_ns: int, feedforward_v: float = 0.0) -> float:
        """An encoder sample: the guard, then the signal's voltage (saturated), or 0 V."""
        return self.output(theta_rad, w_m, now_ns)

    def output(self, theta_rad: float, w_m: float, now_ns: int, feedforward_v: float = 0.0) -> float:
        """The voltage for the newest reading; the tip deflection is not used."""
        if self.start_ns is None:
            return 0.0
        if self._reading is None or theta_rad != self._reading[0]:
            self._reading = (theta_rad, now_ns)
        if self.stop_reason is None:
            reason = guard_violation(theta_rad, now_ns - self.start_ns, self.guard_rad, self.signal.duration_s,
                                     now_ns - self._reading[1], self.still_limit_s)
            if reason is not None:
                self.stop(reason, now_ns)
        if self.stop_reason is not None:
            return 0.0
        v, vmax = self.signal.value(now_ns - self.start_ns), self.max_voltage_v
        return vmax if v > vmax else (-vmax if v < -vmax else v)


# --------------------------------------------------------------------------- what the nominal arm would do


def predicted_outputs(model, signal, rate_hz: float) -> np.ndarray:
    """The outputs of ``model`` from rest under the signal, open loop, held over each control period.

    Parameters
    ----------
    model : arm_model.ArmModel
    signal : Chirp or Prbs
    rate_hz : float

    Returns
    -------
    numpy.ndarray
        (samples, 2): theta [rad] and the tip deflection [m] at each sample, from the start to the end.
    """
    ss = model.physical
    ad, bd = zoh(ss.A, ss.B, 1.0 / rate_hz)
    v = samples(signal, rate_hz)
    x = np.zeros(ss.A.shape[0])
    y = np.empty((len(v), ss.C.shape[0]))
    for k, vk in enumerate(v):
        y[k] = ss.C @ x
        x = ad @ x + bd[:, 0] * vk
    return y


def preflight(model, config, signal, rate_hz: float, guard_rad: float) -> dict:
    """What the nominal model does under the signal; ExcitationError if that is unsafe or useless.

    Unsafe: the hub beyond ``PREFLIGHT_GUARD_FRACTION`` of the guard, or the tip beyond that fraction of
    what the camera can track (the real arm may well be twice as mobile as its datasheet model). Useless:
    the hub within ``PREFLIGHT_MIN_COUNTS`` encoder counts (it would stay still in the recording). Also
    the longest the encoder's reading stays unchanged on the nominal model, for ``still_limit_s``.

    Parameters
    ----------
    model : arm_model.ArmModel
        The arm the controller assumes.
    config : parameters.ArmConfig
        Its encoder (counts) and camera (field of view); either may be absent.
    signal : Chirp or Prbs
    rate_hz : float
    guard_rad : float

    Returns
    -------
    dict
        ``peak_theta_rad``, ``peak_tip_m`` and ``longest_still_s`` (of the reading; None without an encoder)
        on the nominal model.
    """
    outputs = predicted_outputs(model, signal, rate_hz)
    peak_theta, peak_tip = (float(p) for p in np.max(np.abs(outputs), axis=0))
    f = PREFLIGHT_GUARD_FRACTION
    if peak_theta > f * guard_rad:
        raise ExcitationError(f"the excitation would swing the nominal arm's hub to {peak_theta:.3g} rad, beyond "
                              f"{f:g} of the guard ({f * guard_rad:.3g} rad): lower the amplitude or raise the "
                              f"band's low edge")
    if config.camera is not None:
        trackable = min(abs(w) for w in vision.CameraModel.from_config(
            config.camera, vision.marker_distance_m(config)).trackable_deflection_m)
        if peak_tip > f * trackable:
            raise ExcitationError(f"the excitation would deflect the nominal arm's tip by {peak_tip:.3g} m, beyond "
                                  f"{f:g} of what the camera tracks ({f * trackable:.3g} m): lower the amplitude")
    if config.encoder is not None:
        still = PREFLIGHT_MIN_COUNTS * 2.0 * math.pi / config.encoder.counts_per_rev
        if peak_theta < still:
            raise ExcitationError(f"the excitation would leave the hub still: {peak_theta:.3g} rad at most on the "
                                  f"nominal arm, under {PREFLIGHT_MIN_COUNTS} encoder counts ({still:.3g} rad): "
                                  f"raise the amplitude")
    longest = None
    if config.encoder is not None:
        counts = np.round(outputs[:, 0] / (2.0 * math.pi / config.encoder.counts_per_rev))  # as the encoder reads
        changes = np.flatnonzero(np.diff(counts) != 0) + 1
        longest = float(np.max(np.diff(np.concatenate([[0], changes, [len(counts) - 1]])))) / rate_hz
    return {"peak_theta_rad": peak_theta, "peak_tip_m": peak_tip, "longest_still_s": longest}


def still_limit_s(predicted: dict) -> float:
    """How long a reading may stay unchanged during the excitation: ``STILL_MARGIN`` times the nominal model's
    longest, at least ``MIN_STILL_S`` (inf without an encoder model).

    Parameters
    ----------
    predicted : dict
        ``preflight``'s result.

    Returns
    -------
    float
        Seconds.
    """
    longest = predicted.get("longest_still_s")
    return math.inf if longest is None else max(MIN_STILL_S, STILL_MARGIN * longest)
