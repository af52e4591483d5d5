"""Twin data for training: a window model trained on the real LP1 training folds alone, and on
the same folds plus twin-generated instances, tested on the same real test folds.

Protocol (one invocation):

1. The real ``lp1.data`` (88 instances) is split by ``RepeatedStratifiedKFold(n_splits=5,
   n_repeats=R, random_state=--cv-seed)`` (the protocol of ``bench/predictor_accuracy.py``,
   ``--cv-seed`` 0 by default). In fold f, ``--model`` (a name ``celltwin train`` takes, built
   with seed f) is trained on the real training fold alone: the **real** figure.
2. ``--twin-instances N`` twin instances of seed ``--seed`` are generated once
   (:func:`missions.datasets_lp1.generate`, the real file's class mix) and kept on disk in
   ``--cache`` (outside the repository; keyed by N, the seed and a fingerprint of the
   generator's source files, its import closure, so a changed generator generates again).
3. Every *recipe* (``--recipes``, :data:`RECIPES`) trains the model of fold f on the real training
   fold plus (some of) the twin instances and is tested on the real test fold. Whatever a recipe
   selects, weights or aligns is computed from the real **training** fold and the twin data only;
   the real test fold is only predicted. Every recipe's settings are fixed in :data:`RECIPES`
   (written before the figures they produce were seen, or said otherwise in the docs), except
   ``auto``, which picks one of :data:`AUTO_CANDIDATES` (or none) per fold by an inner stratified
   CV on the real training fold alone.
4. Accuracy of a repeat = correct real test predictions over the 88; mean ± std over repeats (as
   ``bench/predictor_accuracy.py``) and over the 5R folds (fold accuracy = correct / fold size);
   per-class recall pooled over repeats. The **real+twin** figure is ``--headline``'s (default
   ``auto``); every other recipe is printed beside it.

How twin data enters a model: sample weights (the real instances weigh 1) go to scikit-learn's
tree ensembles (``sample_weight``) and to the ridge of the rocket kinds (``RidgeClassifierCV``
with ``sample_weight``, features divided by their weighted std). The rocket transform (kernels'
channels, dilations, biases) is the one fitted on the real training fold, as in the real-alone
model of the same fold, except in ``plain``, which is exactly the old protocol: the registry
model fitted on the concatenation. Kinds without sample weights (the torch nets) take only the
unweighted recipes.

Run: ``python bench/twin_training.py [--data DIR] [--repeats 10] [--twin-instances 176] [--seed 1]
[--model rocket_extra_trees] [--json FILE]`` (DIR holds lp1.data; default ``$CELLTWIN_UCI_DATA``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's code, not another one installed in the environment

import numpy as np  # noqa: E402
import torch  # noqa: E402
from sklearn.model_selection import RepeatedStratifiedKFold, StratifiedKFold  # noqa: E402

from predictor.datasets import DatasetError, read_lp, resolve_data_path  # noqa: E402
from predictor.window import (  # noqa: E402
    EnsembleClassifier,
    FeatureForestClassifier,
    RidgeReadout,
    RocketClassifier,
    TreeNodes,
    WindowClassifier,
    build,
    build_named,
    model_names,
    window_features,
)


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
"""Inner stratified folds of ``auto`` (the smallest real class has 12 or 13 instances in a training fold)."""


# --------------------------------------------------------------------------------------------
# Twin data


def generator_sources(root: Path = REPO) -> list[Path]:
    """The project's source files that :mod:`missions.datasets_lp1` imports (its import closure,
    found in a fresh interpreter so that this script's own imports do not count), sorted."""
    code = ("import sys, missions.datasets_lp1\n"
            "print('\\n'.join(str(getattr(m, '__file__', None)) for m in list(sys.modules.values())))")
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True).stdout
    files = {Path(line).resolve() for line in out.splitlines() if line.endswith(".py")}
    return sorted(f for f in files if f.is_relative_to(root) and ".venv" not in f.parts)


