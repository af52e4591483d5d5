"""The bundled mission library: obstacle_detection, shift and grasp_campaign load, run, and do
what they are for (faults counted by kind, the obstacle's side in the IR readings, one grasp
event per staged approach with its drawn label)."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from common.errors import ConfigError
from common.streams import ENCODERS, FAULT_EVENTS, GRASP_EVENTS, IR, WHEEL_CMD, WRENCH
from faults import fault_kinds
from faults.grasp_scenarios import LP1_LABELS
from logs.export import export_lp
from logs.reader import open_log
from missions.files import bundled
from missions.runner import load_mission, run_mission
from missions.schema import LogSection
from predictor.datasets import read_lp

FRONT = {0, 1, 2, 3, 4, 5}
LEFT, RIGHT = (0, 1), (4, 5)
"""IR sensors looking to the robot's left and right (K-Team order)."""


class Recorder:
    """A sink keeping the values of the topics it is given and every event."""

    def __init__(self, *topics: str) -> None:
        self.topics = set(topics)
        self.values: dict[str, list[tuple[int, np.ndarray]]] = {t: [] for t in topics}
        self.events = []

    def open(self, run) -> None:
        pass

    def write(self, topic, t_ns, value) -> None:
        if topic in self.topics:
            self.values[topic].append((t_ns, np.array(value, dtype=float)))

    def event(self, event) -> None:
        self.events.append(event)

    def close(self, status) -> None:
        pass

    def series(self, topic: str) -> tuple[np.ndarray, np.ndarray]:
        rows = self.values[topic]
        return np.array([t for t, _ in rows]), np.array([v for _, v in rows])

    def starts(self):
        return [e for e in self.events if e.topic == FAULT_EVENTS and e.kind == "fault_start"]


def _run(name: str, *topics: str, **kwargs):
    mission = load_mission(bundled(name))
    recorder = Recorder(*topics)
    kept = {}

    def keep(twin, summary):
        kept["twin"] = twin
        kept["service_report"] = twin.masker.report() if hasattr(twin.masker, "report") else None

    summary = run_mission(mission, sink=recorder, before_close=keep, **kwargs)
    return mission, summary, recorder, kept


def test_obstacle_detection_left_near_then_right_far_with_failed_front_sensors():
    mission, summary, rec, _ = _run("obstacle_detection", IR.topic("true"), IR.topic("masked"))
    assert summary.completed and summary.sim_time_s <= 20
    assert (mission.predictor.masker, mission.predictor.mode) == ("service", "mask")
    # faults counted by kind, only the dissertation's kinds, each on 1 to 3 of the six front sensors
    assert set(summary.faults) == {"covered", "replace", "dead", "stuck"}, summary.faults
    starts = rec.starts()
    assert sum(summary.faults.values()) == len(starts) > 0
    assert Counter(e.data["fault"] for e in starts) == Counter(summary.faults)
    for e in starts:
        assert e.data["stream"] == IR.name and 1 <= len(e.data["indices"]) <= 3 and set(e.data["indices"]) <= FRONT
    assert len({tuple(e.data["indices"]) for e in starts}) > 1, "the failed sensors are drawn at random"

    # the obstacle's side in the healthy readings: the left one first, near (strong), the right one later, far
    t, true = rec.series(IR.topic("true"))
    i_left, i_right = int(np.argmax(true[:, 0])), int(np.argmax(true[:, 5]))
    assert t[i_left] < t[i_right]
    assert true[i_left, LEFT].max() > true[i_left, RIGHT].max() + 200
    assert true[i_right, RIGHT].max() > true[i_right, LEFT].max() + 50
    assert true[i_left, 0] > 2 * true[i_right, 5], "the near obstacle reads stronger than the far one"
    # and in what the controllers get after masking, around each pass (±0.25 s)
    tm, masked = rec.series(IR.topic("masked"))
    for i, near, far in ((i_left, LEFT, RIGHT), (i_right, RIGHT, LEFT)):
        around = np.abs(tm - t[i]) <= 250_000_000
        assert masked[around][:, near].max() > masked[around][:, far].max(), (near, masked[around])


