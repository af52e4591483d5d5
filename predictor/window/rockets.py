"""Random-convolution window classifiers: ``minirocket`` and ``multirocket``.

As published: a MiniRocket or MultiRocket transform (:mod:`predictor.rocket`, published
defaults) of the raw counts, every feature divided by its training standard deviation (no
centring; the ridge fits an intercept), then scikit-learn's ``RidgeClassifierCV`` choosing its
penalty by efficient leave-one-out on the training set. The transform's random draws come from
``numpy.random.default_rng(seed)``.

Probabilities are the softmax of the ridge decision values (one per class, about +1 for the
class and -1 for the others on the training set): they rank classes, they are not calibrated.
A class absent from a training set gets a zero weight row and intercept -1.

State arrays (F features, k classes): ``feature_std`` (F,), ``ridge_coef`` (k, F),
``ridge_intercept`` (k,), ``ridge_alpha`` (1,) the penalty chosen, and for representation i the
transform's ``rocket<i>.dilations``, ``.features_per_dilation``, ``.channel_counts``,
``.channel_indices`` (int64) and ``.biases`` (float64) (see :class:`predictor.rocket.RocketParameters`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from pydantic import Field, PositiveFloat, PositiveInt
from sklearn.linear_model import RidgeClassifierCV

from common.config import Strict
from predictor.datasets import CHANNELS
from predictor.rocket import RocketParameters, fit_rocket, rocket_transform
from predictor.window.base import StateArrays, StateError, WindowModel, register_window_model
from predictor.window.features import check_windows

__all__ = [
    "RIDGE_ALPHAS",
    "MiniRocketClassifier",
    "MultiRocketClassifier",
    "RidgeReadout",
    "RocketClassifier",
    "RocketSettings",
]

RIDGE_ALPHAS: tuple[float, ...] = tuple(float(a) for a in np.logspace(-3, 3, 10))
"""Ridge penalties tried by leave-one-out by default (the published choice)."""

_TRANSFORM_ARRAYS = ("dilations", "features_per_dilation", "channel_counts", "channel_indices")
"""Integer arrays of a fitted transform; its float ``biases`` come beside them."""


class RocketSettings(Strict):
    """Settings of a rocket kind; the defaults are the published ones."""

    n_features: PositiveInt = 10_000
    """Feature budget (10 000 for MiniRocket, 50 000 for MultiRocket). Each representation gets
    ``n_features // (representations × poolings)`` (kernel, bias) pairs, rounded down to a
    multiple of the 84 kernels and at least 84."""
    max_dilations_per_kernel: PositiveInt = 32
    """Cap on the distinct dilations of a kernel."""
    ridge_alphas: tuple[PositiveFloat, ...] = Field(default=RIDGE_ALPHAS, min_length=1)
    """Ridge penalties among which leave-one-out chooses."""


@dataclass(frozen=True)
class RidgeReadout:
    """The ridge classifier on std-scaled rocket features.

    Attributes:
        feature_std: (F,) training std of every feature (1 where it was ~0).
        coef: (k, F) one weight row per class.
        intercept: (k,) one intercept per class.
        alpha: (1,) the penalty leave-one-out chose.
    """

    feature_std: np.ndarray
    coef: np.ndarray
    intercept: np.ndarray
    alpha: np.ndarray

    @classmethod
    def fit(cls, features: np.ndarray, y: np.ndarray, n_classes: int, alphas: Sequence[float],
            sample_weight: np.ndarray | None = None) -> RidgeReadout:
        """Fit on (n, F) features and (n,) labels in 0..n_classes-1 (some may be absent); with
        ``sample_weight`` ((n,)), a weighted fit on features scaled by their weighted std."""
        if sample_weight is None:
            std = features.std(axis=0)
        else:
            w = sample_weight / sample_weight.sum()
            std = np.sqrt(w @ (features - w @ features) ** 2)
        std = np.where(std > 1e-12, std, 1.0)
        ridge = RidgeClassifierCV(alphas=np.asarray(alphas, dtype=np.float64)).fit(features / std, y,
                                                                                   sample_weight=sample_weight)
        coef = np.zeros((n_classes, features.shape[1]))
        intercept = np.full(n_classes, -1.0)
        if len(ridge.classes_) == 2:  # scikit-learn keeps one row: positive means classes_[1]
            row, bias = np.ravel(ridge.coef_), float(np.ravel(ridge.intercept_)[0])
            coef[ridge.classes_] = np.stack([-row, row])
            intercept[ridge.classes_] = [-bias, bias]
        else:
            coef[ridge.classes_] = ridge.coef_
            intercept[ridge.classes_] = ridge.intercept_
        return cls(std, coef, intercept, np.array([ridge.alpha_]))

    def decision(self, features: np.ndarray) -> np.ndarray:
        """(n, F) rocket features -> (n, k) ridge decision values."""
        return (features / self.feature_std) @ self.coef.T + self.intercept


_READOUT_ARRAYS = {"feature_std": "feature_std", "coef": "ridge_coef", "intercept": "ridge_intercept", "alpha": "ridge_alpha"}
"""RidgeReadout field -> state array name."""


class RocketClassifier(WindowModel):
    """A rocket transform of each representation of the raw window → :class:`RidgeReadout`.

    Attributes:
        representations: the series the transform sees, in feature order: ``raw`` (the window)
            and ``diff`` (its first difference along time, T - 1 samples).
        poolings: pooling operators per (kernel, bias) pair (1: PPV; 4: PPV, MPV, MIPV, LSPV).
        params: one fitted transform per representation.
        readout: the fitted ridge.
    """

    settings_type = RocketSettings
    default_settings: ClassVar[RocketSettings] = RocketSettings()
    representations: ClassVar[tuple[str, ...]] = ("raw",)
    poolings: ClassVar[int] = 1

    def __init__(self, settings: RocketSettings | None = None, seed: int = 0) -> None:
        super().__init__(settings, seed)
        self.params: list[RocketParameters] = []
        self.readout: RidgeReadout | None = None

    @staticmethod
    def _represent(x: np.ndarray, representation: str) -> np.ndarray:
        """(n, T, 6) -> the series a transform sees: itself, or its first difference (n, T-1, 6)."""
        return x if representation == "raw" else np.diff(x, axis=1)

    def transform(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) raw counts -> (n, F) rocket features (before the std scaling)."""
        if not self.params:
            raise RuntimeError(f"{self.kind} classifier is not trained")
        x = check_windows(windows)
        return np.concatenate(
            [rocket_transform(self._represent(x, r), p) for r, p in zip(self.representations, self.params)], axis=1
        )

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> RocketClassifier:
        y = self._take_labels(windows, y, classes)
        x = check_windows(windows)
        s = self.settings
        rng = np.random.default_rng(self.seed)
        pairs = s.n_features // (len(self.representations) * self.poolings)
        self.params = [
            fit_rocket(
                self._represent(x, r), rng, n_features=pairs,
                max_dilations_per_kernel=s.max_dilations_per_kernel, poolings=self.poolings,
            )
            for r in self.representations
        ]
        self.readout = RidgeReadout.fit(self.transform(x), y, len(self.classes), s.ridge_alphas)
        return self

    def decision_function(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) raw counts -> (n, k) ridge decision values."""
        if self.readout is None:
            raise RuntimeError(f"{self.kind} classifier is not trained")
        return self.readout.decision(self.transform(windows))

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        d = self.decision_function(windows)
        e = np.exp(d - d.max(axis=1, keepdims=True))
        return e / e.sum(axis=1, keepdims=True)

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        if self.readout is None:
            raise RuntimeError(f"{self.kind} classifier is not trained")
        arrays = {name: getattr(self.readout, field) for field, name in _READOUT_ARRAYS.items()}
        for i, p in enumerate(self.params):
            for name in (*_TRANSFORM_ARRAYS, "biases"):
                arrays[f"rocket{i}.{name}"] = getattr(p, name)
        features = {
            "function": "predictor.rocket.rocket_transform",
            "representations": list(self.representations),
            "poolings": self.poolings,
        }
        return arrays, self._meta(len(CHANNELS), features)

    @classmethod
    def from_state(cls, arrays: Mapping[str, np.ndarray], meta: Mapping) -> RocketClassifier:
        model = cls._untrained_from(meta)
        named = StateArrays(arrays, cls.kind)
        for i in range(len(cls.representations)):
            raw = {name: named.take(f"rocket{i}.{name}", integer=True) for name in _TRANSFORM_ARRAYS}
            params = RocketParameters(**raw, biases=named.take(f"rocket{i}.biases"), poolings=cls.poolings)
            try:
                params.check(len(CHANNELS))
            except ValueError as exc:
                raise StateError(f"rocket{i}: {exc}") from None
            model.params.append(params)
        n_features, k = sum(p.n_features for p in model.params), len(model.classes)
        shapes = {"feature_std": (n_features,), "coef": (k, n_features), "intercept": (k,), "alpha": (1,)}
        model.readout = RidgeReadout(**{f: named.take(name, shapes[f]) for f, name in _READOUT_ARRAYS.items()})
        named.done()
        if np.any(model.readout.feature_std <= 0):
            raise StateError("array 'feature_std' must be positive")
        return model


@register_window_model("minirocket")
class MiniRocketClassifier(RocketClassifier):
    """MiniRocket (Dempster et al. 2021) on the raw counts, PPV pooling, 10 000 features."""


@register_window_model("multirocket")
class MultiRocketClassifier(RocketClassifier):
    """MultiRocket (Tan et al. 2022): raw counts and their first difference, 4 poolings, 50 000 features."""

    default_settings = RocketSettings(n_features=50_000)
    representations = ("raw", "diff")
    poolings = 4
