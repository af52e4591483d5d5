"""The Twin's tick: phase order, the fault seam, the masker, the sink's lifecycle, hooks, and the
run digest."""

import subprocess
import sys

import numpy as np
import pytest

from cell.probes import Probe
from cell.twin import SensorSlot, Twin
from cell.world import World
from common.errors import ConfigError
from common.events import Event
from common.streams import FAULT_EVENTS, IR, MISSION_EVENTS, WHEEL_CMD
from logs.sink import DigestSink, RunInfo
from missions.runner import build_twin, run_info, run_mission
from missions.schema import Mission


class CountingSensor:
    """Reads the tick number on all eight IR elements."""

    stream = IR.name

    def __init__(self, world):
        self.world = world

    def sample(self, t_ns):
        return np.full(8, float(self.world.tick))


class FakeUnit:
    name = "fake"
    command_stream = WHEEL_CMD.name
    hooks = ()

    def __init__(self, world, control_steps=2, sensor_steps=3, last_tick=6):
        self.control_steps = control_steps
        self.sensors = (SensorSlot(CountingSensor(world), sensor_steps),)
        self.applied, self.observed = [], []
        self.world = world
        self.last_tick = last_tick

    def plan(self, t_ns):
        return np.array([1.0, 2.0])

    def apply(self, command):
        self.applied.append((self.world.tick, command.copy()))

    def observe(self, stream, t_ns, value):
        self.observed.append((self.world.tick, stream, value.copy()))

    @property
    def done(self):
        return self.world.tick >= self.last_tick

    def summary(self):
        return {}


class Doubler:
    """A masker that flags every value above 50 and halves it."""

    def mask(self, stream, t_ns, value):
        flags = value > 50
        return np.where(flags, value / 2, value), flags

    def take_events(self):
        return ()


class AddOnIndex:
    """A fake fault: adds 100 to element 2 of agv/ir from tick 3 on, and says so once."""

    def __init__(self, dt_ns):
        self.start_ns, self.started = 3 * dt_ns, False

    def apply(self, stream, t_ns, value):
        if stream != IR.name or t_ns < self.start_ns:
            return value, ()
        out = value.copy()
        out[2] += 100
        events = () if self.started else (Event(FAULT_EVENTS, t_ns, "fault_start", "fake", {"indices": [2]}),)
        self.started = True
        return out, events


def test_phases_in_order_with_every_slot(recording_sink):
    with World() as world:
        unit = FakeUnit(world)
        sink = recording_sink()
        twin = Twin(world, (unit,), faults=AddOnIndex(world.dt_ns), masker=Doubler(), sink=sink)
        assert twin.run(max_ticks=100) == 6
        # commands at ticks 0, 2, 4 (before the step), unfaulted here, masked (nothing above 50)
        assert [t for t, _ in unit.applied] == [0, 2, 4]
        assert np.array_equal(unit.applied[0][1], [1.0, 2.0])
        # sensor at ticks 3 and 6 (after the step); the fault adds 100 to element 2 only, then
        # the masker halves what is above 50
        assert [(t, s) for t, s, _ in unit.observed] == [(3, IR.name), (6, IR.name)]
        assert np.array_equal(unit.observed[0][2], [3, 3, 51.5, 3, 3, 3, 3, 3])
        topics = [r[0] for r in sink.values[:4]]
        assert topics == [WHEEL_CMD.topic(s) for s in ("true", "observed", "masked", "flags")]
        at3 = {r[0]: r[2] for r in sink.values if r[0].startswith(IR.name) and r[1] == 3 * world.dt_ns}
        assert np.array_equal(at3[IR.topic("true")], np.full(8, 3.0))
        assert np.array_equal(at3[IR.topic("observed")], [3, 3, 103, 3, 3, 3, 3, 3])
        assert at3[IR.topic("flags")].dtype == bool and at3[IR.topic("flags")].tolist() == [0, 0, 1, 0, 0, 0, 0, 0]
        # the fault's ground truth went to the sink once, stamped with its first tick
        assert [(e.kind, e.t_ns) for e in sink.events] == [("fault_start", 3 * world.dt_ns)]


def test_hooks_run_before_and_after_the_step_and_see_the_tick():
    with World() as world:
        unit = FakeUnit(world)
        before = Probe(lambda twin: len(unit.applied), when="before")
        after = Probe(lambda twin: len(unit.observed))
        Twin(world, (unit,), hooks=(before, after)).run(100)
    # before the step of tick 0 the first command is already out; after the step of tick 3 the
    # first reading is already observed
    assert before.ticks[:3] == [0, 1, 2] and before.values[:3] == [1, 1, 2]
    assert after.ticks[:3] == [1, 2, 3] and after.values[:3] == [0, 0, 1]


SMALL = {
    "name": "small",
    "seed": 5,
    "max_duration_s": 0.5,
    "arm": {"parts": ["block1"], "robot": {"ft": {"period_ms": 20.833333}}},
    "agv": {"sequence": "m_shaped"},
}


