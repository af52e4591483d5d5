"""Small synthetic sets of 15×6 windows for the window-model tests (written by the tests, no real data)."""

from __future__ import annotations

import numpy as np

CLASSES = ("steady", "ramp", "spike")


def separable_windows(n_per_class: int = 12, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(3n, 15, 6) raw-count windows and (3n,) labels of three easily separated shapes.

    steady: Fz ≈ 60 with noise; ramp: Fz falls linearly to about -300 with a torque ramp;
    spike: a large Tx spike at a random early sample, otherwise steady.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(15)
    windows, labels = [], []
    for label in range(3):
        for _ in range(n_per_class):
            w = rng.normal(0.0, 2.0, size=(15, 6))
            w[:, 2] += 60.0
            if label == 1:
                w[:, 2] -= rng.uniform(20.0, 28.0) * t
                w[:, 3] -= rng.uniform(8.0, 12.0) * t
            elif label == 2:
                at = rng.integers(1, 5)
                w[at, 3] += rng.uniform(300.0, 500.0)
                w[at + 1, 3] += rng.uniform(100.0, 200.0)
            windows.append(np.rint(w))
            labels.append(label)
    order = rng.permutation(len(labels))
    return np.array(windows)[order].astype(np.int64), np.array(labels)[order]
