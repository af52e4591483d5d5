"""The wrench watcher: faults at rest flagged and masked near the healthy value, a real contact
passed through to the grasp monitor, no window opened by a sensor fault."""

from __future__ import annotations

import numpy as np
import pytest

from common.devices import WRIST_FT
from common.streams import JOINT_CMD, WRENCH
from missions.files import bundled
from missions.runner import load_mission
from predictor.datasets import default_data_dir, read_lp
from predictor.service import PredictorService
from predictor.service.grasp_monitor import GraspMonitor
from predictor.service.wrench import WrenchWatcher, point_contact
from predictor.service.wrench_model import panda_fk

READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.08])
REST = np.array([-1.0, -1.0, 60.0, -3.0, -1.0, 0.0])
CMD_NS, FT_NS = 50_000_004, 20_833_335  # 12 and 5 physics steps at 240 Hz
WRIST_FT_PERIOD_NS = WRENCH.period_ms * 1e6


def service(**settings) -> PredictorService:
    return PredictorService({"streams": [JOINT_CMD.name, WRENCH.name], "watchers": {WRENCH.name: "wrench"}, **settings})


def drive(svc, n, wrench, command=lambda t: READY):
    """Commands every control period and wrench samples between them, in time order; returns
    the verdicts of the wrench samples."""
    verdicts, k_cmd = [], 0
    for i in range(1, n + 1):
        t = i * FT_NS
        while k_cmd * CMD_NS <= t - FT_NS:  # the commands planned before this sample
            svc.observe(JOINT_CMD.name, k_cmd * CMD_NS, command(k_cmd * CMD_NS))
            k_cmd += 1
        verdicts.append(svc.observe(WRENCH.name, t, wrench(i, t)))
    return verdicts


def healthy(rng):
    noise = np.array(WRIST_FT.noise_std_counts)
    return lambda i, t: np.round(REST + noise * rng.standard_normal(6))


def test_the_catalogue_watches_the_wrench_with_it_and_a_mission_may_choose_the_monitor_alone():
    assert isinstance(PredictorService().watcher(WRENCH.name), WrenchWatcher)
    alone = PredictorService({"watchers": {WRENCH.name: "grasp"}}).watcher(WRENCH.name)
    assert isinstance(alone, GraspMonitor) and not isinstance(alone, WrenchWatcher)


def _replay(svc, window, period=round(WRIST_FT_PERIOD_NS)):
    """An LP window replayed as the bench replays it: the onset from outside, no joint commands."""
    svc.trigger_window(0)
    return [svc.observe(WRENCH.name, j * period, x) for j, x in enumerate(window)]


def test_without_joint_commands_a_contact_reaches_the_monitor_unchanged():
    rng = np.random.default_rng(8)
    rest = np.round(REST + np.array(WRIST_FT.noise_std_counts) * rng.standard_normal((15, 6)))
    window = rest.copy()
    window[4:, 2] -= 40.0 * np.arange(1, 12)  # a collision's ramp on Fz, no torque along it
    window[6:, 3] += 25.0 * np.arange(1, 10)  # and a torque that is no point load's
    verdicts = _replay(PredictorService({"streams": [WRENCH.name], "watchers": {WRENCH.name: "wrench"}}), window)
    assert not any(v.failed.any() for v in verdicts)
    np.testing.assert_array_equal(np.array([v.masked for v in verdicts]), window)


@pytest.mark.parametrize("fault", ["dead", "nan", "held"])
def test_without_joint_commands_what_no_healthy_sensor_gives_is_still_failed(fault):
    rng = np.random.default_rng(9)
    window = np.round(REST + 3.0 * rng.standard_normal((15, 6)))
    if fault == "dead":
        window[8:11] = 0.0
    elif fault == "nan":
        window[8:11, 2] = np.nan
    else:
        window[8:13] = window[7]
    verdicts = _replay(PredictorService({"streams": [WRENCH.name], "watchers": {WRENCH.name: "wrench"}}), window)
    flagged = [j for j, v in enumerate(verdicts) if v.failed.any()]
    expect = {"dead": [8, 9, 10], "nan": [8, 9, 10], "held": [10, 11, 12]}[fault]
    assert flagged == expect, flagged
    for j in expect:
        assert np.isfinite(verdicts[j].masked).all() and verdicts[j].masked.any()


@pytest.mark.skipif(default_data_dir() is None, reason="CELLTWIN_UCI_DATA not set")
def test_fault_free_real_lp1_windows_reach_the_classifier_as_read():
    ds = read_lp(default_data_dir() / "lp1.data")
    for window in ds.windows:
        svc = PredictorService({"streams": [WRENCH.name], "watchers": {WRENCH.name: "wrench"}})
        masked = np.array([v.masked for v in _replay(svc, np.asarray(window, dtype=float))])
        np.testing.assert_array_equal(masked, window)


