"""The dissertation's data preparation: samples, corruption, [-1, 1] scaling, the two splits.

Each of LP1's 88 instances x 15 time steps is one *sample*: six inputs (Fx..Tz raw counts) and
the instance's class as a one-hot target of four outputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from predictor.datasets import LPDataset

__all__ = [
    "CORRUPTION_MAX",
    "MinMaxScaler",
    "Samples",
    "Split",
    "corrupt",
    "majority_vote",
    "one_hot",
    "split_by_instance",
    "split_by_sample",
]

CORRUPTION_MAX = 0.03
"""Largest fraction of input values replaced with erroneous ones (the dissertation's 0–3%)."""


@dataclass(frozen=True)
class Samples:
    """An LP dataset flattened to one row per time step.

    Attributes:
        X: (n*T, 6) float64 raw sensor counts Fx Fy Fz Tx Ty Tz.
        y: (n*T,) int64 class index of the sample's instance.
        instance: (n*T,) int64 instance index (row i comes from instance ``instance[i]``).
        step: (n*T,) int64 time step within the instance, 0..T-1.
        classes: class names, indexed by ``y``.
        window: T, samples per instance.
    """

    X: np.ndarray
    y: np.ndarray
    instance: np.ndarray
    step: np.ndarray
    classes: tuple[str, ...]
    window: int

    @classmethod
    def of(cls, data: LPDataset) -> Samples:
        n, t, c = data.windows.shape
        return cls(
            X=data.windows.reshape(n * t, c).astype(np.float64),
            y=np.repeat(data.y, t),
            instance=np.repeat(np.arange(n), t),
            step=np.tile(np.arange(t), n),
            classes=data.classes,
            window=t,
        )

    @property
    def n_instances(self) -> int:
        return int(self.instance.max()) + 1

    @property
    def instance_labels(self) -> np.ndarray:
        """(n,) class index per instance."""
        return self.y[:: self.window]


def one_hot(y: np.ndarray, n_classes: int) -> np.ndarray:
    """(N,) class indices -> (N, n_classes) float64 one-hot targets."""
    return np.eye(n_classes)[y]


def corrupt(X: np.ndarray, rate: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Replace a fraction ``rate`` of the values of X with erroneous ones.

    Exactly ``round(rate * X.size)`` entries, chosen uniformly without replacement, are each
    replaced by an integer drawn uniformly from their channel's observed range
    [min, max] (a plausible-looking but wrong reading, such as a glitching sensor gives; it
    does not change the channel's range, hence not the scaling).

    Args:
        X: (N, C) raw counts.
        rate: fraction in [0, 1].
    Returns:
        (corrupted copy of X, (N, C) bool mask of the replaced entries).
    """
    if not 0.0 <= rate <= 1.0:
        raise ValueError(f"corruption rate must be in [0, 1], got {rate}")
    X = np.array(X, dtype=np.float64)
    n_bad = int(round(rate * X.size))
    flat = rng.choice(X.size, size=n_bad, replace=False)
    rows, cols = np.unravel_index(flat, X.shape)
    low, high = X.min(axis=0), X.max(axis=0)
    X[rows, cols] = np.floor(rng.uniform(low[cols], high[cols] + 1.0))
    mask = np.zeros(X.shape, dtype=bool)
    mask[rows, cols] = True
    return X, mask


@dataclass(frozen=True)
class MinMaxScaler:
    """Map each column linearly so that [low, high] becomes [-1, 1] (MATLAB ``mapminmax``).

    A constant column maps to 0. Values outside the fitted range map outside [-1, 1].
    """

    low: np.ndarray
    high: np.ndarray

    @classmethod
    def fit(cls, X: np.ndarray) -> MinMaxScaler:
        """Fit on X (N, C) (the training rows)."""
        return cls(X.min(axis=0), X.max(axis=0))

    def transform(self, X: np.ndarray) -> np.ndarray:
        span = self.high - self.low
        safe = np.where(span > 0, span, 1.0)
        return np.where(span > 0, 2.0 * (X - self.low) / safe - 1.0, 0.0)


@dataclass(frozen=True)
class Split:
    """A train/test partition of the sample rows.

    Attributes:
        kind: "sample" (the dissertation's random split of the samples) or "instance" (grouped).
        train: (n_train,) sorted row indices.
        test: (n_test,) sorted row indices.
    """

    kind: str
    train: np.ndarray
    test: np.ndarray


def split_by_sample(n_rows: int, test_fraction: float, rng: np.random.Generator) -> Split:
    """The dissertation's split: a random ``test_fraction`` of all samples is the test set."""
    order = rng.permutation(n_rows)
    n_test = int(round(test_fraction * n_rows))
    return Split("sample", np.sort(order[n_test:]), np.sort(order[:n_test]))


def split_by_instance(samples: Samples, test_fraction: float, rng: np.random.Generator) -> Split:
    """A split by instance, stratified by class: ``round(test_fraction * n_c)`` instances of each
    class c go to the test set with all 15 of their samples; no instance is on both sides."""
    labels = samples.instance_labels
    test_instances = []
    for c in np.unique(labels):
        members = np.flatnonzero(labels == c)
        n_test = int(round(test_fraction * len(members)))
        test_instances.append(rng.choice(members, size=n_test, replace=False))
    is_test = np.isin(samples.instance, np.concatenate(test_instances))
    return Split("instance", np.flatnonzero(~is_test), np.flatnonzero(is_test))


def majority_vote(pred: np.ndarray, scores: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-group prediction by majority vote of per-sample predictions.

    Ties go to the tied class with the largest summed network output.

    Args:
        pred: (N,) predicted class per sample.
        scores: (N, K) network outputs per sample.
        group: (N,) group (instance) index per sample.
    Returns:
        (groups (G,) sorted unique group ids, (G,) predicted class per group).
    """
    groups, inverse = np.unique(group, return_inverse=True)
    k = scores.shape[1]
    votes = np.zeros((len(groups), k))
    np.add.at(votes, (inverse, pred), 1.0)
    summed = np.zeros((len(groups), k))
    np.add.at(summed, inverse, scores)
    best = votes == votes.max(axis=1, keepdims=True)
    return groups, np.where(best, summed, -np.inf).argmax(axis=1)
