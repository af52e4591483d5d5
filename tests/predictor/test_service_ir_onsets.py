"""The IR watcher's tests over a sensor's recent residuals from the map: a small offset that
keeps to one side (a drift's onset, the cumulative sums) and residuals spread wider than a
healthy sensor's (a noise burst, the spread test), each within the per-reading gate, on both
the float path and the numpy path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.devices import IR_NOISE_REL, IR_NOISE_STD_COUNTS
from common.streams import IR
from predictor.service import PredictorService, ir_map

IR_NS = round(IR.period_ms * 1_000_000)
STD = 0.5
"""The prediction's deviation given with every expectation (counts): the map is trusted."""


def ring(n: int, rng: np.random.Generator) -> np.ndarray:
    """Expected readings of a ring in the open, each sensor near its far level and moving a little
    (no two readings of a sensor equal, so no repeat or replay test fires)."""
    return rng.uniform(55, 75, 8) + np.cumsum(rng.uniform(0.2, 0.4, (n, 8)), axis=0)


def at_residuals(expected: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """The readings whose residuals from ``expected`` are ``residuals`` (the watcher's own units:
    the healthy noise at the prediction, its deviation and a count of rounding, in quadrature)."""
    noise = IR_NOISE_STD_COUNTS + IR_NOISE_REL * expected
    return expected + residuals * np.sqrt(STD * STD + noise * noise + 1.0)


def flags_of(readings: np.ndarray, expected: np.ndarray, floats: bool) -> np.ndarray:
    """The flags of each reading given its expectation, on the float path or the numpy path only."""
    watcher = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    if not floats:
        watcher.fast_path = None
    none = np.zeros(8, dtype=bool)
    out = []
    for k, (z, e) in enumerate(zip(readings, expected)):
        watcher.expect(k * IR_NS, e, STD)
        out.append(watcher.observe(k * IR_NS, z, none)[0].copy())
    return np.array(out)


@pytest.fixture(params=[True, False], ids=["floats", "numpy"])
def floats(request):
    return request.param


def test_an_offset_below_the_running_means_gate_is_found_once_its_sum_climbs(floats, monkeypatch):
    rng = np.random.default_rng(31)
    expected = ring(40, rng)
    residuals = np.zeros((40, 8))
    offset = 0.95 * 3.2 * ir_map.MAP_MEAN_STD  # just inside the running mean's gate (map_gate 3.2)
    residuals[10:, 2] = offset
    readings = at_residuals(expected, residuals)
    flags = flags_of(readings, expected, floats)
    assert not flags[:, [0, 1, 3, 4, 5, 6, 7]].any()
    first = 10 + int(np.argmax(flags[10:, 2]))
    assert flags[first, 2] and not flags[:first, 2].any()
    monkeypatch.setattr(ir_map, "ONSET_GATE", math.inf)
    assert not flags_of(readings, expected, floats).any()  # no other test finds it


def test_residuals_spread_wider_than_a_healthy_sensors_fail_inside_the_gate(floats, monkeypatch):
    rng = np.random.default_rng(32)
    expected = ring(30, rng)
    residuals = np.zeros((30, 8))
    residuals[10:14, 5] = [2.9, -2.9, 2.9, -2.9]  # a noise burst: each within the gate, signs alternating
    readings = at_residuals(expected, residuals)
    flags = flags_of(readings, expected, floats)
    squares = np.cumsum(residuals[10:14, 5] ** 2)
    first = 10 + int(np.argmax(squares > ir_map.SPREAD_GATE))
    assert flags[first, 5] and not flags[:first, 5].any()
    assert not np.delete(flags, 5, axis=1).any()
    monkeypatch.setattr(ir_map, "SPREAD_GATE", math.inf)
    assert not flags_of(readings, expected, floats).any()


def test_one_residual_at_the_spread_tests_gate_after_quiet_readings_is_healthy(floats):
    rng = np.random.default_rng(33)
    expected = ring(30, rng)
    residuals = np.zeros((30, 8))
    residuals[12, 4] = 2.9
    assert not flags_of(at_residuals(expected, residuals), expected, floats).any()


def test_the_float_path_keeps_the_sums_and_squares_as_the_numpy_path():
    rng = np.random.default_rng(34)
    n = 300
    expected = ring(n, rng)
    residuals = rng.normal(0, 1, (n, 8))
    residuals[100:140, 3] += np.linspace(0, 4, 40)  # a drift
    residuals[200:215, 6] *= 3  # a noise burst
    readings = at_residuals(expected, residuals)
    fast = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    slow = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    slow.fast_path = None
    none = np.zeros(8, dtype=bool)
    names = ("onset_hi", "onset_lo", "square_1", "square_2", "square_3")
    climbed = 0.0
    for k, (z, e) in enumerate(zip(readings, expected)):
        for w in (fast, slow):
            w.expect(k * IR_NS, e, STD)
        a, b = fast.observe(k * IR_NS, z, none), slow.observe(k * IR_NS, z, none)
        assert np.array_equal(a[0], b[0]), k
        a_h, b_h = fast.history.named(), slow.history.named()
        for name in names:
            assert np.array_equal(a_h[name], b_h[name]), (k, name)
        climbed = max(climbed, float(a_h["onset_hi"].max()))
    assert climbed > 1.0  # the sums moved
