"""What every window classifier is, the registry of kinds, and reading a classifier back from its state.

A window classifier gives one class to a whole window, (T, 6) raw force/torque counts
(channels Fx Fy Fz Tx Ty Tz, T samples 21 ms apart). Every kind, a single model or an ensemble,
has the same surface (:class:`WindowClassifier`), so whatever holds a classifier (the commands,
the model files, the predictor service) needs no case for any kind.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import ClassVar, TypeVar

import numpy as np
from pydantic import ValidationError

from common.config import Strict
from common.errors import format_validation_error
from common.registry import Registry
from predictor.datasets import CHANNELS, WINDOW

__all__ = [
    "WINDOW_MODELS",
    "StateArrays",
    "StateError",
    "WindowClassifier",
    "WindowModel",
    "build",
    "from_state",
    "register_window_model",
]


class StateError(ValueError):
    """Arrays or metadata that do not describe a trained classifier; the message says what is wrong."""


class WindowClassifier(ABC):
    """A classifier of whole windows.

    Life cycle: ``fit(windows, y, classes)``, then ``predict_proba(windows)`` or ``predict``;
    ``state()`` gives named plain arrays and JSON-able metadata (what :mod:`predictor.modelio`
    writes) and ``from_state`` rebuilds an equal classifier from them.

    Attributes:
        kind: the registered name of the class (see :func:`register_window_model`).
        classes: class names in output order; empty until trained.
    """

    kind: ClassVar[str] = ""
    classes: tuple[str, ...]

    @abstractmethod
    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> WindowClassifier:
        """Train on (n, T, 6) raw-count windows with (n,) int labels indexing ``classes``; returns self."""

    @abstractmethod
    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) raw counts -> (n, len(classes)) float64 class probabilities, rows summing to 1."""

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) raw counts -> (n,) int64 indices into :attr:`classes`."""
        return self.predict_proba(windows).argmax(axis=1)

    @abstractmethod
    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays, metadata) of a trained classifier: named numpy arrays and a JSON-able dict
        holding at least ``kind`` and ``classes``."""

    @classmethod
    @abstractmethod
    def from_state(cls, arrays: Mapping[str, np.ndarray], meta: Mapping) -> WindowClassifier:
        """Rebuild a trained classifier from :meth:`state` output; StateError when they do not fit."""


WINDOW_MODELS: Registry[type[WindowClassifier]] = Registry("window model")
"""Window classifier kinds by stable name (filled by :func:`register_window_model`)."""

for _kind, _path in (("features_mlp", "nets:FeatureMLPClassifier"), ("cnn", "nets:CNNClassifier"),
                     ("gru", "nets:GRUClassifier"), ("sample_mlp", "nets:SampleMLPClassifier"),
                     ("features_forest", "trees:FeatureForestClassifier"),
                     ("features_extra_trees", "trees:FeatureExtraTreesClassifier"),
                     ("minirocket", "rockets:MiniRocketClassifier"), ("multirocket", "rockets:MultiRocketClassifier"),
                     ("ensemble", "ensembles:EnsembleClassifier")):
    # known by name at once, each module imported when its kind is first built or loaded
    WINDOW_MODELS.declare(_kind, f"predictor.window.{_path}")

_C = TypeVar("_C", bound=type[WindowClassifier])


def register_window_model(name: str) -> Callable[[_C], _C]:
    """Class decorator: make a :class:`WindowClassifier` class buildable and loadable by ``name``."""

    def decorate(cls: _C) -> _C:
        cls.kind = name
        return WINDOW_MODELS.add(name, cls)

    return decorate


def build(kind: str, settings: Strict | None = None, seed: int = 0) -> WindowClassifier:
    """A fresh, untrained classifier of the registered ``kind`` (its default settings when None)."""
    if kind not in WINDOW_MODELS:
        raise ValueError(f"unknown model kind {kind!r}; choose one of {', '.join(sorted(WINDOW_MODELS))}")
    return WINDOW_MODELS[kind](settings, seed=seed)


def from_state(arrays: Mapping[str, np.ndarray], meta: Mapping) -> WindowClassifier:
    """The trained classifier that ``arrays`` and ``meta`` (from :meth:`WindowClassifier.state`) describe.

    Raises StateError naming the problem: an unknown kind, malformed settings, missing,
    unexpected, misshapen or non-finite arrays.
    """
    kind = meta.get("kind")
    if kind not in WINDOW_MODELS:
        raise StateError(f"unknown model kind {kind!r}; this version knows {', '.join(sorted(WINDOW_MODELS))}")
    return WINDOW_MODELS[kind].from_state(arrays, meta)


