"""The default service model: its recipe builds the same model on any number of workers, the
shipped file is that recipe's model, every mission with the service starts from it, and it gives
learned arrays only (the mission's streams and the code's settings stay)."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import CATALOGUE, IR
from missions.service_model import RECIPE, ServiceRecipe, build_service_model
from predictor import modelfile
from predictor.bundled import DEFAULT_SERVICE_MODEL
from predictor.maskers import MASKERS
from predictor.service import ServiceSettings, load_service, store
from predictor.service.store import read_service_file

TINY = ServiceRecipe(episodes=6, missions=("obstacle_detection",), mission_seeds=(201,), calibration_seeds=(211,),
                     final_steps=50)


def test_the_recipe_gives_the_same_model_on_one_and_two_workers(tmp_path):
    one = modelfile.read(build_service_model(tmp_path / "one.npz", TINY, workers=1))
    two = modelfile.read(build_service_model(tmp_path / "two.npz", TINY, workers=2))
    assert one.meta["digest"] == two.meta["digest"]  # arrays and metadata
    assert one.content["streams"] == [IR.name]
    assert one.extra["recipe"] == TINY.as_json()


def test_the_shipped_model_is_the_recipes_twin_only_ir_warm_start():
    arrays, content = read_service_file(DEFAULT_SERVICE_MODEL)
    extra = modelfile.read(DEFAULT_SERVICE_MODEL).extra
    assert extra["recipe"] == RECIPE.as_json()
    assert extra["training_data"] == "twin IR only"
    assert content["streams"] == [IR.name] and content["grasp"] is None
    assert all(k.startswith(f"{IR.name}.") for k in arrays)
    # no seed of the recipe is one a bench or test reports (bench/ir_detect.py: 1-6, 101-106, 17)
    assert not {*RECIPE.mission_seeds, *RECIPE.calibration_seeds} & {*range(1, 7), *range(101, 107), 17}


def test_every_mission_with_the_service_starts_from_the_shipped_model():
    assert ServiceSettings().model == "default"
    service = MASKERS["service"]({})
    learner = service.watcher(IR.name).learner
    arrays, _ = read_service_file(DEFAULT_SERVICE_MODEL)
    assert learner.net.trained
    assert learner.threshold == float(arrays[f"{IR.name}.threshold"][0])
    np.testing.assert_array_equal(learner.ring_coef, arrays[f"{IR.name}.ring_coef"])
    # the mission's streams: every catalogue stream, though the file holds only the IR ring's
    assert service.streams == tuple(CATALOGUE)
    # and a cold start when the mission says so
    cold = MASKERS["service"]({"model": None}).watcher(IR.name).learner
    assert not cold.net.trained and cold.threshold == 0.5


def test_a_mission_naming_only_the_ir_stream_watches_only_it_with_the_default_model():
    service = MASKERS["service"]({"streams": [IR.name]})
    assert service.streams == (IR.name,)
    assert service.watcher(IR.name).learner.net.trained


def test_the_default_models_stored_settings_never_override_the_codes(tmp_path, monkeypatch):
    # a shipped file whose stored settings differ from today's code (as after a setting changed
    # in code): the code's, and the mission's, are what the service runs with
    arrays, content = read_service_file(DEFAULT_SERVICE_MODEL)
    stale = {**content, "settings": {**content["settings"], "map_gate": 9.5, "learn_every": 7,
                                     "streams": [IR.name, "agv/encoders"]}}
    old = modelfile.write(tmp_path / "old-default.npz", modelfile.SERVICE, arrays, stale)
    monkeypatch.setattr(store, "DEFAULT_SERVICE_MODEL", old)
    service = MASKERS["service"]({"false_alarm": 0.01})
    code = ServiceSettings()
    assert service.settings.map_gate == code.map_gate and service.settings.learn_every == code.learn_every
    assert service.settings.false_alarm == 0.01 and service.settings.model == "default"
    assert service.streams == tuple(CATALOGUE)
    assert service.watcher(IR.name).learner.net.trained
    # the file named by its path is the default model too
    by_path = load_service(old, {"streams": [IR.name]})
    assert by_path.settings.map_gate == code.map_gate and by_path.streams == (IR.name,)


def test_a_fitted_files_settings_and_streams_still_come_from_the_file(tmp_path):
    # a model fitted for a cell keeps its rule: the mission's params win, the streams are the file's
    fitted = load_service("default", {"streams": [IR.name], "map_gate": 2.9})
    from predictor.service import save_service

    path = save_service(fitted, tmp_path / "cell.npz")
    service = load_service(path, {"learn_every": 50})
    assert service.streams == (IR.name,)
    assert service.settings.map_gate == 2.9 and service.settings.learn_every == 50


def test_another_watcher_for_the_ir_stream_starts_cold():
    service = MASKERS["service"]({"streams": [IR.name], "watchers": {IR.name: "history"}})
    assert type(service.watcher(IR.name)).__name__ != "IRWatcher"


def test_a_missing_default_model_is_a_located_error(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "DEFAULT_SERVICE_MODEL", tmp_path / "gone.npz")
    with pytest.raises(store.ServiceModelError, match="gone.npz"):
        MASKERS["service"]({})


def test_learning_steps_leave_a_loaded_classifier_alone_unless_told():
    rng = np.random.default_rng(5)
    readings = np.round(60 + 4 * rng.standard_normal((300, 8)))
    failed = np.zeros((300, 8), dtype=bool)
    failed[::7, 2] = True
    readings[failed] = 0.0  # a dead sensor now and then: positives for the buffer
    weights = {}
    for retrain in (False, True):
        service = MASKERS["service"]({"streams": [IR.name], "learn_every": 100, "ir_retrain_loaded": retrain})
        learner = service.watcher(IR.name).learner
        before, threshold = learner.net.state("")["w1"].copy(), learner.threshold
        for k in range(300):
            service.observe(IR.name, k * 50_000_000, readings[k])
            service.learn(IR.name, k * 50_000_000, failed[k])
        weights[retrain] = (np.array_equal(learner.net.state("")["w1"], before), learner.threshold == threshold)
        assert learner.ring_fitted
    assert weights[False] == (True, True)
    assert weights[True][0] is False


def test_a_file_the_recipe_built_is_a_warm_start_wherever_it_lies(tmp_path):
    # a user's own `celltwin service-model --out FILE`, or a copy of the shipped file, named by its
    # path: learned arrays for the mission's streams and the code's settings, as the default
    built = tmp_path / "mine.npz"
    built.write_bytes(DEFAULT_SERVICE_MODEL.read_bytes())
    service = MASKERS["service"]({"model": str(built)})
    assert service.streams == tuple(CATALOGUE)
    assert service.settings.model == str(built)
    assert service.watcher(IR.name).learner.net.trained
    # a file fitted for a cell (no recipe in its metadata) keeps its own streams
    arrays, content = read_service_file(DEFAULT_SERVICE_MODEL)
    fitted = modelfile.write(tmp_path / "fitted.npz", modelfile.SERVICE, arrays, content, {"training_data": "a cell"})
    assert MASKERS["service"]({"model": str(fitted)}).streams == (IR.name,)
