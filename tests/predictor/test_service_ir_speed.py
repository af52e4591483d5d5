"""The IR watcher's no-map path gives the same values as the code it replaced (``_ir_reference``):
the learned surroundings' bound and grid and the ambient floor's flags and estimates, reading by
reading on a robot driving off its grid and back over cells it cleared, and every IR verdict of a
mission run without the map and with it (where the features serve the readings the map does not
decide alone)."""

from __future__ import annotations

import numpy as np
import pytest

import _ir_reference
import predictor.service.ir as ir_module
from common.devices import ENCODER_PULSE_M, IR_FULL_SCALE
from common.streams import ENCODERS, IR
from missions.evaluation import evaluate
from missions.files import bundled
from missions.runner import load_mission
from missions.schema import Mission
from predictor.service.ir_ambient import AmbientFloor
from predictor.service.ir_surroundings import Surroundings

ENCODER_READS_PER_IR = round(IR.period_ms / ENCODERS.period_ms)


def same(a, b) -> bool:
    """Whether two arrays hold the same values to the bit (NaN where the other has NaN)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def wheel_counts(readings: int, rng: np.random.Generator) -> np.ndarray:
    """Encoder counts ((readings, per IR reading, 2) pulses) of a robot that drives in arcs, turns on
    the spot and backs up, 40 readings a segment, at up to 0.3 m/s: it crosses its own track and,
    once straight ahead for long enough, leaves the grid."""
    period = ENCODERS.period_ms * 1e-3
    segments = -(-readings // 40)
    speeds = rng.uniform(-0.1, 0.3, (segments, 2))
    speeds[::4, 1] = -speeds[::4, 0]  # every fourth segment: a turn on the spot
    speeds[5:9] = 0.3  # straight ahead for 160 readings: off the grid
    per_read = np.repeat(speeds, 40 * ENCODER_READS_PER_IR, axis=0) * period / ENCODER_PULSE_M
    counts = np.cumsum(np.round(per_read), axis=0)[: readings * ENCODER_READS_PER_IR]
    return counts.reshape(readings, ENCODER_READS_PER_IR, 2)


def ring_readings(readings: int, rng: np.random.Generator) -> np.ndarray:
    """Readings ((readings, 8) counts): each sensor near its own far level, with obstacles of
    100-1000 counts, dead values (0) and levels below the floor mixed in."""
    level = rng.uniform(45, 95, 8)
    z = np.round(level + rng.normal(0, 4, (readings, 8)))
    near = rng.random((readings, 8)) < 0.15
    z[near] = rng.uniform(100, 1000, near.sum()).round()
    z[rng.random((readings, 8)) < 0.02] = 0.0
    low = rng.random((readings, 8)) < 0.03
    z[low] -= 20
    return np.clip(z, 0, IR_FULL_SCALE)


@pytest.mark.parametrize("seed", [1, 2])
def test_the_surroundings_bound_and_grid_are_the_reference_ones_reading_by_reading(seed):
    rng = np.random.default_rng(seed)
    n_read = 700
    counts, z_all = wheel_counts(n_read, rng), ring_readings(n_read, rng)
    fast, ref = Surroundings(gate=6.0), _ir_reference.ReferenceSurroundings(gate=6.0)
    floor = rng.uniform(45, 95, 8)
    known_from = rng.integers(0, 60, 8)  # each sensor's floor is trusted from this reading on
    left_grid = 0
    for k in range(n_read):
        for c in counts[k]:
            fast.odometry(c)
            ref.odometry(c)
        assert same(fast.pose, ref.pose)
        trusted = np.where(k >= known_from, floor, np.nan)
        bound_floor = np.where(np.isnan(trusted), IR_FULL_SCALE, trusted)
        bound, cells = fast.bound(bound_floor)
        bound_ref, cells_ref = ref.bound(bound_floor)
        assert same(bound, bound_ref), k
        assert same(cells[0], cells_ref[0]) and same(cells[1], cells_ref[1]), k
        left_grid += not cells[1].all()
        z = z_all[k]
        failed = fast.above(z, bound)
        assert same(failed, ref.above(z, bound_ref))
        accepted = ~failed & (rng.random(8) < 0.9)
        fast.see(z, accepted, trusted, cells)
        ref.see(z, accepted, trusted, cells_ref)
        if k % 50 == 0 or k == n_read - 1:
            assert same(fast.clear, ref.clear) and same(fast.when, ref.when), k
    assert same(fast.clear_to(z_all[0], floor), ref.clear_to(z_all[0], floor))
    # the drive is long enough to leave the grid, and the bound was not at the full range throughout
    assert left_grid > 0
    assert fast.clear.any()


def test_the_ambient_floor_flags_and_estimates_are_the_reference_ones():
    rng = np.random.default_rng(3)
    z_all = ring_readings(600, rng)
    z_all[300:340, 2] = 30.0  # a black cap below the floor
    fast, ref = AmbientFloor(8, 4.5, 1.9), _ir_reference.ReferenceAmbientFloor(8, 4.5, 1.9)
    for k, z in enumerate(z_all):
        if k == 400:
            fast.reset()
            ref.reset()
        flags = fast.below(z)
        assert same(flags, ref.below(z)), k
        accepted = ~flags & (z < 100)
        median = np.median(z_all[max(0, k - 4):k + 1], axis=0)
        fast.learn(z, accepted, median)
        ref.learn(z, accepted, median)
        for name in ("level", "support", "mean"):
            assert same(getattr(fast, name), getattr(ref, name)), (k, name)
        assert same(fast.trusted(), ref.trusted())
    assert (fast.support >= 40).any()  # the floors got trusted, so the flags were asked


def short_mission(localise: bool) -> Mission:
    data = load_mission(bundled("service_ir")).model_dump()
    data["seed"] = 3
    data["agv"]["localise"] = localise
    data["max_duration_s"] = 10.0
    return Mission.model_validate(data)


def verdicts(monkeypatch, localise: bool) -> list[tuple[np.ndarray, ...]]:
    """Every IR verdict (failed, expected, score) of the mission run, in order."""
    out = []
    observe = ir_module.IRWatcher.observe

    def recording(self, t_ns, v, invalid):
        verdict = observe(self, t_ns, v, invalid)
        out.append(tuple(np.array(x, dtype=float) for x in verdict))
        return verdict

    with monkeypatch.context() as m:
        m.setattr(ir_module.IRWatcher, "observe", recording)
        evaluate(short_mission(localise), mode="mask")
    return out


@pytest.mark.parametrize("localise", [False, True], ids=["no_map", "map"])
def test_every_ir_verdict_of_a_mission_is_the_reference_codes(monkeypatch, localise):
    fast = verdicts(monkeypatch, localise)
    monkeypatch.setattr(ir_module, "Surroundings", _ir_reference.ReferenceSurroundings)
    monkeypatch.setattr(ir_module, "AmbientFloor", _ir_reference.ReferenceAmbientFloor)
    monkeypatch.setattr(ir_module, "features", _ir_reference.reference_features)
    ref = verdicts(monkeypatch, localise)
    assert len(fast) == len(ref) > 100
    for k, (a, b) in enumerate(zip(fast, ref)):
        assert all(same(x, y) for x, y in zip(a, b)), k
    assert sum(v[0].sum() for v in fast) > 0  # some readings were failed