def test_the_model_has_the_tool_pointing_down_at_the_ready_pose():
    rot, origin = panda_fk(READY[:7])
    assert rot[0][:, 2] @ np.array([0, 0, -1.0]) > 0.999  # the tool axis points down
    assert 0.2 < origin[0][2] < 0.7


@pytest.mark.parametrize("fault", ["bias", "spike", "stuck", "gain", "dead"])
def test_a_fault_at_rest_is_flagged_and_masked_near_the_healthy_value(fault):
    rng = np.random.default_rng(3)
    clean = healthy(rng)
    truth = {}

    def wrench(i, t):
        v = clean(i, t)
        truth[i] = v
        if not 60 <= i < 70:
            return v
        if fault == "bias":
            return v + 200
        if fault == "spike":
            return v + np.array([0, 0, 600.0, 0, 0, -600.0])
        if fault == "stuck":
            return truth[59].copy()
        if fault == "gain":
            return 3.0 * v
        return np.zeros(6)

    svc = service()
    verdicts = drive(svc, 100, wrench)
    faulty = range(59, 69)  # verdicts are 0-based
    for i in faulty:
        v = verdicts[i]
        err = np.abs(truth[i + 1] - np.asarray(wrench.__call__(i + 1, 0) if False else v.masked))
        if fault != "stuck" or i >= 61:  # a held reading is known once it has repeated
            big = np.abs(truth[i + 1] - v.masked) > 3 * np.array(WRIST_FT.noise_std_counts)
            assert not big.any() or v.failed[big].all(), (fault, i, v.failed, v.masked, truth[i + 1])
            assert (err <= 4).all(), (fault, i, v.masked, truth[i + 1])
    if fault != "stuck":
        assert all(verdicts[i].failed.any() for i in faulty)
    clean_flags = sum(int(verdicts[i].failed.sum()) for i in range(10, 59))
    assert clean_flags <= 2
    assert not svc.take_events()  # no grasp window opened by the fault


def test_a_sensor_fault_at_rest_opens_no_window_only_with_masking():
    rng = np.random.default_rng(4)
    clean = healthy(rng)
    step = lambda i, t: clean(i, t) + (np.array([0, 0, 150.0, 0, 0, 0]) if i >= 50 else 0.0)
    svc = service()
    drive(svc, 90, step)
    assert not svc.take_events()
    plain = service(watchers={WRENCH.name: "grasp"})
    drive(plain, 90, step)
    assert plain.take_events()  # the monitor alone opens a window on it


@pytest.mark.parametrize("spike", [False, True])
def test_a_real_contact_passes_unmasked_and_opens_a_window(spike):
    """``spike``: a one-reading flag on one channel (some 12 deviations: beyond twice the gate, not
    beyond three gates) a few readings before a stiffer contact (gross from its first
    reading), the readings between them back at the model: the flag is then no fault in
    progress, and the contact opens its window at its onset."""
    rng = np.random.default_rng(5)
    clean = healthy(rng)
    svc = service()
    model = svc.watcher(WRENCH.name).model
    tool = np.array(WRIST_FT.tool_point_m)
    moving = lambda t: READY + np.r_[0, 0, 0, -0.08, 0, 0.08, 0, 0] * (t * 1e-9 - 2.0) * (t > 2e9)
    force = {"f": np.zeros(3)}
    rest = {}

    def wrench(i, t):
        row = model.row(t)
        pred = model.table[row if row is not None else -1]
        rest.setdefault("load", pred.copy())
        v = clean(i, t) + pred - rest["load"]  # the motion's own load on the healthy reading
        if spike and i == 116:
            v = v + np.array([0, 8.0, 0, 0, 0, 0])
        if i >= 120:  # the tool runs into something: a force against its motion, growing and staying
            vel = model.velocity[row if row is not None else -1]
            direction = -vel / max(np.linalg.norm(vel), 1e-9)
            if i < 135:
                force["f"] = force["f"] + (6.0 if spike else 1.5) * direction
            f = force["f"]
            v = v + np.r_[f / WRIST_FT.force_resolution, np.cross(tool, f) / WRIST_FT.torque_resolution]
        return np.round(v)

    verdicts = drive(svc, 160, wrench, command=moving)
    if spike:
        assert verdicts[115].failed.any()  # the spike is flagged
    flagged = sum(int(v.failed.any()) for v in verdicts[119:])
    assert flagged <= 2, [v.failed.astype(int).tolist() for v in verdicts[119:]]
    events = svc.take_events()
    assert any(e.data["window_start_ns"] >= 119 * FT_NS for e in events)
    if spike:
        assert not any(v.failed.any() for v in verdicts[116:]), [v.failed.astype(int).tolist() for v in verdicts[116:]]
        assert events[-1].data["window_start_ns"] == 120 * FT_NS


