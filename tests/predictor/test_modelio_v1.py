"""Model files written in the format_version 1 layout still load and predict as when they were written."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import torch

import _v1_models
from _window_data import separable_windows
from predictor import modelfile
from predictor.modelio import FORMAT_VERSION, ModelFormatError, load_model, read_metadata, save_model
from predictor.window import EnsembleSettings, NetSettings, RocketSettings, TreeSettings

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def windows():
    return separable_windows(3, seed=41)[0]


@pytest.mark.parametrize(
    "name, kinds",
    [
        ("ENSEMBLE_V1", ["features_mlp", "features_extra_trees", "minirocket"]),
        ("FOREST_V1", ["features_forest"]),
    ],
)
def test_version_1_file_loads_and_predicts_as_written(tmp_path, windows, name, kinds):
    path = _v1_models.write(getattr(_v1_models, name), tmp_path / f"{name}.model")
    meta = read_metadata(path)
    assert meta["format_version"] == 1
    model = load_model(path)
    members = getattr(model, "members", [model])
    assert [m.kind for m in members] == kinds
    assert model.classes == ("steady", "ramp", "spike")
    np.testing.assert_allclose(model.predict_proba(windows), meta["extra"]["expected_proba"], rtol=0, atol=1e-12)


def test_version_1_settings_become_each_kinds_own(tmp_path):
    model = load_model(_v1_models.write(_v1_models.ENSEMBLE_V1, tmp_path / "e.model"))
    mlp, trees, rocket = model.members
    assert mlp.settings == NetSettings(epochs=5, lr=0.02, weight_decay=1e-3, hidden=(2,), copies=2)
    assert trees.settings == TreeSettings(n_trees=2)
    assert rocket.settings == RocketSettings(n_features=84)
    assert model.settings == EnsembleSettings(members=("features_mlp", "features_extra_trees", "minirocket"))
    # saved again, it is a file of the one model-file format with the same predictions
    again = save_model(tmp_path / "e2.model", model)
    assert (read_metadata(again)["format"], read_metadata(again)["format_version"]) == ("celltwin-model", FORMAT_VERSION)
    x = separable_windows(3, seed=41)[0]
    np.testing.assert_array_equal(load_model(again).predict_proba(x), model.predict_proba(x))


def _rewritten(path, change):
    """``path`` with its version 1 arrays and metadata passed through ``change`` (checksum recomputed)."""
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    meta = json.loads(arrays.pop("__meta__").tobytes())
    change(arrays, meta)
    meta["arrays_sha256"] = modelfile.LEGACY_FORMATS[meta["format"]].checksum(arrays)
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)
    path.write_bytes(buffer.getvalue())
    return path


def test_malformed_version_1_files_are_refused_by_name(tmp_path):
    def no_hidden(arrays, meta):
        del meta["settings"]["hidden"]

    def out_of_tree(arrays, meta):
        arrays["m0/scale.left"] = arrays["m0/scale.left"] + 1000

    def unknown_member(arrays, meta):
        meta["members"][2]["kind"] = "svm"

    forest = _v1_models.write(_v1_models.FOREST_V1, tmp_path / "f.model")
    with pytest.raises(ModelFormatError, match=r"f\.model: malformed settings in the version 1 metadata of a features_forest"):
        load_model(_rewritten(forest, no_hidden))
    forest = _v1_models.write(_v1_models.FOREST_V1, tmp_path / "f.model")
    with pytest.raises(ModelFormatError, match="'left' points outside"):
        load_model(_rewritten(forest, out_of_tree))
    ensemble = _v1_models.write(_v1_models.ENSEMBLE_V1, tmp_path / "e.model")
    with pytest.raises(ModelFormatError, match=r"e\.model: member 2: unknown model kind 'svm'"):
        load_model(_rewritten(ensemble, unknown_member))
