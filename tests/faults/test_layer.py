"""The fault layer: targeting (windows, random schedules, k of n), ground truth, determinism, the
no-fault identity, located errors, missing values, and a bundled mission with faults."""

from __future__ import annotations


import numpy as np
import pytest

from cell.twin import MissingValueError, NoFaults
from common.errors import ConfigError
from common.streams import FAULT_EVENTS, IR
from faults import FaultLayer
from logs.sink import DigestSink, RunInfo
from missions.files import bundled
from missions.runner import build_twin, load_mission, run_mission
from missions.schema import Mission
from test_models import DT, layer, run

SIX = [0, 1, 2, 3, 4, 5]


def test_k_of_n_never_fails_more_than_asked_and_redraws_per_occurrence():
    lay = layer({"fault": "stuck", "stream": IR.name, "targets": {"k_of": SIX, "k": [1, 3]},
                 "schedule": {"rate_per_s": 5, "duration_s": [0.05, 0.2]}})
    _, failed, _ = run(lay, IR.name, np.tile(np.arange(8.0), (2000, 1)))
    per_sample = failed.sum(axis=1)
    assert per_sample.max() <= 3 and not failed[:, 6:].any()
    assert set(per_sample[per_sample > 0]) == {1, 2, 3}, "k drawn over its whole range"
    assert len({tuple(np.flatnonzero(r)) for r in failed if r.any()}) > 5, "new targets per occurrence"
    once = layer({"fault": "dead", "stream": IR.name, "targets": {"k_of": SIX, "k": 2, "redraw": "run"},
                  "schedule": {"rate_per_s": 5, "duration_s": 0.1}})
    _, failed, _ = run(once, IR.name, np.tile(np.arange(8.0), (400, 1)))
    assert len({tuple(np.flatnonzero(r)) for r in failed if r.any()}) == 1


def test_a_schedule_pairs_starts_and_ends_and_a_zero_duration_fails_one_sample():
    lay = layer({"fault": "spike", "stream": IR.name, "indices": [2], "start_s": 1.0, "end_s": 9.0,
                 "schedule": {"rate_per_s": 2}, "params": {"magnitude": 100}})
    events = []
    for i in range(400):
        events += lay.apply(IR.name, i * DT, np.full(8, 500.0))[1]
        failed, _ = lay.last_truth(IR.name)
        assert failed.sum() <= 1
    starts = [e for e in events if e.kind == "fault_start"]
    ends = [e for e in events if e.kind == "fault_end"]
    assert 8 <= len(starts) <= 32, "about 2 per second over 8 s"
    assert all(1e9 <= e.t_ns < 9e9 for e in starts)
    assert all(e.data["failed_values"] == 1 for e in ends) and len(ends) >= len(starts) - 1
    assert [e.data["occurrence"] for e in starts] == list(range(1, len(starts) + 1))
    assert starts[0].topic == FAULT_EVENTS and starts[0].data["indices"] == [2]
    assert lay.counts() == {"spike": len(starts)}


def test_a_fixed_window_starts_and_ends_once_with_the_count():
    lay = layer({"fault": "bias", "stream": IR.name, "indices": [0, 3], "start_s": 0.1, "end_s": 0.3,
                 "params": {"offset": 5}})
    events = [e for i in range(10) for e in lay.apply(IR.name, i * DT, np.zeros(8))[1]]
    assert [(e.kind, e.t_ns) for e in events] == [("fault_start", 2 * DT), ("fault_end", 6 * DT)]
    assert events[0].data["params"] == {"offset": 5.0} and events[1].data["failed_values"] == 8


SMALL = {"name": "small", "seed": 5, "max_duration_s": 0.5, "agv": {"sequence": "m_shaped"}}


def _digest(mission: Mission, faults=None, ticks=120) -> str:
    sink = DigestSink()
    twin = build_twin(mission, sink=sink)
    if faults is not None:
        twin.faults = faults(twin.world)
    try:
        twin.run_episode(RunInfo("m", 0, twin.world.dt_ns), ticks)
    finally:
        twin.world.close()
    return sink.hexdigest()


def test_a_fault_free_layer_is_bit_identical_to_no_fault_layer():
    mission = Mission.model_validate(SMALL)
    none = _digest(mission, lambda world: NoFaults())
    empty = _digest(mission, lambda world: FaultLayer([], world.generator, world.dt_ns))
    later = Mission.model_validate({**SMALL, "faults": [
        {"fault": "noise", "stream": "agv/wheel_cmd", "start_s": 100.0, "params": {"std": 3}}]})
    assert none == empty == _digest(later), "a fault that never begins changes nothing"
    active = Mission.model_validate({**SMALL, "faults": [
        {"fault": "noise", "stream": "agv/wheel_cmd", "start_s": 0.1, "params": {"std": 3}}]})
    assert _digest(active) != none


FAULTY = {**SMALL, "max_duration_s": 1.0, "faults": [
    {"fault": "replace", "stream": "agv/ir", "targets": {"k_of": SIX, "k": [1, 3]},
     "schedule": {"rate_per_s": 4, "duration_s": [0.05, 0.2]}},
    {"fault": "noise", "stream": "agv/wheel_cmd", "schedule": {"rate_per_s": 3, "duration_s": 0.1}, "params": {"std": 2}},
]}


class EventSink(DigestSink):
    def __init__(self):
        super().__init__()
        self.faults = []

    def event(self, event):
        super().event(event)
        if event.topic == FAULT_EVENTS:
            self.faults.append(event.to_json())


