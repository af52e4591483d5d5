"""`predict` classifies the file of the model's problem, as the model's metadata says it (LP1 and
LP4 share class names), and refuses a file of another problem for every pair of LP1..LP5."""

from __future__ import annotations

import itertools

import pytest

from _window_data import separable_windows
from predictor.classifier_files import model_problem, predict_file, train_file
from predictor.datasets import LP_CLASSES, DatasetError, write_lp

# three classes of each file; LP1's with fr_collision, the one class LP4 lacks
FIXTURE_CLASSES = {1: ("normal", "collision", "fr_collision"), 2: ("normal", "front_col", "back_col"),
                   3: ("ok", "slightly_moved", "moved"), 4: ("normal", "collision", "obstruction"),
                   5: ("normal", "bottom_collision", "bottom_obstruction")}


@pytest.fixture(scope="module")
def uci(tmp_path_factory):
    """A folder of lp1.data .. lp5.data fixtures and a model trained on each (`celltwin train`)."""
    folder = tmp_path_factory.mktemp("uci")
    models = {}
    for n, classes in FIXTURE_CLASSES.items():
        assert set(classes) <= set(LP_CLASSES[f"lp{n}.data"])
        x, y = separable_windows(4, seed=40 + n)
        write_lp(folder / f"lp{n}.data", x, [classes[i] for i in y])
        models[n] = folder / f"lp{n}.model"
        train_file(folder / f"lp{n}.data", models[n], kind="features_forest")
    return folder, models


@pytest.mark.parametrize("n", sorted(FIXTURE_CLASSES))
def test_a_folder_gives_the_file_of_the_models_problem(uci, n, monkeypatch):
    folder, models = uci
    assert model_problem(models[n]) == f"lp{n}.data"
    assert set(predict_file(models[n], folder).true) == set(FIXTURE_CLASSES[n])
    monkeypatch.setenv("CELLTWIN_UCI_DATA", str(folder))
    assert set(predict_file(models[n], None).true) == set(FIXTURE_CLASSES[n])


@pytest.mark.parametrize("model, data", list(itertools.permutations(sorted(FIXTURE_CLASSES), 2)))
def test_a_file_of_another_problem_is_refused_naming_both(uci, model, data):
    folder, models = uci
    with pytest.raises(DatasetError) as err:
        predict_file(models[model], folder / f"lp{data}.data")
    message = str(err.value)
    assert message.startswith(f"{folder / f'lp{data}.data'}: its classes (")
    assert f"are those of lp{data}.data, and the model {models[model]} is one of lp{model}.data (" in message
    assert message.endswith(f"(celltwin train --data lp{data}.data)")


def test_a_model_that_says_nothing_of_its_problem_keeps_the_classes_rule(uci, tmp_path):
    folder, _ = uci
    x, y = separable_windows(4, seed=50)
    grasps = write_lp(tmp_path / "grasps.data", x, [FIXTURE_CLASSES[4][i] for i in y])  # LP4's names, or LP1's
    model = tmp_path / "grasps.model"
    train_file(grasps, model, kind="features_forest")
    assert model_problem(model) is None
    assert set(predict_file(model, folder).true) == set(FIXTURE_CLASSES[1])  # lp1.data, as before
    assert set(predict_file(model, folder / "lp4.data").true) == set(FIXTURE_CLASSES[4])
