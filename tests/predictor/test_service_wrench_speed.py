"""The wrench watcher's float path gives the numpy path's verdicts to the bit: its checks on lists
of floats against the array checks they stand for, on readings built to reach every branch, and a
whole mission's run (every record and event, its digest) with the float path and with the numpy
path alone."""

from __future__ import annotations

import numpy as np
import pytest

from common.devices import WRIST_FT
from missions.files import bundled
from missions.runner import load_mission, run_mission, with_changes
from predictor.service.wrench_checks import (RF, LateStream, RecentRange, factor, point_contact, pulls, siblings,
                                             torque_tol)
from predictor.service.settings import ServiceSettings
from predictor.service.wrench_contact import ContactTracker
from predictor.service.wrench_fast import FloatPath
from predictor.service.wrench_floats import (clip_to_range, factor_floats, point_contact_floats, pulls_floats,
                                             siblings_floats, torque_tol_floats)

NOISE = np.array(WRIST_FT.noise_std_counts)
GATE, GATE_FLAGGED = 4.5, 2.5


def readings(seed: int, n: int):
    """(v, e, sd) triples: an expectation with the tool's load, and a reading that is it with one
    of the faults the checks tell apart (a gain, a sign flip, a common offset, zeros, one channel
    off, noise on most channels) on some channels, or healthy."""
    rng = np.random.default_rng(seed)
    for i in range(n):
        e = np.round(rng.normal(0, 60, 6) * rng.choice([0.1, 1.0, 3.0]), 1)
        sd = NOISE * rng.uniform(1.0, 3.0, 6)
        v = e + sd * rng.standard_normal(6)
        channels = rng.random(6) < rng.uniform(0.1, 1.0)
        kind = i % 6
        if kind == 0:
            v = np.where(channels, rng.choice([-1.0, 1.5, 3.0, 0.5]) * e + sd * rng.standard_normal(6), v)
        elif kind == 1:
            v = np.where(channels, v + rng.uniform(-200, 200), v)
        elif kind == 2:
            v = np.where(channels, 0.0, v)
        elif kind == 3:
            v[rng.integers(6)] += rng.uniform(-300, 300)
        elif kind == 4:
            v = np.where(channels, v + rng.normal(0, 80, 6), v)
        yield np.round(v), e, sd


def test_the_float_checks_give_the_array_checks_values_to_the_bit():
    reached = set()
    for v, e, sd in readings(3, 4000):
        d = v - e
        r = np.abs(d) / sd
        for gate_of in (np.full(6, GATE), np.where(np.arange(6) % 2 == 0, GATE_FLAGGED, GATE)):
            gross = r > gate_of
            want = siblings(v, e, d, r, sd, gross, GATE, GATE_FLAGGED)
            got = siblings_floats(v.tolist(), e.tolist(), d.tolist(), r.tolist(), sd.tolist(), gross.tolist(),
                                  GATE, GATE_FLAGGED)
            assert got == want.tolist()
            reached.add((int(gross.sum()), bool(want.any())))
        k = factor(v, e, sd, GATE, GATE_FLAGGED)
        got_k = factor_floats(v.tolist(), e.tolist(), sd.tolist(), GATE, GATE_FLAGGED)
        assert (k is None and got_k is None) or np.float64(k).tobytes() == np.float64(got_k).tobytes()
        reached.add(("factor", k is not None))
    assert {("factor", True), ("factor", False)} <= reached
    assert {(g, flagged) for g in range(1, 6) for flagged in (True, False)} <= reached  # every count of gross channels


def test_the_float_contact_tests_are_the_array_tests():
    rng = np.random.default_rng(7)
    lever = np.array([0.0, 0.0, 0.1])
    settings = ServiceSettings()
    arrays, floats = ContactTracker(settings, 0.02), ContactTracker(settings, 0.02)
    seen = set()
    for i in range(4000):
        var = NOISE**2 * rng.uniform(1, 4, 6)
        push = rng.normal(0, 20, 3)
        at = lever + rng.normal(0, 0.05, 3) * rng.choice([0.0, 0.3, 1.0, 3.0])  # on the tool, near it, or off it
        d = np.r_[push, np.cross(at, push * RF) / WRIST_FT.torque_resolution]
        d = np.round(d + rng.normal(0, 1, 6) * rng.choice([0.0, 1.0, 10.0]), rng.choice([0, 3]))
        if i % 7 == 0:
            d[rng.integers(6)] += rng.uniform(-200, 200)
        tol = torque_tol(var)
        assert torque_tol_floats(var.tolist()) == tol
        want = point_contact(d, tol, 0.1)
        assert point_contact_floats(d.tolist(), tol, 0.1) == want
        force = d[:3] * RF
        assert pulls_floats(force.tolist(), var.tolist()) == pulls(force, var)
        e, vel = rng.normal(0, 60, 6), rng.normal(0, 1, 3) * rng.choice([0.0, 1e-4, 1e-2])
        prev = rng.normal(0, 1, 6) * rng.choice([0.0, 5.0, 50.0])
        arrays.active = floats.active = False
        started = arrays.starts(d, e, var, vel, 0.0, prev)
        assert floats.starts_floats(d.tolist(), e.tolist(), var.tolist(), vel, 0.0, prev.tolist()) == started
        assert floats.active == arrays.active
        seen.add((bool(want), bool(started)))
    assert {(True, True), (True, False), (False, False)} <= seen