def fingerprint(root: Path = REPO) -> str:
    """12 hex digits of the SHA-256 of :func:`generator_sources` (relative paths and bytes): a
    change to the generator's code makes a new cache entry; an edit elsewhere does not."""
    digest = hashlib.sha256()
    for f in generator_sources(root):
        digest.update(str(f.relative_to(root)).encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()[:12]


def twin_dataset(instances: int, seed: int, cache: Path, workers: int = 2, log: Callable[[str], None] = print
                 ) -> tuple[np.ndarray, np.ndarray, Path]:
    """(n, 15, 6) windows, (n,) LP1 class names and the cached LP file of the twin run (instances, seed).

    Generated with :func:`missions.datasets_lp1.generate` and written with its ``write_dataset``
    into ``cache`` unless a file of the same run and generator fingerprint is there already.
    """
    path = cache / f"lp1-n{instances}-s{seed}-{fingerprint()}.data"
    if not path.is_file():
        from missions import datasets_lp1  # deferred: the physics is only needed on a cache miss

        cache.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        results = datasets_lp1.generate(instances, seed, workers=workers)
        tmp = path.with_name(path.name + ".tmp")
        datasets_lp1.write_dataset(tmp, results, seed)
        tmp.with_name(tmp.name + ".npz").replace(path.with_name(path.name + ".npz"))
        tmp.replace(path)
        log(f"generated {instances} twin instances (seed {seed}) in {time.perf_counter() - t0:.0f} s: {path}")
    twin = read_lp(path)
    return twin.windows, np.array(twin.labels), path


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
                 classes: Sequence[str], candidates: Sequence[str], folds: int = AUTO_FOLDS) -> tuple[str, dict]:
    """The candidate recipe (or ``none``) with the most correct inner-test predictions on the real
    training fold (x, y), ties broken by the larger mean log-probability of the true class, then by
    ``none`` first and the candidates' order. Inner folds: ``StratifiedKFold(folds, shuffle=True,
    random_state=seed)``; each inner model is built with seed ``seed``. Returns (name, scores)."""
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


# --------------------------------------------------------------------------------------------
# Evaluation


@dataclass
class Scores:
    """Correct counts of one way of training, per repeat and per fold, and its confusion matrix."""

    repeats: int
    n_classes: int
    per_repeat: np.ndarray = field(init=False)
    per_fold: list[float] = field(default_factory=list)
    confusion: np.ndarray = field(init=False)
    twin_used: list[int] = field(default_factory=list)
    chosen: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.per_repeat = np.zeros(self.repeats, dtype=np.int64)
        self.confusion = np.zeros((self.n_classes, self.n_classes), dtype=np.int64)

    def add(self, repeat: int, y_true: np.ndarray, y_pred: np.ndarray) -> None:
        self.per_repeat[repeat] += int(np.sum(y_true == y_pred))
        self.per_fold.append(float(np.mean(y_true == y_pred)))
        np.add.at(self.confusion, (y_true, y_pred), 1)

    def summary(self, n: int, classes: Sequence[str]) -> dict:
        acc = self.per_repeat / n
        folds = np.array(self.per_fold)
        recall = self.confusion.diagonal() / np.maximum(self.confusion.sum(1), 1)
        out = {
            "accuracy_mean": float(acc.mean()), "accuracy_std_repeats": float(acc.std()),
            "accuracy_std_folds": float(folds.std()), "accuracy_per_repeat": acc.tolist(),
            "misses": int(self.repeats * n - self.per_repeat.sum()),
            "recall": {c: float(r) for c, r in zip(classes, recall)},
            "confusion": self.confusion.tolist(),
        }
        if self.twin_used:
            out["twin_used_mean"] = float(np.mean(self.twin_used))
        if self.chosen:
            out["chosen"] = {c: self.chosen.count(c) for c in dict.fromkeys(self.chosen)}
        return out


def evaluate(x: np.ndarray, y: np.ndarray, classes: Sequence[str], twin_x: np.ndarray, twin_y: np.ndarray,
             model_name: str, recipes: Sequence[str], repeats: int, cv_seed: int = 0, folds: int = 5,
             log: Callable[[str], None] = print) -> dict[str, Scores]:
    """Scores of ``real`` (the model on the real training folds alone) and of every recipe (``auto``
    included when listed), all on the same real test folds."""
    k = len(classes)
    scores = {name: Scores(repeats, k) for name in ["real", *recipes]}
    splitter = RepeatedStratifiedKFold(n_splits=folds, n_repeats=repeats, random_state=cv_seed)
    for fold, (train, test) in enumerate(splitter.split(x, y)):
        repeat = fold // folds
        t0 = time.perf_counter()
        real_model = build_named(model_name, seed=fold).fit(x[train], y[train], classes)
        scores["real"].add(repeat, y[test], real_model.predict(x[test]))
        cache = FeatureCache(real_model)
        for name in recipes:
            if name == "auto":
                chosen, _ = inner_choice(model_name, fold, x[train], y[train], twin_x, twin_y, classes, AUTO_CANDIDATES)
                scores[name].chosen.append(chosen)
                if chosen == "none":
                    m, used = real_model, 0
                else:
                    m, used = train_recipe(RECIPES[chosen], model_name, fold, real_model, cache, x[train], y[train],
                                           twin_x, twin_y, classes)
            else:
                m, used = train_recipe(RECIPES[name], model_name, fold, real_model, cache, x[train], y[train],
                                       twin_x, twin_y, classes)
            scores[name].add(repeat, y[test], m.predict(x[test]))
            scores[name].twin_used.append(used)
        wrong = {n: int(np.sum(s.confusion) - np.trace(s.confusion)) for n, s in scores.items()}
        log(f"fold {fold + 1}/{folds * repeats} ({time.perf_counter() - t0:.0f} s), misses so far: "
            + " ".join(f"{n} {v}" for n, v in wrong.items()))
    return scores


