"""The counter watcher on encoder counts: what it follows after a flag, and what it never follows."""

from __future__ import annotations

import numpy as np

from common.streams import ENCODERS
from predictor.service import PredictorService

PERIOD_NS = round(ENCODERS.period_ms * 1_000_000)


def run(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(flags, masked) of each row of ``counts`` ((m, 2) pulses) through a fresh service."""
    service = PredictorService({"streams": [ENCODERS.name]})
    verdicts = [service.observe(ENCODERS.name, k * PERIOD_NS, c) for k, c in enumerate(counts)]
    return np.array([v.failed for v in verdicts]), np.array([v.masked for v in verdicts])


def test_wrong_counts_drawn_anew_at_every_reading_are_never_followed_however_long_they_last():
    rng = np.random.default_rng(4)
    counts = 20.0 * np.arange(200)[:, None] + np.array([0.0, 3.0])
    counts[50:70, 0] = rng.integers(-2**31, 2**31 - 1, 20)  # a replaced left count for 20 readings
    flags, masked = run(counts)
    assert flags[50:70, 0].all(), f"let through: {np.flatnonzero(~flags[50:70, 0]) + 50}"
    assert np.abs(masked[:, 0] - 20.0 * np.arange(200)).max() < 1e-9
    assert not flags[70:].any() and not flags[:50].any()


def test_a_counter_whose_rate_changes_at_once_is_followed_at_its_new_rate():
    """A wheel that stops dead and rolls back (a crash): the rate goes from +100 to -25 pulses a
    period in one reading; a few readings are flagged, then the counter is followed at the rate
    of its own readings, not extrapolated at the rate from before."""
    k = np.arange(200)
    rate = np.where(k < 100, np.minimum(10.0 * k, 100.0), -25.0)  # from rest, then the crash
    counts = np.cumsum(rate)[:, None] + np.array([0.0, 5.0])
    flags, masked = run(counts)
    assert not flags[:100].any()
    assert flags[100:, 0].sum() <= 3, f"flagged: {np.flatnonzero(flags[:, 0])}"
    assert not flags[104:].any()
    assert np.abs(masked[104:] - counts[104:]).max() == 0


def test_a_wrong_first_count_is_dropped_after_one_reading():
    """The episode's first count replaced: the next count that agrees with the one after it is
    followed, not held at the first until four flags went by."""
    counts = 10.0 * np.arange(50)[:, None] + np.array([0.0, 3.0])
    counts[0, 0] = -1.4e9
    flags, masked = run(counts)
    assert flags[:, 0].sum() <= 1 and not flags[:, 1].any()
    assert np.abs(masked[2:] - counts[2:]).max() == 0


def test_a_turn_that_begins_under_a_replaced_count_is_healthy_again_at_once():
    """The rate changes by up to the gate per reading while two counts are replaced: the first
    healthy count after them lies within the gate grown over the gap, and is not flagged."""
    k = np.arange(120)
    rate = np.where(k < 60, 30.0, np.maximum(30.0 - 20.0 * (k - 59), -45.0))  # a wheel reversing
    counts = np.cumsum(rate)[:, None] + np.array([0.0, 9.0])
    counts[60:62, 0] = [-6.9e8, 1.7e8]
    flags, _ = run(counts)
    assert np.flatnonzero(flags[:, 0]).tolist() == [60, 61]
