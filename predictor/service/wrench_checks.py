"""The wrench watcher's tests on one reading, as pure functions of arrays (counts unless named),
and the held-or-replayed test on the stream's own history (:mod:`predictor.service.wrench`).

- :func:`point_contact`: a wrench change that a force on the fingers or a held part explains;
- :func:`pulls`: a force that pulls the tool along its axis (nothing on the fingers does);
- :func:`factor`: the expectation times one factor on every channel (a gain, a sign flip);
- :func:`lagging`: the servo's inertial load read in part (the arm's motion softer than the model's);
- :func:`siblings`: the channels within the gate that the gross channels' common change explains;
- :class:`ReplayTest`: a reading that repeats a recent one at the same lag, several times running;
- :class:`LateStream`: a stream found late, followed until it is on time again;
- :class:`RecentRange`: the range of the last accepted readings, which a replacement keeps to.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from common.devices import WRIST_FT

__all__ = ["GAIN_MAX", "TOOL_Z", "LateStream", "RecentRange", "ReplayTest", "factor", "lagging", "point_contact",
           "pulls", "siblings", "torque_tol"]

RF, RT = WRIST_FT.force_resolution, WRIST_FT.torque_resolution
TOOL_Z = (0.04, 0.3)
"""Where along the tool axis a contact on the tool can act (m, sensor frame): the fingers and
a part held in them, not the flange."""
TOOL_R = 0.08
"""How far off the tool axis a contact can act (m)."""
GAIN_MAX = 5.0
"""The largest factor a sensor's gain fault is taken to scale its channels by."""
WHOLE = 4
"""Gross channels, off the model by no common offset, that fail the whole reading: a fault that
strikes most of the amplifier's channels at once (noise, a gain, a sign flip, a dead sensor)
leaves the others near the model by chance only."""
LOAD_COUNTS = 20.0
"""Counts of the tool's load a channel carries for a common factor to show on it."""


def point_contact(d: np.ndarray, torque_tol: float, torsion: float = 0.1) -> bool:
    """Whether a wrench change ``d`` (6,) counts is a force at one patch of the tool: its torque
    about the sensor has little along the force (within ``torque_tol`` N·m plus ``torsion``
    times the torque's size: a pad's friction twists), and the line of action passes through the
    tool (within ``TOOL_R`` of its axis, along it in ``TOOL_Z``)."""
    F = d[:3] * RF
    T = d[3:] * RT
    f2 = float(F @ F)
    if f2 < 1e-6:
        return False
    f = math.sqrt(f2)
    along = float(T @ F) / f
    if abs(along) > torque_tol + torsion * float(np.sqrt(T @ T)):
        return False
    p0 = np.cross(F, T) / f2  # the point nearest the sensor's origin on the line of action
    u = F / f
    if abs(u[2]) < 1e-3:
        return TOOL_Z[0] <= p0[2] <= TOOL_Z[1] and math.hypot(p0[0], p0[1]) <= TOOL_R
    lo, hi = sorted(((TOOL_Z[0] - p0[2]) / u[2], (TOOL_Z[1] - p0[2]) / u[2]))
    # the point on the line nearest the axis, within the tool's length
    lam = -(p0[0] * u[0] + p0[1] * u[1]) / max(u[0] ** 2 + u[1] ** 2, 1e-12)
    lam = min(max(lam, lo), hi)
    p = p0 + lam * u
    return math.hypot(p[0], p[1]) <= TOOL_R


def pulls(force: np.ndarray, var: np.ndarray) -> bool:
    """Whether a contact force (N, sensor frame) pulls the tool along its axis, beyond 3
    deviations of Fz (``var``: the channels' expected error variances, counts²)."""
    return float(force[2]) > 0.3 * float(np.sqrt(force @ force)) + 3.0 * math.sqrt(float(var[2])) * RF


def torque_tol(var: np.ndarray) -> float:
    """The torque along a contact's force that the noise allows (N·m): 4 deviations of the
    noisiest torque channel."""
    return 4.0 * math.sqrt(float(var[3:].max())) * RT


def factor(v: np.ndarray, e: np.ndarray, sd: np.ndarray, gate: float, gate_flagged: float) -> float | None:
    """The factor readings ``v`` are their expectations ``e`` times, or None: a least-squares fit
    in noise units (``sd``) that leaves every channel within ``gate_flagged`` deviations (widened
    by the factor: the noise is scaled too) and moves one of them beyond ``gate``, fitted where a
    channel carries more than ``LOAD_COUNTS`` of the tool's load and no larger than ``GAIN_MAX``."""
    if not (np.abs(e) > LOAD_COUNTS).any():
        return None  # a factor shows on the channels that carry the tool's weight
    w = 1.0 / (sd * sd)
    k = float(v * w @ e) / float(e * w @ e)
    if abs(k) > GAIN_MAX:
        return None
    if not (np.abs(v - k * e) <= gate_flagged * max(1.0, abs(k)) * sd).all():
        return None
    return k if (np.abs((k - 1.0) * e) > gate * sd).any() else None


