"""MiniRocket / MultiRocket: the transform against a direct convolution, the published sizes,
pooling operators, learning, determinism and the plain-array model file."""

from __future__ import annotations

import numpy as np
import pytest

from _window_data import CLASSES, separable_windows
from predictor.modelio import ModelFormatError, load_model, save_model
from predictor.rocket import KERNEL_INDICES, RocketParameters, _pool, fit_rocket, rocket_transform
from predictor.window import EnsembleClassifier, RocketSettings, TreeSettings, build

SMALL = {
    "minirocket": RocketSettings(n_features=840),
    "multirocket": RocketSettings(n_features=2688),
}


def _direct_output(window: np.ndarray, kernel: int, dilation: int, channels: np.ndarray) -> np.ndarray:
    """(T,) the kernel's zero-padded convolution, summed over ``channels``, computed tap by tap."""
    weights = np.full(9, -1.0)
    weights[KERNEL_INDICES[kernel]] = 2.0
    t_len = window.shape[0]
    out = np.zeros(t_len)
    for t in range(t_len):
        for j in range(9):
            s = t + (j - 4) * dilation
            if 0 <= s < t_len:
                out[t] += weights[j] * window[s, channels].sum()
    return out


def test_published_sizes_for_a_15_sample_window():
    x, _ = separable_windows(4, seed=0)
    p = fit_rocket(x, np.random.default_rng(0))
    assert list(p.dilations) == [1] and list(p.features_per_dilation) == [119]
    assert len(KERNEL_INDICES) == 84 and p.n_features == 84 * 119 == 9996
    assert p.channel_counts.min() >= 1 and p.channel_counts.max() <= 6
    features = rocket_transform(x, p)
    assert features.shape == (len(x), 9996)
    assert features.min() >= 0.0 and features.max() <= 1.0
    multi = fit_rocket(x, np.random.default_rng(0), n_features=6250, poolings=4)
    assert multi.n_features == 84 * 74 * 4


def test_longer_series_get_several_dilations():
    x = np.random.default_rng(1).normal(size=(5, 100, 6))
    p = fit_rocket(x, np.random.default_rng(0))
    assert p.dilations[0] == 1 and p.dilations[-1] == 12 and len(p.dilations) > 5
    assert p.features_per_dilation.sum() == 119


def test_features_match_a_direct_convolution():
    x, _ = separable_windows(3, seed=2)
    x = x.astype(float)
    p = fit_rocket(x, np.random.default_rng(3))
    features = rocket_transform(x, p)
    starts = np.concatenate([[0], np.cumsum(p.channel_counts)])
    for kernel in (0, 1, 47, 83):  # even kernels pool the padded output, odd ones the valid part
        channels = p.channel_indices[starts[kernel] : starts[kernel + 1]]
        biases = p.biases[kernel * 119 : (kernel + 1) * 119]
        for i in range(len(x)):
            out = _direct_output(x[i], kernel, 1, channels)
            if kernel % 2 == 1:
                out = out[4:-4]
            expected = (out[None, :] > biases[:, None]).mean(axis=1)
            np.testing.assert_allclose(features[i, kernel * 119 : (kernel + 1) * 119], expected)


def test_biases_are_quantiles_of_training_outputs():
    x, _ = separable_windows(3, seed=4)
    p = fit_rocket(x, np.random.default_rng(5))
    features = rocket_transform(x, p)
    # Each bias is a quantile of some training window's output: on the training set no
    # (kernel, bias) feature is constant 0 across all windows for padded kernels.
    padded = np.concatenate([np.arange(k * 119, (k + 1) * 119) for k in range(0, 84, 2)])
    assert np.all(features[:, padded].max(axis=0) > 0.0)


def test_pooling_operators_on_a_known_output():
    output = np.array([[1.0, 3.0, 3.0, -1.0, 5.0, 0.0]])
    f = _pool(output, np.array([2.0, 10.0]), poolings=4)
    ppv, mpv, mipv, lspv = f[0, [0, 1]], f[0, [2, 3]], f[0, [4, 5]], f[0, [6, 7]]
    np.testing.assert_allclose(ppv, [3 / 6, 0.0])
    np.testing.assert_allclose(mpv, [(1 + 1 + 3) / 3, 0.0])
    np.testing.assert_allclose(mipv, [(1 + 2 + 4) / 3 / 6, -1.0])
    np.testing.assert_allclose(lspv, [2 / 6, 0.0])


