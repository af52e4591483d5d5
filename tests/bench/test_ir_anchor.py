"""bench/ir_anchor.py's pieces on small arrays: the independent faults of protocol (b), the split
by episode, the kinds of the persistent faults, the anchor's Kalman filter and its features."""

from __future__ import annotations

import numpy as np
import pytest

import ir_anchor as bench
from common.errors import UserError
from faults import fault_kinds


def readings(episodes: int = 40, length: int = 60, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Healthy-looking counts: a slow ramp per sensor plus noise, whole counts."""
    rng = np.random.default_rng(seed)
    t = np.arange(length)[:, None]
    runs = [np.round(60 + 3 * t * (j + 1) / length + rng.normal(0, 3, (length, 8))) for j in range(episodes)]
    return np.concatenate(runs), np.repeat(np.arange(episodes), length)


def test_independent_faults_follow_the_anchors_model():
    true, episode = readings()
    observed, kind = bench.inject_independent(true, episode, np.random.default_rng(3))
    rows = kind.any(axis=1)
    assert abs(rows.mean() - bench.RATE) < 0.03
    assert not kind[:, 6:].any()  # only the six front sensors
    assert set(np.unique(kind[rows].astype(bool).sum(axis=1))) == {1, 2, 3}
    names = {name: code for code, name in enumerate(bench.KINDS, start=1)}
    assert np.all(observed[kind == names["covered_white"]] == 1023)
    assert np.all(observed[kind == names["dead"]] == 0)
    black = observed[kind == names["covered_black"]]
    assert abs(black.mean() - 60) < 2 and black.min() > 30
    random = observed[kind == names["replace"]]
    assert np.all(random == np.floor(random)) and random.max() > 900 and random.min() < 100
    spike = kind == names["spike"]
    step, inside = np.abs(observed - true)[spike], (observed[spike] > 0) & (observed[spike] < 1023)
    assert np.all((step[inside] >= 300) & (step[inside] <= 800)) and inside.sum() > 10
    assert np.all(np.isin(observed[spike][~inside], (0, 1023)))  # the others clipped into the range
    assert np.all(observed == np.round(observed))  # whole counts, as the device reads
    assert np.all(observed[kind == 0] == true[kind == 0])
    # a stuck value is the sensor's own true reading 10..40 readings before, in its episode
    start = np.searchsorted(episode, episode)
    for i, j in zip(*np.nonzero(kind == names["stuck"])):
        earlier = true[max(i - 40, start[i]):max(i - 9, start[i] + 1), j]
        assert observed[i, j] in earlier
    again, _ = bench.inject_independent(true, episode, np.random.default_rng(3))
    assert np.array_equal(observed, again)


def test_split_by_episode():
    _, episode = readings(episodes=30, length=5)
    parts = bench.split_episodes(episode)
    counts = [np.unique(episode[parts[p]]).size for p in ("train", "validation", "test")]
    assert counts == [18, 4, 8]
    assert not (parts["train"] & parts["test"]).any() and sum(m.sum() for m in parts.values()) == len(episode)
    with pytest.raises(UserError, match="--episodes"):
        bench.split_episodes(np.repeat(np.arange(3), 5))


def test_covered_values_split_into_white_and_black():
    kinds = list(fault_kinds())
    covered, dead = kinds.index("covered"), kinds.index("dead")
    d = {"fault_kinds": np.array(kinds), "fault": np.array([[covered, covered, dead, 0]]), "failed": np.array([[True, True, True, False]]),
         "observed": np.array([[1020.0, 62.0, 0.0, 70.0]])}
    codes = bench.persistent_kinds(d)
    assert [bench.KINDS[c - 1] if c else "none" for c in codes[0]] == ["covered_white", "covered_black", "dead", "none"]


def test_kalman_refuses_an_outlier_and_takes_a_lasting_step_in():
    z = np.full((40, 8), 100.0)
    z[10, 0] = 600.0  # one outlier
    z[20:, 1] = 400.0  # a step that stays
    _, res = bench.kalman_track(z, np.zeros(40, dtype=int))
    assert res[10, 0] > bench.KALMAN_GATE and abs(res[11, 0]) < 0.5  # the level was held through it
    assert np.all(res[20:20 + bench.KALMAN_HOLD + 1, 1] > bench.KALMAN_GATE)
    assert abs(res[-1, 1]) < 1.0  # taken in after the hold


def test_features_start_afresh_at_each_episode():
    z = np.arange(4 * 8, dtype=float).reshape(4, 8) * 10
    x = bench.anchor_features(z, np.array([0, 0, 1, 1])).reshape(4, 8, len(bench.FEATURES))
    col = {name: k for k, name in enumerate(bench.FEATURES)}
    assert np.array_equal(x[2, :, col["previous"]], z[2])  # no reading of the episode before
    assert np.array_equal(x[3, :, col["previous"]], z[2]) and np.array_equal(x[3, :, col["previous_2"]], z[2])
    assert np.all(x[2, :, col["kalman_residual_previous"]] == 0)
    assert np.array_equal(x[1, :, col["sensor"]], np.arange(8))
