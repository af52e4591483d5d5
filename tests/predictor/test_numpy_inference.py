"""The numpy forward passes equal the torch forward passes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from _window_data import CLASSES, separable_windows
from predictor.numpy_inference import FastSampleMLP, FastWindowMLP, export, fast_feature_layout, window_features_fast
from predictor.numpy_inference import _feature_plan as feature_plan
from predictor.window import NetSettings, build, window_features

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def data():
    return separable_windows(8, seed=21)


def _torch_logits(model, inputs: np.ndarray) -> np.ndarray:
    x = torch.as_tensor((inputs - model.input_center) / model.input_scale)
    with torch.no_grad():
        return torch.stack([net(x) for net in model.nets]).mean(0).numpy()


@pytest.mark.parametrize("hidden,copies", [((10, 8, 5, 4), 1), ((6,), 3), ((5, 3), 2)])
def test_sample_path_equals_torch(data, hidden, copies):
    x, y = data
    settings = NetSettings(epochs=30, lr=0.02, weight_decay=0.0, hidden=hidden, copies=copies)
    model = build("sample_mlp", settings, seed=1).fit(x, y, CLASSES)
    fast = export(model)
    assert isinstance(fast, FastSampleMLP)
    samples = x.reshape(-1, 6).astype(np.float64)
    np.testing.assert_allclose(fast.predict_proba(samples), model.predict_sample_proba(samples), atol=1e-9)
    expected = _torch_logits(model, samples).argmax(axis=1)
    assert [fast.predict_one(s) for s in samples] == list(expected)
    assert [fast.predict_window(w) for w in x.astype(float)] == list(model.predict(x))


@pytest.mark.parametrize("hidden,copies", [((32,), 3), ((8, 4), 2), ((4,), 1)])
def test_window_path_equals_torch(data, hidden, copies):
    x, y = data
    settings = NetSettings(epochs=40, lr=0.02, weight_decay=1e-3, hidden=hidden, copies=copies)
    model = build("features_mlp", settings, seed=3).fit(x, y, CLASSES)
    fast = export(model)
    assert isinstance(fast, FastWindowMLP)
    # Unseen, noisier windows too, so that the comparison is not only on training points.
    rng = np.random.default_rng(5)
    windows = np.concatenate([x, np.rint(x + rng.normal(0, 30, x.shape))]).astype(np.float64)
    np.testing.assert_allclose(fast.predict_proba(windows), model.predict_proba(windows), atol=1e-6)
    expected = _torch_logits(model, window_features(windows)).argmax(axis=1)
    assert [fast.predict_one(w) for w in windows] == list(expected)


def test_fast_features_are_the_features_in_another_order():
    rng = np.random.default_rng(0)
    windows = np.rint(rng.normal(0, 200, size=(20, 15, 6)))
    windows[0] = 0.0  # all-zero window
    windows[1] = 63.0  # constant channels
    order, gain, offset = fast_feature_layout(15)
    assert sorted(order) == list(range(56))
    plan = feature_plan(15)
    reference = window_features(windows)
    for w, ref in zip(windows, reference):
        got = window_features_fast(w, plan)
        assert got.shape == (57,) and got[-1] == 1.0
        np.testing.assert_allclose(got[:56], (ref[order] - offset) / gain, atol=2e-6)


def test_export_refuses_kinds_without_a_numpy_path(data):
    x, y = data
    cnn = build("cnn", NetSettings(epochs=2, hidden=(4,)), seed=0).fit(x, y, CLASSES)
    with pytest.raises(TypeError, match="no numpy forward pass for model kind 'cnn'"):
        export(cnn)
