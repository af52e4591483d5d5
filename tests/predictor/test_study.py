"""Data preparation of the study: scaling, corruption, splits, votes; models; one run's determinism."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from predictor.datasets import LPDataset
from predictor.models import MLP, Elman, init_elman, init_mlp
from predictor.study.data import (
    MinMaxScaler,
    Samples,
    corrupt,
    majority_vote,
    split_by_instance,
    split_by_sample,
)
from predictor.study.sweep import Run, StudyConfig, iter_runs, run_one
from predictor.trainers import get_flat
from predictor.trainers.flat import FlatMLP

CLASSES = ("normal", "collision", "fr_collision", "obstruction")


def _dataset(per_class: int = 4, seed: int = 0) -> LPDataset:
    rng = np.random.default_rng(seed)
    labels = [c for c in CLASSES for _ in range(per_class)]
    base = {c: rng.integers(-50, 50, size=6) for c in CLASSES}
    windows = np.stack([base[c] + rng.integers(-5, 6, size=(15, 6)) for c in labels])
    return LPDataset(windows.astype(np.int64), tuple(labels), "fixture")


def test_samples_flatten_instances_in_order() -> None:
    data = _dataset()
    s = Samples.of(data)
    assert s.X.shape == (len(data) * 15, 6)
    np.testing.assert_array_equal(s.X[15:30], data.windows[1])
    assert np.all(s.instance[15:30] == 1) and list(s.step[15:30]) == list(range(15))
    np.testing.assert_array_equal(s.instance_labels, data.y)


def test_scaler_maps_the_training_range_onto_minus_one_one() -> None:
    rng = np.random.default_rng(1)
    X = rng.uniform(-300, 700, (50, 6))
    X[:, 3] = 7.0  # a constant channel
    scaled = MinMaxScaler.fit(X).transform(X)
    np.testing.assert_allclose(scaled[:, [0, 1, 2, 4, 5]].min(axis=0), -1.0)
    np.testing.assert_allclose(scaled[:, [0, 1, 2, 4, 5]].max(axis=0), 1.0)
    assert np.all(scaled[:, 3] == 0.0)
    outside = MinMaxScaler.fit(X[:10]).transform(X)
    assert outside.min() < -1.0 or outside.max() > 1.0  # test rows may fall outside


@pytest.mark.parametrize("rate", [0.0, 0.01, 0.03])
def test_corruption_replaces_the_stated_fraction_within_the_channel_range(rate: float) -> None:
    X = Samples.of(_dataset(per_class=6)).X
    bad, mask = corrupt(X, rate, np.random.default_rng(2))
    assert mask.sum() == round(rate * X.size)
    assert np.all(bad[~mask] == X[~mask])
    assert np.all(bad >= X.min(axis=0)) and np.all(bad <= X.max(axis=0))
    assert np.all(bad == np.round(bad))  # integer counts, like the sensor's


def test_corruption_is_deterministic_by_seed() -> None:
    X = Samples.of(_dataset()).X
    a, ma = corrupt(X, 0.03, np.random.default_rng(3))
    b, mb = corrupt(X, 0.03, np.random.default_rng(3))
    c, mc = corrupt(X, 0.03, np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ma, mb)
    assert not np.array_equal(ma, mc)
    with pytest.raises(ValueError, match="rate"):
        corrupt(X, 1.5, np.random.default_rng(0))


def test_sample_split_is_a_partition_of_the_stated_size() -> None:
    split = split_by_sample(1320, 0.3, np.random.default_rng(5))
    assert len(split.test) == 396 and len(split.train) == 924
    assert len(np.intersect1d(split.train, split.test)) == 0
    np.testing.assert_array_equal(np.sort(np.concatenate([split.train, split.test])), np.arange(1320))


def test_instance_split_never_shares_an_instance_and_is_stratified() -> None:
    s = Samples.of(_dataset(per_class=10))
    for seed in range(5):
        split = split_by_instance(s, 0.3, np.random.default_rng(seed))
        train_inst, test_inst = set(s.instance[split.train]), set(s.instance[split.test])
        assert not train_inst & test_inst
        assert len(split.train) + len(split.test) == len(s.X)
        test_labels = s.instance_labels[sorted(test_inst)]
        assert np.bincount(test_labels, minlength=4).tolist() == [3, 3, 3, 3]


def test_majority_vote_breaks_ties_by_summed_output() -> None:
    pred = np.array([0, 0, 1, 2, 2, 1, 1])
    scores = np.array([[0.9, 0, 0], [0.8, 0, 0], [0, 0.9, 0], [0, 0, 0.6], [0, 0, 0.6], [0, 0.7, 0], [0, 0.7, 0]])
    groups, vote = majority_vote(pred, scores, np.array([0, 0, 0, 1, 1, 1, 1]))
    assert groups.tolist() == [0, 1]
    assert vote.tolist() == [0, 1]  # group 1: two votes each for 1 and 2; class 1 has the larger sum (1.4 > 1.2)


def test_mlp_layout_matches_the_flat_view() -> None:
    model = init_mlp(MLP(6, [5, 3], 4), np.random.default_rng(6))
    assert [tuple(p.shape) for p in model.parameters()] == [(5, 6), (5,), (3, 5), (3,), (4, 3), (4,)]
    X = np.random.default_rng(7).uniform(-1, 1, (9, 6))
    with torch.no_grad():
        expected = model(torch.as_tensor(X)).numpy()
    np.testing.assert_allclose(FlatMLP.of(model).predict(get_flat(model), X), expected, atol=1e-12)
    with pytest.raises(ValueError, match="output"):
        MLP(6, [2], 4, output="relu")


def test_nguyen_widrow_spreads_the_first_layer_over_the_input_range() -> None:
    model = init_mlp(MLP(6, [10], 4), np.random.default_rng(8))
    W = model.layers[0].weight.detach().numpy()
    np.testing.assert_allclose(np.linalg.norm(W, axis=1), 4.0 * 0.7 * 10 ** (1 / 6), rtol=1e-12)
    out = model.layers[1].weight.detach().numpy()
    assert np.all(np.abs(out) <= 1.0)


def test_elman_carries_context_across_time_steps() -> None:
    model = init_elman(Elman(6, 4, 3), np.random.default_rng(9))
    x = torch.zeros(2, 5, 6, dtype=torch.float64)
    x[0, 0] = 1.0  # an input at t=0 only
    with torch.no_grad():
        y = model(x)
    assert y.shape == (2, 5, 3)
    assert not torch.allclose(y[0, 3], y[1, 3])  # still felt three steps later, through the context


def test_a_run_is_deterministic_and_records_its_scores() -> None:
    samples = Samples.of(_dataset())
    config = StudyConfig(repeats=1, max_iter=10)
    run = Run("instance", 0, "scg", (3,))
    a, b = run_one(samples, config, run), run_one(samples, config, run)
    a.pop("seconds"), b.pop("seconds")
    assert a == b
    assert 0.0 <= a["rate"] <= 100.0 and 0.0 <= a["rate_instance"] <= 100.0
    assert a["n_params"] == 6 * 3 + 3 + 3 * 4 + 4
    other = run_one(samples, StudyConfig(repeats=1, max_iter=10, seed=1), run)
    assert other["corruption_rate"] != a["corruption_rate"]


def test_the_study_enumerates_every_cell() -> None:
    config = StudyConfig(repeats=3, architectures=((2,), (3, 2)), repeats_by_method={"lm": 1}, elman_architectures=((2,),))
    runs = list(iter_runs(config))
    per_method = {m: sum(r.method == m for r in runs) for m in ("lm", "br", "rp", "bpnet", "elman")}
    assert per_method == {"lm": 1 * 2 * 2, "br": 3 * 2 * 2, "rp": 3 * 2 * 2, "bpnet": 3 * 2 * 2, "elman": 3 * 2 * 1}
    with pytest.raises(ValueError, match="split"):
        StudyConfig(splits=("sample", "bogus"))
