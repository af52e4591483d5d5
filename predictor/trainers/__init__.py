"""Trainers of the dissertation's study, registered by name (see :mod:`predictor.trainers.registered`).

>>> from predictor.trainers import train, StopRule, TrainData
>>> result = train("lm", model, TrainData(X, T), StopRule(goal=1e-3, max_iter=1000))
"""

from predictor.trainers import registered as _registered  # noqa: F401  (fills TRAINERS)
from predictor.trainers.base import (
    TRAINERS,
    SequenceData,
    StopRule,
    TrainData,
    TrainResult,
    get_trainer,
    register_trainer,
    train,
)
from predictor.trainers.flat import FlatMLP, get_flat, set_flat

__all__ = [
    "TRAINERS",
    "FlatMLP",
    "SequenceData",
    "StopRule",
    "TrainData",
    "TrainResult",
    "get_flat",
    "get_trainer",
    "register_trainer",
    "set_flat",
    "train",
]
