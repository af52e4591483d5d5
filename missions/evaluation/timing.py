"""What one ``observe`` of the service costs outside a mission's loop, and the filterpy step it
is measured against (the loop's own times come from :func:`missions.evaluation.evaluate`'s
``times``)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Iterable

import numpy as np

from common.streams import ENCODERS, IR, WHEEL_CMD
from predictor.service import load_service

__all__ = ["filterpy_step_us", "isolated_observe_us", "percentiles_us"]


def percentiles_us(times_ns: Iterable[int], qs: tuple[float, ...] = (50, 99)) -> list[float]:
    """Percentiles ``qs`` of times in ns, in us."""
    times = list(times_ns)
    return [float(np.percentile(times, q)) / 1e3 for q in qs]


def filterpy_step_us(n: int = 3000) -> float:
    """Median time (us) of one filterpy ``KalmanFilter`` predict + update (constant velocity,
    one element): the cost the service's hot path is held against, measured in this process."""
    from predictor.service.kalman import filterpy_twin

    kf = filterpy_twin(IR.period_ms * 1e-3, 4e6, 25.0)
    z = np.array([[60.0]])
    clock = time.perf_counter_ns
    times = []
    for _ in range(n):
        t0 = clock()
        kf.predict()
        kf.update(z)
        times.append(clock() - t0)
    return float(np.median(times)) / 1e3


def isolated_observe_us(model: Path, n: int = 3000) -> dict[str, list[float]]:
    """Observe times of the headline configuration's calls made back to back: a wheel command
    with its desired one shared, encoder counts, an IR reading with its expected reading (p50,
    p99 in us); the service warm-started from ``model``."""
    service = load_service(model)
    rng = np.random.default_rng(0)
    desired = np.array([10.0, 12.0])
    expected = np.full(IR.size, 60.0)
    spread = np.full(IR.size, 0.5)
    clock = time.perf_counter_ns
    out = {}
    calls = (
        (WHEEL_CMD.name, lambda k: service.plan(WHEEL_CMD.name, k, desired), lambda k: desired.copy()),
        (ENCODERS.name, lambda k: None, lambda k: np.array([5.0 * k, 5.0 * k])),
        (IR.name, lambda k: service.expect(IR.name, k, expected, spread),
         lambda k: np.round(expected + 4.2 * rng.standard_normal(IR.size))),
    )
    for stream, before, value in calls:
        times = []
        for k in range(n):
            before(k)
            v = value(k)
            t0 = clock()
            service.observe(stream, k, v)
            times.append(clock() - t0)
        out[stream] = percentiles_us(times)
    return out
