"""The grasp window judged whole: samples that break its shape, found and repaired before it is
classified.

The grasp monitor classifies a window when it holds all its samples (15 × 6 counts), so the
window can be judged non-causally: a sample is checked against the samples before and after it
on the same channel, and against the other channels at the same samples. What is found unsound
is repaired by linear interpolation from the sound samples of the same channel around it. The
values the service emitted while the window filled stay what they were (the masked stream is
causal); only the classifier's input is the repaired window.

A **run** is one to ``max_run`` consecutive samples, with a sound sample on each side, or a
**tail run** reaching the window's last sample, with two sound samples before it: the onset
sample (the window's first, the one that crossed the robot's threshold) is never part of one.
Over a run each channel has a **line**, from the sample before the run to the sample after it
(over a tail run: from the sample before it, carried on by the mean step of the ``slope``
samples before that), and a deviation from it. A channel **moves** with the run where
it leaves its line by more than ``deviate`` times its own scale (the 30th percentile of its
absolute second differences, at least ``floor`` counts), and is **outlying** where it leaves
its line by more than ``outlier`` times the largest second difference the channel keeps within
``reach`` samples of the run once the run is on its line: a bias or a gain that steps in and out,
a spike, a burst of noise, a replaced, dead, held or sign-flipped stretch on a channel otherwise
quiet there; not a smooth load, a ramp, a step that stays, nor a swing among the swings of a
collision's ringing.

Fewer than ``shared`` channels moving: the outlying ones are repaired (but not one that stays
within ``deviate`` scales of the sample before the run or of the one after it, a step that stays,
unless it holds the reading before the run exactly), and those **flipped**,
the negation of their line on a line that stays off zero (a sign flip of a loaded channel, which
a collision's ringing on the channel earlier in the window does not hide), or every moving one
where ``held`` or more of them repeat exactly samples read before the run. ``shared`` or more
channels moving is what a contact gives (a force at a distance gives torques), and the run is
kept as read unless the moving channels' deviations are one fault's, which no contact gives:
the same size on every one of them at each sample (a bias, a drift, a spike), every one the line
times one factor far from 1 (a gain, a sign flip), every one repeating exactly samples read
before the run (a held or a late reading: the noise never repeats a moving load), an
outlying torque about the tool axis (Tz) of more than ``twist`` times the largest other
deviation (a contact at the fingers or the part twists the tool little about its axis: a
replaced or noisy stretch), or, over three samples or more, deviations that change sign from
one sample to the next on more than ``jagged`` of the steps (noise or replaced values: a
contact's load swings slower than the sensor's period).

Runs are found greedily, the one whose repaired channels leave their lines the most first (the
shortest of those that come close), up to ``max_runs`` per window. A tail run is judged with
``deviate`` and ``outlier`` times ``tail_strict`` (its line is a guess, not one between two
readings) and only when no other run is unsound, or where the run found ends on the window's last
sample and that sample leaves the trend before the run as far (the fault reaches the last
sample: a line to it would follow the fault). A missing value (NaN) is
interpolated from its channel's finite ones first.

The window's **evidence** of a fault is, over its repaired runs, the largest ratio of a repaired
channel's deviation from its line to the largest second difference left on that channel within
``reach`` samples: how far a run stands out of what surrounds it, whatever the classifier makes of
the window. Beyond ``certain`` (more than any healthy twin window's repair gave) the grasp monitor
reads the repaired window without asking its classifier.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Judged", "RepairSettings", "judge_window", "repair_window"]

TZ = 5
"""The channel of the torque about the tool axis (Fx Fy Fz Tx Ty Tz)."""


@dataclass(frozen=True)
class RepairSettings:
    """How a window is judged (counts, samples)."""

    max_run: int = 6
    """Longest run of samples of one channel that is repaired."""
    outlier: float = 6.0
    """How many times the largest second difference left on the channel a run must leave its
    line by to be unsound."""
    reach: int = 4
    """Samples on each side of a run whose second differences it is compared with (a
    collision's ringing at the onset does not hide a fault later in the window)."""
    floor: float = 2.0
    """Smallest scale of a channel's second differences (counts): the sensor's noise and rounding."""
    deviate: float = 8.0
    """Scales (a low quantile of the channel's absolute second differences) by which a channel
    leaves its line over a run to count as moving with it."""
    shared: int = 3
    """Channels moving together over a run that make it a contact, kept as read unless their
    deviations are one fault's."""
    twist: float = 0.35
    """Share of the largest other channel's deviation beyond which the torque about the tool
    axis (Tz) makes a run a fault: a contact at the fingers or the part gives little of it."""
    common_tolerance: float = 0.15
    """Relative spread within which deviations are one size, or channels one factor."""
    max_runs: int = 3
    """Runs repaired per window at most."""
    held: int = 2
    """Moving channels that, all repeating samples read before the run, make it a held or late
    reading whatever their swings."""
    jagged: float = 0.5
    """Share of a run's steps, over its moving channels, whose deviation changes sign, beyond
    which a run of three or more samples moving ``shared`` or more channels is noise (a burst of
    noise or of replaced values), not a contact."""
    tails: bool = True
    """Whether a run may reach the window's last sample, judged against the line of the sound
    samples before it carried on, when no run inside the window is unsound."""
    tail_strict: float = 2.0
    """How many times ``deviate`` and ``outlier`` a run to the last sample must exceed (its line
    is a guess, not a line between two readings)."""
    slope: int = 3
    """Sound samples before a run to the last sample whose mean step carries its line on."""
    flip_level: float = 4.0
    """Scales by which a channel's line must stay off zero over a run for the run to be read as
    its negation (a sign flip of a loaded channel)."""
    certain: float = 300.0
    """Evidence (:attr:`Judged.evidence`) beyond which the grasp monitor reads the repaired window
    whatever its classifier makes of either: beyond every repair of a healthy twin window (at most
    273 on the 1,056 windows of generation seeds 31-42)."""


def _lines(x: np.ndarray, a: int, b: int, slope: int = 3) -> np.ndarray:
    """The samples a..b-1 of every channel of ``x`` ((T, C)) on the line from sample a-1 to b; a
    run that reaches the last sample (b = T), on the line from sample a-1 carried on by the mean
    step of the ``slope`` samples before it."""
    if b == len(x):
        k = min(slope, a - 1)
        return x[a - 1] + np.arange(1, b - a + 1)[:, None] * (x[a - 1] - x[a - 1 - k]) / k
    w = (np.arange(a, b) - (a - 1)) / (b - (a - 1))
    return x[a - 1] + w[:, None] * (x[b] - x[a - 1])


def _scale(x: np.ndarray, floor: float) -> np.ndarray:
    """Per channel, a scale of its second differences robust to a run of faulted samples (their
    30th percentile), at least ``floor``."""
    return np.maximum(np.quantile(np.abs(np.diff(x, n=2, axis=0)), 0.3, axis=0), floor)


def _one_fault(dev: np.ndarray, seg: np.ndarray, line: np.ndarray, scale: np.ndarray, tol: float) -> bool:
    """Whether a run's deviations on the channels it moves ((n, k): ``dev`` = ``seg`` − ``line``)
    are one fault's: every channel off its line by the same size at each sample, or every
    channel its line times one factor far from 1."""
    size = np.abs(dev)
    same_size = bool(np.all(np.ptp(size, axis=1) <= tol * size.max(axis=1) + 2 * scale.max()))
    ll = float(np.sum(line * line))
    if same_size or ll <= 0.0:
        return same_size
    k = float(np.sum(seg * line)) / ll
    rest = seg - k * line
    return bool(abs(k - 1.0) >= 0.5 and np.all(np.abs(rest) <= tol * np.abs(seg) + 3 * scale))


def _jagged(dev: np.ndarray, scale: np.ndarray, deviate: float, share: float) -> bool:
    """Whether a run's deviations ((n, k), on the channels it moves, whose scales are ``scale``)
    change sign from one sample to the next on more than ``share`` of the steps between two
    samples that both leave the line by more than ``deviate`` scales (a burst of noise or of
    replaced values; a contact's load swings slower than the sensor's period)."""
    big = np.abs(dev) > deviate * scale
    steps = big[1:] & big[:-1]
    flips = steps & (np.signbit(dev[1:]) != np.signbit(dev[:-1]))
    return bool(steps.sum() >= 2 and flips.sum() > share * steps.sum())


def _flipped(seg: np.ndarray, line: np.ndarray, scale: np.ndarray, s: RepairSettings) -> np.ndarray:
    """Per channel ((k,) bool), whether a run ``seg`` ((n, k)) is the negation of its ``line``
    within ``common_tolerance`` of it and three scales, on a line that stays more than
    ``flip_level`` scales off zero: a sign flip of a loaded channel, however the channels around
    it swing."""
    return np.all(np.abs(seg + line) <= s.common_tolerance * np.abs(line) + 3 * scale, axis=0) \
        & np.all(np.abs(line) > s.flip_level * scale, axis=0)


def _stepped(x: np.ndarray, a: int, b: int, near: np.ndarray) -> np.ndarray:
    """Per channel ((C,) bool), whether the run a..b-1 of ``x`` ((T, C)) stays within ``near``
    ((C,) counts) of the sample before it or of the sample after it: a step that stays, at one
    end of the run, which its line would smear over the run."""
    seg = x[a:b]
    return np.all(np.abs(seg - x[a - 1]) <= near, axis=0) | np.all(np.abs(seg - x[b]) <= near, axis=0)


def _replayed(x: np.ndarray, a: int, b: int, lags: int = 8) -> bool:
    """Whether the run a..b-1 of ``x`` ((T, k), the channels it moves) repeats, exactly on every
    channel, samples of the window read before it: one held sample (stuck) or a stretch of them
    at one lag (a late stream). A sensor's noise never repeats a moving load on several channels."""
    return any(np.array_equal(x[a:b], x[a - k:b - k]) if k > 1 else bool((x[a:b] == x[a - 1]).all())
               for k in range(1, min(lags, a) + 1))


def _runs(T: int, max_run: int, tails: bool):
    """Every run (a, b) of samples a..b-1 with a sound sample on each side, the first and the
    last sample excluded; with ``tails``, also every run to the last sample with two sound
    samples before it."""
    for a in range(1, T - 1):
        for b in range(a + 1, min(a + max_run, T - 1) + 1):
            yield a, b
    if tails:
        for a in range(max(T - max_run, 2), T):
            yield a, T


def _best_run(x: np.ndarray, s: RepairSettings):
    """The unsound run to repair ((a, b, channels, evidence)), or None: of the runs whose repaired
    channels leave their lines the most (the sum over them of deviation / what is left, at least
    half the largest sum), the shortest, so that sound samples beside a fault stay as read; but
    the tail run that explains the most where that run's line ends on the last sample and the
    last sample leaves the trend before the run as a tail run must (the fault reaches it). Its
    evidence: the largest of those ratios on its channels (over ``tail_strict`` for a tail run)."""
    scale = _scale(x, s.floor)
    found = []
    for a, b in _runs(len(x), s.max_run, s.tails):
        strict = s.tail_strict if b == len(x) else 1.0
        line = _lines(x, a, b, s.slope)
        seg = x[a:b]
        dev = seg - line
        size = np.abs(dev).max(axis=0)
        moving = size > strict * s.deviate * scale
        if not moving.any():
            continue
        lo = max(a - 1 - s.reach, 0)
        trial = x[lo:b + 1 + s.reach].copy()  # the run on its line, with the samples around it
        trial[a - lo:b - lo] = line
        left = np.maximum(np.abs(np.diff(trial, n=2, axis=0)).max(axis=0), s.floor)
        outlying = moving & (size > strict * s.outlier * left)
        # a tail's line is a guess: no flip is read against it
        flipped = moving & _flipped(seg, line, scale, s) if b < len(x) else np.zeros_like(moving)
        if moving.sum() >= s.shared:
            twisted = outlying[TZ] and size[TZ] > s.twist * size[:TZ].max()
            jagged = b - a >= 3 and _jagged(dev[:, moving], scale[moving], s.deviate, s.jagged)
            if not (twisted or jagged or _replayed(x[:, moving], a, b) or _one_fault(
                    dev[:, moving], seg[:, moving], line[:, moving], scale[moving], s.common_tolerance)):
                continue
            channels = moving
        elif moving.sum() >= s.held and _replayed(x[:, moving], a, b):
            channels = moving
        else:
            channels = outlying | flipped
            if b < len(x):  # a step that stays is no run: kept unless it holds the reading before it
                channels = channels & ~(_stepped(x, a, b, s.deviate * scale) & ~np.all(seg == x[a - 1], axis=0))
        if channels.any():
            ratio = size[channels] / left[channels]
            found.append((float(ratio.sum()), a, b, channels, float(ratio.max()) / strict))
    inside = [f for f in found if f[2] < len(x)]
    if not found:
        return None
    if not inside:  # tail runs: the one whose trend explains the most (a shorter one's trend may start in the fault)
        return max(found, key=lambda f: f[0])[1:]
    top = max(f[0] for f in inside)
    best = min((f for f in inside if f[0] >= 0.5 * top), key=lambda f: (f[2] - f[1], -f[0]))
    _, a, b, channels, _ = best
    tails = [f for f in found if f[2] == len(x)]
    if b == len(x) - 1 and tails:  # its line ends on the last sample: is that sample sound?
        last = np.abs(x[-1] - _lines(x, a, len(x), s.slope)[-1])
        if np.any(last[channels] > s.tail_strict * s.deviate * scale[channels]):
            return max(tails, key=lambda f: f[0])[1:]
    return best[1:]


@dataclass(frozen=True)
class Judged:
    """A window judged whole (:func:`judge_window`)."""

    window: np.ndarray
    """(T, 6) counts, its unsound samples repaired (a copy of the input where none is)."""
    unsound: np.ndarray
    """(T, 6) bool: the samples repaired."""
    evidence: float
    """How plainly the window holds a fault: of its repaired runs, the largest ratio of a repaired
    channel's deviation from its line to the largest second difference left on it within
    ``reach`` samples (a tail run's over ``tail_strict``); infinite where a value was missing
    (NaN), 0 where nothing was repaired."""


def judge_window(window: np.ndarray, settings: RepairSettings = RepairSettings()) -> Judged:
    """The window ((T, 6) counts) judged whole: its unsound samples repaired, which they were, and
    the evidence of a fault (:class:`Judged`)."""
    x = np.array(window, dtype=float)
    T, C = x.shape
    unsound = ~np.isfinite(x)
    evidence = np.inf if unsound.any() else 0.0
    for c in np.flatnonzero(unsound.any(axis=0)):  # a missing value: from the channel's sound ones
        ok = np.flatnonzero(~unsound[:, c])
        x[:, c] = np.interp(np.arange(T), ok, x[ok, c]) if ok.size else 0.0
    for _ in range(settings.max_runs):
        best = _best_run(x, settings)
        if best is None:
            break
        a, b, channels, ratio = best
        x[a:b, channels] = _lines(x, a, b, settings.slope)[:, channels]
        unsound[a:b, channels] = True
        evidence = max(evidence, ratio)
    return Judged(x, unsound, evidence)


def repair_window(window: np.ndarray, settings: RepairSettings = RepairSettings()) -> tuple[np.ndarray, np.ndarray]:
    """The window ((T, 6) counts) with its unsound samples repaired, and which they were ((T, 6)
    bool). A window with nothing unsound comes back equal to the input (a copy)."""
    judged = judge_window(window, settings)
    return judged.window, judged.unsound
