"""Twin data for training: a window model trained on the real training folds of one UCI problem
(LP1 by default) alone, and on the same folds plus twin-generated instances, tested on the same
real test folds.

Protocol (one invocation, problem N = ``--problem``, 1 by default):

1. The real ``lpN.data`` is split by ``RepeatedStratifiedKFold(n_splits=K, n_repeats=R,
   random_state=--cv-seed)`` (the protocol of ``bench/predictor_accuracy.py``, ``--cv-seed`` 0 by
   default); K is ``--folds``, by default the problem's
   (:data:`missions.evaluation.lp.FOLDS`: 5, but 3 for LP2 and LP3, whose smallest classes
   have 5 and 3 instances, so that every class is in every test fold). In fold f, ``--model``
   (a name ``celltwin train`` takes, built with seed f) is trained on the real training fold
   alone: the **real** figure.
2. The twin instances: ``--sim FILE`` (an LP file of problem N), or ``--twin-instances M`` of
   seed ``--seed`` generated once (LP1: :func:`missions.datasets_lp1.generate`, the real
   file's class mix; LP2..LP5: :func:`missions.datasets_lp.generate`) and kept on disk in
   ``--cache`` (outside the repository; keyed by N, M, the seed and a fingerprint of the
   generator's source files, its import closure, so a changed generator generates again).
   ``--real-only`` takes none and gives the real figure alone.
3. Every *recipe* (``--recipes``, :data:`twin_recipes.RECIPES`) trains the model of fold f on the
   real training fold plus (some of) the twin instances and is tested on the real test fold.
   Whatever a recipe selects, weights or aligns is computed from the real **training** fold and
   the twin data only; the real test fold is only predicted, and no twin instance is ever in a
   test fold. Every recipe's settings are fixed in ``RECIPES`` (written before the figures they
   produce were seen, or said otherwise in the docs), except ``auto``, which picks one of
   ``AUTO_CANDIDATES`` (or none) per fold by an inner stratified CV on the real training fold
   alone (4 inner folds, fewer where a class of the training fold has fewer instances).
4. Accuracy of a repeat = correct real test predictions over the real file's instances; mean ±
   std over repeats (as ``bench/predictor_accuracy.py``) and over the K R folds (fold accuracy =
   correct / fold size); per-class recall pooled over repeats. The **real+twin** figure is
   ``--headline``'s (default the first recipe, ``auto``); every other recipe is printed beside it.

How twin data enters a model: sample weights (the real instances weigh 1) go to scikit-learn's
tree ensembles (``sample_weight``) and to the ridge of the rocket kinds (``RidgeClassifierCV``
with ``sample_weight``, features divided by their weighted std). The rocket transform (kernels'
channels, dilations, biases) is the one fitted on the real training fold, as in the real-alone
model of the same fold, except in ``plain``, which is exactly the old protocol: the registry
model fitted on the concatenation. Kinds without sample weights (the torch nets) take only the
unweighted recipes.

Run: ``python bench/twin_training.py [--problem 1] [--data DIR] [--repeats 10] [--twin-instances 176]
[--seed 1] [--sim FILE] [--real-only] [--folds K] [--model rocket_extra_trees] [--json FILE]``
(DIR holds lpN.data; default ``$CELLTWIN_UCI_DATA``).
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import importlib.util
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
from sklearn.model_selection import RepeatedStratifiedKFold  # noqa: E402

from missions.evaluation.lp import FOLDS, read_problem_file  # noqa: E402
from missions.lp_problems import PROBLEMS  # noqa: E402
from predictor.datasets import DatasetError, read_lp, resolve_data_path  # noqa: E402
from predictor.window import build_named, model_names  # noqa: E402
from twin_recipes import (  # noqa: E402,F401  (re-exported: the recipes are this bench's)
    AUTO_CANDIDATES,
    AUTO_FOLDS,
    RECIPES,
    FeatureCache,
    Recipe,
    align,
    inner_choice,
    recipe_fits,
    refit,
    train_recipe,
)


class BenchError(Exception):
    """Something the bench cannot do as asked; ``main`` prints it and exits 2."""


# --------------------------------------------------------------------------------------------
# Twin data

GENERATORS: dict[int, str] = {1: "missions.datasets_lp1", **{n: "missions.datasets_lp" for n in range(2, 6)}}
"""The module that generates each problem's twin instances."""


def generator_sources(root: Path = REPO, module: str = GENERATORS[1]) -> list[Path]:
    """The project's source files that ``module`` imports (its import closure, found in a fresh
    interpreter so that this script's own imports do not count), sorted."""
    code = (f"import sys, {module}\n"
            "print('\\n'.join(str(getattr(m, '__file__', None)) for m in list(sys.modules.values())))")
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True).stdout
    files = {Path(line).resolve() for line in out.splitlines() if line.endswith(".py")}
    return sorted(f for f in files if f.is_relative_to(root) and ".venv" not in f.parts)


