"""The wrench watcher in a cell with contacts: a contact that began while a fault covered the
stream, a contact while the fingers are open, and a fault in the readings that set the offsets."""

from __future__ import annotations

import numpy as np

from common.devices import WRIST_FT
from common.streams import WRENCH
from predictor.service.settings import ServiceSettings
from predictor.service.wrench_contact import ContactTracker
from test_service_wrench import READY, REST, drive, service

NOISE = np.array(WRIST_FT.noise_std_counts)
TOOL = np.array(WRIST_FT.tool_point_m)
DESCENDING = lambda t: READY + np.r_[0, 0.1, 0, 0.1, 0, 0, 0, 0] * t * 1e-9  # a slow approach


def _at_the_tool(f: np.ndarray) -> np.ndarray:
    """The wrench (6,) counts of a force ``f`` (N, sensor frame) at the tool point."""
    return np.r_[f / WRIST_FT.force_resolution, np.cross(TOOL, f) / WRIST_FT.torque_resolution]


def _healthy_on_the_model(svc, rng):
    """Healthy readings on the servo model's wrench (the rest reading at its first row)."""
    model = svc.watcher(WRENCH.name).model

    def reading(i, t):
        row = model.row(t)
        return REST - model.table[0] + model.table[row if row is not None else -1] + NOISE * rng.standard_normal(6)

    return reading


def test_a_contact_that_began_under_a_fault_starts_once_its_readings_follow_one_another():
    """After a gross flag (a fault in progress) a contact does not start on one reading, however
    it grew; three failed readings in a row that a push on the fingers explains, each within the
    contact's bound of the one before, start it while the tool moves, never at rest (where a
    fault's steady readings follow one another as well), and a reading no contact explains
    starts the count again."""
    settings = ServiceSettings()
    var = np.square(NOISE) + settings.wrench_floor**2
    e = np.array(REST)
    moving, still = np.array([0.0, 0.0, -0.05]), np.zeros(3)
    push = lambda n: _at_the_tool(np.array([-(40.0 + 3.0 * n), 0.0, 0.0]))  # grown under the fault

    def starts(tracker, readings, vel):
        return [tracker.starts(d, e, var, vel, 0.0, np.zeros(6), False) for d in readings]

    assert starts(ContactTracker(settings, 0.021), [push(n) for n in range(3)], moving) == [False, False, True]
    assert not any(starts(ContactTracker(settings, 0.021), [push(0)] * 5, still))  # steady, at rest
    twist = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 200.0])  # a torque about the axis: no load at one point
    broken = [push(0), push(1), twist, push(2), push(3), push(4)]
    assert starts(ContactTracker(settings, 0.021), broken, moving) == [False, False, False, False, False, True]


def test_a_steady_contact_after_the_fingers_opened_does_not_join_the_offsets():
    """The fingers close and open again (a change of the payload is learned for a while after),
    then a push of 3 N on the fingers (lighter than a part they take) stays steady for 20
    readings and goes: with the fingers open it is no grasp settling, so the offsets the watcher
    ends with are those of the same run without the push, and it ends out of contact."""
    gripper = lambda t: DESCENDING(t) - np.r_[0, 0, 0, 0, 0, 0, 0, 0.08] * (0.5e9 <= t < 0.6e9)

    def run(push: bool):
        rng = np.random.default_rng(32)
        svc = service()
        clean = _healthy_on_the_model(svc, rng)

        def wrench(i, t):
            v = clean(i, t)
            if push and 60 <= i < 80:  # 3 N across the fingers, on over two readings, steady
                v = v + _at_the_tool(np.array([0.0, 3.0 * min(i - 59, 2) / 2, 0.0]))
            return np.round(v)

        drive(svc, 120, wrench, command=gripper)
        return svc.watcher(WRENCH.name)

    pushed, plain = run(True), run(False)
    np.testing.assert_allclose(pushed.offset, plain.offset, atol=1.0)
    assert not pushed.touch.active
