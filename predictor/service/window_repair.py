"""The grasp window judged whole: samples that break its shape, found and repaired before it is
classified.

The grasp monitor classifies a window when it holds all its samples (15 × 6 counts), so the
window can be judged non-causally: a sample is checked against the samples before and after it
on the same channel, and against the other channels at the same time. What it finds is repaired
by linear interpolation from the sound samples of the same channel around it. The values the
service emitted while the window filled stay what they were (the masked stream is causal); only
the classifier's input is the repaired window.

A **run** is one to ``max_run`` consecutive samples of one channel, with a sound sample on each
side (the onset sample, the window's first, is the reference: it is never part of a run, nor is
the last). Its **roughness gain** is how much the sum of the channel's squared second
differences drops when the run is replaced by the line between its neighbours, in units of the
channel's own scale (a low quantile of its absolute second differences, at least ``floor``
counts): a bias or a gain that steps in and out, a spike, a burst of noise, a replaced, dead,
held or sign-flipped stretch all gain much; a smooth load, a ramp, or a step that stays, gain
nothing.

A run that gains more than ``gain`` is repaired unless the contact explains it: a real contact
moves several channels at once (a force at a distance gives torques), so a run is kept when
``shared`` or more channels deviate from their own line over the same samples by more than
``deviate`` scales. On every channel at once, a run is repaired where the six channels'
deviations are one fault's, which no contact gives: the same size on every channel (a bias, a
drift, a spike on all six), or every channel the line times one factor far from 1 (a gain, a
sign flip).

Runs are found greedily, the largest gain first, up to ``max_runs`` per window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["RepairSettings", "repair_window"]

TZ = 5
"""The channel of the torque about the tool axis (Fx Fy Fz Tx Ty Tz)."""


@dataclass(frozen=True)
class RepairSettings:
    """How a window is judged (counts, samples)."""

    max_run: int = 6
    """Longest run of samples of one channel that is repaired."""
    outlier: float = 4.0
    """How many times the largest second difference left on the channel a run must leave its
    line by to be unsound."""
    left_quantile: float = 1.0
    """Quantile of the absolute second differences left on a channel with a run repaired that
    the run's deviation is compared with."""
    floor: float = 2.0
    """Smallest scale of a channel's second differences (counts): the sensor's noise and rounding."""
    deviate: float = 6.0
    """Scales (a low quantile of the channel's absolute second differences) by which a channel
    leaves its line over a run to count as moving with it."""
    shared: int = 3
    """Channels moving together over a run that make it a contact, kept as read unless their
    deviations are one fault's."""
    twist: float = 0.5
    """Share of the largest other channel's deviation beyond which the torque about the tool
    axis (Tz) makes a run a fault: a contact at the fingers or the part gives little of it."""
    common_tolerance: float = 0.15
    """Relative spread within which deviations are one size, or channels one factor."""
    max_runs: int = 2
    """Runs repaired per window at most."""


def _lines(x: np.ndarray, a: int, b: int) -> np.ndarray:
    """The samples a..b-1 of every channel of ``x`` ((T, C)) on the line from sample a-1 to b."""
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


def _runs(T: int, max_run: int):
    """Every run (a, b) of samples a..b-1 with a sound sample on each side, the first and the
    last sample excluded."""
    for a in range(1, T - 1):
        for b in range(a + 1, min(a + max_run, T - 1) + 1):
            yield a, b


def _best_run(x: np.ndarray, s: RepairSettings):
    """The unsound run that leaves its line the most ((score, a, b, channels)), or None."""
    scale = _scale(x, s.floor)
    best = None
    for a, b in _runs(len(x), s.max_run):
        line = _lines(x, a, b)
        seg = x[a:b]
        dev = seg - line
        size = np.abs(dev).max(axis=0)
        moving = size > s.deviate * scale
        if not moving.any():
            continue
        trial = x.copy()
        trial[a:b] = line
        left = np.maximum(np.quantile(np.abs(np.diff(trial, n=2, axis=0)), s.left_quantile, axis=0), s.floor)
        outlying = moving & (size > s.outlier * left)
        if moving.sum() >= s.shared:
            twisted = outlying[TZ] and size[TZ] > s.twist * size[:TZ].max()
            if not (twisted or _one_fault(dev[:, moving], seg[:, moving], line[:, moving], scale[moving],
                                          s.common_tolerance)):
                continue
            channels = moving
        else:
            channels = outlying
        if not channels.any():
            continue
        score = float((size[channels] / left[channels]).sum())
        if best is None or score > best[0]:
            best = (score, a, b, channels)
    return best


def repair_window(window: np.ndarray, settings: RepairSettings = RepairSettings()) -> tuple[np.ndarray, np.ndarray]:
    """The window ((T, 6) counts) with its unsound samples repaired, and which they were ((T, 6)
    bool). A window with nothing unsound comes back equal to the input (a copy)."""
    x = np.array(window, dtype=float)
    T, C = x.shape
    unsound = ~np.isfinite(x)
    for c in np.flatnonzero(unsound.any(axis=0)):  # a missing value: from the channel's sound ones
        ok = np.flatnonzero(~unsound[:, c])
        x[:, c] = np.interp(np.arange(T), ok, x[ok, c]) if ok.size else 0.0
    for _ in range(settings.max_runs):
        best = _best_run(x, settings)
        if best is None:
            break
        _, a, b, channels = best
        x[a:b, channels] = _lines(x, a, b)[:, channels]
        unsound[a:b, channels] = True
    return x, unsound