def fingerprint(root: Path = REPO, module: str = GENERATORS[1]) -> str:
    """12 hex digits of the SHA-256 of :func:`generator_sources` (relative paths and bytes): a
    change to the generator's code makes a new cache entry; an edit elsewhere does not."""
    digest = hashlib.sha256()
    for f in generator_sources(root, module):
        digest.update(str(f.relative_to(root)).encode())
        digest.update(f.read_bytes())
    return digest.hexdigest()[:12]


def generator(problem: int) -> str:
    """The name of problem ``problem``'s generator module; BenchError saying what to pass
    instead when it is not in this checkout."""
    module = GENERATORS[problem]
    if importlib.util.find_spec(module) is None:
        raise BenchError(f"--problem {problem}: {module} (the twin's generator of LP{problem}) is not in this "
                         f"checkout; pass --sim FILE (a twin LP{problem} file) or --real-only")
    return module


def twin_dataset(problem: int, instances: int, seed: int, cache: Path, workers: int = 2,
                 log: Callable[[str], None] = print) -> tuple[np.ndarray, np.ndarray, Path]:
    """(n, 15, 6) windows, (n,) class names and the cached LP file of the twin run (problem,
    instances, seed).

    Generated with the problem's generator (:data:`GENERATORS`) and written with its
    ``write_dataset`` into ``cache`` unless a file of the same run and generator fingerprint is
    there already.
    """
    module = generator(problem)
    path = cache / f"lp{problem}-n{instances}-s{seed}-{fingerprint(module=module)}.data"
    if not path.is_file():
        gen = importlib.import_module(module)  # deferred: the physics is only needed on a cache miss
        cache.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        tmp = path.with_name(path.name + ".tmp")
        if problem == 1:
            results = gen.generate(instances, seed, workers=workers)
            gen.write_dataset(tmp, results, seed)
        else:
            results = gen.generate(problem, instances, seed, workers=workers)
            gen.write_dataset(tmp, problem, results, seed)
        arrays = tmp.with_name(tmp.name + ".npz")
        if arrays.is_file():
            arrays.replace(path.with_name(path.name + ".npz"))
        tmp.replace(path)
        log(f"generated {instances} twin LP{problem} instances (seed {seed}) in {time.perf_counter() - t0:.0f} s: "
            f"{path}")
    twin = read_lp(path)
    return twin.windows, np.array(twin.labels), path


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


def parse(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problem", type=int, default=1, choices=sorted(PROBLEMS), help="UCI problem (default 1)")
    parser.add_argument("--data", type=Path, default=None,
                        help="folder with lpN.data, or the file (default $CELLTWIN_UCI_DATA)")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--folds", type=int, default=None, help="n_splits of the repeated stratified k-fold "
                        "(default the problem's: 5, 3 for LP2 and LP3)")
    parser.add_argument("--cv-seed", type=int, default=0, help="random_state of the repeated k-fold split")
    parser.add_argument("--sim", type=Path, default=None, help="twin LP file of the problem (instead of generating)")
    parser.add_argument("--real-only", action="store_true", help="the real-alone figure only, no twin data")
    parser.add_argument("--twin-instances", type=int, default=176)
    parser.add_argument("--seed", type=int, default=1, help="seed of the twin run")
    parser.add_argument("--model", default="rocket_extra_trees", choices=model_names())
    parser.add_argument("--recipes", default="auto", help=f"comma-separated: auto, {', '.join(RECIPES)}")
    parser.add_argument("--headline", default=None, help="the recipe printed as real+twin (default: the first)")
    parser.add_argument("--workers", type=int, default=2, help="generation workers on a cache miss")
    parser.add_argument("--cache", type=Path, default=None, help="default: the temporary folder's celltwin-twin-lpN")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    args.folds = FOLDS[args.problem] if args.folds is None else args.folds
    if args.cache is None:
        args.cache = Path(tempfile.gettempdir()) / f"celltwin-twin-lp{args.problem}"
    return args


