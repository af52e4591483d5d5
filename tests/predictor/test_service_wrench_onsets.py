"""Grasp windows on the masked wrench: a fault in the readings that set the offsets opens none, and
a contact whose start a fault covered opens its window where the healthy wrench opens it (the
readings the watcher failed before it found the contact, a baseline from its guesses)."""

from __future__ import annotations

import numpy as np

from common.devices import WRIST_FT
from common.streams import JOINT_CMD, WRENCH
from predictor.service.grasp_monitor import GraspMonitor
from predictor.service.settings import ServiceSettings
from test_service_wrench import CMD_NS, FT_NS, READY, REST, drive, healthy, service

NOISE = np.array(WRIST_FT.noise_std_counts)
PUSH = np.array([0.0, 0.0, 40.0, 0.0, 0.0, 0.0])  # beyond the monitor's 20 counts of force


def _monitor(**settings) -> GraspMonitor:
    monitor = GraspMonitor(WRENCH, ServiceSettings(**settings))
    for i in range(3):  # the baseline
        monitor.observe(i * FT_NS, REST.copy(), monitor.nothing)
    return monitor


def _feed(monitor: GraspMonitor, start: int, samples) -> None:
    """``samples``: (reading, replaced) from sample ``start`` on, one period apart."""
    for k, (v, replaced) in enumerate(samples):
        monitor.observe((start + k) * FT_NS, np.asarray(v, dtype=float), monitor.nothing, replaced=replaced)


def _starts(monitor: GraspMonitor) -> list[int]:
    return [round(e.data["window_start_ns"] / FT_NS) for e in monitor.events]


def test_a_contact_found_on_a_trail_of_failed_readings_opens_at_the_first_that_departs():
    monitor = _monitor()
    _feed(monitor, 3, [(REST, True), (REST, True)])
    monitor.backdate([(5 * FT_NS, (REST + 0.2 * PUSH).tolist()), (6 * FT_NS, (REST + PUSH).tolist())])
    _feed(monitor, 7, [(REST + PUSH, False)] * 14)
    assert _starts(monitor) == [6]
    assert monitor.events[0].data["samples"] == 15


def test_an_arming_monitor_under_a_fault_takes_its_baseline_from_the_guesses():
    """A motion starts while the watcher replaces every reading: after ``grasp_baseline_guesses``
    guesses the baseline is theirs, and the contact's first reading opens the window (with the
    readings alone the baseline would be the contact's first readings, and the window late)."""
    settings = ServiceSettings()
    monitor = GraspMonitor(WRENCH, settings)
    n = settings.grasp_baseline_guesses
    _feed(monitor, 0, [(REST, True)] * n + [(REST + PUSH + k, False) for k in range(15)])
    assert _starts(monitor) == [n]
    few = GraspMonitor(WRENCH, settings)
    _feed(few, 0, [(REST, True)] * (n - 1) + [(REST + PUSH + 2 * k, False) for k in range(30)])
    assert _starts(few) != [n - 1]


def test_a_fault_in_the_readings_that_set_the_offsets_opens_no_window():
    """A replacement's garbage at the second reading, which the feedback reports: the watcher sets
    its offsets again, and the garbage it passed as read while setting them takes no part in the
    monitor's baseline (which it would leave far from the healthy readings after it)."""
    rng = np.random.default_rng(41)
    svc = service()
    for i in range(1, 61):
        t = i * FT_NS
        svc.observe(JOINT_CMD.name, t - FT_NS, READY)
        v = np.round(REST + 0.37 + NOISE * rng.standard_normal(6))
        if i == 2:
            v = v + np.array([0, 2000.0, -3000.0, 0, 0, 0])
        svc.observe(WRENCH.name, t, v)
        svc.learn(WRENCH.name, t, np.r_[False, i == 2, i == 2, False, False, False])
    assert not svc.take_events()


def _healthy_onsets(readings, command) -> list[int]:
    """Window starts (reading index, 1-based) of a grasp monitor on the healthy wrench, with the
    same joint commands, in the order ``drive`` gives them."""
    monitor = GraspMonitor(WRENCH, ServiceSettings())
    k = 0
    for i, v in enumerate(readings, start=1):
        t = i * FT_NS
        while k * CMD_NS <= t - FT_NS:
            monitor.command(k * CMD_NS, command(k * CMD_NS))
            k += 1
        monitor.observe(t, v, monitor.nothing)
    return [round(e.data["window_start_ns"] / FT_NS) for e in monitor.events]


def test_a_contact_whose_start_a_bias_covered_opens_its_window_within_two_samples_of_the_healthy_one():
    """The tool runs into something while a bias covers the stream; the bias ends a reading after
    the healthy wrench's onset, and the watcher finds the contact on the readings that follow one
    another after it: its window starts where the contact began, not where it was found."""
    tool = np.array(WRIST_FT.tool_point_m)
    moving = lambda t: READY + np.r_[0, 0, 0, -0.08, 0, 0.08, 0, 0] * (t * 1e-9 - 2.0) * (t > 2e9)

    def run(fault_from: int | None):
        rng = np.random.default_rng(42)
        clean = healthy(rng)
        svc = service()
        model = svc.watcher(WRENCH.name).model
        force, rest, read = {"f": np.zeros(3)}, {}, []

        def wrench(i, t):
            row = model.row(t)
            pred = model.table[row if row is not None else -1]
            rest.setdefault("load", pred.copy())
            v = clean(i, t) + pred - rest["load"]
            if i >= 120:  # a force against the tool's motion, growing for 15 readings and staying
                vel = model.velocity[row if row is not None else -1]
                if i < 135:
                    force["f"] = force["f"] - 6.0 * vel / max(np.linalg.norm(vel), 1e-9)
                f = force["f"]
                v = v + np.r_[f / WRIST_FT.force_resolution, np.cross(tool, f) / WRIST_FT.torque_resolution]
            v = np.round(v)
            read.append(v)
            if fault_from is not None and fault_from <= i <= fault_from + 4:
                return v + 80.0  # a bias on every channel over the contact's start
            return v

        verdicts = drive(svc, 160, wrench, command=moving)
        return verdicts, [round(e.data["window_start_ns"] / FT_NS) for e in svc.take_events()], read

    _, _, read = run(None)
    (onset, *_) = [s for s in _healthy_onsets(read, moving) if s >= 115]
    verdicts, starts, _ = run(onset - 3)  # the bias ends right after the onset
    assert all(verdicts[i - 1].failed.all() for i in range(onset - 3, onset + 2))  # the bias is failed
    assert [s for s in starts if s >= 115] and abs([s for s in starts if s >= 115][0] - onset) <= 2
