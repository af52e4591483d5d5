"""Whole-window classifiers: features, one protocol for every kind, learning a separable set,
determinism, the trees' arrays."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.ensemble import ExtraTreesClassifier, RandomForestClassifier

from _window_data import CLASSES, separable_windows
from predictor.datasets import default_data_dir, read_lp
from predictor.modelio import load_model, save_model
from predictor.window import (
    FEATURE_NAMES,
    WINDOW_MODELS,
    EnsembleClassifier,
    EnsembleSettings,
    NetSettings,
    RocketSettings,
    TreeSettings,
    WindowClassifier,
    build,
    from_state,
    signed_log,
    window_features,
)

torch.set_num_threads(1)

FAST = {  # fewer steps than the defaults: the synthetic set is easy
    "features_mlp": NetSettings(epochs=100, lr=0.02, weight_decay=1e-3, hidden=(16,), copies=2),
    "cnn": NetSettings(epochs=100, lr=0.02, weight_decay=1e-3, hidden=(8,), copies=1),
    "gru": NetSettings(epochs=100, lr=0.02, weight_decay=1e-3, hidden=(8,), copies=1),
    "sample_mlp": NetSettings(epochs=200, lr=0.02, weight_decay=0.0, hidden=(8, 4), copies=1),
    "features_forest": TreeSettings(n_trees=30),
    "features_extra_trees": TreeSettings(n_trees=30),
    "minirocket": RocketSettings(n_features=840),
    "multirocket": RocketSettings(n_features=2688),
    "ensemble": EnsembleSettings(members=("features_forest", "minirocket")),  # members with default settings
}


def test_every_registered_kind_has_fast_settings():
    assert set(WINDOW_MODELS) == set(FAST)


def test_features_shape_names_and_values():
    windows, _ = separable_windows(3)
    f = window_features(windows)
    assert f.shape == (len(windows), len(FEATURE_NAMES)) == (9, 56)
    assert np.all(np.isfinite(f))
    # Column meaning: mean of Fz, then the signed log.
    col = FEATURE_NAMES.index("mean_Fz")
    np.testing.assert_allclose(f[:, col], signed_log(windows[:, :, 2].mean(axis=1)))
    col = FEATURE_NAMES.index("first_Tx")
    np.testing.assert_allclose(f[:, col], signed_log(windows[:, 0, 3].astype(float)))


def test_features_of_a_ramp_and_a_settling_load():
    t = np.arange(15.0)
    ramp = np.zeros((15, 6))
    ramp[:, 2] = -20.0 * t
    settle = np.zeros((15, 6))
    settle[:, 2] = -300.0 * (1 - np.exp(-t))
    f = window_features(np.stack([ramp, settle]))
    peak_at = f[:, FEATURE_NAMES.index("peak_at_force")]
    assert peak_at[0] == 1.0 and peak_at[1] == 1.0  # settling still creeps up to the end
    late = f[:, FEATURE_NAMES.index("late_minus_early_force")]
    assert late[0] > 0.5 > late[1] > 0.0
    slope = f[:, FEATURE_NAMES.index("slope_Fz")]
    np.testing.assert_allclose(slope[0], signed_log(-20.0))


def test_constant_and_zero_windows_give_finite_features():
    f = window_features(np.stack([np.zeros((15, 6)), np.full((15, 6), 63.0)]))
    assert np.all(np.isfinite(f))


def test_features_reject_bad_shapes():
    with pytest.raises(ValueError, match=r"\(n, T>=3, 6\)"):
        window_features(np.zeros((2, 15, 5)))


@pytest.mark.parametrize("kind", sorted(FAST))
def test_each_kind_learns_a_separable_set(kind):
    x_train, y_train = separable_windows(12, seed=1)
    x_test, y_test = separable_windows(6, seed=2)
    model = build(kind, FAST[kind], seed=0).fit(x_train, y_train, CLASSES)
    assert model.classes == CLASSES
    proba = model.predict_proba(x_test)
    assert proba.shape == (len(x_test), 3)
    np.testing.assert_allclose(proba.sum(axis=1), 1.0)
    assert np.mean(model.predict(x_test) == y_test) >= 0.9


@pytest.mark.parametrize("kind", sorted(FAST))
def test_every_kind_has_one_surface_and_round_trips_through_its_state(kind):
    x, y = separable_windows(4, seed=9)
    model = build(kind, FAST[kind], seed=3)
    assert isinstance(model, WindowClassifier) and model.kind == kind and model.classes == ()
    model.fit(x, y, CLASSES)
    arrays, meta = model.state()
    assert meta["kind"] == kind and meta["classes"] == list(CLASSES)
    assert type(model.settings).model_validate(meta["settings"]) == model.settings
    assert all(isinstance(v, np.ndarray) for v in arrays.values())
    assert not any(name.split("/")[-1].startswith("scale") for name in arrays)  # every array has its own name
    again = from_state(arrays, meta)
    assert type(again) is type(model) and again.classes == CLASSES and again.settings == model.settings
    np.testing.assert_array_equal(again.predict_proba(x), model.predict_proba(x))
    np.testing.assert_array_equal(again.predict(x), model.predict(x))


def test_settings_are_checked_and_belong_to_their_kind():
    with pytest.raises(TypeError, match="features_forest takes TreeSettings, got NetSettings"):
        build("features_forest", NetSettings())
    with pytest.raises(ValueError, match="n_trees"):
        TreeSettings(n_trees=0)
    with pytest.raises(ValueError, match="extra"):
        RocketSettings(n_features=840, hidden=(840,))
    with pytest.raises(ValueError, match="lr"):
        NetSettings(lr=float("nan"))
    with pytest.raises(ValueError, match="one hidden size"):
        build("cnn", NetSettings(hidden=(8, 4)))
    with pytest.raises(ValueError, match="unknown model kind 'svm'"):
        build("ensemble", EnsembleSettings(members=("features_forest", "svm")))


def test_tree_depth_is_a_setting():
    x, y = separable_windows(10, seed=4)
    stumps = build("features_forest", TreeSettings(n_trees=5, max_depth=1), seed=0).fit(x, y, CLASSES)
    assert len(stumps.nodes.feature) == 5 * 3  # a root and two leaves per tree


@pytest.mark.parametrize("kind", ["features_mlp", "cnn", "features_forest", "minirocket"])
def test_same_seed_same_model_other_seed_other_model(kind):
    x, y = separable_windows(8, seed=3)
    a = build(kind, FAST[kind], seed=5).fit(x, y, CLASSES).predict_proba(x)
    b = build(kind, FAST[kind], seed=5).fit(x, y, CLASSES).predict_proba(x)
    c = build(kind, FAST[kind], seed=6).fit(x, y, CLASSES).predict_proba(x)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_forest_arrays_predict_as_scikit_learn():
    x, y = separable_windows(10, seed=4)
    x_test, _ = separable_windows(5, seed=5)
    model = build("features_forest", FAST["features_forest"], seed=7).fit(x, y, CLASSES)
    reference = RandomForestClassifier(n_estimators=30, random_state=7, n_jobs=1).fit(window_features(x), y)
    np.testing.assert_allclose(model.predict_proba(x_test), reference.predict_proba(window_features(x_test)), atol=1e-12)


def test_extra_trees_arrays_predict_as_scikit_learn(tmp_path):
    x, y = separable_windows(10, seed=4)
    x_test, _ = separable_windows(5, seed=5)
    model = build("features_extra_trees", FAST["features_extra_trees"], seed=7).fit(x, y, CLASSES)
    reference = ExtraTreesClassifier(n_estimators=30, random_state=7, n_jobs=1).fit(window_features(x), y)
    expected = reference.predict_proba(window_features(x_test))
    np.testing.assert_allclose(model.predict_proba(x_test), expected, atol=1e-12)
    # Pure leaves make probabilities seed-free here; the split thresholds are not.
    again = build("features_extra_trees", FAST["features_extra_trees"], seed=7).fit(x, y, CLASSES)
    other = build("features_extra_trees", FAST["features_extra_trees"], seed=8).fit(x, y, CLASSES)
    np.testing.assert_array_equal(again.nodes.threshold, model.nodes.threshold)
    assert not np.array_equal(other.nodes.threshold[:50], model.nodes.threshold[:50])
    loaded = load_model(save_model(tmp_path / "et.npz", model))
    assert loaded.kind == "features_extra_trees"
    np.testing.assert_allclose(loaded.predict_proba(x_test), expected, atol=1e-12)


def test_ensemble_is_the_mean_of_its_members():
    x, y = separable_windows(8, seed=6)
    members = [build(k, FAST[k], seed=1) for k in ("features_mlp", "features_forest")]
    ensemble = EnsembleClassifier.from_members(members).fit(x, y, CLASSES)
    expected = np.mean([m.predict_proba(x) for m in members], axis=0)
    np.testing.assert_allclose(ensemble.predict_proba(x), expected)
    assert ensemble.classes == CLASSES


def test_labels_must_index_the_classes():
    x, y = separable_windows(4)
    with pytest.raises(ValueError, match="indices into classes"):
        build("features_mlp", FAST["features_mlp"]).fit(x, y + 1, CLASSES)


def test_unknown_kind_names_the_choices():
    with pytest.raises(ValueError, match="features_mlp"):
        build("svm")


def test_untrained_model_refuses_to_predict():
    with pytest.raises(RuntimeError, match="not trained"):
        build("cnn").predict_proba(np.zeros((1, 15, 6)))


@pytest.mark.skipif(default_data_dir() is None, reason="CELLTWIN_UCI_DATA not set")
def test_real_lp_files_give_finite_features():
    for name in ("lp1.data", "lp4.data", "lp5.data"):
        assert np.all(np.isfinite(window_features(read_lp(default_data_dir() / name).windows)))