def test_point_contact_tells_a_load_on_the_tool_from_a_common_offset():
    f = np.array([2.0, -1.0, -8.0])
    p = np.array([0.01, 0.0, 0.11])
    d = np.r_[f / WRIST_FT.force_resolution, np.cross(p, f) / WRIST_FT.torque_resolution]
    assert point_contact(d, 0.03)
    assert not point_contact(np.full(6, 200.0), 0.03)
    assert not point_contact(np.array([0, 0, 0, 30.0, 0, 0]), 0.03)


def _faulted_drive(fast: bool):
    """A moving arm, healthy readings with the motion's load, faults of several kinds and a
    contact: every verdict and the learned state, on the fast path or on numpy alone."""
    rng = np.random.default_rng(12)
    noise = np.array(WRIST_FT.noise_std_counts)
    svc = service()
    watcher = svc.watcher(WRENCH.name)
    watcher.fast = fast
    model = watcher.model
    moving = lambda t: READY + np.r_[0.05, 0, 0, -0.08, 0, 0.08, 0, 0.01] * np.sin(t * 1e-9)
    held = {}

    def wrench(i, t):
        row = model.row(t)
        v = np.round(REST - model.table[0] + model.table[row if row is not None else -1] + noise * rng.standard_normal(6))
        if 40 <= i < 45:
            v = v + 150.0
        if 60 <= i < 66:
            v = held.setdefault("v", v)
        if 80 <= i < 84:
            v = 3.0 * v
        if 100 <= i < 112:
            v = v + np.r_[0, 0, -8.0 * (i - 99), 0, 0, 0]  # a push along the tool axis
        return v

    verdicts = drive(svc, 140, wrench, command=moving)
    return verdicts, watcher


def test_the_fast_path_gives_what_the_numpy_path_gives():
    fast, w_fast = _faulted_drive(True)
    slow, w_slow = _faulted_drive(False)
    assert sum(int(v.failed.any()) for v in fast) > 10  # the faults took the numpy path
    for a, b in zip(fast, slow):
        np.testing.assert_array_equal(a.failed, b.failed)
        np.testing.assert_array_equal(a.masked, b.masked)
        np.testing.assert_array_equal(a.expected, b.expected)
        np.testing.assert_array_equal(a.score, b.score)
    np.testing.assert_array_equal(w_fast.offset, w_slow.offset)
    np.testing.assert_array_equal(w_fast.spread, w_slow.spread)
    assert [e.data for e in w_fast.take_events()] == [e.data for e in w_slow.take_events()]


def test_the_service_wrench_mission_gets_the_wrench_watcher():
    params = load_mission(bundled("service_wrench")).predictor.params
    assert isinstance(PredictorService(params).watcher(WRENCH.name), WrenchWatcher)


def test_a_cell_whose_healthy_wrench_moves_more_than_the_noise_is_learned_and_a_fault_there_still_flagged():
    # a stiffer solver shakes the fingers: a vertical force at the tool point, several counts each sample
    rng = np.random.default_rng(21)
    noise = np.array(WRIST_FT.noise_std_counts)
    lever = np.array(WRIST_FT.tool_point_m)

    def wrench(i, t):
        push = np.array([1.5, 1.5, 6.0]) * rng.standard_normal(3)  # counts of force
        torque = np.cross(lever, push * WRIST_FT.force_resolution) / WRIST_FT.torque_resolution
        v = REST + np.r_[push, torque] + noise * rng.standard_normal(6)
        return np.round(v + (200.0 if 150 <= i < 155 else 0.0))

    verdicts = drive(service(), 170, wrench)
    assert sum(int(v.failed.sum()) for v in verdicts[60:149]) <= 2  # learned within its first second
    assert all(v.failed.all() for v in verdicts[149:154])  # a bias on every channel is still a fault


def test_a_late_stream_is_failed_past_the_readings_it_repeats():
    rng = np.random.default_rng(22)
    noise = np.array(WRIST_FT.noise_std_counts)
    swing = lambda i: np.r_[0, 0, 30.0 * np.sin(i / 4.0), 0, 0, 0]  # a load that keeps changing
    true = {i: np.round(REST + swing(i) + noise * rng.standard_normal(6)) for i in range(0, 121)}
    late = lambda i, t: true[i - 5] if 80 <= i < 95 else true[i]
    svc = service(wrench_gate=1e6, wrench_gate_flagged=1e6)  # no expectation tells: only the stream's history
    verdicts = drive(svc, 120, late)
    flagged = [i + 1 for i, v in enumerate(verdicts) if v.failed.any()]
    assert set(range(82, 95)) <= set(flagged)  # from its third repeat to its end
    assert not [i for i in flagged if i < 80]