def _fault_events(data) -> list[bytes]:
    sink = EventSink()
    run_mission(Mission.model_validate(data), sink=sink)
    return sink.faults


def test_the_same_mission_and_seed_give_the_same_faults():
    a, b = _fault_events(FAULTY), _fault_events(FAULTY)
    assert len(a) > 4 and a == b
    assert _fault_events({**FAULTY, "seed": 6}) != a


@pytest.mark.parametrize(("faults", "message"), [
    ("- {fault: stuk, stream: agv/ir}", "faults.0.fault: fault 'stuk' is not available"),
    ("- {fault: bias, stream: agv/ir, params: {ofset: 3}}", "faults.0.params.offset: Field required"),
    ("- {fault: bias, stream: agv/ir, params: {offset: 3, x: 1}}", "faults.0.params.x: unknown key"),
    ("- {fault: spike, stream: agv/ir, params: {magnitude: -5}}", "faults.0.params.magnitude: Input should be greater than 0"),
    ("- {fault: bias, stream: agv/irr, params: {offset: 3}}", "faults.0.stream: stream 'agv/irr' is not one of"),
    ("- {fault: dead, stream: agv/ir, indices: [8]}", "faults.0.indices: [8] outside 0..7 of agv/ir"),
    ("- {fault: dead, stream: agv/ir, targets: {k_of: [0, 1], k: 3}}", "faults.0.targets.k: must satisfy"),
    ("- {fault: dead, stream: agv/ir, indices: [1], targets: {k_of: [0, 1, 2]}}", "faults.0: give indices or targets"),
    ("- {fault: dead, stream: agv/ir, schedule: {rate_per_s: 1, duration_s: [2, 1]}}", "faults.0.schedule.duration_s"),
    ("- {fault: dead, stream: agv/ir, schedule: {rate: 1}}", "faults.0.schedule.rate: unknown key"),
    ("- {fault: dead, stream: agv/ir, start_s: 2, end_s: 1}", "faults.0: end_s (1.0) must be after start_s"),
    ("- {fault: sign_flip, stream: agv/ir}", "faults.0: sign_flip needs a signed stream"),
    ("- {fault: covered, stream: agv/wheel_cmd}", "faults.0: covered applies to the IR ring"),
    ("- {fault: delay, stream: agv/ir, params: {samples: 0}}", "faults.0.params.samples"),
    ("- {fault: stuck, stream: agv/ir, params: {value: 2000}}", "faults.0.params.value: 2000 is outside"),
])
def test_malformed_fault_sections_give_located_errors(tmp_path, faults, message):
    path = tmp_path / "mission.yaml"
    path.write_text(f"agv: {{sequence: m_shaped}}\nfaults:\n  {faults}\n")
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    assert f"{path}: {message}" in str(info.value)


def test_a_dropout_on_a_command_or_a_count_is_held_by_the_robot_and_said_once(recording_sink):
    # no masker: the NaN reaches the AGV, which keeps its last command and its last count as a
    # motor controller and an odometry do when a sample does not arrive; the run completes near
    # the fault-free run, and one mission event per command stream says so
    command = {"fault": "dropout", "stream": "agv/wheel_cmd", "start_s": 0.1, "end_s": 0.2}
    count = {"fault": "dropout", "stream": "agv/encoders", "indices": [0], "start_s": 0.25, "end_s": 0.35}
    free = run_mission(Mission.model_validate(SMALL))
    sink = recording_sink()
    held = run_mission(Mission.model_validate({**SMALL, "faults": [command, count]}), sink=sink)
    assert held.faults == {"dropout": 2} and held.status == free.status
    said = [e for e in sink.events if e.kind == "held"]
    assert [(e.source, e.data["stream"]) for e in said] == [("agv", "agv/wheel_cmd")]
    assert 0.1e9 <= said[0].t_ns < 0.2e9
    missing = [v for topic, t, v in sink.values if topic == "agv/wheel_cmd/masked" and np.isnan(v).any()]
    assert missing, "the NaN commands are in the record as they came"
    a, b = (np.array(s.units["agv"]["end_pose"][:2]) for s in (free, held))
    assert 0 < np.hypot(*(a - b)) < 0.005, "held for 100 ms, the path bends a little and goes on"


def test_a_missing_first_command_is_a_located_error_and_on_the_ir_ring_is_recorded():
    drop = {"fault": "dropout", "stream": "agv/wheel_cmd", "start_s": 0.0, "end_s": 0.1}
    with pytest.raises(MissingValueError, match=r"agv/wheel_cmd at t = 0\.000 s: a missing value \(NaN\) reached the agv.s actuators"):
        run_mission(Mission.model_validate({**SMALL, "faults": [drop]}))
    summary = run_mission(Mission.model_validate({**SMALL, "faults": [{**drop, "stream": "agv/ir"}]}))
    assert summary.faults == {"dropout": 1}


def test_the_bundled_faulty_mission_counts_its_faults_by_kind(celltwin):
    mission = load_mission(bundled("faulty_agv"))
    assert len({f.fault for f in mission.faults}) >= 4
    done = celltwin("run", bundled("faulty_agv"), "--no-log")
    assert done.returncode == 0, done.stderr
    line = next(line for line in done.stdout.splitlines() if line.startswith("faults"))
    for kind in {f.fault for f in mission.faults}:
        assert kind in line
