"""A mission's timeline: notes and obstacle placements at given times, recorded as mission events
(and so in the log), and acting on the world; bad entries named by key."""

import numpy as np
import pytest
from pydantic import ValidationError

from common.errors import ConfigError
from common.streams import IR, MISSION_EVENTS
from logs.reader import open_log
from missions.runner import build_twin, run_mission
from missions.schema import Mission

BASE = {
    "name": "timeline",
    "seed": 3,
    "max_duration_s": 1.5,
    "world": {"layout": {"arena": {"obstacles": [
        {"name": "box", "xy": [0.5, -1.7], "size": [0.05, 0.3, 0.05], "mass": 0.0}]}}},
    "agv": {"sequence": "m_shaped"},
}
TIMELINE = [
    {"at_s": 0.5, "do": "note", "text": "operator enters"},
    {"at_s": 1.0, "do": "place", "body": "box", "xy": [-0.21, -1.2], "text": "a box in the way"},
]


def _run(data, sink, tmp_path=None):
    """Run a mission of ``data`` into ``sink`` (and logged to ``tmp_path / "t.mcap"`` when given)."""
    if tmp_path is not None:
        data = {**data, "log": {"sink": "mcap", "path": str(tmp_path / "t.mcap")}}
    run_mission(Mission.model_validate(data), sink=sink)
    return sink


def test_entries_happen_at_their_time_act_on_the_world_and_reach_the_log(tmp_path, recording_sink):
    rec = _run({**BASE, "timeline": TIMELINE}, recording_sink(), tmp_path)
    steps = [e for e in rec.events if e.kind == "timeline"]
    assert [(e.data["do"], e.source) for e in steps] == [("note", "timeline"), ("place", "box")]
    dt = round(1e9 / 240)
    # the first tick at or after the entry's time
    assert [e.t_ns for e in steps] == [-(-500_000_000 // dt) * dt, -(-1_000_000_000 // dt) * dt]
    # the box now stands 4 cm ahead of the AGV: its front sensors see it, they did not before
    ir = [(t, v) for topic, t, v in rec.values if topic == IR.topic("true")]
    before = np.array([v for t, v in ir if t < steps[1].t_ns])
    after = np.array([v for t, v in ir if t > steps[1].t_ns])
    assert after[:, 2:4].mean() > before[:, 2:4].mean() + 200
    plain = [(t, v) for topic, t, v in _run(BASE, recording_sink()).values if topic == IR.topic("true")]
    assert np.array_equal(np.array([v for t, v in plain if t < steps[1].t_ns]), before)
    events = [e for e in open_log(tmp_path / "t.mcap").events(MISSION_EVENTS) if e.kind == "timeline"]
    assert [e.data["text"] for e in events] == ["operator enters", "a box in the way"]


def test_an_unknown_obstacle_is_named_by_key():
    mission = Mission.model_validate({**BASE, "timeline": [{"at_s": 1, "do": "place", "body": "crate", "xy": [0, -1.2]}]})
    with pytest.raises(ConfigError, match=r"timeline\.0\.body: no obstacle 'crate' in the layout \(obstacles: \['box'\]\)"):
        build_twin(mission)


@pytest.mark.parametrize(("entry", "message"), [
    ({"at_s": 1, "do": "note"}, "a note needs a text"),
    ({"at_s": 1, "do": "place", "body": "box"}, "place needs a body"),
    ({"at_s": -1, "do": "note", "text": "x"}, "greater than or equal to 0"),
    ({"at_s": 1, "do": "explode"}, "note"),
    ({"at_s": 5, "do": "note", "text": "x"}, r"timeline\.0\.at_s: 5 s is after max_duration_s \(1\.5 s\): the run ends "
                                             "before this note happens"),
    ({"at_s": 1, "do": "place", "body": "box", "xy": [9, 9]},
     r"timeline\.0\.xy: \(9, 9\) is not inside the arena \(centre \(0\.0, -1\.2\), size \(1\.2, 1\.2\) m\)"),
])
def test_malformed_entries_are_refused(entry, message):
    with pytest.raises(ValidationError, match=message):
        Mission.model_validate({**BASE, "timeline": [entry]})