def _records(data, sink, ticks=120):
    """The values ``sink`` (a fresh recording sink) received over ``ticks`` ticks of a mission of ``data``."""
    mission = Mission.model_validate(data)
    twin = build_twin(mission, sink=sink)
    try:
        for _ in range(ticks):
            twin.tick()
        return sink.values
    finally:
        twin.world.close()


def test_default_slots_change_nothing_bit_for_bit(recording_sink):
    """No faults and a pass-through masker: observed and masked are the true values exactly."""
    records = _records(SMALL, recording_sink())
    by_topic = {}
    for topic, t_ns, value in records:
        by_topic.setdefault(topic, []).append(value)
    streams = {t.rsplit("/", 1)[0] for t in by_topic}
    assert streams == {"arm/wrench", "arm/joint_cmd", "agv/ir", "agv/encoders", "agv/wheel_cmd"}
    for s in streams:
        true = np.array(by_topic[s + "/true"])
        assert np.array_equal(true, np.array(by_topic[s + "/observed"]))
        assert np.array_equal(true, np.array(by_topic[s + "/masked"]))
        assert not np.array(by_topic[s + "/flags"]).any()


def test_a_mission_fault_changes_only_its_target_and_is_recorded(recording_sink):
    fault = {"fault": "bias", "stream": "agv/ir", "indices": [3], "start_s": 0.1, "end_s": 0.3, "params": {"offset": 200}}
    clean = _records(SMALL, recording_sink())
    faulted = _records({**SMALL, "faults": [fault]}, recording_sink())
    assert len(clean) == len(faulted)
    changed_topics = set()
    for (topic, t_ns, a), (_, _, b) in zip(clean, faulted):
        if not np.array_equal(a, b):
            changed_topics.add(topic)
            if topic == "agv/ir/observed":
                assert 0.1e9 <= t_ns < 0.3e9
                assert np.flatnonzero(a != b).tolist() == [3]
    # the fault reaches what the IR stream observes and, through the pass-through masker, what
    # goes on; the IR has no consumer, so nothing else moves
    assert changed_topics == {"agv/ir/observed", "agv/ir/masked"}


def _digest(data):
    summary = run_mission(Mission.model_validate(data))
    return summary.digest


def test_digest_same_for_one_seed_and_differs_for_another():
    a, b, c = _digest(SMALL), _digest(SMALL), _digest({**SMALL, "seed": 6})
    assert a == b
    assert a != c, "sensor noise differs by seed, and the digest covers every stream"


class Boom:
    """A hook that fails (or is interrupted) at a given tick."""

    def __init__(self, tick, exc):
        self.tick, self.exc = tick, exc

    def before_step(self, twin):
        if twin.world.tick == self.tick:
            raise self.exc

    def after_step(self, twin):
        pass


@pytest.mark.parametrize(("exc", "status"), [(RuntimeError("boom"), "error"), (KeyboardInterrupt(), "interrupted")])
def test_sink_is_closed_on_error_and_on_ctrl_c(exc, status, recording_sink):
    with World() as world:
        sink = recording_sink()
        twin = Twin(world, (FakeUnit(world, last_tick=50),), sink=sink, hooks=(Boom(10, exc),))
        with pytest.raises(type(exc)):
            twin.run_episode(RunInfo("m", 0, world.dt_ns), max_ticks=100)
    assert sink.calls == [("open", "m"), ("close", status)]
    assert twin.status == status
    assert [e.kind for e in sink.events] == ["start"] and sink.events[0].topic == MISSION_EVENTS


def test_episode_status_completed_or_stopped():
    with World() as world:
        sink = DigestSink()
        twin = Twin(world, (FakeUnit(world, last_tick=20),), sink=sink)
        twin.run_episode(RunInfo("m", 0, world.dt_ns), max_ticks=10)
        assert (twin.status, sink.status) == ("stopped", "stopped")
        twin.run_episode(RunInfo("m", 0, world.dt_ns), max_ticks=100)
        assert (twin.status, sink.status, world.tick) == ("completed", "completed", 20)


def test_run_info_carries_the_mission_with_defaults_and_versions():
    mission = Mission.model_validate(SMALL)
    info = run_info(mission, 4_166_667)
    assert info.seed == 5 and "max_duration_s: 0.5" in info.mission_text and "rate_hz: 240" in info.mission_text
    assert Mission.model_validate(__import__("yaml").safe_load(info.mission_text)) == mission
    assert info.versions["pybullet"] != "not installed"


class Truthful(AddOnIndex):
    def last_truth(self, stream):
        failed = np.zeros(8 if stream == IR.name else 2, dtype=bool)
        if stream == IR.name and self.started:
            failed[2] = True
        return failed, np.where(failed, 0, -1)