class StateArrays:
    """The arrays of one classifier's state, taken by name.

    A missing name, and (at :meth:`done`) any array that was never taken, is a StateError: a
    file whose arrays do not match its kind is refused rather than partly used.
    """

    def __init__(self, arrays: Mapping[str, np.ndarray], kind: str) -> None:
        self._arrays = dict(arrays)
        self._kind = kind
        self._taken: set[str] = set()

    def take(self, name: str, shape: tuple[int, ...] | None = None, integer: bool = False) -> np.ndarray:
        """The array ``name``, checked: the given shape, finite values, or integers (then as int64)."""
        if name not in self._arrays:
            raise StateError(f"missing array {name!r} for a {self._kind} model")
        self._taken.add(name)
        value = np.asarray(self._arrays[name])
        if shape is not None and value.shape != shape:
            raise StateError(f"array {name!r} has shape {value.shape}, expected {shape}")
        if integer:
            if value.dtype.kind not in "iu":
                raise StateError(f"array {name!r} must hold integers, got {value.dtype}")
            return value.astype(np.int64)
        if value.dtype.kind != "f" or not np.all(np.isfinite(value)):
            raise StateError(f"array {name!r} must hold finite floats ({value.dtype})")
        return value

    def names(self, prefix: str) -> list[str]:
        """Names starting with ``prefix``, sorted."""
        return sorted(n for n in self._arrays if n.startswith(prefix))

    def done(self) -> None:
        """StateError if an array was never taken."""
        extra = sorted(set(self._arrays) - self._taken)
        if extra:
            raise StateError(f"unexpected arrays for a {self._kind} model: {', '.join(extra)}")


class WindowModel(WindowClassifier):
    """One registered kind: a settings model, a seed, and the metadata every kind writes.

    Subclasses set :attr:`settings_type` (a frozen pydantic model, unknown keys rejected) and
    :attr:`default_settings`.
    """

    settings_type: ClassVar[type[Strict]] = Strict
    default_settings: ClassVar[Strict] = Strict()

    def __init__(self, settings: Strict | None = None, seed: int = 0) -> None:
        settings = self.default_settings if settings is None else settings
        if not isinstance(settings, self.settings_type):
            raise TypeError(f"{self.kind} takes {self.settings_type.__name__}, got {type(settings).__name__}")
        self.settings = settings
        self.seed = int(seed)
        self.classes: tuple[str, ...] = ()

    def _take_labels(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> np.ndarray:
        """Record ``classes`` and return ``y`` (n,) as int64 indices into them, one per window."""
        y = np.asarray(y, dtype=np.int64)
        self.classes = tuple(classes)
        if len(y) != len(windows) or y.min() < 0 or y.max() >= len(self.classes):
            raise ValueError("labels must be indices into classes, one per window")
        return y

    def _meta(self, n_in: int, features: dict) -> dict:
        """The JSON-able metadata every kind writes beside its arrays.

        Args:
            n_in: size of one model input (features per window, or channels per sample).
            features: what the inputs are (a function's import path and column names).
        """
        return {
            "kind": self.kind,
            "classes": list(self.classes),
            "settings": self.settings.model_dump(mode="json"),
            "seed": self.seed,
            "n_in": int(n_in),
            "window": WINDOW,
            "channels": list(CHANNELS),
            "features": features,
        }

    @classmethod
    def _untrained_from(cls, meta: Mapping) -> WindowModel:
        """A classifier with the settings, seed and classes of ``meta`` and nothing trained yet."""
        try:
            settings = cls.settings_type.model_validate(meta["settings"])
        except KeyError:
            raise StateError(f"metadata of a {cls.kind} model lacks its settings") from None
        except ValidationError as exc:
            problems = format_validation_error(exc, "settings").replace("\n", "; ")
            raise StateError(f"malformed settings in the metadata of a {cls.kind} model: {problems}") from None
        try:
            model = cls(settings, seed=int(meta["seed"]))
            model.classes = tuple(str(c) for c in meta["classes"])
        except (KeyError, TypeError, ValueError) as exc:
            raise StateError(f"malformed metadata of a {cls.kind} model: {exc!r}") from None
        return model
