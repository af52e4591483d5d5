"""What every trainer shares: the stopping rule, the result record, the registry by name."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import torch

from common.registry import Registry

__all__ = [
    "Objective",
    "SequenceData",
    "StopRule",
    "TRAINERS",
    "TrainData",
    "TrainResult",
    "Trainer",
    "get_trainer",
    "register_trainer",
    "train",
]


@dataclass(frozen=True)
class StopRule:
    """When training stops (MATLAB ``trainParam``): whichever comes first.

    Attributes:
        goal: training-performance goal (MSE over all N x K entries; the BPnet trainer reads it as MAE).
        max_iter: maximum iterations (MATLAB epochs: one full-batch update, or one pass for BPnet).
        min_grad: stop when the gradient norm of the performance falls below this; None uses the
            trainer's MATLAB default.
    """

    goal: float = 0.0
    max_iter: int = 1000
    min_grad: float | None = None

    def __post_init__(self) -> None:
        if self.goal < 0 or self.max_iter < 0:
            raise ValueError(f"goal and max_iter must be >= 0, got {self.goal}, {self.max_iter}")


@dataclass(frozen=True)
class TrainData:
    """Per-sample training data for a feed-forward model.

    Attributes:
        X: (N, n_in) float64 inputs, scaled to [-1, 1].
        T: (N, K) float64 targets (one-hot for classification).
    """

    X: np.ndarray
    T: np.ndarray

    def __post_init__(self) -> None:
        if self.X.ndim != 2 or self.T.ndim != 2 or len(self.X) != len(self.T):
            raise ValueError(f"X must be (N, n_in) and T (N, K), got {self.X.shape}, {self.T.shape}")
        if not (np.all(np.isfinite(self.X)) and np.all(np.isfinite(self.T))):
            raise ValueError("training data contains NaN or infinite values")


@dataclass(frozen=True)
class SequenceData:
    """Sequences for a recurrent model; only entries where ``mask`` is set count in the loss.

    Attributes:
        X: (B, L, n_in) float64 inputs, scaled to [-1, 1].
        T: (B, L, K) float64 targets.
        mask: (B, L) bool, True where the target belongs to the training set.
    """

    X: np.ndarray
    T: np.ndarray
    mask: np.ndarray

    def __post_init__(self) -> None:
        if self.X.ndim != 3 or self.T.shape[:2] != self.X.shape[:2] or self.mask.shape != self.X.shape[:2]:
            raise ValueError(f"X (B, L, n), T (B, L, K), mask (B, L) expected, got {self.X.shape}, {self.T.shape}, {self.mask.shape}")
        if not self.mask.any():
            raise ValueError("sequence mask selects no training target")


@dataclass(frozen=True)
class TrainResult:
    """What a trainer did.

    Attributes:
        trainer: registry name.
        iterations: iterations run (MATLAB epochs).
        stop: why it stopped: "goal", "max_iter", "min_grad", "mu_max", "no_progress".
        history: (iterations + 1,) training performance before each iteration and at the end.
        extra: trainer-specific final values (e.g. BR's gamma, alpha, beta; LM's mu).
    """

    trainer: str
    iterations: int
    stop: str
    history: np.ndarray
    extra: dict[str, float] = field(default_factory=dict)

    @property
    def final(self) -> float:
        return float(self.history[-1])


class Objective(Protocol):
    """A scalar training performance of a flat parameter vector ``w`` (P,)."""

    def value(self, w: np.ndarray) -> float: ...

    def value_and_grad(self, w: np.ndarray) -> tuple[float, np.ndarray]: ...


Trainer = Callable[[torch.nn.Module, "TrainData | SequenceData", StopRule, np.random.Generator], TrainResult]

TRAINERS: Registry[Trainer] = Registry("trainer")
"""Trainers by registry name, filled by :func:`register_trainer`."""

register_trainer = TRAINERS.register
"""Decorator: the decorated function is the trainer called by the given name."""


def get_trainer(name: str) -> Trainer:
    """The trainer registered as ``name``; a KeyError listing the known names otherwise."""
    try:
        return TRAINERS[name]
    except KeyError:
        raise KeyError(f"unknown trainer {name!r}; known: {', '.join(sorted(TRAINERS))}") from None


def train(
    name: str,
    model: torch.nn.Module,
    data: TrainData | SequenceData,
    stop: StopRule = StopRule(),
    rng: np.random.Generator | None = None,
) -> TrainResult:
    """Train ``model`` in place with the trainer called ``name``.

    ``rng`` feeds trainers that draw random numbers (BPnet's presentation order); the
    deterministic ones ignore it.
    """
    return get_trainer(name)(model, data, stop, rng if rng is not None else np.random.default_rng(0))