def test_desired_commands_and_ground_truth_reach_the_masker_only_when_asked(recording_masker):
    def run(**flags):
        with World() as world:
            masker = recording_masker(Doubler())
            twin = Twin(world, (FakeUnit(world),), faults=Truthful(world.dt_ns), masker=masker, **flags)
            twin.run(100)
            twin.emit(Event("arm/grasp", world.t_ns, "grasp", "scenario", {"label": "collision"}))
            return masker.calls, world.dt_ns

    calls, dt = run()
    assert {c[0] for c in calls} == {"mask"}
    calls, dt = run(share_desired=True, feedback=True)
    # the plan comes before the command is masked; feedback after every mask, with the truth
    assert calls[:3] == [("plan", WHEEL_CMD.name, 0), ("mask", WHEEL_CMD.name, 0),
                         ("feedback", WHEEL_CMD.name, 0, [False, False])]
    ir = [c for c in calls if c[0] == "feedback" and c[1] == IR.name]
    assert [c[2] for c in ir] == [3 * dt, 6 * dt] and all(c[3][2] and sum(c[3]) == 1 for c in ir)
    assert calls[-1] == ("feedback", "arm/grasp", 6 * dt, {"label": "collision"})


class Expecting(FakeUnit):
    """A unit that predicts its IR readings (as the AGV's localiser does)."""

    def expect(self, stream, t_ns):
        return (np.full(8, 60.0), np.ones(8)) if stream == IR.name else None


def test_a_units_expected_reading_reaches_the_masker_just_before_the_reading_only_when_asked(recording_masker):
    def run(**flags):
        with World() as world:
            masker = recording_masker(Doubler())
            Twin(world, (Expecting(world),), masker=masker, **flags).run(100)
            return [c for c in masker.calls if c[1] == IR.name]

    assert {c[0] for c in run()} == {"mask"}
    calls = run(share_expected=True)
    assert len(calls) >= 4
    # every IR reading is announced, at its own time, right before it is masked
    assert calls == [(kind, IR.name, t) for _, _, t in calls[1::2] for kind in ("expect", "mask")]


def test_importing_the_twin_loads_no_predictor_service_until_a_mission_names_it():
    """The masker registry knows the service by name without importing it; the first lookup does."""
    code = ("import sys, cell.twin, missions.runner\n"
            "loaded = sorted(m for m in sys.modules if m.startswith('predictor.service'))\n"
            "assert not loaded, loaded\n"
            "from predictor.maskers import MASKERS\n"
            "assert 'service' in MASKERS and MASKERS.require('service') == 'service'\n"
            "assert 'predictor.service' not in sys.modules\n"
            "from predictor.service import PredictorService\n"
            "assert isinstance(MASKERS.get('service')({}), PredictorService)\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def _sensor_steps(mission: Mission) -> list[int]:
    twin = build_twin(mission)
    try:
        return [slot.steps for slot in next(u for u in twin.units if u.name == "arm").sensors]
    finally:
        twin.world.close()


@pytest.mark.parametrize(("rate_hz", "steps"), [(240, 5), (1000, 21), (500, 10)])
def test_an_arm_without_a_sensor_period_reads_at_the_nearest_whole_step(rate_hz, steps):
    # the device's 21 ms is a whole number of steps at 1 kHz only; a mission that names no period
    # runs at any rate, while a period given must still be a whole multiple
    world = {"physics": {"rate_hz": rate_hz}}
    assert _sensor_steps(Mission.model_validate({"world": world, "arm": {"parts": ["block1"]}})) == [steps]
    given = Mission.model_validate({"world": world, "arm": {"parts": ["block1"], "robot": {"ft": {"period_ms": 21}}}})
    if rate_hz == 1000:
        assert _sensor_steps(given) == [21]
    else:
        with pytest.raises(ConfigError, match=r"arm\.robot\.ft\.period_ms: 21.0 ms is not a whole multiple"):
            _sensor_steps(given)


class Judging(FakeUnit):
    """A unit whose skill judges its own grasp: one approach ends at tick 4."""

    def take_outcomes(self):
        if self.world.tick != 4:
            return []
        return [{"index": 1, "part": "p", "start_ns": 0, "made": True, "stopped": False}]


def test_a_units_own_grasp_outcomes_reach_the_sink_once_and_no_masker(recording_sink, recording_masker):
    with World() as world:
        sink, masker = recording_sink(), recording_masker()
        Twin(world, (Judging(world),), sink=sink, masker=masker, feedback=True).run(10)
        dt = world.dt_ns
    own = [e for e in sink.events if e.topic == "arm/grasp"]
    assert [(e.t_ns, e.kind, e.source, e.data["made"]) for e in own] == [(4 * dt, "outcome", "fake", True)]
    assert not [c for c in masker.calls if c[0] == "feedback" and c[1] == "arm/grasp"]


def test_a_ctrl_c_while_the_sink_opens_still_closes_it(recording_sink):
    class SlowToOpen(type(recording_sink())):
        def open(self, run):
            super().open(run)
            raise KeyboardInterrupt  # Ctrl-C while the log writes its scene

    with World() as world:
        sink = SlowToOpen()
        twin = Twin(world, (FakeUnit(world),), sink=sink)
        with pytest.raises(KeyboardInterrupt):
            twin.run_episode(RunInfo("m", 0, world.dt_ns), max_ticks=10)
    assert sink.calls == [("open", "m"), ("close", "interrupted")] and twin.status == "interrupted"