def _pm(s: Mapping) -> str:
    return (f"{100 * s['accuracy_mean']:.2f}% (± {100 * s['accuracy_std_repeats']:.2f} over repeats, "
            f"± {100 * s['accuracy_std_folds']:.2f} over folds; {s['misses']} misses)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="folder with lp1.data, or the file (default $CELLTWIN_UCI_DATA)")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--cv-seed", type=int, default=0, help="random_state of the repeated k-fold split")
    parser.add_argument("--twin-instances", type=int, default=176)
    parser.add_argument("--seed", type=int, default=1, help="seed of the twin run")
    parser.add_argument("--model", default="rocket_extra_trees", choices=model_names())
    parser.add_argument("--recipes", default="auto", help=f"comma-separated: auto, {', '.join(RECIPES)}")
    parser.add_argument("--headline", default=None, help="the recipe printed as real+twin (default: the first)")
    parser.add_argument("--workers", type=int, default=2, help="generation workers on a cache miss")
    parser.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "celltwin-twin-lp1")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    recipes = [r for r in args.recipes.split(",") if r]
    unknown = [r for r in recipes if r != "auto" and r not in RECIPES]
    if unknown or not recipes:
        print(f"error: unknown recipe(s) {unknown}; choose among auto, {', '.join(RECIPES)}", file=sys.stderr)
        return 2
    headline = args.headline or recipes[0]
    if headline not in recipes:
        print(f"error: --headline {headline!r} is not among --recipes", file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # the net kinds on one thread, as in the other benches
    try:
        real = read_lp(resolve_data_path(args.data))
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    classes = real.classes
    twin_x, twin_names, twin_path = twin_dataset(args.twin_instances, args.seed, args.cache, args.workers)
    twin_y = np.array([classes.index(c) for c in twin_names], dtype=np.int64)
    print(f"real LP1: {len(real)} instances {real.counts()}; twin: {len(twin_y)} instances (seed {args.seed}) "
          f"{ {c: int(np.sum(twin_y == i)) for i, c in enumerate(classes)} }", flush=True)
    start = time.perf_counter()
    load0 = os.getloadavg()[0]
    scores = evaluate(real.windows, real.y, classes, twin_x, twin_y, args.model, recipes, args.repeats, args.cv_seed,
                      log=lambda s: print(s, flush=True))
    wall = time.perf_counter() - start
    n = len(real)
    summary = {name: s.summary(n, classes) for name, s in scores.items()}
    r, t = summary["real"], summary[headline]
    print()
    print(f"{args.model}, RepeatedStratifiedKFold(n_splits=5, n_repeats={args.repeats}, random_state={args.cv_seed}); "
          f"twin {args.twin_instances} instances, seed {args.seed}; real+twin recipe: {headline}")
    print(f"accuracy real: {100 * r['accuracy_mean']:.2f}%")
    print(f"accuracy real+twin: {100 * t['accuracy_mean']:.2f}%")
    print(f"difference (real+twin - real): {100 * (t['accuracy_mean'] - r['accuracy_mean']):+.2f} points")
    for name in ("real", headline):
        s = summary[name]
        label = "real" if name == "real" else "real+twin"
        print(f"recall {label}: " + ", ".join(f"{c} {100 * v:.2f}%" for c, v in s["recall"].items()))
    print()
    for name, s in summary.items():
        extra = f"; twin used {s['twin_used_mean']:.0f}" if "twin_used_mean" in s else ""
        extra += f"; chosen {s['chosen']}" if "chosen" in s else ""
        print(f"  {name:20s} {_pm(s)}{extra}")
    load1 = os.getloadavg()[0]
    print(f"wall time {wall:.0f} s; load average {load0:.2f} at the start, {load1:.2f} at the end, {os.cpu_count()} CPUs")
    if args.json is not None:
        out = {
            "model": args.model, "repeats": args.repeats, "cv_seed": args.cv_seed, "twin_instances": args.twin_instances,
            "twin_seed": args.seed, "twin_file": twin_path.name, "headline": headline,
            "recipes": {name: asdict(RECIPES[name]) for name in recipes if name in RECIPES},
            "auto_candidates": list(AUTO_CANDIDATES), "scores": summary, "wall_s": wall,
            "load_average": [load0, load1], "cpus": os.cpu_count(),
        }
        args.json.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