def twin_of(args: argparse.Namespace, classes: Sequence[str]) -> tuple[np.ndarray, np.ndarray, str]:
    """The twin windows, their class indices into ``classes`` and the file's name (:func:`parse`'s
    ``--sim``, or generated); none with ``--real-only``. Twin instances of a class that the real
    file lacks are left out."""
    if args.real_only:
        return np.zeros((0, 15, 6), dtype=np.int64), np.zeros(0, dtype=np.int64), ""
    if args.sim is not None:
        twin = read_problem_file(args.sim, args.problem)
        x, names, name = twin.windows, np.array(twin.labels), args.sim.name
    else:
        x, names, path = twin_dataset(args.problem, args.twin_instances, args.seed, args.cache, args.workers)
        name = path.name
    keep = np.isin(names, list(classes))
    return x[keep], np.array([classes.index(c) for c in names[keep]], dtype=np.int64), name


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    recipes = [] if args.real_only else [r for r in args.recipes.split(",") if r]
    unknown = [r for r in recipes if r != "auto" and r not in RECIPES]
    if unknown or not (recipes or args.real_only):
        print(f"error: unknown recipe(s) {unknown}; choose among auto, {', '.join(RECIPES)}", file=sys.stderr)
        return 2
    headline = args.headline or (recipes[0] if recipes else "real")
    if not args.real_only and headline not in recipes:
        print(f"error: --headline {headline!r} is not among --recipes", file=sys.stderr)
        return 2
    problem = PROBLEMS[args.problem]
    foreign = [r for r in recipes if r != "auto" and not recipe_fits(r, problem.classes)]
    if foreign:
        print(f"error: recipe(s) {foreign} keep classes that LP{args.problem} does not have", file=sys.stderr)
        return 2
    torch.set_num_threads(1)  # the net kinds on one thread, as in the other benches
    try:
        real = read_problem_file(resolve_data_path(args.data, name=problem.file), args.problem)
        classes = tuple(c for c in problem.classes if c in real.labels)
        y = np.array([classes.index(c) for c in real.labels], dtype=np.int64)
        if args.folds < 2 or min(np.bincount(y)) < args.folds:
            raise BenchError(f"--folds {args.folds}: the smallest class of {real.source} has {min(np.bincount(y))} "
                             "instances; every class must be in every test fold (2 <= folds <= that)")
        twin_x, twin_y, twin_name = twin_of(args, classes)
    except (DatasetError, BenchError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    twin_counts = {c: int(np.sum(twin_y == i)) for i, c in enumerate(classes)}
    twin_text = "none (--real-only)" if args.real_only else f"{len(twin_y)} instances ({twin_name}) {twin_counts}"
    print(f"real LP{args.problem}: {len(real)} instances {real.counts()}; twin: {twin_text}", flush=True)
    start = time.perf_counter()
    load0 = os.getloadavg()[0]
    scores = evaluate(real.windows, y, classes, twin_x, twin_y, args.model, recipes, args.repeats, args.cv_seed,
                      folds=args.folds, log=lambda s: print(s, flush=True))
    wall = time.perf_counter() - start
    n = len(real)
    summary = {name: s.summary(n, classes) for name, s in scores.items()}
    split = f"RepeatedStratifiedKFold(n_splits={args.folds}, n_repeats={args.repeats}, random_state={args.cv_seed})"
    shown = {"real": "real"} if args.real_only else {"real": "real", headline: "real+twin"}
    print()
    print(f"LP{args.problem} ({problem.title}), {args.model}, {split}; "
          + ("real training folds alone" if args.real_only else f"twin {twin_name}; real+twin recipe: {headline}"))
    for name, label in shown.items():
        print(f"accuracy {label}: {100 * summary[name]['accuracy_mean']:.2f}%")
    if not args.real_only:
        r, t = summary["real"], summary[headline]
        print(f"difference (real+twin - real): {100 * (t['accuracy_mean'] - r['accuracy_mean']):+.2f} points")
    for name, label in shown.items():
        print(f"accuracy std over repeats {label}: {100 * summary[name]['accuracy_std_repeats']:.2f} points")
    for name, label in shown.items():
        print(f"recall {label}: " + ", ".join(f"{c} {100 * v:.2f}%" for c, v in summary[name]["recall"].items()))
    print()
    for name, s in summary.items():
        extra = f"; twin used {s['twin_used_mean']:.0f}" if "twin_used_mean" in s else ""
        extra += f"; chosen {s['chosen']}" if "chosen" in s else ""
        print(f"  {name:20s} {_pm(s)}{extra}")
    load1 = os.getloadavg()[0]
    print(f"wall time {wall:.0f} s; load average {load0:.2f} at the start, {load1:.2f} at the end, {os.cpu_count()} CPUs")
    if args.json is not None:
        out = {
            "problem": args.problem, "model": args.model, "split": split, "folds": args.folds,
            "repeats": args.repeats, "cv_seed": args.cv_seed, "real_file": Path(real.source).name, "real_only": args.real_only,
            "twin_instances": len(twin_y), "twin_seed": None if args.sim or args.real_only else args.seed,
            "twin_file": twin_name, "headline": headline,
            "recipes": {name: asdict(RECIPES[name]) for name in recipes if name in RECIPES},
            "auto_candidates": list(AUTO_CANDIDATES), "scores": summary, "wall_s": wall,
            "load_average": [load0, load1], "cpus": os.cpu_count(),
        }
        args.json.write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
