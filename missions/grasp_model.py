"""The default window classifiers: fitted from twin data only, the same models for every run.

Every mission with an arm classifies the windows of each UCI problem with these unless it names
other models, so a user fits nothing. A recipe (:data:`RECIPES`, one per problem) regenerates
its problem in the twin at fixed seeds, in the problem's own mix (problem 1: the staged grasp
failures of :mod:`missions.datasets_lp1`; problems 2 to 5: the families of staged episodes that
serve them, :mod:`missions.datasets_lp`), and fits one window classifier on every instance. Its
arrays are the same for any number of workers (the dataset is the same bytes, the fit is
seeded), which the file's digest shows. The files shipped with the package,
:data:`predictor.bundled.DEFAULT_PROBLEM_MODELS`, are what ``celltwin grasp-model --problem N``
writes.

A file of problems 2 to 5 names its problem in its metadata (``extra.problem``), so the service
can refuse a file of another problem. Problem 1's file predates the per-problem recipes: its
metadata is written as it always was (no ``problem`` key; its classes and ``training_data`` say
LP1), so the shipped file keeps its bytes.

It lives in ``missions`` because it drives the twin; the predictor only reads the files.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from missions import datasets_lp, datasets_lp1
from missions.lp_problems import PROBLEMS

__all__ = ["RECIPE", "RECIPES", "GraspRecipe", "build_grasp_model", "fit_and_save", "training_set"]


@dataclass(frozen=True)
class GraspRecipe:
    """How a default window classifier is made."""

    kind: str = "features_forest"
    """Window model kind (:func:`predictor.window.build_named`). A random forest on the window
    features: on the 88 real LP1 instances, trained on twin data alone (6 x 88 instances), it
    scored 96.6-97.7 % over fit seeds 0-2, extra trees 94.3-95.5 %, rocket + extra trees
    95.5-96.6 % at ten times the size and time."""
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    """Generation seeds of the twin's runs."""
    instances: int | None = 88
    """Instances per run, in the problem's mix (problem 1: :data:`missions.datasets_lp1.DEFAULT_MIX`;
    others: the serving families' ``mix``); None: the serving families' mixes summed, the real
    file's count as far as they stage it."""
    fit_seed: int = 0
    """Seed of the classifier's fit."""

    def per_run(self, problem: int) -> int:
        """Instances of one run of ``problem`` (None: problem 1's real count, or the serving
        families' mixes summed)."""
        if self.instances is not None:
            return self.instances
        return datasets_lp.REAL_COUNTS[1] if problem == 1 else len(datasets_lp.plan_tasks(problem, None, 0))

    def total_for(self, problem: int) -> int:
        """Instances of every run of ``problem``."""
        return len(self.seeds) * self.per_run(problem)

    @property
    def total(self) -> int:
        """Instances of every run of problem 1."""
        return self.total_for(1)


RECIPE = GraspRecipe()
"""The recipe of the shipped problem-1 model (the grasp classifier)."""

RECIPES: dict[int, GraspRecipe] = {
    1: RECIPE,
    2: GraspRecipe(seeds=(1, 2, 3, 4, 5, 6), instances=None),
    3: GraspRecipe(seeds=(1, 2, 3, 4, 5, 6), instances=None),
    4: GraspRecipe(seeds=(1, 2, 3, 4), instances=None),
    5: GraspRecipe(seeds=(1, 2, 3), instances=None),
}
"""The recipe of each problem's shipped model. Problems 2 to 5 take the serving families' mixes
per run (47, 47, 117 and 162 instances, the real files' counts as far as the families stage
them). On one worker at a load average of 5-11 on two cores, a build took 2.7 minutes (LP2),
7.7 (LP3, whose moved and lost parts are drawn again most often), 4.1 (LP4) and 9.1 (LP5);
two workers halve that on an idle machine."""


def training_set(problem: int, recipe: GraspRecipe, workers: int = 1,
                 progress: Callable[[int], None] | None = None) -> tuple[np.ndarray, list[str]]:
    """The recipe's twin data for ``problem``: ((n, 15, 6) int64 windows, n labels), run after
    run in the order of ``recipe.seeds``."""
    datasets_lp.check_problem(problem)
    windows, labels = [], []
    for seed in recipe.seeds:
        if problem == 1:
            for inst in datasets_lp1.generate(recipe.per_run(1), seed, workers=workers, progress=progress):
                windows.append(inst.window)
                labels.append(inst.label)
        else:
            for staged in datasets_lp.generate(problem, recipe.instances, seed, workers=workers, progress=progress):
                windows.append(staged.window)
                labels.append(staged.labels[problem])
    return np.stack(windows).astype(np.int64), labels


def fit_and_save(out: str | os.PathLike, problem: int, windows: np.ndarray, labels: list[str],
                 recipe: GraspRecipe) -> Path:
    """Fit the recipe's classifier on ``windows`` and ``labels`` (every class of ``problem``'s
    file, in its order) and save it to ``out`` with its record (recipe, counts, problem)."""
    # deferred: the window classifiers import torch, which the rest of the missions do not need
    from predictor.modelio import data_sha256, save_model
    from predictor.window import build_named

    classes = PROBLEMS[problem].classes
    unknown = sorted(set(labels) - set(classes))
    if unknown:
        raise ValueError(f"problem {problem}: labels {unknown} are not among its classes {list(classes)}")
    y = np.array([classes.index(label) for label in labels])
    model = build_named(recipe.kind, seed=recipe.fit_seed).fit(windows, y, classes)
    record = {**asdict(recipe), "seeds": list(recipe.seeds)}
    extra = {"training_data": f"twin LP{problem} only", "recipe": record, "n_instances": len(labels),
             "counts": {c: labels.count(c) for c in classes}}
    if problem != 1:  # problem 1's record is as it was written before recipes were per problem
        extra["problem"] = problem
    return save_model(out, model, data_hash=data_sha256(windows, labels), extra=extra)


def build_grasp_model(out: str | os.PathLike, recipe: GraspRecipe = RECIPE, workers: int = 1,
                      progress: Callable[[int], None] | None = None, problem: int = 1) -> Path:
    """Generate the recipe's twin data of ``problem``, fit its classifier on every instance,
    save it to ``out``.

    ``progress`` is called with the number of instances finished since the last call.
    """
    windows, labels = training_set(problem, recipe, workers, progress)
    return fit_and_save(out, problem, windows, labels, recipe)
