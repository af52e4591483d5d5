"""The servo wrench model's table read row by row, as the wrench watcher reads it (each row
computed on its first read, the rows at the samples' cadence with the command), against the
table built at once; and the grasp monitor's windows classified when the events are taken, the
same events as when they are taken at once."""

from __future__ import annotations

import numpy as np
import pytest
from test_service_lp_problems import PERIOD, REST, Recording, _service
from test_service_wrench_model import CMD_NS, READY, ReferenceServo

from common.streams import PHASE_EVENTS, WRENCH
from predictor.service.wrench_model import ServoWrench

SAMPLE_NS = 20_833_333
"""The wrench samples' period in the twin (every fifth servo step at 240 Hz)."""


def _commands(seed: int, n: int):
    """Joint commands (t_ns, command): on time, now and then early, late or one missed."""
    rng = np.random.default_rng(seed)
    t = 0
    for k in range(n):
        t += int(rng.choice([CMD_NS, CMD_NS, CMD_NS, 54_166_671, 41_666_670, 2 * CMD_NS]))
        yield t, READY + rng.standard_normal(8) * 0.05 * (k % 7 != 0)


def _read(model: ServoWrench, k: int) -> tuple:
    """Row ``k`` as the watcher reads it: the float rows, the arrays, the velocity."""
    return (model.rows[k], model.inertia_rows[k], model.payload_rows[k], model.dynamic_list[k],
            model.table[k].tobytes(), model.inertia[k].tobytes(), model.payload[k].tobytes(),
            model.velocity[k].tobytes())


def _reference_row(ref: ReferenceServo, k: int) -> tuple:
    return (ref.rows[k], ref.inertia_rows[k], ref.payload_rows[k], ref.dynamic_list[k], ref.table[k].tobytes(),
            ref.inertia[k].tobytes(), ref.payload[k].tobytes(), np.ascontiguousarray(ref.velocity[k]).tobytes())


@pytest.mark.parametrize("interpolated", [False, True])
def test_rows_read_at_the_samples_cadence_are_the_whole_tables_rows_to_the_bit(interpolated):
    model, ref = ServoWrench(240.0, 4.0, 1.0, interpolated), ReferenceServo(240.0, 4.0, 1.0, interpolated)
    sample, ready, read = SAMPLE_NS, 0, 0
    for t, command in _commands(11, 150):
        while sample < t:  # the samples before this command read the present table
            if model.q is None:  # no command yet: the watcher reads no model
                sample += SAMPLE_NS
                continue
            k = model.row(sample)
            k = len(model.rows) - 1 if k is None else k
            ready += dict.__contains__(model.rows, k)
            read += 1
            assert _read(model, k) == _reference_row(ref, k)
            sample += SAMPLE_NS
        model.command(t, command)
        ref.command(t, command)
    assert read > 300
    assert ready > 0.8 * read  # the rows at the cadence were computed with the command


def test_a_row_read_off_the_cadence_or_from_the_end_is_computed_when_read():
    model, ref = ServoWrench(240.0, 4.0, 1.0), ReferenceServo(240.0, 4.0, 1.0)
    for i, (t, command) in enumerate(_commands(12, 40)):
        model.command(t, command)
        ref.command(t, command)
        n = len(model.rows)
        for k in ((i % 5) * 2 % n, -1, -n, (3 - i % 4) % n):  # a cadence, then the reads break it
            assert _read(model, k) == _reference_row(ref, k)
    with pytest.raises(IndexError, match="out of range"):
        model.rows[len(model.rows)]
    assert np.asarray(model.table).tobytes() == ref.table.tobytes()


def _calls():
    """A run's calls to the service: three windows (no phase; a transfer; an approach with a
    spike on one sample), the phase shared between them."""
    t = 0
    for phase, spike in ((None, False), ("transfer", False), ("approach", True)):
        if phase is not None:
            yield "plan", t, {"phase": phase, "problems": {"transfer": [2, 3, 5], "approach": [1]}[phase]}
        for k in range(5 + 15 + 12):  # rest, a push that stays, then it settles
            v = REST.copy()
            if 5 <= k < 20:
                v[2] -= 40.0 * (k - 4) + (900.0 if spike and k == 12 else 0.0)
            yield "observe", t, v
            t += PERIOD


def _events(events) -> list:
    return [(e.topic, e.t_ns, e.kind, e.source, repr(e.data)) for e in events]


def test_a_windows_verdict_is_decided_when_the_events_are_taken():
    service, recorders = _service()
    for kind, t, data in _calls():
        if kind == "plan":
            service.plan(PHASE_EVENTS, t, data)
            continue
        service.observe(WRENCH.name, t, data)
        if service.watcher(WRENCH.name).monitor.collecting is not None or not service.watcher(WRENCH.name).monitor.verdicts:
            continue
        assert not recorders[1].windows  # the completing sample only stored the window
        (event,) = service.take_events()
        assert event.t_ns == t and len(recorders[1].windows) >= 1
        return
    pytest.fail("no window was completed")


def test_verdicts_taken_later_are_the_events_taken_at_once():
    at_once, _ = _service()
    later, recorders = _service()
    events = []
    for kind, t, data in _calls():
        for service in (at_once, later):
            if kind == "plan":
                service.plan(PHASE_EVENTS, t, data)
            else:
                service.observe(WRENCH.name, t, data)
        events += at_once.take_events()
    assert len(events) == 3 and [e.data["phase"] for e in events] == [None, "transfer", "approach"]
    later.set_classifier(Recording(1, "normal"))  # after the windows: their verdicts keep the classifier of their moment
    assert _events(later.take_events()) == _events(events)
    assert later.take_events() == []


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_a_copy_of_the_model_computes_its_own_rows(how):
    """The endpoint's sessions are copies of one service (a pickle, or a deep copy)."""
    import copy
    import pickle

    commands = list(_commands(13, 12))
    model, alone = ServoWrench(240.0, 4.0, 1.0), ReferenceServo(240.0, 4.0, 1.0)
    for t, command in commands[:6]:
        model.command(t, command)
        alone.command(t, command)
    model.rows[0]  # a cadence begun before the copy
    copied = pickle.loads(pickle.dumps(model)) if how == "pickle" else copy.deepcopy(model)
    for t, command in commands[6:]:
        model.command(*commands[0])  # the original goes its own way
        copied.command(t, command)
        alone.command(t, command)
        for k in range(len(copied.rows)):
            assert _read(copied, k) == _reference_row(alone, k)