def lagging(d: np.ndarray, var: np.ndarray, inertia: np.ndarray, gate: float) -> bool:
    """Whether the residual ``d`` (counts, error variances ``var``) is the model's inertial load
    ``inertia`` (counts, as the expectation holds it) read in part: ``d`` is ``-k`` times it, with
    ``k`` in 0..1, every channel then within ``gate`` deviations, and the part missing beyond the
    gate on some channel (a servo that starts or stops the arm more softly than the model: the
    sensor reads less of the load, never more nor another)."""
    w = 1.0 / var
    ii = float(inertia * w @ inertia)
    if ii <= 0.0:
        return False
    k = -float(d * w @ inertia) / ii
    if not 0.0 < k <= 1.0:
        return False
    sd = np.sqrt(var)
    return bool((np.abs(d + k * inertia) <= gate * sd).all() and (np.abs(k * inertia) > gate * sd).any())


def _explains(v, h, d, sd, channels, gate_flagged: float) -> bool:
    """Whether ``h`` explains the readings ``v`` on ``channels`` better than the expectation
    does (residuals ``d``): their squared residuals, in deviations ``sd``, smaller by more than
    ``gate_flagged`` squared in all."""
    better = (d / sd) ** 2 - ((v - h) / sd) ** 2
    return float(better[channels].sum()) > gate_flagged**2


def siblings(v, e, d, r, sd, gross, gate: float, gate_flagged: float) -> np.ndarray:
    """The channels within the gate (``~gross``) that the gross channels' common change explains
    better than the expectation ``e`` does: all of them when two or more gross channels read the
    expectation times one factor, or when the six channels do with a factor outside 0..1 that
    explains the channels within the gate better than ``e`` (a gain or a sign flip scales every
    channel, and no push on the tool amplifies or reverses its load), or when ``WHOLE`` or more
    channels are gross by no common offset; those an all-zero reading, a single gross channel's
    ratio or one common offset explains at least twice as well; with no common change, those
    beyond ``gate_flagged``. ``d``: residuals, ``r``: in deviations ``sd``."""
    others = ~gross
    if not others.any():
        return np.zeros(len(v), dtype=bool)
    g = gross & np.isfinite(v)
    if g.any():
        vg, eg, dg = v[g], e[g], d[g]
        if g.sum() >= 2 and factor(vg, eg, sd[g], gate, gate_flagged) is not None:
            return others  # a gain or a sign flip: the amplifier scales every channel
        if np.isfinite(v).all():
            k = factor(v, e, sd, gate, gate_flagged)
            if k is not None and not 0.0 <= k <= 1.0 and _explains(v, k * e, d, sd, others, gate_flagged):
                return others  # every channel the expectation amplified or reversed (no push does that)
        if g.sum() >= WHOLE and np.ptp(dg) > 0.1 * float(np.abs(dg).max()):
            return others  # most channels off the model in no common offset: the whole reading is
        candidates = []
        if (vg == 0).all():
            candidates.append(np.zeros(len(v)))
        if g.sum() == 1 and (np.abs(eg) > LOAD_COUNTS).any():
            candidates.append(float(vg[0] / eg[0]) * e)
        if g.sum() >= 2 and np.ptp(dg) <= 0.1 * float(np.abs(dg).max()):
            candidates.append(e + float(np.median(dg)))
        if candidates:
            out = np.zeros(len(v), dtype=bool)
            for h in candidates:
                out |= others & (np.abs(v - h) < 0.5 * np.abs(d)) & (r > 1.0)
            return out
    with np.errstate(invalid="ignore"):
        return others & (r > gate_flagged)


class ReplayTest:
    """Whether a reading repeats, at the same lag as the ones before it, one of the last eight
    readings in all six channels, ``repeat`` times running (a held or replayed stream).

    ``lag`` and ``run``: the lag of the last repeat (1: held; more: late) and how many readings
    in a row repeated at it.
    """

    def __init__(self, repeat: int) -> None:
        self.repeat = repeat
        self.reset()

    def reset(self) -> None:
        """Forget the history (a new episode)."""
        self.history: deque[list[float]] = deque(maxlen=8)
        self.lag, self.run = 0, 0

    def __call__(self, v: np.ndarray, finite: bool) -> bool:
        return self.step(v.tolist(), finite)

    def step(self, row: list[float], finite: bool) -> bool:
        """The test on a reading given as the list of its six values (what :meth:`__call__` takes
        as an array), which it keeps: the caller changes it no more."""
        history = self.history
        if not finite:
            self.run = 0
            history.append(row)
            return False
        lag = 0
        if row in history:  # one scan in C; most readings repeat none
            for k, past in enumerate(reversed(history), start=1):
                if past == row:
                    lag = k
                    break
        history.append(row)
        if lag and (lag == self.lag or self.run == 0):
            self.lag, self.run = lag, self.run + 1
        else:
            self.lag, self.run = lag, (1 if lag else 0)
        return self.run >= self.repeat


