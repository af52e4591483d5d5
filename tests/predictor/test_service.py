"""The predictor service's contract on plain arrays (no physics)."""

from __future__ import annotations

import subprocess
import sys
import zipfile

import numpy as np
import pytest

from common.errors import UserError
from common.events import Event
from common.streams import CATALOGUE, ENCODERS, GRASP_EVENTS, IR, JOINT_CMD, PREDICTOR_EVENTS, WHEEL_CMD, WRENCH
from predictor.maskers import MASKERS
from predictor.service import PredictorService, ServiceError, ServiceModelError, load_service, save_service
from predictor.service.fit import fit_ir
from predictor.service.kalman import ConstantVelocity, filterpy_twin
from predictor.service.scoring import against_world, detectable, detection, ir_noise

MS = 1_000_000
IR_NS = round(IR.period_ms * MS)
CMD_NS = round(WHEEL_CMD.period_ms * MS)


def synthetic_ir(n: int, rng: np.random.Generator, fault_rate: float = 0.3):
    """IR-like episodes on arrays: a floor per sensor, obstacles passing as smooth bumps, the
    device's noise, and faults on 1-3 of the six front sensors (white cover, dead, arbitrary
    value, spike). Returns (true, observed, failed)."""
    t = np.arange(n) * IR.period_ms * 1e-3
    floor = rng.uniform(50, 80, 8)
    true = np.tile(floor, (n, 1))
    for _ in range(max(1, n // 60)):
        centre, width, peak = rng.uniform(0, t[-1]), rng.uniform(0.5, 2.0), rng.uniform(100, 900)
        sensors = rng.choice(6, size=2, replace=False)
        bump = peak * np.exp(-0.5 * ((t - centre) / width) ** 2)
        true[:, sensors[0]] += bump
        true[:, sensors[1]] += 0.5 * bump
    true = np.clip(np.round(true + rng.normal(0, 1, true.shape) * (3 + 0.02 * true)), 0, 1023)
    observed, failed = true.copy(), np.zeros(true.shape, dtype=bool)
    i = 0
    while i < n:
        if rng.random() < fault_rate / 10:
            length = int(rng.integers(1, 20))
            targets = rng.choice(6, size=int(rng.integers(1, 4)), replace=False)
            kind = rng.integers(4)
            rows = slice(i, min(n, i + length))
            for s in targets:
                if kind == 0:
                    observed[rows, s] = np.clip(np.round(1020 + rng.normal(0, 2, len(t[rows]))), 0, 1023)
                elif kind == 1:
                    observed[rows, s] = 0
                elif kind == 2:
                    observed[rows, s] = rng.integers(0, 1024, len(t[rows]))
                else:
                    observed[rows, s] = np.clip(true[rows, s] + rng.choice([-500, 500]), 0, 1023)
                failed[rows, s] = True
            i += length + 5
        i += 1
    return true, observed, failed


def smooth_command(n: int, rng: np.random.Generator) -> np.ndarray:
    """A wheel command like the position mode's: trapezoidal speed ramps (units)."""
    out = np.zeros((n, 2))
    k = 0
    while k < n:
        length, peak = int(rng.integers(20, 60)), rng.uniform(-60, 60)
        ramp = np.minimum(1, np.minimum(np.arange(length), length - 1 - np.arange(length)) / 8)
        out[k:k + length, 0] = peak * ramp[: n - k]
        out[k:k + length, 1] = rng.choice([-1, 1]) * peak * ramp[: n - k]
        k += length
    return out


def test_every_stream_gets_a_verdict_and_bad_values_are_flagged_and_masked_finite():
    service = PredictorService()
    for name, s in CATALOGUE.items():
        mid = s._low + 0.51 * (s._high - s._low)  # off the middle: a wrench of zero on all six channels is a dead sensor's
        first = service.observe(name, 0, mid)
        assert first.failed.shape == first.masked.shape == first.expected.shape == first.score.shape == s.shape
        assert not first.failed.any()
        bad = mid.copy()
        bad[0], bad[-1] = np.nan, np.inf
        if s.size > 2:
            bad[1] = s.high[1] + 1
        v = service.observe(name, 10 * MS, bad)
        assert v.failed[0] and v.failed[-1] and (s.size <= 2 or v.failed[1]), name
        assert np.isfinite(v.masked).all(), name
        assert ((v.masked >= s._low) & (v.masked <= s._high)).all(), name
        assert ((v.score >= 0) & (v.score <= 1)).all(), name


def test_wrong_shape_unknown_stream_and_garbage_are_errors_naming_the_stream():
    service = PredictorService({"streams": [IR.name]})
    with pytest.raises(ServiceError, match="agv/ir: expected shape"):
        service.observe(IR.name, 0, np.zeros(7))
    with pytest.raises(ServiceError, match="unknown stream 'agv/laser'"):
        service.observe("agv/laser", 0, np.zeros(8))
    with pytest.raises(ServiceError, match="agv/wheel_cmd.*not registered"):
        service.observe(WHEEL_CMD.name, 0, np.zeros(2))
    with pytest.raises(ServiceError, match="agv/ir: a value must be"):
        service.observe(IR.name, 0, ["a"] * 8)
    with pytest.raises(ServiceError, match="agv/ir: feedback expected shape"):
        service.learn(IR.name, 0, np.zeros(3, dtype=bool))
    assert issubclass(ServiceError, UserError)
    # the service still answers after the errors
    assert service.observe(IR.name, 0, np.full(8, 60.0)).masked.shape == (8,)


def test_kalman_equations_are_filterpy_s():
    rng = np.random.default_rng(3)
    dt, q, r = 0.05, 4e3, 9.0
    ours = ConstantVelocity(1, dt, q, r)
    theirs = filterpy_twin(dt, q, r)
    z = np.cumsum(rng.normal(0, 5, 200)) + 100
    ours.update(z[:1], np.array([True]))  # a first value sets the position outright
    theirs.update(z[0])
    theirs.x[0, 0], theirs.x[1, 0] = z[0], 0.0
    for k in range(1, 200):
        x, s = ours.predict()
        theirs.predict()
        assert x[0] == pytest.approx(theirs.x[0, 0], rel=1e-9)
        assert s[0] == pytest.approx(theirs.P[0, 0] + r, rel=1e-6)
        use = k % 7 != 0  # a flagged value: predict only
        ours.update(z[k:k + 1], np.array([use]))
        theirs.update(z[k] if use else None)
        assert ours.x[0] == pytest.approx(theirs.x[0, 0], rel=1e-6)
        assert ours.v[0] == pytest.approx(theirs.x[1, 0], rel=1e-5, abs=1e-6)


def test_wheel_commands_against_the_shared_desired_command():
    rng = np.random.default_rng(5)
    service = PredictorService({"streams": [WHEEL_CMD.name]})
    desired = smooth_command(3000, rng)
    desired[100] = [140.0, -140.0]  # beyond the range: the robot clips it; equal is healthy
    flags, failed = [], []
    for k, d in enumerate(desired):
        observed = d.copy()
        hit = rng.random(2) < 0.1
        observed[hit] = rng.uniform(-127, 127, hit.sum())
        service.plan(WHEEL_CMD.name, k * CMD_NS, d)
        v = service.observe(WHEEL_CMD.name, k * CMD_NS, observed)
        assert np.array_equal(v.masked, np.clip(d, -127, 127))
        flags.append(v.failed)
        failed.append(hit)
    assert np.array_equal(np.array(flags), np.array(failed))


def test_wheel_commands_without_the_desired_one_use_the_stream_history():
    rng = np.random.default_rng(6)
    service = PredictorService({"streams": [WHEEL_CMD.name]})
    desired = smooth_command(4000, rng)
    flags, failed, big = [], [], []
    for k, d in enumerate(desired):
        observed = d.copy()
        hit = rng.random(2) < 0.01
        observed[hit] = np.clip(d[hit] + rng.choice([-1, 1], hit.sum()) * rng.uniform(20, 100, hit.sum()), -127, 127)
        v = service.observe(WHEEL_CMD.name, k * CMD_NS, observed)
        flags.append(v.failed)
        failed.append(hit)
        big.append(np.abs(v.masked - d) < 10)
    flags, failed = np.array(flags), np.array(failed)
    found = failed & (np.abs(np.clip(desired, -127, 127) - desired) < 1)
    assert (flags & found).sum() / found.sum() > 0.95
    assert (flags & ~failed).sum() / (~failed).sum() < 0.01
    assert np.array(big).mean() > 0.99  # masked values track the healthy command


def p_controlled_wheels(service, n: int, seed: int) -> dict[str, np.ndarray]:
    """Two wheels under a proportional position controller, ``command = 0.01 v_ref + 0.2 (r_ref -
    counts)`` (speed units; pulses and pulses/s), through ``service``: each period the counts are
    observed, then the command is computed from the masked counts;
    1% of commands are replaced by a value 20-100 units off. Every 40 periods a wheel is held
    back 150 pulses over 4 periods and let go over 4 (within the encoder watcher's gate), and
    the healthy command catches up, its rate changing by up to 9 units a period."""
    rng = np.random.default_rng(seed)
    dt = WHEEL_CMD.period_ms * 1e-3
    t = np.arange(n) * dt
    v_ref = 900.0 * np.stack([np.sin(2 * np.pi * t / 1.5), np.sin(2 * np.pi * t / 2.1 + 1)], axis=1)
    r_ref = np.cumsum(v_ref, axis=0) * dt
    k = np.arange(n)
    bump = 150.0 * np.sin(np.pi * np.minimum(k % 40, 8) / 8) ** 2
    counts = np.floor(r_ref - np.stack([np.where(k // 40 % 2 == 0, bump, 0.0), np.where(k // 40 % 2 == 1, bump, 0.0)], axis=1))
    true, flags, failed, masked = (np.zeros((n, 2)) for _ in range(4))
    for i in range(n):
        seen = service.observe(ENCODERS.name, i * CMD_NS, counts[i]).masked
        true[i] = 0.01 * v_ref[i] + 0.2 * (r_ref[i] - seen)
        observed = true[i].copy()
        hit = rng.random(2) < 0.01
        observed[hit] += rng.choice([-1, 1], hit.sum()) * rng.uniform(20, 100, hit.sum())
        v = service.observe(WHEEL_CMD.name, i * CMD_NS, np.clip(observed, -127, 127))
        flags[i], failed[i], masked[i] = v.failed, hit, v.masked
    return {"true": true, "flags": flags.astype(bool), "failed": failed.astype(bool), "masked": masked}


def test_wheel_commands_without_the_desired_one_follow_the_plan_through_the_encoder_counts():
    """With the counts watched too, the fallback judges the command plus the controller's gain
    times the counts, which follows the plan: a replaced command is caught and masked with what
    the controller commands, catch-up included; the catch-ups themselves are not flagged. These
    two wheels follow plans of their own (not one profile, as the position mode drives them), so
    only each wheel's own line can tell: the line is let flag alone (``wheel_line_gap``, off by
    default) and replace what it flags (``wheel_blind_mask``, off by default)."""
    settings = {"streams": [ENCODERS.name, WHEEL_CMD.name], "wheel_line_gap": 2, "wheel_blind_mask": True}
    r = p_controlled_wheels(PredictorService(settings), 4000, seed=8)
    flags, failed = r["flags"], r["failed"]
    assert (flags & failed).sum() / failed.sum() > 0.95
    after = np.zeros_like(failed)
    after[1:] = failed[:-1]
    assert (flags & ~failed & ~after).sum() == 0, "no false alarm but right after a replaced command"
    assert (flags & ~failed).sum() <= failed.sum()
    assert np.mean(np.abs(r["masked"] - r["true"])[failed] < 2.0) > 0.95


def run_ir(service, observed):
    service.watcher(IR.name).reset_history()
    return np.array([service.observe(IR.name, k * IR_NS, o).failed for k, o in enumerate(observed)])


def test_ir_cold_start_rules_then_learning_from_feedback():
    rng = np.random.default_rng(7)
    true, observed, failed = synthetic_ir(1500, rng)
    cold = PredictorService({"streams": [IR.name]})
    flags = run_ir(cold, observed)
    found = detectable(true, observed, failed, ir_noise(true), 1023)
    r = detection(flags, failed, found)
    assert r["recall"] > 0.9 and r["false_alarm"] < 0.02, r
    warm = PredictorService({"streams": [IR.name], "learn_every": 100})
    fit_ir(warm, observed, failed, passes=1, final_steps=200)
    true2, observed2, failed2 = synthetic_ir(1500, np.random.default_rng(8))
    found2 = detectable(true2, observed2, failed2, ir_noise(true2), 1023)
    r2 = detection(run_ir(warm, observed2), failed2, found2)
    assert warm.watcher(IR.name).learner.net.trained
    assert r2["recall"] > 0.85 and r2["false_alarm"] < 0.02, r2


def test_the_ir_warm_start_learns_from_every_reading_not_only_the_buffers_latest():
    # faults only in the first 600 readings; the learning buffer (16,384 sensor values: 2,048
    # readings) keeps only the last, fault-free ones, so a warm start that trained on the buffer
    # alone would learn nothing
    rng = np.random.default_rng(12)
    _, observed, failed = synthetic_ir(600, rng)
    _, clean, _ = synthetic_ir(2100, rng, fault_rate=0.0)
    service = PredictorService({"streams": [IR.name]})
    fit_ir(service, np.concatenate([observed, clean]), np.concatenate([failed, np.zeros((2100, 8), dtype=bool)]),
           passes=1, final_steps=200)
    assert service.watcher(IR.name).learner.net.trained
    # and what it learned is a detector (on these easy synthetic faults the fixed rules alone reach
    # about 97% at 1.8%: the point here is only that the early faults were learned from)
    true2, observed2, failed2 = synthetic_ir(1500, np.random.default_rng(13))
    r = detection(run_ir(service, observed2), failed2, detectable(true2, observed2, failed2, ir_noise(true2), 1023))
    assert r["recall"] > 0.8 and r["false_alarm"] < 0.03, r


def test_ir_map_expectation_is_used_and_replaces_failed_values():
    service = PredictorService({"streams": [IR.name]})
    for k in range(20):
        service.observe(IR.name, k * IR_NS, np.full(8, 60.0) + k % 2)
    predicted = np.array([60, 400, 60, 60, 60, 60, 60, 60.0])
    service.expect(IR.name, 20 * IR_NS, predicted, 5.0)
    v = service.observe(IR.name, 20 * IR_NS, np.array([60, 60, 60, 60, 60, 60, 60, 61.0]))  # a black cap on 1
    assert v.failed[1] and not v.failed[0] and v.masked[1] == 400
    with pytest.raises(ServiceError, match="agv/wheel_cmd: its detector takes no outside expectation"):
        PredictorService().expect(WHEEL_CMD.name, 0, np.zeros(2))


def test_prequential_report_judges_each_verdict_before_learning():
    service = PredictorService({"streams": [IR.name]})
    service.observe(IR.name, 0, np.full(8, 60.0))
    service.learn(IR.name, 0, np.zeros(8, dtype=bool))
    v = service.observe(IR.name, IR_NS, np.array([0, 60, 60, 60, 60, 60, 60, 60.0]))
    assert v.failed[0]
    service.learn(IR.name, IR_NS, np.eye(8, dtype=bool)[0])
    report = service.report()[IR.name]
    assert (report["tp"], report["fp"], report["fn"], report["tn"]) == (1, 0, 0, 15)


class FakeClassifier:
    """A window classifier without torch: 'collision' when the mean |Fz| is large."""

    classes = ("normal", "collision")

    def predict_proba(self, windows):
        big = np.abs(windows[:, :, 2]).mean(axis=1) > 200
        return np.stack([np.where(big, 0.1, 0.9), np.where(big, 0.9, 0.1)], axis=1)


def test_grasp_onset_window_and_verdict_event():
    # the monitor's own behaviour: the grasp monitor alone watches the wrench
    service = PredictorService({"streams": [WRENCH.name], "onset_counts": 30, "watchers": {WRENCH.name: "grasp"}})
    service.set_classifier(FakeClassifier())
    period = round(WRENCH.period_ms * MS)
    rng = np.random.default_rng(9)
    samples = [rng.normal(0, 3, 6) for _ in range(40)]
    samples += [np.array([0, 0, -500.0 - 10 * k, 0, 0, 0]) for k in range(20)]
    samples += [rng.normal(0, 3, 6) for _ in range(40)]
    events = []
    for k, s in enumerate(samples):
        service.observe(WRENCH.name, k * period, s)
        events.extend(service.take_events())
    assert len(events) == 1
    e = events[0]
    assert e.topic == PREDICTOR_EVENTS and e.kind == "grasp_verdict"
    assert e.data["window_start_ns"] == 40 * period and e.t_ns == 54 * period and e.data["samples"] == 15
    assert e.data["class"] == "collision" and e.data["probabilities"]["collision"] == pytest.approx(0.9)
    service.feedback(GRASP_EVENTS, e.t_ns, {"class": "collision"})
    assert service.report()["grasp"] == {"windows": 1, "accuracy": 1.0}
    # an onset chosen outside: the next 15 samples, whatever their force
    service.trigger_window(100 * period)
    for k in range(15):
        service.observe(WRENCH.name, (100 + k) * period, np.zeros(6))
    (e2,) = service.take_events()
    assert e2.data["class"] == "normal" and e2.data["window_start_ns"] == 100 * period
    Event(e2.topic, e2.t_ns, e2.kind, e2.source, e2.data).to_json()  # plain JSON


def _motion_onset(streams) -> int:
    """Where a slow ramp's window starts (in samples) when the wrench's rest level moved by 15
    counts while the arm rested (under the 20-count rule: no onset), then the arm moved (the
    grasp monitor alone: the synthetic wrench is no arm's)."""
    service = PredictorService({"streams": streams, "watchers": {WRENCH.name: "grasp"}})
    period = round(WRENCH.period_ms * MS)
    start = 40  # the command moves from here; the wrench ramps from start + 3
    rest = np.array([0.1, -0.2, 0.3, 0.5, -0.4, 0.2, 0.0, 0.0])
    for k in range(start + 30):
        if JOINT_CMD.name in streams:
            service.observe(JOINT_CMD.name, k * period, rest + 1e-3 * max(0, k - start + 1))
        fz = 0.0 if k < 20 else 15.0 - 3.0 * max(0, k - start - 2)
        service.observe(WRENCH.name, k * period, np.array([0.0, 0.0, fz, 0.0, 0.0, 0.0]))
    (event,) = service.take_events()
    return event.data["window_start_ns"] // period


def test_the_grasp_monitor_takes_its_baseline_when_the_arm_starts_to_move():
    # the robot's rule: F0 at the start of the motion (15 counts), so the ramp 15 - 3j is detected
    # at j = 7 (-6, 21 counts off); a baseline from the rest before (0) would see it at j = 12
    assert _motion_onset([WRENCH.name, JOINT_CMD.name]) == 40 + 9
    assert _motion_onset([WRENCH.name]) == 40 + 14


def test_save_load_round_trip_and_corrupt_files_are_refused(tmp_path):
    rng = np.random.default_rng(10)
    _, observed, failed = synthetic_ir(800, rng)
    service = PredictorService({"streams": [IR.name, WHEEL_CMD.name]})
    fit_ir(service, observed, failed, passes=1, final_steps=50)
    path = save_service(service, tmp_path / "service.npz")
    again = load_service(path)
    assert again.streams == service.streams
    a, b = run_ir(service, observed[:200]), run_ir(again, observed[:200])
    assert np.array_equal(a, b)
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("agv/ir.ring_coef.npy")
    name_len, extra_len = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little"), \
        int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
    raw[info.header_offset + 30 + name_len + extra_len + info.compress_size // 2] ^= 0xFF  # one array's stored bytes
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(ServiceModelError, match="flipped.npz"):
        load_service(bad)
    with np.load(path, allow_pickle=False) as z:  # a changed weight under the old metadata
        arrays = {k: z[k] for k in z.files}
    arrays["agv/ir.threshold"] = arrays["agv/ir.threshold"] + 0.1
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(ServiceModelError, match="edited.npz: checksum mismatch"):
        load_service(tmp_path / "edited.npz")
    short = tmp_path / "short.npz"
    short.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ServiceModelError, match="short.npz: not a readable service model archive"):
        load_service(short)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(ServiceModelError, match="other.npz: missing metadata"):
        load_service(other)
    with pytest.raises(ServiceModelError, match="missing.npz: no such model file"):
        load_service(tmp_path / "missing.npz")


def test_registered_as_the_service_masker_and_params_are_checked(tmp_path):
    masker = MASKERS["service"]({"false_alarm": 0.01})
    assert isinstance(masker, PredictorService)
    masked, flags = masker.mask(IR.name, 0, np.array([np.nan] + [60.0] * 7))
    assert flags[0] and np.isfinite(masked).all()
    with pytest.raises(ValueError, match="unknown_key"):
        MASKERS["service"]({"unknown_key": 1})
    path = save_service(PredictorService({"streams": [IR.name]}), tmp_path / "m.npz")
    assert MASKERS["service"]({"model": str(path)}).streams == (IR.name,)


def test_importing_the_service_pulls_in_neither_torch_nor_pybullet_nor_cell():
    code = ("import sys, predictor.maskers, predictor.service; "
            "bad = [m for m in ('torch', 'pybullet', 'cell', 'filterpy') if m in sys.modules]; "
            "assert not bad, bad; assert 'service' in predictor.maskers.MASKERS")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_ir_map_catches_a_cap_near_the_expected_level_by_its_persistence():
    rng = np.random.default_rng(12)
    service = PredictorService({"streams": [IR.name]})
    expected = np.full(8, 60.0)
    noise = 3 + 0.02 * expected
    flags, failed = [], []
    for k in range(1200):
        z = np.round(expected + rng.normal(0, 1, 8) * noise)
        cap = 300 <= k < 340
        if cap:  # a black cap whose level is 2.5 deviations above the far reading: no single reading stands out
            z[2] = np.round(71 + rng.normal(0, 2))
        service.expect(IR.name, k * IR_NS, expected, 0.5)
        flags.append(service.observe(IR.name, k * IR_NS, z).failed)
        failed.append(np.eye(8, dtype=bool)[2] & cap)
    flags, failed = np.array(flags), np.array(failed)
    assert flags[303:340, 2].mean() > 0.9, "a level held off the map's prediction is flagged within a few readings"
    assert (flags & ~failed).sum() / (~failed).sum() < 0.005


def test_ir_map_holds_a_value_read_five_times_in_a_row_stuck_even_where_the_map_expects_it():
    rng = np.random.default_rng(15)
    expected = np.full(8, 120.0)
    noise = 3 + 0.02 * expected
    for path in ("float", "numpy"):
        watcher = PredictorService({"streams": [IR.name]}).watcher(IR.name)
        if path == "numpy":
            watcher.fast_path = None
        none = np.zeros(8, dtype=bool)
        flags = []
        for k in range(60):
            z = np.round(expected + rng.normal(0, 1, 8) * noise)
            if k >= 40:  # sensor 4 stuck at a value 0.7 deviations from the prediction
                z[4] = np.round(expected[4] + 0.7 * noise[4])
            watcher.expect(k * IR_NS, expected, 0.5)
            flags.append(watcher.observe(k * IR_NS, z, none)[0].copy())
        flags = np.array(flags)
        assert not flags[40:44, 4].any(), path  # near the prediction: no single reading, nor four, is evidence
        assert flags[44:, 4].all(), path  # the fifth equal reading is
        assert not flags[:40].any() and not np.delete(flags, 4, axis=1).any(), path


def test_ir_map_counts_repeats_from_an_episodes_first_reading():
    for path in ("float", "numpy"):
        watcher = PredictorService({"streams": [IR.name]}).watcher(IR.name)
        if path == "numpy":
            watcher.fast_path = None
        flags = []
        for k in range(5):  # the same reading, on the map's prediction, from the first one on
            watcher.expect(k * IR_NS, np.full(8, 60.0), 0.5)
            flags.append(watcher.observe(k * IR_NS, np.full(8, 60.0), np.zeros(8, dtype=bool))[0].any())
        assert flags == [False] * 4 + [True], path  # the fifth equal reading, not the fourth


def test_ir_map_watches_a_sensor_closer_right_after_it_failed():
    expected = np.full(8, 120.0)
    noise = 3 + 0.02 * expected
    spread = np.sqrt(0.5**2 + noise**2 + 1.0)
    for path in ("float", "numpy"):
        watcher = PredictorService({"streams": [IR.name]}).watcher(IR.name)
        if path == "numpy":
            watcher.fast_path = None
        none = np.zeros(8, dtype=bool)
        readings = [expected.copy() for _ in range(30)]
        readings[10][3] += 2.6 * spread[3]  # 2.6 deviations off, the sensor healthy before: within the gate
        readings[20][3] += 6.0 * spread[3]  # gross: failed
        readings[21][3] -= 2.6 * spread[3]  # 2.6 deviations off right after: failed too
        readings[22][3] -= 1.0 * spread[3]  # back within the closer gate: healthy
        flags = []
        for k, z in enumerate(readings):
            z = np.round(z + (k % 3) - 1.0)  # small changes, so that no value repeats
            watcher.expect(k * IR_NS, expected, 0.5)
            flags.append(watcher.observe(k * IR_NS, z, none)[0].copy())
        flags = np.array(flags)
        assert list(np.flatnonzero(flags[:, 3])) == [20, 21], path
        assert not np.delete(flags, 3, axis=1).any(), path


def test_an_expectation_of_the_wrong_shape_or_not_finite_is_refused_by_name():
    service = PredictorService({"streams": [IR.name]})
    with pytest.raises(ServiceError, match="agv/ir: expectation: expected 8 values"):
        service.expect(IR.name, 0, np.zeros(7))
    with pytest.raises(ServiceError, match="agv/ir: expectation: expected 8 values and one std or 8"):
        service.expect(IR.name, 0, np.zeros(8), np.ones(3))
    with pytest.raises(ServiceError, match="finite"):
        service.expect(IR.name, 0, np.full(8, np.nan))
    service.expect(IR.name, 0, np.zeros(8), np.ones(8))  # one std per value is fine


def test_the_ir_fast_path_on_python_floats_decides_and_remembers_as_the_numpy_path():
    rng = np.random.default_rng(13)
    true, observed, failed = synthetic_ir(600, rng)
    fast = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    slow = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    slow.fast_path = None  # always the numpy path
    none = np.zeros(8, dtype=bool)
    expected = np.clip(true + rng.normal(0, 1, true.shape), 0, 1023)
    # a sensor stuck while the expected reading moves away from it, through every test's range
    observed[300:340, 1] = observed[299, 1]
    expected[300:340, 1] = observed[299, 1] + np.linspace(0, 40, 40)
    for k, (z, e) in enumerate(zip(observed, expected)):
        for w in (fast, slow):
            w.expect(k * IR_NS, e, 0.5)
        a, b = fast.observe(k * IR_NS, z, none), slow.observe(k * IR_NS, z, none)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]), k
        a_h, b_h = fast.history.named(), slow.history.named()
        for name in ("x", "v", "run", "flag_run", "level", "map_mean", "prev", "prev_masked", "replay_2", "replay_5",
                     "hist", "raw"):
            assert np.allclose(a_h[name], b_h[name], rtol=0, atol=1e-9), (k, name)
    assert fast.last_x is None and slow.last_x is not None  # the fast path computed no features
    assert 0 < np.array(failed).sum()


def test_the_ir_fast_path_hands_its_history_to_the_numpy_path_between_readings():
    # runs of readings on the float path (nothing read back between them), then one whose
    # prediction is not trusted: the numpy path must start from the float path's history
    rng = np.random.default_rng(14)
    true, observed, _ = synthetic_ir(400, rng)
    fast = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    slow = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    slow.fast_path = None
    none = np.zeros(8, dtype=bool)
    expected = np.clip(true + rng.normal(0, 1, true.shape), 0, 1023)
    flagged = 0
    for k, (z, e) in enumerate(zip(observed, expected)):
        std = 500.0 if k % 7 == 6 else 0.5  # every seventh reading: the map is not trusted
        for w in (fast, slow):
            w.expect(k * IR_NS, e, std)
        a, b = fast.observe(k * IR_NS, z, none), slow.observe(k * IR_NS, z, none)
        assert np.array_equal(a[0], b[0]) and np.allclose(a[1], b[1], rtol=0, atol=1e-9), k
        flagged += int(a[0].sum())
    a_h, b_h = fast.history.named(), slow.history.named()
    for name in ("x", "v", "run", "flag_run", "level", "map_mean", "prev", "prev_masked", "replay_2", "replay_5", "hist",
                 "raw"):
        assert np.allclose(a_h[name], b_h[name], rtol=0, atol=1e-9), name
    assert flagged > 0


def test_a_grasp_verdict_decided_on_the_sample_its_outcome_arrives_is_paired_with_that_outcome():
    class Always:
        classes = ("normal", "collision")

        def predict_proba(self, windows):
            return np.array([[0.0, 1.0]] * len(windows))

    period = round(WRENCH.period_ms * MS)
    service = PredictorService({"streams": [WRENCH.name]})
    service.set_classifier(Always())
    service.trigger_window(0)
    for j in range(15):
        service.observe(WRENCH.name, j * period, [-1.0, -1.0, 62.0, -3.0, -1.0, 0.0])
    # the unit's outcome reaches the service before the Twin takes the verdict of the same sample
    service.feedback(GRASP_EVENTS, 14 * period, {"label": "collision"})
    assert [e.data["class"] for e in service.take_events()] == ["collision"]
    service.feedback(GRASP_EVENTS, 100 * period, {"label": "normal"})  # the next approach: no verdict
    assert service.outcomes == [("collision", "collision"), (None, "normal")]


def test_an_outcome_waits_for_the_verdict_of_a_window_its_approach_started():
    """The service's own onset can come a few samples after the robot's, so the robot's outcome
    arrives while the service still collects the window: the verdict, decided later, is this
    approach's, not the next one's; a verdict from before an approach is nobody's."""
    class Always:
        classes = ("normal", "fr_collision")

        def predict_proba(self, windows):
            return np.array([[0.0, 1.0]] * len(windows))

    period = round(WRENCH.period_ms * MS)
    rest = np.array([-1.0, -1.0, 62.0, -3.0, -1.0, 0.0])
    service = PredictorService({"streams": [WRENCH.name], "watchers": {WRENCH.name: "grasp"}})  # the monitor's pairing
    service.set_classifier(Always())
    for j in range(10):  # arms on the quiet samples
        service.observe(WRENCH.name, j * period, rest)
    for j in range(10, 20):  # onset at sample 10
        service.observe(WRENCH.name, j * period, rest + [0, 0, -40.0 - j, 0, 0, 0])
    # the robot's outcome of the approach that started at sample 2 arrives mid-window
    service.feedback(GRASP_EVENTS, 19 * period, {"label": "fr_collision", "start_ns": 2 * period})
    assert service.outcomes == []
    for j in range(20, 25):
        service.observe(WRENCH.name, j * period, rest + [0, 0, -60.0, 0, 0, 0])
    assert [e.data["class"] for e in service.take_events()] == ["fr_collision"]
    service.feedback(GRASP_EVENTS, 200 * period, {"label": "normal", "start_ns": 100 * period})
    assert service.outcomes == [("fr_collision", "fr_collision"), (None, "normal")]


def test_against_world_sets_a_near_world_failure_apart_and_bounds_a_per_reading_test():
    rng = np.random.default_rng(3)
    world = rng.uniform(50, 400, (4000, 8))
    true = world + rng.normal(0, 1, world.shape) * ir_noise(world)
    observed, failed = true.copy(), np.zeros(world.shape, dtype=bool)
    # a cap that reads the scene's own level while the healthy sample was 4 deviations off it:
    # counted as detectable against the healthy sample, yet as close to the scene as health
    true[0, 0] = world[0, 0] + 4 * ir_noise(world[0, 0])
    observed[0, 0], failed[0, 0] = world[0, 0] + 0.5, True
    # a replacement far from both
    observed[1, 1], failed[1, 1] = world[1, 1] + 300, True
    found = detectable(true, observed, failed, ir_noise(true), 1023.0)
    assert found[0, 0] and found[1, 1]
    flags = failed.copy()
    flags[0, 0] = False
    w = against_world(flags, found, failed, observed, true, world)
    assert (w["near_world"], w["near_world_flagged"], w["far_detectable"], w["recall_far"]) == (1, 0, 1, 1.0)
    # the oracle's gate flags 0.5 % of the clean values: about 2.8 deviations of a Gaussian
    assert 2.6 < w["oracle_gate"] < 3.0
    assert w["oracle_hits"] == 1 and w["oracle_recall"] == 0.5


def test_a_counter_that_jumps_for_good_is_followed_after_a_few_flags_at_its_rate():
    """Encoder counts at 20 pulses a period jump by 500 (a wheel slipped): the first readings
    after the jump are flagged, then the counter is followed at its rate, not at the jump's."""
    service = PredictorService({"streams": [ENCODERS.name]})
    counts = 20.0 * np.arange(300)[:, None] + np.array([0.0, 7.0])
    counts[100:, 0] += 500.0
    flags = np.array([service.observe(ENCODERS.name, k * CMD_NS, c).failed for k, c in enumerate(counts)])
    assert not flags[:100].any() and flags[100:103, 0].all()
    assert not flags[103:].any(), f"flagged again after the restart: {np.flatnonzero(flags[103:, 0])[:5] + 103}"
