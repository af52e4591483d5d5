"""bench/twin_training.py on a tiny synthetic LP1-like set (written here, no real data): the
weighted refit is the registry model when no twin instance enters, the alignment moves the twin
class means onto the real ones, and the script prints both headline figures."""

from __future__ import annotations

import json

import numpy as np
import pytest

import twin_training as tt
from missions.lp_problems import PROBLEMS
from predictor.datasets import LP1_CLASSES, write_lp
from predictor.window import EnsembleClassifier, RidgeReadout, RocketSettings, TreeSettings, build


def lp1_like(n_per_class: int, seed: int, shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(4n, 15, 6) int64 windows of four easy shapes and (4n,) indices into LP1_CLASSES.

    normal: flat; collision: an early Tx spike; fr_collision: Fz falling to the end;
    obstruction: Fz deep from the start. ``shift`` adds a constant to Fz (a domain offset)."""
    rng = np.random.default_rng(seed)
    t = np.arange(15)
    windows, labels = [], []
    for label in range(4):
        for _ in range(n_per_class):
            w = rng.normal(0.0, 2.0, size=(15, 6))
            w[:, 2] += 60.0 + shift
            if label == 1:
                w[rng.integers(0, 3), 3] += rng.uniform(200.0, 400.0)
            elif label == 2:
                w[:, 2] -= rng.uniform(8.0, 12.0) * t
            elif label == 3:
                w[:, 2] -= rng.uniform(250.0, 350.0)
            windows.append(np.rint(w))
            labels.append(label)
    order = rng.permutation(len(labels))
    return np.array(windows)[order].astype(np.int64), np.array(labels)[order]


def small_model(seed: int = 0) -> EnsembleClassifier:
    return EnsembleClassifier.from_members(
        [build("features_extra_trees", TreeSettings(n_trees=20), seed=seed),
         build("minirocket", RocketSettings(n_features=840), seed=seed)], seed=seed)


def test_refit_without_twin_instances_is_the_model_itself():
    x, y = lp1_like(6, seed=0)
    test_x, _ = lp1_like(3, seed=1)
    model = small_model().fit(x, y, LP1_CLASSES)
    cache = tt.FeatureCache(model)
    again = tt.refit(model, cache, [("real", x, y, 1.0)], LP1_CLASSES)
    np.testing.assert_allclose(again.predict_proba(test_x), model.predict_proba(test_x), atol=1e-12)
    rocket = model.members[1]
    ones = RidgeReadout.fit(cache.features(1, "real", x), y, 4, rocket.settings.ridge_alphas, sample_weight=np.ones(len(y)))
    plain = RidgeReadout.fit(cache.features(1, "real", x), y, 4, rocket.settings.ridge_alphas)
    np.testing.assert_allclose(ones.coef, plain.coef, atol=1e-8)


def test_weighted_twin_instances_enter_and_the_real_test_set_is_never_needed():
    x, y = lp1_like(6, seed=0)
    twin_x, twin_y = lp1_like(4, seed=2, shift=15.0)
    model = small_model().fit(x, y, LP1_CLASSES)
    cache = tt.FeatureCache(model)
    for name in ("weight0.3", "correct", "align_mean", "fr_obs"):
        out, used = tt.train_recipe(tt.RECIPES[name], "rocket_extra_trees", 0, model, cache, x, y,
                                    twin_x, twin_y, LP1_CLASSES)
        assert 0 < used <= len(twin_y)
        assert out.predict(x).shape == y.shape
    assert tt.train_recipe(tt.RECIPES["fr_obs"], "rocket_extra_trees", 0, model, cache, x, y, twin_x, twin_y,
                           LP1_CLASSES)[1] == int(np.sum(twin_y >= 2))


def test_alignment_moves_each_twin_class_onto_the_real_one():
    x, y = lp1_like(6, seed=0)
    twin_x, twin_y = lp1_like(4, seed=2, shift=40.0)
    for how, stat in (("mean", lambda w: w.mean((0, 1))), ("baseline", lambda w: w[:, 0].mean(0))):
        moved = tt.align(x, y, twin_x, twin_y, how)
        for c in range(4):
            assert np.abs(stat(moved[twin_y == c]) - stat(x[y == c])).max() <= 0.5  # rounding to counts
    assert tt.align(x, y, twin_x, twin_y, "none") is twin_x


def test_script_prints_real_and_real_plus_twin(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(tt, "fingerprint", lambda root=tt.REPO, module=None: "fixture")  # the cache entry written below
    x, y = lp1_like(5, seed=0)
    write_lp(tmp_path / "lp1.data", x, [LP1_CLASSES[i] for i in y])
    twin_x, twin_y = lp1_like(3, seed=3, shift=10.0)
    cache = tmp_path / "cache"
    cache.mkdir()
    write_lp(cache / "lp1-n12-s4-fixture.data", twin_x, [LP1_CLASSES[i] for i in twin_y])
    out_json = tmp_path / "out.json"
    code = tt.main(["--data", str(tmp_path), "--repeats", "1", "--twin-instances", "12", "--seed", "4",
                    "--model", "features_extra_trees", "--recipes", "weight0.3,rocket_w1", "--cache", str(cache),
                    "--json", str(out_json)])
    assert code == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    assert any(line.startswith("accuracy real: ") and line.endswith("%") for line in lines)
    assert any(line.startswith("accuracy real+twin: ") and line.endswith("%") for line in lines)
    assert "difference (real+twin - real)" in text and "recall real+twin: normal" in text
    result = json.loads(out_json.read_text())
    assert result["headline"] == "weight0.3"
    assert set(result["scores"]) == {"real", "weight0.3", "rocket_w1"}
    assert 0.0 <= result["scores"]["real"]["accuracy_mean"] <= 1.0


def test_unknown_recipe_is_refused(capsys):
    assert tt.main(["--recipes", "nonsense"]) == 2
    assert "unknown recipe" in capsys.readouterr().err


@pytest.mark.parametrize("how", ["sideways"])
def test_unknown_alignment_is_an_error(how):
    x, y = lp1_like(2, seed=0)
    with pytest.raises(ValueError, match="unknown alignment"):
        tt.align(x, y, x, y, how)


class Recorder:
    """A stand-in window model that predicts the first class and keeps every window set it is
    asked to predict (the scoring calls), so a test sees what the test folds held."""

    seen: list[np.ndarray] = []

    def __init__(self, *args, **kwargs) -> None:
        pass

    def fit(self, x, y, classes):
        self.classes = tuple(classes)
        return self

    def predict(self, x):
        Recorder.seen.append(np.asarray(x).copy())
        return np.zeros(len(x), dtype=np.int64)


def test_test_folds_hold_the_real_instances_only(monkeypatch):
    import twin_recipes

    x, y = lp1_like(5, seed=0)
    twin_x, twin_y = lp1_like(3, seed=3)
    twin_x[:, 0, 5] = 999_999  # a mark no real window carries
    Recorder.seen = []
    for module in (tt, twin_recipes):
        monkeypatch.setattr(module, "build_named", lambda name, seed=0: Recorder())
    scores = tt.evaluate(x, y, LP1_CLASSES, twin_x, twin_y, "stand-in", ["plain"], repeats=2, folds=4,
                         log=lambda s: None)
    assert len(Recorder.seen) == 2 * 4 * 2  # every fold: the real-alone model and the recipe's
    assert not any(np.any(w[:, 0, 5] == 999_999) for w in Recorder.seen)
    for repeat in range(2):  # each repeat's test folds are the real windows, each once
        tested = np.concatenate(Recorder.seen[repeat * 8:(repeat + 1) * 8:2])
        assert sorted(map(bytes, tested)) == sorted(map(bytes, x))
    assert all(s.confusion.sum() == 2 * len(y) for s in scores.values())


def lp3_like(seed: int) -> tuple[np.ndarray, list[str]]:
    """LP3-sized classes (the smallest, ``lost``, of 3) of easy shapes."""
    x, y = lp1_like(9, seed=seed)
    classes = PROBLEMS[3].classes
    keep = np.concatenate([np.flatnonzero(y == c)[:n] for c, n in zip(range(4), (9, 6, 6, 3))])
    return x[keep], [classes[i] for i in y[keep]]


def test_another_problem_from_a_twin_file_on_its_own_folds(tmp_path, capsys):
    real_x, real_labels = lp3_like(0)
    write_lp(tmp_path / "lp3.data", real_x, real_labels)
    twin = write_lp(tmp_path / "twin.data", *lp3_like(5))
    out_json = tmp_path / "out.json"
    code = tt.main(["--problem", "3", "--data", str(tmp_path), "--sim", str(twin), "--repeats", "1",
                    "--model", "features_extra_trees", "--recipes", "weight0.3", "--json", str(out_json)])
    assert code == 0, capsys.readouterr().err
    text = capsys.readouterr().out
    assert "RepeatedStratifiedKFold(n_splits=3, n_repeats=1, random_state=0)" in text
    assert "recall real+twin: ok " in text and "lost" in text
    result = json.loads(out_json.read_text())
    assert result["problem"] == 3 and result["folds"] == 3 and result["twin_instances"] == 24
    assert set(result["scores"]["real"]["recall"]) == set(PROBLEMS[3].classes)
    assert code == 0 and tt.main(["--problem", "3", "--data", str(tmp_path), "--real-only", "--repeats", "1",
                                  "--model", "features_extra_trees"]) == 0
    assert "accuracy real: " in capsys.readouterr().out
    assert tt.main(["--problem", "3", "--data", str(tmp_path), "--folds", "4", "--real-only"]) == 2
    assert "--folds 4: the smallest class" in capsys.readouterr().err


def test_a_missing_generator_or_a_file_of_another_problem_is_told(tmp_path, capsys, monkeypatch):
    write_lp(tmp_path / "lp2.data", *lp3_like(0))  # LP3's classes in an LP2 file
    assert tt.main(["--problem", "2", "--data", str(tmp_path), "--real-only"]) == 2
    assert "class 'ok' is not a class of LP2" in capsys.readouterr().err
    write_lp(tmp_path / "lp3.data", *lp3_like(0))
    monkeypatch.setitem(tt.GENERATORS, 3, "missions.no_such_generator")
    assert tt.main(["--problem", "3", "--data", str(tmp_path)]) == 2
    assert "missions.no_such_generator (the twin's generator of LP3) is not in this checkout; pass --sim FILE" \
        in capsys.readouterr().err
