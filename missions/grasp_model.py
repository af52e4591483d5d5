"""The default grasp classifier: fitted from twin data only, the same model for every run.

Every mission with an arm classifies grasps with it unless it names another model, so a user
fits nothing. The recipe (:data:`RECIPE`) regenerates LP1 in the twin (staged grasp failures,
:mod:`missions.datasets_lp1`) at fixed seeds and fits one window classifier on every instance;
its arrays are the same for any number of workers (the dataset is the same bytes, the fit is
seeded), which the file's digest shows. The file shipped with the package,
:data:`predictor.bundled.DEFAULT_GRASP_MODEL`, is what ``celltwin grasp-model`` writes.

It lives in ``missions`` because it drives the twin; the predictor only reads the file.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from missions.datasets_lp1 import generate
from predictor.datasets import LP1_CLASSES

__all__ = ["RECIPE", "GraspRecipe", "build_grasp_model"]


@dataclass(frozen=True)
class GraspRecipe:
    """How the default grasp classifier is made."""

    kind: str = "features_forest"
    """Window model kind (:func:`predictor.window.build_named`). A random forest on the window
    features: on the 88 real LP1 instances, trained on twin data alone (6 x 88 instances), it
    scored 96.6-97.7 % over fit seeds 0-2, extra trees 94.3-95.5 %, rocket + extra trees
    95.5-96.6 % at ten times the size and time."""
    seeds: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    """Generation seeds of the twin's LP1 runs."""
    instances: int = 88
    """Instances per run, in the real file's class mix (:data:`missions.datasets_lp1.DEFAULT_MIX`)."""
    fit_seed: int = 0
    """Seed of the classifier's fit."""

    @property
    def total(self) -> int:
        return len(self.seeds) * self.instances


RECIPE = GraspRecipe()
"""The recipe of the shipped default model."""


def build_grasp_model(out: str | os.PathLike, recipe: GraspRecipe = RECIPE, workers: int = 1,
                      progress: Callable[[int], None] | None = None) -> Path:
    """Generate the recipe's twin data, fit its classifier on every instance, save it to ``out``.

    ``progress`` is called with the number of instances finished since the last call.
    """
    # deferred: the window classifiers import torch, which the rest of the missions do not need
    from predictor.modelio import data_sha256, save_model
    from predictor.window import build_named

    windows, labels = [], []
    for seed in recipe.seeds:
        for inst in generate(recipe.instances, seed, workers=workers, progress=progress):
            windows.append(inst.window)
            labels.append(inst.label)
    x = np.stack(windows).astype(np.int64)
    y = np.array([LP1_CLASSES.index(label) for label in labels])
    model = build_named(recipe.kind, seed=recipe.fit_seed).fit(x, y, LP1_CLASSES)
    extra = {"training_data": "twin LP1 only", "recipe": {**asdict(recipe), "seeds": list(recipe.seeds)},
             "n_instances": len(labels), "counts": {c: labels.count(c) for c in LP1_CLASSES}}
    return save_model(out, model, data_hash=data_sha256(x, labels), extra=extra)
