"""The IR watcher's doubt of the map: a pose estimate that lost the robot makes the map disagree
with many healthy sensors at once, reading after reading; faults on a few sensors do not."""

from __future__ import annotations

import numpy as np

from common.streams import IR
from predictor.service import PredictorService

IR_NS = round(IR.period_ms * 1_000_000)


def far_ring(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(noise-free, read) of a healthy ring in the open: each sensor near its far level."""
    level = np.tile(rng.uniform(55, 75, 8), (n, 1))
    read = np.clip(np.round(level + rng.normal(0, 1, level.shape) * (3 + 0.02 * level)), 0, 1023)
    return level, read


def flags_of(readings: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """The flags of each reading given its expectation (deviation 0.5: trusted), from the shipped model."""
    watcher = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    none = np.zeros(8, dtype=bool)
    out = []
    for k, (z, e) in enumerate(zip(readings, expected)):
        watcher.expect(k * IR_NS, e, 0.5)
        out.append(watcher.observe(k * IR_NS, z, none)[0].copy())
    return np.array(out)


def test_a_map_that_expects_a_wall_the_healthy_ring_does_not_see_is_set_aside():
    rng = np.random.default_rng(21)
    level, read = far_ring(200, rng)
    lost = level.copy()
    lost[:, :5] = 300.0  # the pose estimate puts a wall beside the robot where there is none
    flags = flags_of(read, lost)
    assert flags[:, :5].mean() < 0.05, f"flagged {flags[:, :5].mean():.0%} of the healthy sensors the map doubts"


def test_faults_on_a_few_sensors_with_a_good_map_are_still_the_maps_to_find():
    rng = np.random.default_rng(22)
    level, read = far_ring(200, rng)
    faulted = read.copy()
    faulted[50:100, 1] = 40.0 + (np.arange(50) % 2)  # two sensors read wrong for 2.5 s
    faulted[50:100, 4] = 300.0 + (np.arange(50) % 3)
    flags = flags_of(faulted, level)
    assert flags[50:100, [1, 4]].all()
    assert flags[:, [0, 2, 3, 5, 6, 7]].mean() <= 0.01
