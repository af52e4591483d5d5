"""IR detection at the bench's level: a localised mission run within the targets (from the shipped
warm start, as a user gets it), the map's part in it, what the warm start does without the map,
and the readings that fail whatever the classifier scores."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import IR
from missions.evaluation import evaluate
from missions.files import bundled
from missions.runner import load_mission
from missions.schema import Mission
from predictor.service import PredictorService
from predictor.service.ir_features import F, certain

IR_NS = round(IR.period_ms * 1_000_000)


def localised(seed: int, localise: bool = True, model: str | None = "default") -> Mission:
    data = load_mission(bundled("obstacle_detection")).model_dump()
    data["seed"] = seed
    data["agv"]["localise"] = localise
    data["predictor"]["params"] = {**data["predictor"]["params"], "model": model}
    return Mission.model_validate(data)


@pytest.fixture(scope="module")
def with_map():
    # obstacle_detection at a seed neither the bench nor the tuning uses: 20 s, about 2 s of wall
    return evaluate(localised(41), mode="mask")["ir"]


def test_localised_runs_find_the_failed_ir_values_within_the_false_alarm_budget(with_map):
    # the budget is a rate over runs, as the targets pool them: three seeds neither the bench nor
    # the tuning uses (one run's 1,200 clean values hold 6 false alarms at 0.5 %)
    runs = [with_map] + [evaluate(localised(seed), mode="mask")["ir"] for seed in (42, 43)]
    detectable = sum(r["detectable"] for r in runs)
    found = sum(round(r["recall"] * r["detectable"]) for r in runs)
    clean = sum(r["values"] - r["failed"] for r in runs)
    false = sum(round(r["false_alarm"] * (r["values"] - r["failed"])) for r in runs)
    assert detectable > 300
    assert found / detectable >= 0.98, runs
    assert false / clean <= 0.005, runs


def test_the_map_is_what_finds_them(with_map):
    # the same run without the AGV's localisation: the stream's history and the ring alone
    without = evaluate(localised(41, localise=False), mode="mask")["ir"]
    assert without["recall"] < with_map["recall"] - 0.05, (without, with_map)


def test_the_warm_start_halves_the_no_map_false_alarms_of_a_cold_start():
    # the same run without the map, from the shipped model and from nothing: before its
    # classifier has trained, a cold start flags healthy far readings by its rules alone
    warm = evaluate(localised(41, localise=False), mode="mask")["ir"]
    cold = evaluate(localised(41, localise=False, model=None), mode="mask")["ir"]
    assert warm["false_alarm"] <= 0.5 * cold["false_alarm"], (warm, cold)
    assert warm["recall"] >= cold["recall"] - 0.02, (warm, cold)


def test_dead_and_white_cover_readings_fail_whatever_the_classifier_scores():
    service = PredictorService({"streams": [IR.name]})
    watcher = service.watcher(IR.name)
    net = watcher.learner.net
    net.trained = True
    net.proba = lambda x: np.zeros(len(x))  # a classifier that flags nothing
    rng = np.random.default_rng(3)
    for k in range(30):
        service.observe(IR.name, k * IR_NS, np.round(60 + 4 * rng.standard_normal(8)))
    reading = np.round(60 + 4 * rng.standard_normal(8))
    reading[1], reading[3] = 0.0, 1021.0  # sensor 1 dead, sensor 3 under a white cover
    v = service.observe(IR.name, 30 * IR_NS, reading)
    assert v.failed[1] and v.failed[3]
    assert not v.failed[[0, 2, 4, 5, 6, 7]].any()
    x = watcher.last_x
    assert certain(x)[[1, 3]].all() and x[1, F.above_floor] < 0


def test_a_healthy_far_ring_is_not_certain_to_have_failed():
    service = PredictorService({"streams": [IR.name]})
    rng = np.random.default_rng(4)
    flagged = 0
    for k in range(400):
        v = service.observe(IR.name, k * IR_NS, np.round(55 + 4 * rng.standard_normal(8)))
        flagged += int(certain(service.watcher(IR.name).last_x).sum())
    assert flagged == 0
