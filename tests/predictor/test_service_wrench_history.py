"""The wrench watcher on a moving arm whose healthy wrench follows the joint commands: a held
sensor found at its first held reading, a late stream failed for as long as it lags the model,
faults on most channels failed whole, a window the healthy wrench opens during a masked fault
opened on time, and a fault from the first reading on not kept as the sensor's offset."""

from __future__ import annotations

import numpy as np

from common.devices import WRIST_FT
from common.streams import JOINT_CMD, WRENCH
from predictor.service.grasp_monitor import GraspMonitor
from predictor.service.settings import ServiceSettings
from test_service_wrench import CMD_NS, FT_NS, READY, REST, drive, service

NOISE = np.array(WRIST_FT.noise_std_counts)
SWING = np.r_[0.0, 0.5, 0, 1.0, 0, -0.5, 0, 0]


def moving(speed: float = 1.0):
    """Joint commands: at rest, then from 1 s on three joints at ``speed`` times 0.5-1 rad/s (the
    servo's jerk at every command swings Fz by up to 20 counts at 1)."""
    return lambda t: READY + SWING * speed * max(t * 1e-9 - 1.0, 0.0)


def moving_arm(seed: int, fault=None, settings=None, speed: float = 1.0):
    """A service on the moving arm, its healthy wrench from the joint commands (the rest reading
    off whole counts, white noise); ``fault(i, healthy)`` gives the observed reading. Returns the
    verdicts and the healthy readings (both 1-based: index 0 is reading 1)."""
    rng = np.random.default_rng(seed)
    svc = service(**(settings or {}))
    model = svc.watcher(WRENCH.name).model
    healthy, rest = [], {}

    def wrench(i, t):
        row = model.row(t)
        load = model.table[row if row is not None else -1]
        rest.setdefault("load", load.copy())
        v = np.round(REST + 0.37 - rest["load"] + load + NOISE * rng.standard_normal(6))
        healthy.append(v)
        return v if fault is None else fault(i, healthy)

    return drive(svc, 150, wrench, command=moving(speed)), healthy, svc


def test_the_moving_arm_alone_raises_next_to_no_flag():
    for seed in (30, 31):
        verdicts, _, _ = moving_arm(seed)
        assert sum(int(v.failed.sum()) for v in verdicts) <= 2  # of 900 values


def test_a_sensor_held_while_the_arm_moves_is_failed_from_its_first_held_reading():
    held = lambda i, h: h[59] if 60 < i <= 75 else h[-1]  # reading 60 held for 15 readings
    verdicts, healthy, _ = moving_arm(32, held)
    moved = [i for i in range(60, 75) if (np.abs(healthy[i] - healthy[59]) > 3 * NOISE).any()]
    assert moved and moved[0] == 60  # the arm moves on at once: the first held reading is off
    assert verdicts[60].failed.all()  # the model moved, the reading did not
    assert all(v.failed.all() for v in verdicts[62:75])  # and from its third repeat on
    assert not any(v.failed.any() for v in verdicts[:60])


def test_a_late_stream_is_failed_for_as_long_as_it_lags_the_model():
    late = lambda i, h: h[i - 6] if 60 < i <= 100 else h[-1]  # five readings late for 40 readings
    verdicts, _, _ = moving_arm(33, late)
    assert all(v.failed.all() for v in verdicts[62:100])  # past the readings it repeats, and past the hold
    assert sum(int(v.failed.any()) for v in verdicts[100:]) <= 10  # on time again: found before the hold ran out
    assert not any(v.failed.any() for v in verdicts[:60])


def test_noise_on_every_channel_fails_the_channels_it_left_near_the_model():
    rng = np.random.default_rng(34)
    noisy = lambda i, h: h[-1] + (50.0 * rng.standard_normal(6) if 60 < i <= 80 else 0.0)
    verdicts, _, _ = moving_arm(35, noisy)
    assert all(v.failed.all() for v in verdicts[60:80])


def _healthy_windows(healthy, speed: float):
    """Window starts (reading index, 1-based) of a grasp monitor on the healthy wrench, with the
    same joint commands."""
    monitor = GraspMonitor(WRENCH, ServiceSettings())
    command, k = moving(speed), 0
    for i, v in enumerate(healthy):
        t = (i + 1) * FT_NS
        while k * CMD_NS <= t - FT_NS:  # the commands planned before this sample, as drive sends them
            monitor.command(k * CMD_NS, command(k * CMD_NS))
            k += 1
        monitor.observe(t, v, np.zeros(6, dtype=bool))
    return [round(e.data["window_start_ns"] / FT_NS) for e in monitor.events]


def test_a_window_the_healthy_wrench_opens_while_a_fault_is_masked_opens_on_time():
    _, healthy, _ = moving_arm(36, speed=1.6)
    (first, *_) = _healthy_windows(healthy, 1.6)  # the servo's jerk crosses the monitor's threshold
    garbage = np.random.default_rng(37)

    def replaced(i, h):  # Fz replaced by garbage from the reading before to five after
        v = h[-1].copy()
        if first - 1 <= i <= first + 5:
            v[2] = garbage.uniform(-4000, 4000)
        return v

    verdicts, _, svc = moving_arm(36, replaced, speed=1.6)
    assert all(verdicts[i - 1].failed[2] for i in range(first - 1, first + 6))
    starts = [round(e.data["window_start_ns"] / FT_NS) for e in svc.take_events()]
    assert starts and starts[0] == first



def test_a_fault_from_the_first_reading_on_does_not_stand_as_the_sensors_offset_with_feedback():
    rng = np.random.default_rng(39)
    svc = service()
    flags = []
    for i in range(1, 101):
        t = i * FT_NS
        svc.observe(JOINT_CMD.name, t - FT_NS, READY)
        v = np.round(REST + 0.37 + NOISE * rng.standard_normal(6))
        biased = i <= 5
        if biased:
            v[1] += 100.0  # a bias on Fy from the first reading
        flags.append(svc.observe(WRENCH.name, t, v).failed.any())
        svc.learn(WRENCH.name, t, np.r_[False, biased, False, False, False, False])
    assert sum(flags[10:]) <= 1
