"""The map's test for a late IR stream: readings replaying earlier ones exactly, three in a row at
one lag, while off the prediction."""

from __future__ import annotations

import numpy as np

from common.streams import IR
from predictor.service import PredictorService

IR_NS = round(IR.period_ms * 1_000_000)


def late_sensor(lag: int, fast: bool):
    """Sensor 2 of a ring near its far level reads, from reading 40 on, its healthy reading of ``lag``
    readings before (a late stream), while the map expects the scene coming nearer; the flags of
    each reading, the readings and the expected ones."""
    rng = np.random.default_rng(21)
    expected = np.full((80, 8), 60.0)
    expected[:, 2] = 60.0 + 3.0 * np.arange(80)  # the scene comes slowly nearer sensor 2
    healthy = np.round(expected + rng.normal(0, 4.2, expected.shape))
    observed = healthy.copy()
    observed[40:, 2] = healthy[40 - lag:80 - lag, 2]
    watcher = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    if not fast:
        watcher.fast_path = None
    none = np.zeros(8, dtype=bool)
    flags = []
    for k, (z, e) in enumerate(zip(observed, expected)):
        watcher.expect(k * IR_NS, e, 0.5)
        flags.append(watcher.observe(k * IR_NS, z, none)[0].copy())
    return np.array(flags), observed, expected


def test_a_late_sensor_is_failed_from_its_third_replayed_reading_off_the_map_on_both_paths():
    # the raw history holds the healthy readings a late stream replays for its first ``lag``
    # readings (later ones replay late ones): the third to the lag-th of them are failed
    for lag in (3, 4, 5):
        a, observed, expected = late_sensor(lag, fast=True)
        b, _, _ = late_sensor(lag, fast=False)
        assert np.array_equal(a, b), lag
        assert np.abs(observed[42:40 + lag, 2] - expected[42:40 + lag, 2]).min() > 3 + 0.02 * 200, lag
        assert a[42:40 + lag, 2].all(), (lag, a[40:46, 2])
    a, _, _ = late_sensor(2, fast=True)  # two replayed readings are not enough
    assert not a[40:42, 2].any()