def test_a_part_taken_by_the_fingers_is_the_payload_and_a_gain_while_holding_it_is_a_fault():
    rng = np.random.default_rng(23)
    noise = np.array(WRIST_FT.noise_std_counts)
    closed = lambda t: READY - np.r_[0, 0, 0, 0, 0, 0, 0, 0.08] * (t >= 1.5e9)  # the fingers close at 1.5 s
    part = 0.15 / WRIST_FT.force_resolution * 9.81  # a 0.15 kg part at the tool point: Fz counts
    load = lambda i: np.r_[0, 0, part * min(max(i - 90, 0), 5) / 5, 0, 0, 0]  # lifted over five readings

    def wrench(i, t):
        v = np.round(REST + load(i) + noise * rng.standard_normal(6))
        return 3.0 * v if 140 <= i < 145 else v

    verdicts = drive(service(), 160, wrench, command=closed)
    assert sum(int(v.failed.any()) for v in verdicts[:139]) <= 1
    assert all(v.failed.any() for v in verdicts[139:144])


def test_a_push_across_the_fingers_while_the_arm_moves_along_the_tool_is_a_contact():
    rng = np.random.default_rng(24)
    noise = np.array(WRIST_FT.noise_std_counts)
    svc = service()
    model = svc.watcher(WRENCH.name).model
    descending = lambda t: READY + np.r_[0, 0.1, 0, 0.1, 0, 0, 0, 0] * t * 1e-9  # a slow approach
    tool = np.array(WRIST_FT.tool_point_m)

    def wrench(i, t):
        row = model.row(t)
        v = REST - model.table[0] + model.table[row if row is not None else -1] + noise * rng.standard_normal(6)
        if 100 <= i < 103:  # the fingers brush a part's side: 25 N across the tool, at its point
            f = np.array([25.0, 0.0, 0.0])
            v = v + np.r_[f / WRIST_FT.force_resolution, np.cross(tool, f) / WRIST_FT.torque_resolution]
        return np.round(v)

    verdicts = drive(svc, 130, wrench, command=descending)
    assert not any(v.failed.any() for v in verdicts[99:102])
    assert any(abs(e.data["window_start_ns"] - 100 * FT_NS) <= FT_NS for e in svc.take_events())


def test_what_the_watcher_learned_goes_to_a_file_and_back():
    svc = service()
    drive(svc, 60, healthy(np.random.default_rng(3)))
    learned = svc.watcher(WRENCH.name)
    arrays = learned.state("w/")
    assert set(arrays) == {"w/offset", "w/spread", "w/gain"}
    fresh = service().watcher(WRENCH.name)
    assert fresh.state("w/") == {}  # it has read nothing
    fresh.load({}, "w/")  # a file of the monitor alone: nothing to take
    assert fresh.state("w/") == {}
    fresh.load(arrays, "w/")
    for name in ("offset", "spread", "gain"):
        np.testing.assert_array_equal(getattr(fresh, name), getattr(learned, name))
    assert set(fresh.state("w/")) == set(arrays)  # what it loaded, it keeps for the next file
    with pytest.raises(ValueError, match="w/gain"):
        fresh.load({**arrays, "w/gain": np.zeros(5)}, "w/")


def test_a_servo_transient_the_sensor_reads_in_part_is_no_fault_and_reaches_the_monitor_as_read():
    """A motion from rest that the servo starts more softly than the model: the healthy wrench
    carries a fifth of the predicted inertial load. The watcher flags none of it, and its monitor
    opens the windows the monitor alone opens on the same wrench."""

    def run(watcher):
        rng = np.random.default_rng(6)
        clean = healthy(rng)
        svc = service(watchers={WRENCH.name: watcher})
        model = WrenchWatcher(WRENCH, svc.settings).model  # the same servo model, fed the same commands
        moving = lambda t: READY + np.r_[0, 0.05, 0, -0.1, 0, 0.05, 0, 0] * (t > 2e9)
        rest = {}

        def wrench(i, t):
            row = model.row(t)
            row = row if row is not None else -1
            pred = model.table[row]
            rest.setdefault("load", pred.copy())
            return np.round(clean(i, t) + pred - rest["load"] - 0.8 * model.inertia[row])

        def command(t):
            model.command(t, moving(t))
            return moving(t)

        verdicts = drive(svc, 160, wrench, command=command)
        return verdicts, [e.data["window_start_ns"] for e in svc.take_events()]

    verdicts, windows = run("wrench")
    assert not any(v.failed.any() for v in verdicts), [i for i, v in enumerate(verdicts) if v.failed.any()]
    assert windows == run("grasp")[1]
