"""The IR watcher without a map, from one reading to the next: the classifier set aside on an
episode's first readings, and the holds of a sensor failed at the previous reading
(:mod:`predictor.service.ir_hold`)."""

from __future__ import annotations

import numpy as np

from common.streams import IR
from missions.evaluation import evaluate
from missions.files import bundled
from missions.runner import load_mission
from missions.schema import Mission
from predictor.service.ir_hold import NoMapHolds


def holds(**changes) -> NoMapHolds:
    args = {"settle": 6, "hold_gate": 10.0, "hold_readings": 4, "clear_gate_flagged": 2.0, "floor_gate_flagged": 2.0}
    args.update(changes)
    return NoMapHolds(8, **args)


def test_the_classifier_is_set_aside_for_the_first_readings_of_each_episode():
    h = holds()
    assert [h.settling() for _ in range(8)] == [True] * 6 + [False] * 2
    h.reset()
    assert h.settling()
    assert not holds(settle=0).settling()


def test_a_sensor_failed_at_a_gross_level_stays_failed_there_until_it_comes_back():
    h = holds()
    xp = np.full(8, 65.0)  # the level the Kalman filter holds while the sensor is failed
    previous = np.full(8, 65.0)
    previous[3] = 260.0  # sensor 3 read 260 counts at the previous reading, which was failed
    run = np.zeros(8)
    run[3] = 1
    z = np.full(8, 66.0)
    z[3] = 250.0
    kept = h.level_kept(z, xp, previous, run)
    assert kept.tolist() == [False] * 3 + [True] + [False] * 4
    back = z.copy()
    back[3] = 70.0  # back within the gate of the held level: released
    assert not h.level_kept(back, xp, previous, run).any()
    nearer_the_level = z.copy()
    nearer_the_level[3] = 150.0  # still far from the level, but nearer it than the failed reading
    assert not h.level_kept(nearer_the_level, xp, previous, run)[3]
    run[3] = 4  # held for hold_readings readings: no longer
    assert not h.level_kept(z, xp, previous, run)[3]
    run[3] = 1
    assert not holds(hold_gate=None).level_kept(z, xp, previous, run).any()


def test_a_sensor_failed_by_the_surroundings_or_the_floor_is_followed_with_the_lower_gate():
    h = holds()
    bound = np.full(8, 120.0)  # noise 5.4 counts: the lower gate at 130.8, the full one (6) at 152.4
    floor = np.full(8, 60.0)  # noise 4.2 counts: the lower gate at 51.6
    none = np.zeros(8, dtype=bool)
    above = none.copy()
    above[1] = True
    below = none.copy()
    below[6] = True
    z = np.full(8, 61.0)
    z[1], z[6] = 200.0, 40.0
    assert not h.followed(z, bound, floor, above, below).any()  # nothing failed before
    z[1], z[6] = 140.0, 50.0  # inside the full gates, beyond the lower ones
    assert h.followed(z, bound, floor, none, none).tolist() == [False, True] + [False] * 4 + [True, False]
    assert h.followed(z, bound, floor, none, none)[[1, 6]].all()  # followed while it stays there
    z[1], z[6] = 125.0, 58.0  # back within the lower gates: released
    assert not h.followed(z, bound, floor, none, none).any()
    z[1], z[6] = 140.0, 50.0
    assert not h.followed(z, bound, floor, none, none).any()  # and not failed again by the lower gate
    nan_floor = np.full(8, np.nan)
    assert not h.followed(z, bound, nan_floor, none, below).any()
    assert not h.followed(z, bound, nan_floor, none, none).any()  # no floor: nothing to follow below
    off = holds(clear_gate_flagged=None)
    off.followed(z, bound, floor, above, below)
    assert not off.followed(z, bound, floor, none, none).any()


def first_readings_false_alarms(settle: int) -> int:
    """False alarms of the first six IR readings of ``service_ir`` seed 101 without the map (its
    sensor 2 starts at 50 counts, below the level the warm start's history holds)."""
    data = load_mission(bundled("service_ir")).model_dump()
    data["seed"] = 101
    data["max_duration_s"] = 1.0
    data["agv"]["localise"] = False
    data["predictor"]["params"] = {**data["predictor"]["params"], "ir_settle": settle}
    r = evaluate(Mission.model_validate(data), mode="mask", arrays=True)
    a = r["arrays"][IR.name]
    return int((a["flags"][:6] & ~a["failed"][:6]).sum())


def test_the_first_readings_of_a_run_raise_no_false_alarm_from_the_classifier():
    assert first_readings_false_alarms(0) > 0
    assert first_readings_false_alarms(6) == 0
