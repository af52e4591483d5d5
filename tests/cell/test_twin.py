"""The Twin's tick: phase order, the fault/predictor/log slots, determinism of whole runs."""

import hashlib

import numpy as np
import pytest

from cell.twin import SensorSlot, Twin
from cell.world import World
from missions.runner import build_twin
from missions.schema import Mission
from robots.sensors import Reading


class RecordingSink:
    def __init__(self):
        self.records = []

    def write(self, topic, t_ns, value):
        self.records.append((topic, t_ns, np.array(value, copy=True)))

    def digest(self) -> str:
        h = hashlib.sha256()
        for topic, t_ns, value in self.records:
            h.update(topic.encode())
            h.update(t_ns.to_bytes(8, "little"))
            h.update(value.astype(np.float64).tobytes())
        return h.hexdigest()


class CountingSensor:
    stream = "test/sensor"

    def __init__(self, world):
        self.world = world

    def sample(self, t_ns):
        value = np.array([float(self.world.tick)])
        return Reading(self.stream, t_ns, value, value + 100.0)


class FakeUnit:
    name = "fake"
    command_stream = "test/cmd"

    def __init__(self, world, control_steps=2, sensor_steps=3):
        self.control_steps = control_steps
        self.sensors = (SensorSlot(CountingSensor(world), sensor_steps),)
        self.applied, self.observed = [], []
        self.world = world

    def plan(self, t_ns):
        return np.array([1.0, 2.0])

    def apply(self, command):
        self.applied.append((self.world.tick, command.copy()))

    def observe(self, stream, t_ns, value):
        self.observed.append((self.world.tick, stream, value.copy()))

    @property
    def done(self):
        return self.world.tick >= 6


class Doubler:
    """A masker that flags every value above 50 and halves it."""

    def mask(self, stream, t_ns, value):
        flags = value > 50
        return np.where(flags, value / 2, value), flags


def test_phases_in_order_with_every_slot():
    with World() as world:
        unit = FakeUnit(world)
        sink = RecordingSink()
        faults = lambda stream, t_ns, v: v * 10  # noqa: E731
        twin = Twin(world, (unit,), command_faults=faults, masker=Doubler(), sink=sink)
        assert twin.run(max_ticks=100) == 6
        # commands at ticks 0, 2, 4 (before the step): desired x10 by the fault slot, then masked
        assert [t for t, _ in unit.applied] == [0, 2, 4]
        assert np.array_equal(unit.applied[0][1], [10.0, 20.0])
        # sensor at ticks 3 and 6 (after the step), observed = tick + 100, masked to half
        assert [(t, s) for t, s, _ in unit.observed] == [(3, "test/sensor"), (6, "test/sensor")]
        assert unit.observed[0][2][0] == pytest.approx(103 / 2)
        topics = [r[0] for r in sink.records[:4]]
        assert topics == ["test/cmd/true", "test/cmd/observed", "test/cmd/masked", "test/cmd/flags"]
        sensor = {r[0]: r for r in sink.records if r[0].startswith("test/sensor") and r[1] == 3 * world.dt_ns}
        assert set(sensor) == {"test/sensor/true", "test/sensor/observed", "test/sensor/masked", "test/sensor/flags"}
        assert sensor["test/sensor/true"][2][0] == 3.0
        assert sensor["test/sensor/flags"][2].dtype == bool and sensor["test/sensor/flags"][2][0]


SMALL = {
    "name": "small",
    "seed": 5,
    "max_duration_s": 3.0,
    "arm": {"parts": ["block1"], "robot": {"ft": {"period_ms": 20.833333}}},
    "agv": {"sequence": "m_shaped"},
}


def _run(data, ticks=480):
    mission = Mission.model_validate(data)
    sink = RecordingSink()
    twin = build_twin(mission, sink=sink)
    try:
        for _ in range(ticks):
            twin.tick()
        return twin.world.state_hash(), sink.digest(), sink
    finally:
        twin.world.close()


def test_same_mission_and_seed_same_state_and_log():
    a = _run(SMALL)
    b = _run(SMALL)
    assert a[0] == b[0]
    assert a[1] == b[1]
    topics = {r[0] for r in a[2].records}
    assert {"arm/wrench/true", "agv/ir/observed", "agv/encoders/masked", "agv/wheel_cmd/true"} <= topics


def test_another_seed_changes_the_sensor_noise():
    a = _run(SMALL, ticks=120)
    b = _run({**SMALL, "seed": 6}, ticks=120)
    assert a[1] != b[1]
