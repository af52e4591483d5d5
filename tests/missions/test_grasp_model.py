"""The default grasp classifier: its recipe builds the same model on any number of workers, and
the shipped file is that recipe's model."""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import pytest

from missions.grasp_model import RECIPE, RECIPES, GraspRecipe, build_grasp_model
from predictor.bundled import DEFAULT_GRASP_MODEL, DEFAULT_PROBLEM_MODELS
from predictor.datasets import LP1_CLASSES, LP_CLASSES, default_data_dir, read_lp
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


def test_a_problems_recipe_gives_the_same_model_on_one_and_two_workers(tmp_path):
    tiny = GraspRecipe(seeds=(3,), instances=3)
    one = read_metadata(build_grasp_model(tmp_path / "one.npz", tiny, workers=1, problem=4))
    two = read_metadata(build_grasp_model(tmp_path / "two.npz", tiny, workers=2, problem=4))
    assert one["digest"] == two["digest"]
    assert one["extra"]["problem"] == 4 and one["extra"]["training_data"] == "twin LP4 only"
    assert tuple(one["content"]["classes"]) == LP_CLASSES["lp4.data"] and one["extra"]["n_instances"] == 3
    other = read_metadata(build_grasp_model(tmp_path / "other.npz", GraspRecipe(seeds=(4,), instances=3), problem=4))
    assert other["content"]["data_sha256"] != one["content"]["data_sha256"]


@pytest.mark.parametrize("problem", [2, 3, 4, 5])
def test_each_shipped_problem_model_is_its_recipes_twin_only_classifier(problem):
    recipe = RECIPES[problem]
    meta = read_metadata(DEFAULT_PROBLEM_MODELS[problem])
    assert meta["extra"]["problem"] == problem and meta["extra"]["training_data"] == f"twin LP{problem} only"
    assert meta["content"]["kind"] == recipe.kind
    assert tuple(meta["content"]["classes"]) == LP_CLASSES[f"lp{problem}.data"]
    assert meta["extra"]["recipe"] == {**asdict(recipe), "seeds": list(recipe.seeds)}
    assert meta["extra"]["n_instances"] == recipe.total_for(problem)
    assert DEFAULT_PROBLEM_MODELS[problem].stat().st_size < 1_000_000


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