class LateStream:
    """A stream found late (its readings replay older ones at a lag above one), followed by the
    expectations of the last readings: past the lag its values are new, and each reading is
    judged late by which expectation it fits, the one of ``lag`` readings before or its own.

    ``hold`` readings are failed after the lag is found; a reading that fits the lagged
    expectation better by more than ``late_margin`` (the difference of the squared residuals in
    variance units, summed over the channels) fails the next ``hold`` readings too (a late bus
    in motion stays found for as long as it lasts); evidence that the readings fit their own
    expectations, summed (a CUSUM) past ``on_time``, ends it at once. At rest the two
    expectations agree and the hold runs out. A channel beyond ``gate`` deviations of both
    expectations (another fault on top of the late stream) takes no part.
    """

    def __init__(self, hold: int, on_time: float, late_margin: float, gate: float) -> None:
        self.hold, self.on_time, self.late_margin = hold, on_time, late_margin
        self.gate2 = gate * gate
        self.expected: deque = deque(maxlen=9)
        """The expectations (6,) counts of the last readings, newest last (the present one's
        included once it is judged)."""
        self.reset()

    def reset(self) -> None:
        """Not late (a new episode)."""
        self.expected.clear()
        self.lag = self.left = 0
        self.evidence = 0.0

    def found(self, lag: int) -> None:
        """A replay at ``lag`` readings: the stream is late from now."""
        self.lag, self.left, self.evidence = lag, self.hold, 0.0

    def moved(self, e: np.ndarray, sd: np.ndarray, lag: int, gate: float) -> bool:
        """Whether the expectation ``e`` (the present one) moved since ``lag`` readings before by
        more than ``gate`` deviations ``sd`` on some channel."""
        if lag >= len(self.expected):
            return False
        return bool((np.abs(e - np.asarray(self.expected[-1 - lag])) > gate * sd).any())

    def step(self, v: np.ndarray, e: np.ndarray, var: np.ndarray) -> bool:
        """Whether the reading ``v`` (expectation ``e``, error variances ``var``; ``e`` already
        appended to :attr:`expected`) is still late."""
        if not self.left:
            return False
        self.left -= 1
        if self.lag < len(self.expected):
            lagged = np.asarray(self.expected[-1 - self.lag])
            now, then = (v - e) ** 2 / var, (v - lagged) ** 2 / var
            with np.errstate(invalid="ignore"):
                # a channel neither expectation explains carries another fault: it tells nothing
                told = np.minimum(now, then) <= self.gate2
            return self._weigh(float((now - then)[told].sum()))
        return True

    def step_floats(self, v: list[float], e: list[float], var: list[float]) -> bool:
        """:meth:`step` on lists of floats (the same arithmetic, the same state)."""
        if not self.left:
            return False
        self.left -= 1
        if self.lag < len(self.expected):
            lagged = self.expected[-1 - self.lag]
            llr = 0.0
            for a, b, c, s in zip(v, e, lagged.tolist() if isinstance(lagged, np.ndarray) else lagged, var):
                now, then = (a - b) * (a - b) / s, (a - c) * (a - c) / s
                if (now if now < then else then) <= self.gate2:  # a channel neither explains tells nothing
                    llr += now - then
            return self._weigh(llr)
        return True

    def _weigh(self, llr: float) -> bool:
        """Whether the stream is still followed as late after a reading whose log-likelihood ratio
        of the lagged expectation over the present one is ``llr``: a clear lean to the lag holds
        it longer; evidence for the present one, summed, ends it."""
        if llr > self.late_margin:
            self.left = max(self.left, self.hold)
        self.evidence = max(0.0, self.evidence - llr)
        if self.evidence > self.on_time:
            self.left = 0
            return False
        return True


class RecentRange:
    """What a failed channel is replaced by out of contact: the expectation, kept within 3
    deviations (the noise and the learned spread) plus a share of the model's inertial load
    (``axial`` along the tool axis, ``lateral`` across it) of the range the last 16 accepted
    readings spanned: a servo transient the model predicts shows (the grasp monitor opens its
    window on it as on the healthy wrench), one it over-predicts shows no more load than the
    healthy stream did."""

    def __init__(self, lateral: float, axial: float) -> None:
        self.share = np.array([lateral, lateral, axial, lateral, lateral, axial])
        self.readings: deque[list[float]] = deque(maxlen=16)
        """The last accepted readings (counts)."""

    def reset(self) -> None:
        """No reading yet (a new episode)."""
        self.readings.clear()

    def append(self, reading: list[float]) -> None:
        """An accepted reading (six counts)."""
        self.readings.append(reading)

    def clip(self, e: np.ndarray, var: np.ndarray, inertia) -> np.ndarray:
        """The expectation ``e`` (counts; error variances ``var`` without the model's, the
        model's inertial load ``inertia``) kept to the range."""
        if not self.readings:
            return e
        seen = np.array(self.readings)
        margin = 3.0 * np.sqrt(var) + self.share * np.abs(inertia)
        return np.clip(e, seen.min(axis=0) - margin, seen.max(axis=0) + margin)