def test_transform_is_deterministic_by_seed():
    x, _ = separable_windows(4, seed=6)
    a = fit_rocket(x, np.random.default_rng(7))
    b = fit_rocket(x, np.random.default_rng(7))
    c = fit_rocket(x, np.random.default_rng(8))
    np.testing.assert_array_equal(a.biases, b.biases)
    np.testing.assert_array_equal(a.channel_indices, b.channel_indices)
    assert not np.array_equal(a.channel_indices, c.channel_indices) or not np.array_equal(a.biases, c.biases)


def test_too_short_windows_are_refused():
    with pytest.raises(ValueError, match="at least 9 samples"):
        fit_rocket(np.zeros((2, 8, 6)), np.random.default_rng(0))


def test_parameters_check_names_the_problem():
    x, _ = separable_windows(2, seed=0)
    p = fit_rocket(x, np.random.default_rng(0), n_features=840)
    bad = RocketParameters(p.dilations, p.features_per_dilation, p.channel_counts, p.channel_indices + 6, p.biases)
    with pytest.raises(ValueError, match="channel_indices outside"):
        rocket_transform(x, bad)


@pytest.mark.parametrize("kind", sorted(SMALL))
def test_learns_a_separable_set_with_two_or_three_classes(kind):
    x_train, y_train = separable_windows(12, seed=1)
    x_test, y_test = separable_windows(6, seed=2)
    model = build(kind, SMALL[kind], seed=0).fit(x_train, y_train, CLASSES)
    assert np.mean(model.predict(x_test) == y_test) >= 0.9
    np.testing.assert_allclose(model.predict_proba(x_test).sum(axis=1), 1.0)
    keep_train, keep_test = y_train < 2, y_test < 2  # two classes seen: scikit-learn's single-row case
    two = build(kind, SMALL[kind], seed=0).fit(x_train[keep_train], y_train[keep_train], CLASSES)
    assert np.mean(two.predict(x_test[keep_test]) == y_test[keep_test]) >= 0.9
    assert np.all(two.predict(x_test) < 2)  # the unseen class is never chosen here


@pytest.mark.parametrize("kind", sorted(SMALL))
def test_save_load_round_trip(tmp_path, kind):
    x, y = separable_windows(8, seed=3)
    model = build(kind, SMALL[kind], seed=4).fit(x, y, CLASSES)
    path = save_model(tmp_path / f"{kind}.npz", model)
    loaded = load_model(path)
    assert loaded.kind == kind and loaded.classes == CLASSES
    np.testing.assert_array_equal(loaded.predict_proba(x), model.predict_proba(x))


def test_a_corrupt_rocket_file_is_refused(tmp_path):
    x, y = separable_windows(6, seed=5)
    model = build("minirocket", SMALL["minirocket"], seed=0).fit(x, y, CLASSES)
    model.params[0] = RocketParameters(
        model.params[0].dilations,
        model.params[0].features_per_dilation,
        model.params[0].channel_counts,
        model.params[0].channel_indices,
        model.params[0].biases[:-1],
    )
    path = save_model(tmp_path / "bad.npz", model)
    with pytest.raises(ModelFormatError, match="rocket0: biases length"):
        load_model(path)


def test_rocket_and_trees_ensemble_round_trip(tmp_path):
    x, y = separable_windows(8, seed=6)
    trees = TreeSettings(n_trees=20)
    model = EnsembleClassifier.from_members(
        [build("features_extra_trees", trees, seed=1), build("multirocket", SMALL["multirocket"], seed=1)]
    ).fit(x, y, CLASSES)
    loaded = load_model(save_model(tmp_path / "pair.npz", model))
    assert [m.kind for m in loaded.members] == ["features_extra_trees", "multirocket"]
    np.testing.assert_allclose(loaded.predict_proba(x), model.predict_proba(x), atol=1e-12)
