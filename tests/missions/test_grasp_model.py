"""The default grasp classifier: its recipe builds the same model on any number of workers, and
the shipped file is that recipe's model."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

from missions.grasp_model import RECIPE, GraspRecipe, build_grasp_model
from predictor.bundled import DEFAULT_GRASP_MODEL
from predictor.datasets import LP1_CLASSES, default_data_dir, read_lp
from predictor.modelio import load_model, read_metadata

TINY = GraspRecipe(seeds=(3,), instances=4)


def test_the_recipe_gives_the_same_model_on_one_and_two_workers(tmp_path):
    one = read_metadata(build_grasp_model(tmp_path / "one.npz", TINY, workers=1))
    two = read_metadata(build_grasp_model(tmp_path / "two.npz", TINY, workers=2))
    assert one["digest"] == two["digest"]  # arrays and metadata
    assert one["content"]["data_sha256"] == two["content"]["data_sha256"]
    # another seed is another dataset, so another model
    other = read_metadata(build_grasp_model(tmp_path / "other.npz", GraspRecipe(seeds=(4,), instances=4)))
    assert other["content"]["data_sha256"] != one["content"]["data_sha256"]


def test_the_shipped_model_is_the_recipes_twin_only_classifier():
    meta = read_metadata(DEFAULT_GRASP_MODEL)
    assert meta["content"]["kind"] == RECIPE.kind
    assert tuple(meta["content"]["classes"]) == LP1_CLASSES
    assert meta["extra"]["training_data"] == "twin LP1 only"
    assert meta["extra"]["recipe"] == {**asdict(RECIPE), "seeds": list(RECIPE.seeds)}
    assert meta["extra"]["n_instances"] == RECIPE.total


@pytest.mark.skipif(default_data_dir() is None, reason="CELLTWIN_UCI_DATA not set")
def test_the_shipped_model_classifies_the_real_lp1_file():
    real = read_lp(default_data_dir() / "lp1.data")
    model = load_model(DEFAULT_GRASP_MODEL)
    accuracy = float(np.mean(model.predict(real.windows) == real.y))
    assert accuracy >= 0.95, accuracy
