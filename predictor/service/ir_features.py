"""The IR ring's features and fixed rules: pure functions of one reading and the ring's history.

Fifteen features per sensor (:data:`FEATURES`, each read by its name through :data:`F`; the
last is the fixed rules' own score) go to the IR watcher's classifier; until it is trained, the
rules (:func:`rules`) decide. Every feature but the rules' score is clipped to a range in its
raw unit and scaled to about -3..3 (:data:`CLIP`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from common.devices import IR_FULL_SCALE, IR_NOISE_REL, IR_NOISE_STD_COUNTS, IR_SATURATED_COUNTS
from predictor.service.ir_history import FLAG_RUN, LEVEL, PREV, PREV_MASKED, RUN, V, X

__all__ = ["CLIP", "F", "FEATURES", "FeatureIndex", "certain", "features", "rules"]


class FeatureIndex(NamedTuple):
    """Each feature's row in a features array: the reading, the previous raw and masked
    readings, the Kalman and ring residuals (in their deviations), the run of equal readings,
    saturation, the distance above the sensor's lowest healthy reading, the mean of the other
    sensors, the residual from the median of the last five, the step from the previous reading
    (in noise deviations), the run of flagged readings, the spread of the last five raw readings
    (in noise deviations), the distance from the sensor's usual far level (in noise deviations),
    and the fixed rules' own score."""

    counts: int
    previous: int
    previous_masked: int
    kalman_residual: int
    ring_residual: int
    repeat_run: int
    saturated: int
    above_floor: int
    ring_mean: int
    median_residual: int
    step: int
    flagged_run: int
    spread: int
    above_level: int
    rules: int


FEATURES: tuple[str, ...] = FeatureIndex._fields
"""The classifier's features per sensor, in order."""
F = FeatureIndex(*range(len(FEATURES)))
"""Each feature's index by name: ``f[F.repeat_run]``."""

_FULL = IR_FULL_SCALE
CLIP: dict[str, tuple[float, float, float]] = {
    "counts": (0, _FULL, 1 / _FULL),
    "previous": (0, _FULL, 1 / _FULL),
    "previous_masked": (0, _FULL, 1 / _FULL),
    "kalman_residual": (-30, 30, 0.1),
    "ring_residual": (-30, 30, 0.1),
    "repeat_run": (0, 10, 0.1),
    "saturated": (0, 1, 1),
    "above_floor": (-100, 1000, 0.01),
    "ring_mean": (0, _FULL, 1 / _FULL),
    "median_residual": (-30, 30, 0.1),
    "step": (0, 60, 0.1),
    "flagged_run": (0, 20, 0.05),
    "spread": (0, 10, 0.3),
    "above_level": (-30, 30, 0.1),
}
"""Each scaled feature's ``(low, high, scale)``: clipped to low..high in its raw unit, then
multiplied by scale (to about -3..3). The rules' score is neither clipped nor scaled."""

_CLIPPED = len(CLIP)
assert F.previous_masked == F.previous + 1 and PREV_MASKED == PREV + 1  # copied as one block
assert tuple(CLIP) == FEATURES[:_CLIPPED] and FEATURES[_CLIPPED:] == ("rules",)
_LO = np.array([CLIP[n][0] for n in FEATURES[:_CLIPPED]], dtype=float)[:, None]
_HI = np.array([CLIP[n][1] for n in FEATURES[:_CLIPPED]], dtype=float)[:, None]
_SCALE = np.array([CLIP[n][2] for n in FEATURES[:_CLIPPED]], dtype=float)[:, None]


def features(z: np.ndarray, rows: np.ndarray, hist: np.ndarray, raw: np.ndarray, floor: np.ndarray,
             ring_coef: np.ndarray, ring_std: np.ndarray, dt: float, inv_sqrt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(features (n, 15), kalman prediction (n,))`` of reading ``z`` ((n,) counts, invalid values
    already replaced), from the ring's per-sensor histories ``rows`` (:mod:`~predictor.service.
    ir_history`), the last five masked and raw readings ``hist``, ``raw`` ((5, n)), each sensor's
    lowest healthy reading ``floor``, the ring reconstruction (``ring_coef`` (n, n + 1),
    ``ring_std``) and the fixed-gain Kalman filter's period ``dt`` (s) and inverse innovation
    deviation. Changes nothing."""
    n = z.size
    flag_run, prev = rows[FLAG_RUN], rows[PREV]
    xp = rows[X] + dt * rows[V]
    med = np.sort(hist, axis=0)[2]
    noise = IR_NOISE_STD_COUNTS + IR_NOISE_REL * med
    # a flagged sensor's prediction ages: its deviation grows as the filter's covariance
    # would without updates, so a detector that lost the signal lets it back in (none flagged:
    # a factor of 1, which changes nothing)
    aged = 1.0 / np.sqrt(1.0 + 0.5 * flag_run * flag_run) if flag_run.any() else 1.0
    f = np.empty((len(FEATURES), n))
    f[F.counts] = z
    f[F.previous:F.previous_masked + 1] = rows[PREV:PREV_MASKED + 1]
    f[F.kalman_residual] = (z - xp) * inv_sqrt_s * aged
    f[F.ring_residual] = (z - ring_coef[:, 0] - ring_coef[:, 1:] @ z) / ring_std
    f[F.repeat_run] = rows[RUN] + (z == prev)
    f[F.saturated] = z >= IR_SATURATED_COUNTS
    f[F.above_floor] = z - floor
    f[F.ring_mean] = (z.sum() - z) / (n - 1)
    f[F.median_residual] = (z - med) / noise * aged
    f[F.step] = np.abs(z - prev) / noise
    f[F.flagged_run] = flag_run
    f[F.spread] = (raw.max(axis=0) - raw.min(axis=0)) / noise
    f[F.above_level] = (z - rows[LEVEL]) / noise
    g = f[:_CLIPPED]
    np.minimum(np.maximum(g, _LO, out=g), _HI, out=g)
    g *= _SCALE
    f[F.rules] = rules(f)
    return f.T, xp


def rules(f: np.ndarray) -> np.ndarray:
    """Scores in 0..1 from fixed rules on the scaled features ((15, n), rows as :data:`FEATURES`),
    what decides before the classifier is trained."""
    history = np.minimum(np.abs(f[F.kalman_residual]), np.abs(f[F.median_residual])) * 1.25  # both views must disagree
    stuck = f[F.repeat_run] >= 0.4
    return np.minimum(np.maximum(history, stuck | certain(f.T).T), 1.0)


def certain(x: np.ndarray) -> np.ndarray:
    """Per sensor, the readings no healthy sensor gives, from the features ((n, 15), as
    :func:`features` returns them): more than 15 counts below the sensor's lowest healthy reading
    (a dead sensor reads 0, a healthy one never below its ambient floor's noise), or saturated
    straight after a masked reading below 800 counts (a white cover: an approach climbs through
    the curve). They fail whatever the classifier scores, which a classifier trained on a
    buffer of mostly far readings does not always learn (about 180 of 2,700 missed values of
    the no-map runs were dead sensors before)."""
    return (x[..., F.above_floor] < -0.15) | ((x[..., F.saturated] > 0) & (x[..., F.previous_masked] < 800 / _FULL))
