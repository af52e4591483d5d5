"""Model files written in the format_version 1 layout still load and predict as when they were written."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import _v1_models
from _window_data import separable_windows
from predictor.modelio import load_model, read_metadata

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
