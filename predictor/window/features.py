"""Inputs of the window classifiers, computed from raw windows.

A window is (T, 6) raw force/torque counts, channels Fx Fy Fz Tx Ty Tz, T samples 21 ms apart
(T = 15 in the UCI LP files); a batch of windows is (n, T, 6).
"""

from __future__ import annotations

import numpy as np

from predictor.datasets import CHANNELS

__all__ = ["FEATURE_NAMES", "check_windows", "sequence_inputs", "signed_log", "window_features"]


def check_windows(windows: np.ndarray, min_samples: int = 1) -> np.ndarray:
    """``windows`` as a float64 (n, T, 6) array, T >= ``min_samples``; ValueError otherwise."""
    x = np.asarray(windows, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != len(CHANNELS) or x.shape[1] < min_samples:
        raise ValueError(f"windows must be (n, T>={min_samples}, 6), got {x.shape}")
    return x


def signed_log(x: np.ndarray) -> np.ndarray:
    """sign(x)·log(1 + |x|): compresses raw counts (from ~1 to ~1500) to a similar scale."""
    return np.sign(x) * np.log1p(np.abs(x))


_STATS = ("mean", "std", "min", "max", "first", "last", "slope", "rms")
_SHAPE = ("peak_at", "last_vs_peak", "last_minus_first", "late_minus_early")

FEATURE_NAMES: tuple[str, ...] = tuple(f"{s}_{c}" for s in _STATS for c in CHANNELS) + tuple(
    f"{s}_{m}" for m in ("force", "torque") for s in _SHAPE
)
"""Column names of :func:`window_features`, in order (56 columns for 6 channels)."""


def window_features(windows: np.ndarray) -> np.ndarray:
    """Engineered features of whole windows.

    Args:
        windows: (n, T, 6) raw counts, channels Fx Fy Fz Tx Ty Tz, T >= 3 samples 21 ms apart.

    Returns:
        (n, 56) float64, columns :data:`FEATURE_NAMES`:

        * per channel, the signed log (:func:`signed_log`) of: mean, std, min, max, first and
          last sample, least-squares slope (counts per sample) and root mean square. These
          summarise the level, spread, extent and trend of each channel (the forest baseline
          uses mean, std, min, max only).
        * for the force magnitude |F| = ‖(Fx, Fy, Fz)‖ and torque magnitude |T|, four shape
          numbers in [-1, 1]: where the peak is (0 first sample .. 1 last), last sample relative
          to the peak ((last − peak)/peak), (last − first)/peak, and (mean of the last third −
          mean of the first third)/peak. They tell a load that keeps growing to the end of the
          window (the arm keeps pushing: a front collision) from one that jumps and settles or
          decays (the arm is stopped: an obstruction), whatever its size.
    """
    x = check_windows(windows, min_samples=3)
    t = np.arange(x.shape[1], dtype=np.float64)
    t -= t.mean()
    slope = np.einsum("ntc,t->nc", x, t) / np.dot(t, t)
    stats = [x.mean(1), x.std(1), x.min(1), x.max(1), x[:, 0], x[:, -1], slope, np.sqrt((x**2).mean(1))]
    per_channel = signed_log(np.concatenate(stats, axis=1))
    third = max(1, x.shape[1] // 3)
    shape = []
    for magnitude in (np.linalg.norm(x[:, :, :3], axis=2), np.linalg.norm(x[:, :, 3:], axis=2)):
        peak = magnitude.max(1) + 1.0  # +1 count keeps an all-zero window finite
        shape += [
            magnitude.argmax(1) / (x.shape[1] - 1),
            (magnitude[:, -1] - peak) / peak,
            (magnitude[:, -1] - magnitude[:, 0]) / peak,
            (magnitude[:, -third:].mean(1) - magnitude[:, :third].mean(1)) / peak,
        ]
    return np.concatenate([per_channel, np.stack(shape, axis=1)], axis=1)


def sequence_inputs(windows: np.ndarray) -> np.ndarray:
    """(n, T, 6) raw counts -> (n, T, 6) signed-log counts, the CNN/GRU input before scaling."""
    return signed_log(check_windows(windows))