def test_shift_arm_and_agv_every_fault_kind_masked_and_learned():
    mission, summary, rec, kept = _run("shift", WHEEL_CMD.topic("true"), WHEEL_CMD.topic("masked"))
    assert summary.completed and summary.sim_time_s <= 20
    assert set(summary.units) == {"arm", "agv"}
    assert summary.units["arm"]["grasps_made"] == summary.units["arm"]["approaches"] == 2
    section = mission.predictor
    assert (section.masker, section.mode, section.learn) == ("service", "mask", True)
    # every fault kind occurred, each on the streams it was meant for
    assert set(summary.faults) == set(fault_kinds()) - {"none"}, summary.faults
    on = {}
    for e in rec.starts():
        on.setdefault(e.data["stream"], set()).add(e.data["fault"])
    assert on[IR.name] == set(fault_kinds()) - {"none", "sign_flip"}
    assert on[WHEEL_CMD.name] == set(fault_kinds()) - {"none", "covered"}
    assert on[ENCODERS.name] == {"spike", "replace", "dropout"}
    assert on[WRENCH.name] == set(fault_kinds()) - {"none", "covered"}
    # the service replaced every failed wheel command with the planner's, and learned from the truth
    _, desired = rec.series(WHEEL_CMD.topic("true"))
    _, masked = rec.series(WHEEL_CMD.topic("masked"))
    np.testing.assert_array_equal(masked, np.clip(desired, WHEEL_CMD.low, WHEEL_CMD.high))
    report = kept["service_report"]
    assert report[IR.name]["tp"] > 0 and report[WHEEL_CMD.name]["tp"] > 0, report


def test_grasp_campaign_one_event_per_approach_with_its_label(tmp_path):
    mission = load_mission(bundled("grasp_campaign"))
    path = tmp_path / "campaign.mcap"
    mission = mission.model_copy(update={"log": LogSection(sink="mcap", path=str(path))})
    rec, kept = Recorder(), {}
    summary = run_mission(mission, sink=rec, before_close=lambda twin, s: kept.update(
        classes=list(twin.units[0].skill.classes), grasps=list(twin.masker.outcomes)))
    assert summary.completed and summary.sim_time_s <= 20
    spec = mission.campaign
    events = [e for e in rec.events if e.topic == GRASP_EVENTS]
    assert len(events) == spec.approaches
    # the labels drawn, in the drawn order, in the mix's proportions
    drawn = [LP1_LABELS[name] for name in kept["classes"]]
    assert [e.data["label"] for e in events] == drawn
    assert Counter(drawn) == {LP1_LABELS[n]: c for n, c in spec.mix.items()}
    assert [e.data["approach"] for e in events] == list(range(spec.approaches))
    for e in events:
        assert np.asarray(e.data["window"]).shape == (15, 6)
    # a campaign does not draw again: a staged failure that did not happen (an object that broke
    # between two readings) is reported as such, and the summary counts the others
    as_staged = sum(e.data["detected"] == (e.data["scenario"] != "normal") for e in events)
    assert as_staged >= spec.approaches - 2, [e.data["detected"] for e in events]
    times = [e.t_ns for e in events]
    assert times == sorted(times) and len(set(times)) == len(times)
    assert summary.units["campaign"]["as_staged"] == as_staged
    line = next(line for line in summary.lines() if line.startswith("campaign     8 of 8 approaches"))
    assert f"agreed with the staged outcome on {as_staged} of 8" in line and "; 8 gave an F/T window" in line, line
    # the service got each staged class as feedback; the log's windows export as an LP file
    assert [staged for _, staged in kept["grasps"]] == drawn
    n, counts = export_lp(open_log(path), tmp_path / "campaign.data")
    assert n == spec.approaches and counts == dict(Counter(drawn))
    data = read_lp(tmp_path / "campaign.data")
    assert list(data.labels) == drawn
    np.testing.assert_array_equal(data.windows[0], np.asarray(events[0].data["window"]))


@pytest.mark.parametrize(("text", "message"), [
    ("campaign: {}\narm: {parts: [block1]}\n", "give arm or campaign, not both"),
    ("campaign: {mix: {juggling: 1}}\n", "campaign.mix"),
    ("campaign: {mix: {normal: 0}}\n", "every weight is 0"),
])
def test_campaign_section_errors_name_the_key(tmp_path, text, message):
    path = tmp_path / "mission.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    assert message in str(info.value)
