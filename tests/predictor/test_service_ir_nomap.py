"""The IR watcher without a map: each sensor's ambient floor learned from its accepted readings,
and the free space learned in the odometry frame from them (a robot driving straight through an
empty arena, on plain arrays)."""

from __future__ import annotations

import numpy as np

from common.devices import ENCODER_PULSE_M, IR_NOISE_REL, IR_NOISE_STD_COUNTS
from common.streams import ENCODERS, IR
from predictor.service import PredictorService
from predictor.service.ir_ambient import SUPPORT, AmbientFloor

IR_NS = round(IR.period_ms * 1_000_000)
ENC_NS = round(ENCODERS.period_ms * 1_000_000)
SPEED_MPS = 0.1


def empty_arena(n: int, rng: np.random.Generator) -> np.ndarray:
    """Healthy readings of a ring that sees nothing: each sensor at its own ambient floor, with the
    device's noise ((n, 8) counts)."""
    floor = rng.uniform(50, 80, 8)
    return np.round(floor + rng.standard_normal((n, 8)) * (IR_NOISE_STD_COUNTS + IR_NOISE_REL * floor))


def drive(service: PredictorService, readings: np.ndarray, odometry: bool = True) -> np.ndarray:
    """The robot driving straight at SPEED_MPS, two encoder readings per IR reading; the flags."""
    pulses = SPEED_MPS * ENCODERS.period_ms * 1e-3 / ENCODER_PULSE_M
    flags = []
    per = IR_NS // ENC_NS
    for k, z in enumerate(readings):
        if odometry:
            for e in range(per):
                i = k * per + e
                service.observe(ENCODERS.name, i * ENC_NS, np.array([i * pulses, i * pulses]))
        flags.append(service.observe(IR.name, k * IR_NS, z).failed)
    return np.array(flags)


def service(**params) -> PredictorService:
    return PredictorService({"streams": [IR.name, ENCODERS.name], **params})


def test_a_black_cap_below_the_learned_floor_is_failed_and_the_floor_itself_is_not():
    rng = np.random.default_rng(3)
    floor = AmbientFloor(8, gate=4.5, mean_gate=1.9)
    healthy = empty_arena(200, rng)
    flags = []
    for k, z in enumerate(healthy):
        flags.append(floor.below(z))
        floor.learn(z, np.ones(8, dtype=bool), np.median(healthy[max(0, k - 4):k + 1], axis=0))
    assert (floor.support >= SUPPORT).all()
    level = healthy.mean(axis=0)
    assert np.abs(floor.level - level).max() < 2.0, (floor.level, level)
    assert np.mean(flags) < 0.005
    # a cap on sensor 2 at 15 counts below its floor, with a cap's small noise
    cap = healthy[:20].copy()
    cap[:, 2] = np.round(floor.level[2] - 15 + 2 * rng.standard_normal(20))
    caught = [floor.below(z)[2] for z in cap]
    assert np.mean(caught) >= 0.8, caught


def test_a_healthy_run_without_a_map_raises_few_alarms():
    readings = empty_arena(200, np.random.default_rng(5))
    flags = drive(service(), readings)
    assert flags.mean() < 0.005, flags.sum()


def test_a_drift_where_the_robot_has_seen_no_obstacle_is_failed_by_the_learned_surroundings():
    readings = empty_arena(200, np.random.default_rng(9))
    start = 100
    # the left sensor drifts by 80 counts/s: its view was cleared by the front-left one's, ahead
    readings[start:, 0] = np.minimum(readings[start:, 0] + 4.0 * np.arange(1, 101), 1000)
    high = readings[:, 0] > 200
    learned = drive(service(), readings)[:, 0]
    blind = drive(service(ir_clear_gate=None), readings)[:, 0]
    assert learned[high].mean() >= 0.9, learned[high].mean()
    assert learned[high].mean() > blind[high].mean() + 0.3, (learned[high].mean(), blind[high].mean())
    # without the encoder counts the watcher does not know where the robot is, and learns nothing
    unplaced = drive(service(), readings, odometry=False)[:, 0]
    assert unplaced[high].mean() < learned[high].mean() - 0.3


def test_a_drift_in_the_first_readings_of_a_run_is_failed_by_the_surroundings_before_the_floor_is_trusted():
    # the surroundings place their bound with a sensor's floor from its fifth reading within the
    # band on; the floor's own test waits for SUPPORT readings, which a drifting sensor never gets
    caught = []
    for seed in (1, 2, 3):
        readings = empty_arena(60, np.random.default_rng(seed))
        readings[12:, 0] = np.minimum(readings[12:, 0] + 8.0 * np.arange(1, 49), 1000)
        high = readings[:, 0] > 200
        assert high[:SUPPORT].any()
        flags = drive(service(), readings)[:, 0]
        assert not flags[:12].any()
        caught.append(flags[high].mean())
    assert min(caught) >= 0.9, caught
