"""How twin instances enter a training fold of ``bench/twin_training.py``: the recipes, the
per-class alignment of twin windows onto the real training fold, the weighted refit of a
trained real-alone model, and the inner cross-validation of the ``auto`` recipe.

Whatever a recipe selects, weights or aligns is computed from the real **training** fold and the
twin data only; nothing here sees a real test fold.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sklearn.model_selection import StratifiedKFold

from predictor.window import (
    EnsembleClassifier,
    FeatureForestClassifier,
    RidgeReadout,
    RocketClassifier,
    TreeNodes,
    WindowClassifier,
    build,
    build_named,
    window_features,
)

__all__ = ["AUTO_CANDIDATES", "AUTO_FOLDS", "RECIPES", "FeatureCache", "Recipe", "align", "inner_choice",
           "inner_folds", "members_of", "recipe_fits", "refit", "train_recipe"]


# --------------------------------------------------------------------------------------------
# Recipes


@dataclass(frozen=True)
class Recipe:
    """How the twin instances enter a training fold.

    Attributes:
        text: one line for the report.
        weight: sample weight of every twin instance kept (the real ones weigh 1).
        classes: keep only twin instances of these classes (None: all).
        align: ``none``; ``baseline``: per class and channel, the twin windows are shifted by the
            real training fold's mean first sample minus the twin's (the per-class rest offset);
            ``mean``: the same with the mean over the whole window; ``quantile``: per class, sample
            and channel, every twin value replaced by the real training fold's value at the same
            quantile (the twin's rank kept, the real marginal taken).
        keep: ``all``; ``correct``: only twin instances that the real-alone model of the fold
            gives their own class; ``confident``: correct with that class's probability at least
            ``confidence``.
        confidence: see ``keep``.
        members: the kinds of the model's members that see the twin instances (None: every member);
            the others are the real-alone model's own.
        registry: the registry model fitted on the concatenation (transform included), nothing else.
    """

    text: str
    weight: float = 1.0
    classes: tuple[str, ...] | None = None
    align: str = "none"
    keep: str = "all"
    confidence: float = 0.0
    members: tuple[str, ...] | None = None
    registry: bool = False


RECIPES: dict[str, Recipe] = {
    "plain": Recipe("registry model on real + every twin instance, weight 1 (the old protocol)", registry=True),
    "weight1": Recipe("every twin instance, weight 1, rocket transform of the real fold"),
    "weight0.3": Recipe("every twin instance, weight 0.3", weight=0.3),
    "weight0.1": Recipe("every twin instance, weight 0.1", weight=0.1),
    "correct": Recipe("twin instances the real-fold model classifies correctly, weight 1", keep="correct"),
    "correct_w0.3": Recipe("the same, weight 0.3", keep="correct", weight=0.3),
    "confident": Recipe("twin instances the real-fold model gives their class with probability >= 0.6, weight 1",
                        keep="confident", confidence=0.6),
    "align_baseline": Recipe("every twin instance, per-class first-sample offset to the real fold, weight 1",
                             align="baseline"),
    "align_mean": Recipe("every twin instance, per-class window-mean offset to the real fold, weight 1",
                         align="mean"),
    "align_mean_correct": Recipe("per-class window-mean offset, then only those classified correctly, weight 1",
                                 align="mean", keep="correct"),
    "rocket_w1": Recipe("every twin instance into the multirocket member only (the trees: real alone), weight 1",
                        members=("multirocket",)),
    "rocket_w0.3": Recipe("the same, weight 0.3", members=("multirocket",), weight=0.3),
    "rocket_w0.1": Recipe("the same, weight 0.1", members=("multirocket",), weight=0.1),
    "trees_w0.3": Recipe("every twin instance into the tree member only, weight 0.3",
                         members=("features_extra_trees", "features_forest"), weight=0.3),
    "align_quantile": Recipe("every twin instance, per-class quantile mapping of every sample and channel onto "
                             "the real fold, weight 1", align="quantile"),
    "rocket_quantile": Recipe("the same into the multirocket member only, weight 1", align="quantile",
                              members=("multirocket",)),
    "scarce": Recipe("twin fr_collision only (the scarcest real class, 16 of 88), weight 1",
                     classes=("fr_collision",)),
    "fr_obs": Recipe("twin fr_collision and obstruction only, weight 1", classes=("fr_collision", "obstruction")),
}
"""Every recipe the script knows, by name (see the docs for which were tried and their figures)."""

AUTO_CANDIDATES: tuple[str, ...] = ("weight0.3", "correct", "align_mean_correct", "rocket_w0.3")
"""The recipes ``auto`` chooses among (or none: real alone) by inner CV on the real training fold
(the first three fixed before any figure was seen; ``rocket_w0.3`` added after an exploration on
other splits, see the docs)."""
AUTO_FOLDS = 4
"""Inner stratified folds of ``auto`` (LP1's smallest real class has 12 or 13 instances in a
training fold); fewer where a class of the training fold has fewer instances (:func:`inner_folds`)."""


def inner_folds(y: np.ndarray) -> int:
    """Inner folds of ``auto`` on a training fold labelled ``y``: :data:`AUTO_FOLDS`, or the
    instances of its smallest class if fewer (at least 2), so that every class is in every inner fold."""
    return max(2, min(AUTO_FOLDS, int(np.bincount(y)[np.unique(y)].min())))


def recipe_fits(name: str, classes: Sequence[str]) -> bool:
    """Whether every class the recipe ``name`` keeps is one of ``classes`` (``scarce`` and
    ``fr_obs`` name LP1's classes)."""
    kept = RECIPES[name].classes
    return kept is None or set(kept) <= set(classes)



def align(real_x: np.ndarray, real_y: np.ndarray, twin_x: np.ndarray, twin_y: np.ndarray, how: str) -> np.ndarray:
    """The twin windows shifted per class and channel onto the real training windows (see :class:`Recipe`).

    Args:
        real_x, twin_x: (n, T, 6) counts; real_y, twin_y: (n,) class indices. A class missing on
            either side is left as it is.
    """
    if how == "none":
        return twin_x
    out = twin_x.astype(np.float64).copy()
    for c in np.unique(twin_y):
        r, t = real_x[real_y == c], twin_x[twin_y == c]
        if len(r) == 0:
            continue
        if how == "baseline":
            offset = r[:, 0].mean(0) - t[:, 0].mean(0)
        elif how == "mean":
            offset = r.mean((0, 1)) - t.mean((0, 1))
        elif how == "quantile":
            rank = (t.argsort(0).argsort(0) + 0.5) / len(t)  # (n_c, T, 6) in (0, 1)
            mapped = np.empty(t.shape)
            for s_, ch in np.ndindex(t.shape[1], t.shape[2]):
                mapped[:, s_, ch] = np.quantile(r[:, s_, ch], rank[:, s_, ch])
            out[twin_y == c] = mapped
            continue
        else:
            raise ValueError(f"unknown alignment {how!r}")
        out[twin_y == c] += offset
    return np.rint(out).astype(np.int64)


# --------------------------------------------------------------------------------------------
# Weighted refits of a trained real-alone model


def members_of(model: WindowClassifier) -> list[WindowClassifier]:
    return list(model.members) if isinstance(model, EnsembleClassifier) else [model]


class FeatureCache:
    """Each member's input features of named window sets within one fold (rocket transforms are the
    costly part: computed once per set). ``features(i, key, windows)``: member i's features."""

    def __init__(self, model: WindowClassifier) -> None:
        self.members = members_of(model)
        self._store: dict[tuple[int, str], np.ndarray] = {}

    def features(self, i: int, key: str, windows: np.ndarray) -> np.ndarray:
        if (i, key) not in self._store:
            m = self.members[i]
            if isinstance(m, RocketClassifier):
                self._store[i, key] = m.transform(windows)
            elif isinstance(m, FeatureForestClassifier):
                self._store[i, key] = window_features(windows)
            else:
                self._store[i, key] = np.asarray(windows)
        return self._store[i, key]

    def select(self, key: str, windows: np.ndarray, index: np.ndarray) -> str:
        """Cache the rows ``index`` of every member's features of the set ``key`` (``windows``) as a
        set of their own; returns its key."""
        sub = f"{key}:{hashlib.sha1(np.asarray(index, dtype=np.int64).tobytes()).hexdigest()[:10]}"
        for i in range(len(self.members)):
            if (i, sub) not in self._store:
                self._store[i, sub] = self.features(i, key, windows)[index]
        return sub

    def proba(self, model: WindowClassifier, key: str, windows: np.ndarray) -> np.ndarray:
        """``model.predict_proba(windows)`` for a model whose members share the cached transforms."""
        out = []
        for i, m in enumerate(members_of(model)):
            if isinstance(m, RocketClassifier):
                d = m.readout.decision(self.features(i, key, windows))
                e = np.exp(d - d.max(axis=1, keepdims=True))
                out.append(e / e.sum(axis=1, keepdims=True))
            else:
                out.append(m.predict_proba(windows))
        return np.mean(out, axis=0)


def refit(real_model: WindowClassifier, cache: FeatureCache, parts: Sequence[tuple[str, np.ndarray, np.ndarray, float]],
          classes: Sequence[str], kinds: Sequence[str] | None = None) -> WindowClassifier:
    """A model like ``real_model`` (same kinds, settings, seeds; the rocket members keep its fitted
    transform) trained on the concatenated ``parts``: (cache key, windows, labels, sample weight).
    Members whose kind is not in ``kinds`` (None: all) stay ``real_model``'s."""
    y = np.concatenate([p[2] for p in parts])
    weight = np.concatenate([np.full(len(p[2]), float(p[3])) for p in parts])
    w = None if np.all(weight == 1.0) else weight
    fitted = []
    for i, m in enumerate(cache.members):
        if kinds is not None and m.kind not in kinds:
            new = m
        elif isinstance(m, RocketClassifier):
            x = np.concatenate([cache.features(i, key, wins) for key, wins, _, _ in parts])
            new = type(m)(m.settings, seed=m.seed)
            new.classes, new.params = tuple(classes), m.params
            new.readout = RidgeReadout.fit(x, y, len(classes), m.settings.ridge_alphas, sample_weight=w)
        elif isinstance(m, FeatureForestClassifier):
            x = np.concatenate([cache.features(i, key, wins) for key, wins, _, _ in parts])
            s = m.settings
            trees = m.untrained_forest()
            trees.fit(x, y, sample_weight=w)
            new = type(m)(s, seed=m.seed)
            new.classes, new.nodes = tuple(classes), TreeNodes.from_sklearn(trees, len(classes))
        else:
            if w is not None:
                raise ValueError(f"{m.kind} takes no sample weights: use a recipe of weight 1")
            new = build(m.kind, m.settings, seed=m.seed).fit(np.concatenate([p[1] for p in parts]), y, classes)
        fitted.append(new)
    if isinstance(real_model, EnsembleClassifier):
        out = EnsembleClassifier.from_members(fitted, seed=real_model.seed)
        out.classes = tuple(classes)
        return out
    return fitted[0]


def train_recipe(recipe: Recipe, model_name: str, seed: int, real_model: WindowClassifier, cache: FeatureCache,
                 x: np.ndarray, y: np.ndarray, twin_x: np.ndarray, twin_y: np.ndarray, classes: Sequence[str]
                 ) -> tuple[WindowClassifier, int]:
    """(model, twin instances used) of ``recipe`` on the real training windows (x, y) and the twin pool.

    ``real_model`` is the real-alone model trained on (x, y) (its transform, and its predictions
    for the filters); ``cache`` its feature cache, holding the real set under ``real``."""
    if recipe.registry:
        both = build_named(model_name, seed=seed).fit(np.concatenate([x, twin_x]), np.concatenate([y, twin_y]), classes)
        return both, len(twin_y)
    tx = align(x, y, twin_x, twin_y, recipe.align)
    key = f"twin:{recipe.align}"
    keep = np.ones(len(twin_y), dtype=bool)
    if recipe.classes is not None:
        keep &= np.isin(twin_y, [classes.index(c) for c in recipe.classes])
    if recipe.keep != "all":
        p = cache.proba(real_model, key, tx)
        keep &= p.argmax(1) == twin_y
        if recipe.keep == "confident":
            keep &= p[np.arange(len(twin_y)), twin_y] >= recipe.confidence
    if not keep.any():
        return real_model, 0
    sel = np.flatnonzero(keep)
    sub_key = cache.select(key, tx, sel)
    parts = [("real", x, y, 1.0), (sub_key, tx[sel], twin_y[sel], recipe.weight)]
    return refit(real_model, cache, parts, classes, recipe.members), len(sel)


# --------------------------------------------------------------------------------------------
# Inner CV for ``auto``


def inner_choice(model_name: str, seed: int, x: np.ndarray, y: np.ndarray, twin_x: np.ndarray, twin_y: np.ndarray,
                 classes: Sequence[str], candidates: Sequence[str], folds: int | None = None) -> tuple[str, dict]:
    """The candidate recipe (or ``none``) with the most correct inner-test predictions on the real
    training fold (x, y), ties broken by the larger mean log-probability of the true class, then by
    ``none`` first and the candidates' order. Inner folds: ``StratifiedKFold(folds, shuffle=True,
    random_state=seed)``, ``folds`` by default :func:`inner_folds`; each inner model is built with
    seed ``seed``. Returns (name, scores)."""
    folds = inner_folds(y) if folds is None else folds
    names = ["none", *candidates]
    correct = dict.fromkeys(names, 0)
    logp = dict.fromkeys(names, 0.0)
    for tr, te in StratifiedKFold(folds, shuffle=True, random_state=seed).split(x, y):
        base = build_named(model_name, seed=seed).fit(x[tr], y[tr], classes)
        cache = FeatureCache(base)
        for name in names:
            m = base if name == "none" else train_recipe(
                RECIPES[name], model_name, seed, base, cache, x[tr], y[tr], twin_x, twin_y, classes)[0]
            p = m.predict_proba(x[te])
            correct[name] += int(np.sum(p.argmax(1) == y[te]))
            logp[name] += float(np.sum(np.log(np.maximum(p[np.arange(len(te)), y[te]], 1e-12))))
    order = {n: i for i, n in enumerate(names)}
    best = max(names, key=lambda n: (correct[n], round(logp[n], 9), -order[n]))
    return best, {n: {"correct": correct[n], "log_p": logp[n]} for n in names}
