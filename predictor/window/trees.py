"""Tree ensembles on the engineered window features: ``features_forest``, ``features_extra_trees``.

Trained with scikit-learn; the fitted trees are copied into flat arrays (:class:`TreeNodes`) and
walked with numpy, so a saved model is plain arrays like every other kind.

State arrays (N nodes over all trees, k classes, M trees): ``node_feature`` (N,) int64,
``node_threshold`` (N,) float64, ``node_left`` and ``node_right`` (N,) int64, ``node_value``
(N, k) float64 and ``tree_roots`` (M,) int64.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from pydantic import PositiveInt

from common.config import Strict
from predictor.window.base import StateArrays, StateError, WindowModel, register_window_model
from predictor.window.features import FEATURE_NAMES, window_features

__all__ = ["FeatureExtraTreesClassifier", "FeatureForestClassifier", "TreeNodes", "TreeSettings"]


class TreeSettings(Strict):
    """Settings of a tree ensemble; everything else is scikit-learn's default."""

    n_trees: PositiveInt = 200
    """Trees in the ensemble (scikit-learn's ``n_estimators``)."""
    max_depth: PositiveInt | None = None
    """Deepest split level of a tree; None grows every tree until its leaves are pure."""


@dataclass(frozen=True)
class TreeNodes:
    """Every node of every tree, in flat arrays; a leaf points to itself.

    Attributes:
        feature: (N,) int64 feature column tested at each node (0 at leaves).
        threshold: (N,) float64 a sample goes left when its feature is <= this (0 at leaves).
        left, right: (N,) int64 indices of the children (the node itself at leaves).
        value: (N, k) float64 class fractions of the training samples that reached the node.
        roots: (M,) int64 index of each tree's root.
    """

    feature: np.ndarray
    threshold: np.ndarray
    left: np.ndarray
    right: np.ndarray
    value: np.ndarray
    roots: np.ndarray

    @classmethod
    def from_sklearn(cls, forest, n_classes: int) -> TreeNodes:
        """Copy the fitted trees of a scikit-learn forest classifier (labels 0..n_classes-1, some may be absent)."""
        parts: dict[str, list[np.ndarray]] = {"feature": [], "threshold": [], "left": [], "right": [], "value": []}
        roots, offset = [], 0
        for tree in forest.estimators_:
            t = tree.tree_
            leaf = t.children_left < 0
            value = np.zeros((t.node_count, n_classes))
            value[:, forest.classes_] = t.value[:, 0, :]
            value /= np.maximum(value.sum(axis=1, keepdims=True), 1e-300)
            parts["feature"].append(np.where(leaf, 0, t.feature).astype(np.int64))
            parts["threshold"].append(np.where(leaf, 0.0, t.threshold))
            parts["left"].append(np.where(leaf, np.arange(t.node_count), t.children_left) + offset)
            parts["right"].append(np.where(leaf, np.arange(t.node_count), t.children_right) + offset)
            parts["value"].append(value)
            roots.append(offset)
            offset += t.node_count
        return cls(**{name: np.concatenate(chunks) for name, chunks in parts.items()}, roots=np.array(roots, dtype=np.int64))

    def check(self, n_features: int, n_classes: int) -> None:
        """StateError unless the arrays describe trees over ``n_features`` columns and ``n_classes`` classes."""
        n = len(self.feature)
        if any(a.shape != (n,) for a in (self.feature, self.threshold, self.left, self.right)):
            raise StateError("tree arrays differ in length")
        if self.value.shape != (n, n_classes):
            raise StateError(f"leaf values have shape {self.value.shape}, expected ({n}, {n_classes})")
        if self.roots.ndim != 1 or self.roots.size == 0:
            raise StateError("tree_roots must list at least one root")
        for name in ("left", "right", "roots"):
            index = getattr(self, name)
            if index.min() < 0 or index.max() >= n:
                raise StateError(f"tree array {name!r} points outside the {n} nodes")
        if self.feature.min() < 0 or self.feature.max() >= n_features:
            raise StateError(f"tree split features outside the {n_features} feature columns")

    def proba(self, x: np.ndarray) -> np.ndarray:
        """(n, n_features) float64 features -> (n, k) mean over trees of the leaf class fractions."""
        node = np.broadcast_to(self.roots, (len(x), len(self.roots))).copy()
        rows = np.arange(len(x))[:, None]
        while True:
            nxt = np.where(x[rows, self.feature[node]] <= self.threshold[node], self.left[node], self.right[node])
            if np.array_equal(nxt, node):  # every walk sits on a leaf (leaves point to themselves)
                break
            node = nxt
        return self.value[node].mean(axis=1)


_ARRAYS = {
    "feature": "node_feature",
    "threshold": "node_threshold",
    "left": "node_left",
    "right": "node_right",
    "value": "node_value",
    "roots": "tree_roots",
}
"""TreeNodes field -> state array name."""


@register_window_model("features_forest")
class FeatureForestClassifier(WindowModel):
    """A random forest (scikit-learn's ``RandomForestClassifier``, random_state=seed) on
    :func:`window_features` (56 columns), kept and walked as :class:`TreeNodes`."""

    settings_type = TreeSettings
    default_settings: ClassVar[TreeSettings] = TreeSettings()
    trees: ClassVar[str] = "RandomForestClassifier"
    """The scikit-learn tree ensemble that fits the trees, by name: scikit-learn is imported only
    to fit, never to load or predict."""

    def __init__(self, settings: TreeSettings | None = None, seed: int = 0) -> None:
        super().__init__(settings, seed)
        self.nodes: TreeNodes | None = None

    def untrained_forest(self):
        """The scikit-learn ensemble of this classifier's settings and seed, not yet fitted."""
        from sklearn import ensemble  # deferred: fitting only; a loaded model walks its arrays

        s = self.settings
        return getattr(ensemble, self.trees)(n_estimators=s.n_trees, max_depth=s.max_depth, random_state=self.seed,
                                             n_jobs=1)

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> FeatureForestClassifier:
        y = self._take_labels(windows, y, classes)
        forest = self.untrained_forest()
        forest.fit(window_features(windows), y)
        self.nodes = TreeNodes.from_sklearn(forest, len(self.classes))
        return self

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        if self.nodes is None:
            raise RuntimeError(f"{self.kind} classifier is not trained")
        # scikit-learn compares float32 features with float64 thresholds; do the same.
        return self.nodes.proba(window_features(windows).astype(np.float32).astype(np.float64))

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        if self.nodes is None:
            raise RuntimeError(f"{self.kind} classifier is not trained")
        arrays = {name: getattr(self.nodes, field) for field, name in _ARRAYS.items()}
        features = {"function": "predictor.window.window_features", "names": list(FEATURE_NAMES)}
        return arrays, self._meta(len(FEATURE_NAMES), features)

    @classmethod
    def from_state(cls, arrays: Mapping[str, np.ndarray], meta: Mapping) -> FeatureForestClassifier:
        model = cls._untrained_from(meta)
        named = StateArrays(arrays, cls.kind)
        integer = {"feature", "left", "right", "roots"}
        model.nodes = TreeNodes(**{field: named.take(name, integer=field in integer) for field, name in _ARRAYS.items()})
        named.done()
        model.nodes.check(len(FEATURE_NAMES), len(model.classes))
        return model


@register_window_model("features_extra_trees")
class FeatureExtraTreesClassifier(FeatureForestClassifier):
    """Extremely randomised trees (scikit-learn's ``ExtraTreesClassifier``: random split thresholds,
    no bootstrap) on :func:`window_features`, kept and walked as plain arrays like ``features_forest``."""

    trees = "ExtraTreesClassifier"