def test_the_float_clip_is_the_recent_ranges_clip():
    rng = np.random.default_rng(4)
    recent = RecentRange(0.2, 0.5)
    assert clip_to_range([1.0] * 6, [1.0] * 6, [0.0] * 6, recent.readings, recent.share.tolist()) == [1.0] * 6
    for i in range(300):
        recent.append(np.round(rng.normal(0, 30, 6)).tolist())
        e, var, inertia = rng.normal(0, 60, 6), rng.uniform(1, 30, 6), rng.normal(0, 20, 6)
        want = recent.clip(e, var, inertia)
        got = clip_to_range(e.tolist(), var.tolist(), inertia.tolist(), recent.readings, recent.share.tolist())
        assert np.array(got).tobytes() == want.tobytes()


def test_the_late_streams_float_step_is_its_array_step():
    rng = np.random.default_rng(5)
    arrays, floats = LateStream(4, 30.0, 2.0, GATE), LateStream(4, 30.0, 2.0, GATE)
    truth = [rng.normal(0, 40, 6) for _ in range(400)]
    lates = 0
    for i in range(3, 400):
        if i % 60 == 3:
            for s in (arrays, floats):
                s.found(3)
        e = truth[i]
        v = truth[i - 3] if (i // 30) % 2 else e + NOISE * rng.standard_normal(6)
        v = np.where(rng.random(6) < 0.1, v + 300.0, v)  # another fault on top, now and then
        var = NOISE**2 * rng.uniform(1, 4, 6)
        arrays.expected.append(e)
        floats.expected.append(e.tolist())
        late = arrays.step(v, e, var)
        assert floats.step_floats(v.tolist(), e.tolist(), var.tolist()) == late
        assert (floats.left, floats.evidence) == (arrays.left, arrays.evidence)
        lates += late
    assert 0 < lates < 397


def test_the_contacts_float_step_is_its_array_step():
    rng = np.random.default_rng(6)
    settings = ServiceSettings()
    arrays, floats = ContactTracker(settings, 0.02), ContactTracker(settings, 0.02)
    outcomes = set()
    for i in range(3000):
        if not arrays.active:
            arrays.active = floats.active = True
        var = NOISE**2 * rng.uniform(1, 4, 6)
        d = rng.normal(0, 1, 6) * np.sqrt(var) * rng.choice([0.5, 3.0, 30.0])
        jump = rng.normal(0, 1, 6) * rng.choice([1.0, 4.0, 20.0, 200.0])
        vel = rng.normal(0, 1, 3) * rng.choice([0.0, 1e-5, 1e-4])  # the contact bound: a few to some 20 counts
        fingers, holding = float(rng.choice([0.0, 1e-4])), bool(rng.random() < 0.5)
        if (i // 12) % 4 == 0:  # a held part settling: steady readings while the fingers hold
            d, jump, holding = np.sqrt(var) * 5.0, 0.1 * rng.standard_normal(6), True
        r = np.abs(d) / np.sqrt(var)
        failed, settled = arrays.step(jump, d, r, var, vel, fingers, np.zeros(6, dtype=bool), holding)
        got, got_settled = floats.step_floats(jump.tolist(), d.tolist(), r.tolist(), var.tolist(), vel, fingers, holding)
        assert got == failed.tolist()
        assert (got_settled is None) == (settled is None)
        assert (floats.active, floats.calm, floats.steady) == (arrays.active, arrays.calm, arrays.steady)
        assert floats.held.tobytes() == arrays.held.tobytes()
        outcomes.add((bool(failed.any()), settled is not None, arrays.active))
    assert {(True, False, True), (False, False, True), (False, True, False), (False, False, False)} <= outcomes


def _numpy_only(self, t_ns, v):
    """What the watcher gives with ``fast`` off: the numpy path for a reading of the float path."""
    return self._observe(t_ns, v, self.nothing, True)


@pytest.mark.parametrize("name, seed", [("service_wrench", 6), ("shift", 17)])
def test_a_mission_run_is_the_same_on_the_float_path_and_on_numpy_alone(name, seed, monkeypatch):
    mission = with_changes(load_mission(bundled(name)), seed, **{"log.sink": "none"})
    floats = run_mission(mission)
    monkeypatch.setattr(FloatPath, "_fast", _numpy_only)
    alone = run_mission(mission)
    assert floats.records == alone.records and floats.records > 1000
    assert floats.digest == alone.digest
    assert floats.detection == alone.detection
