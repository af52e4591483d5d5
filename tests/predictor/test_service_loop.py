"""The service in the loop of a mission, in each mode, with figures from the Twin's records."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import IR, WHEEL_CMD
from missions.cli_service import report_lines
from missions.evaluation import evaluate
from missions.files import bundled
from missions.runner import load_mission, run_mission

@pytest.fixture(scope="module")
def runs():
    mission = load_mission(bundled("service_ir"))
    return {mode: evaluate(mission, mode=mode, arrays=True) for mode in ("off", "flag", "mask")}


def stage(r, stream, key):
    return r["arrays"][stream][key]


def test_off_flags_nothing_and_changes_nothing(runs):
    r = runs["off"]
    assert r["status"] == "completed"
    assert not stage(r, IR.name, "flags").any() and not stage(r, WHEEL_CMD.name, "flags").any()
    assert np.array_equal(stage(r, IR.name, "masked"), stage(r, IR.name, "observed"))
    assert r["ir"]["failed"] > 50 and r["wheel"]["failed"] > 20  # the mission does fail values
    assert r["ir"]["recall"] == 0.0


def test_flag_watches_but_the_raw_values_go_on(runs):
    r = runs["flag"]
    flags = stage(r, IR.name, "flags")
    assert flags.any()
    assert np.array_equal(stage(r, IR.name, "masked"), stage(r, IR.name, "observed"))
    assert r["wheel"]["recall"] == 1.0 and r["wheel"]["false_alarm"] == 0.0
    assert r["ir"]["recall"] > 0.6 and r["ir"]["false_alarm"] < 0.05


def test_mask_replaces_failed_values_and_commands(runs):
    r = runs["mask"]
    assert r["status"] == "completed"
    flags, masked, observed = (stage(r, IR.name, s) for s in ("flags", "masked", "observed"))
    assert np.array_equal(masked[~flags], observed[~flags])
    assert (masked[flags] != observed[flags]).mean() > 0.9
    assert np.isfinite(masked).all()
    w = r["wheel"]
    assert w["recall"] == 1.0 and w["false_alarm"] == 0.0
    wm, wd = stage(r, WHEEL_CMD.name, "masked"), stage(r, WHEEL_CMD.name, "true")
    assert np.allclose(wm, np.clip(wd, -127, 127))  # every command the motors got is the planner's
    assert r["ir"]["recall"] > 0.6 and r["side_masked"]["readings"] > 20
    lines = report_lines(r)
    assert lines[0].startswith("mission service_ir seed 11 mode mask")


def test_the_bundled_mission_runs_from_the_runner():
    mission = load_mission(bundled("service_ir"))
    summary = run_mission(mission.model_copy(update={"max_duration_s": 1.0}))
    assert summary.ticks == 240 and summary.faults


class Obstruction:
    """A grasp classifier that reads every window as an obstruction."""

    classes = ("normal", "collision", "fr_collision", "obstruction")

    def predict_proba(self, windows):
        return np.tile([0.1, 0.1, 0.1, 0.7], (len(windows), 1))


def test_a_campaign_reports_grasp_accuracy_and_confusion_from_the_services_pairing():
    from predictor.service import PredictorService

    mission = load_mission(bundled("grasp_campaign"))
    service = PredictorService()
    service.set_classifier(Obstruction())
    g = evaluate(mission, mode="mask", service=service)["grasp"]
    m = np.array(g["confusion"])
    assert g["classes"] == list(Obstruction.classes) and g["judged"] == g["staged"] == 8
    # rows: the staged classes, two of each; columns: "obstruction" where a verdict of the approach
    # came, "normal" where none (a verdict from after an outcome is no approach's)
    assert m.sum(axis=1).tolist() == [2, 2, 2, 2] and m[:, 1:3].sum() == 0
    assert 6 <= m[:, 3].sum() <= g["verdicts"]
    assert g["accuracy"] == pytest.approx((m[0, 0] + m[3, 3]) / 8)
    assert any(line.startswith(f"  grasp accuracy {100 * g['accuracy']:.2f}% of 8") for line in report_lines(
        {"mission": "c", "seed": 0, "mode": "mask", "status": "completed", "ticks": 1, "grasp": g}))
