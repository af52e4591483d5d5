"""The IR watcher's learned surroundings, ambient floor and features as they were first written (one
numpy expression per step, every sample point's cell computed apart, ``nan_to_num``, ``np.clip``):
the reference the faster code is compared with, value for value (tests/predictor/test_service_ir_speed.py)."""

from __future__ import annotations

import math

import numpy as np

from common.devices import (ENCODER_PULSE_M, IR_NOISE_REL, IR_NOISE_STD_COUNTS, IR_SATURATED_COUNTS, KHEPERA,
                            KheperaRing)
from predictor.service.ir_ambient import ALPHA, BAND, EARLY, MEMORY, RESTART, SIDE, SUPPORT
from predictor.service.ir_features import _CLIPPED, _HI, _LO, _SCALE, FEATURES, F, rules
from predictor.service.ir_history import FLAG_RUN, LEVEL, PREV, PREV_MASKED, RUN, V, X
from predictor.service.ir_surroundings import CELL_M, GRID_CELLS, HORIZON_M, MARGIN_M, NEAR_M, STEP_M

__all__ = ["ReferenceAmbientFloor", "ReferenceSurroundings", "reference_features"]


class ReferenceSurroundings:
    """The odometry pose and the grid of clear cells of one robot's IR ring.

    Args:
        ring: the ring's geometry and calibration (:data:`common.devices.KHEPERA`).
        gate: noise deviations above the bound that fail a reading.

    Attributes:
        pose: the odometry pose (x, y, yaw) in its own frame (the first counts heard: the origin).
        clear: per cell, a bit per sensor that saw it clear (``(GRID_CELLS, GRID_CELLS)`` uint8).
    """

    def __init__(self, ring: KheperaRing = KHEPERA, gate: float = 4.0) -> None:
        self.ring, self.gate = ring, gate
        n, k = len(ring.headings_deg), ring.rays_per_sensor
        spread = np.radians(np.linspace(-ring.cone_half_angle_deg, ring.cone_half_angle_deg, k))
        w = np.cos(spread) ** ring.weight_power
        self.weights = w / w.sum()
        """Each ray's weight in its sensor's reading ((k,))."""
        pos, head = np.radians(ring.positions_deg), np.radians(ring.headings_deg)
        ray = (head[:, None] + spread[None, :]).ravel()
        s = np.arange(0.0, ring.max_range_m + 1e-9, STEP_M)
        self.s = s
        """Distance of each sample point from its ray's start ((p,) m)."""
        ox, oy = np.repeat(ring.rim_m * np.cos(pos), k), np.repeat(ring.rim_m * np.sin(pos), k)
        # every sample point in the robot frame: (n k, p)
        self.px = ox[:, None] + np.cos(ray)[:, None] * s[None, :]
        self.py = oy[:, None] + np.sin(ray)[:, None] * s[None, :]
        self.bits = np.repeat((1 << np.arange(n)).astype(np.uint8), k)[:, None]
        self.others = ~self.bits
        # a ray's first NEAR_M only its own sensor sees: its own clearing counts there
        self.mask = np.where(s[None, :] <= NEAR_M, np.uint8(255), self.others)
        self.n, self.k = n, k
        d_mm, c = (np.array(v, dtype=float) for v in zip(*ring.calibration))
        self._d_mm, self._c = d_mm, c
        self.clear = np.zeros((GRID_CELLS, GRID_CELLS), dtype=np.uint8)
        self.when = np.full((GRID_CELLS, GRID_CELLS), -np.inf)
        """Per cell, the odometer's reading when it was last cleared (m)."""
        self.odometer = 0.0
        """Distance driven, the two wheels' mean (m)."""
        self.pose = np.zeros(3)
        self._counts: tuple[float, float] | None = None

    # odometry ---------------------------------------------------------------------------------
    def odometry(self, counts: np.ndarray) -> None:
        """Move by the encoder counts ((2,) pulses, left and right) since the last ones."""
        left, right = float(counts[0]), float(counts[1])
        if not (math.isfinite(left) and math.isfinite(right)):
            return
        if self._counts is not None:
            dl = (left - self._counts[0]) * ENCODER_PULSE_M
            dr = (right - self._counts[1]) * ENCODER_PULSE_M
            x, y, th = self.pose
            d, dth = 0.5 * (dl + dr), (dr - dl) / self.ring.axle_width_m
            self.odometer += 0.5 * (abs(dl) + abs(dr))
            mid = th + 0.5 * dth
            self.pose = np.array([x + d * math.cos(mid), y + d * math.sin(mid), th + dth])
        self._counts = (left, right)

    # the ring's counts --------------------------------------------------------------------------
    def counts_at(self, d_m: np.ndarray, floor: np.ndarray) -> np.ndarray:
        """Counts of white paper at ``d_m`` (m, any shape ending in the sensors' rays (n, k)) for
        sensors of ambient ``floor`` ((n,)): the calibration curve, linear between its points
        (above the curve: the bound errs high), decaying to the floor beyond the last one."""
        d = d_m * 1e3
        near = np.interp(d, self._d_mm, self._c)
        f = floor[:, None]
        tail = f + (self._c[-1] - f) * np.exp(-(d - self._d_mm[-1]) / self.ring.ambient_decay_mm)
        return np.maximum(np.where(d > self._d_mm[-1], tail, near), f)

    def clear_to(self, z: np.ndarray, floor: np.ndarray) -> np.ndarray:
        """How far each ray is clear ((n, k) m) given reading ``z`` ((n,) counts) of sensors of
        ambient ``floor``: a ray meeting white paper nearer would have raised the reading by more
        than the reading's excess over the floor plus two noise deviations."""
        excess = np.maximum(z - floor, 0.0) + 2 * (IR_NOISE_STD_COUNTS + IR_NOISE_REL * z)
        per_ray = floor[:, None] + excess[:, None] / self.weights[None, :]  # counts a ray may add to
        c = self._c
        # the calibration curve inverted (decreasing counts: interpolate on the reversed table)
        d_mm = np.interp(per_ray, c[::-1], self._d_mm[::-1])
        top = per_ray <= c[-1]  # within the tail: invert the decay to the floor
        f = floor[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            tail = self._d_mm[-1] - self.ring.ambient_decay_mm * np.log(np.maximum(per_ray - f, 1e-9) / (c[-1] - f))
        d_mm = np.where(top, np.minimum(tail, self.ring.max_range_m * 1e3), d_mm)
        return np.maximum(d_mm * 1e-3, 0.0)

    # the grid ---------------------------------------------------------------------------------
    def _cells(self) -> tuple[np.ndarray, np.ndarray]:
        """Flat cell index of every sample point at the current pose ((n k, p)), and whether it
        lies on the grid."""
        x, y, th = self.pose
        c, s = math.cos(th), math.sin(th)
        gx = np.floor((x + c * self.px - s * self.py) / CELL_M).astype(np.int64) + GRID_CELLS // 2
        gy = np.floor((y + s * self.px + c * self.py) / CELL_M).astype(np.int64) + GRID_CELLS // 2
        on = (gx >= 0) & (gx < GRID_CELLS) & (gy >= 0) & (gy < GRID_CELLS)
        return np.where(on, gx * GRID_CELLS + gy, 0), on

    def bound(self, floor: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """``(bound (n,) counts, cells)``: the most each sensor reads where the grid is right, and
        the sample points' cells at the current pose (for :meth:`see`)."""
        idx, on = cells = self._cells()
        known = (on & ((self.clear.ravel()[idx] & self.mask) != 0)
                 & (self.when.ravel()[idx] >= self.odometer - HORIZON_M))
        # the first point of each ray not known clear, less one cell
        first = np.where(known.all(axis=1), known.shape[1], np.argmin(known, axis=1))
        d = np.maximum(self.s[np.minimum(first, len(self.s) - 1)] - MARGIN_M, 0.0)
        d = np.where(first >= known.shape[1], self.ring.max_range_m, d).reshape(self.n, self.k)
        return (self.counts_at(d, floor) * self.weights[None, :]).sum(axis=1), cells

    def above(self, z: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """Per sensor, whether reading ``z`` lies above ``bound`` by more than ``gate`` noise deviations."""
        return z > bound + self.gate * (IR_NOISE_STD_COUNTS + IR_NOISE_REL * bound)

    def see(self, z: np.ndarray, accepted: np.ndarray, floor: np.ndarray, cells) -> None:
        """Clear the cells that reading ``z`` ((n,) counts) shows clear, for the sensors
        ``accepted`` ((n,) bool) whose ambient ``floor`` is known (finite)."""
        use = accepted & np.isfinite(floor)
        if not use.any():
            return
        idx, on = cells
        reach = self.clear_to(z, np.nan_to_num(floor)).reshape(-1)  # (n k,)
        mark = on & (self.s[None, :] <= reach[:, None]) & np.repeat(use, self.k)[:, None]
        flat = self.clear.ravel()
        cleared = idx[mark]
        np.bitwise_or.at(flat, cleared, np.broadcast_to(self.bits, mark.shape)[mark])
        self.when.ravel()[cleared] = self.odometer


class ReferenceAmbientFloor:
    """The ambient floors of a ring of ``n`` sensors and the test of readings below them.

    Args:
        n: sensors.
        gate: deviations below the floor that fail a single reading; None: no reading is failed.
        mean_gate: deviations below the floor of the running mean that fail a reading.

    Attributes:
        level: each sensor's floor (counts); NaN before its first reading.
        support: readings within the band behind each estimate.
        mean: running mean of each sensor's deviations from its floor.
    """

    def __init__(self, n: int, gate: float | None, mean_gate: float) -> None:
        self.gate, self.mean_gate = gate, mean_gate
        self.level = np.full(n, np.nan)
        self.support = np.zeros(n)
        self.mean = np.zeros(n)

    def reset(self) -> None:
        """A new episode, which may be another robot's (a dataset's episodes): learn the floors anew."""
        self.level[:] = np.nan
        self.support[:] = 0.0
        self.mean[:] = 0.0

    def trusted(self) -> np.ndarray:
        """Each sensor's floor where it has :data:`SUPPORT` readings behind it, else NaN ((n,) counts)."""
        return np.where(self.support >= SUPPORT, self.level, np.nan)

    def estimate(self, support: float = EARLY) -> np.ndarray:
        """Each sensor's floor where it has ``support`` readings behind it, else NaN ((n,) counts;
        added with the surroundings' use of the floor from its first readings on, the one
        expression the faster class has too)."""
        return np.where(self.support >= support, self.level, np.nan)

    def below(self, z: np.ndarray) -> np.ndarray:
        """Per sensor, whether reading ``z`` ((n,) counts) is failed for lying below its floor;
        updates the running mean."""
        level = self.level
        noise = IR_NOISE_STD_COUNTS + IR_NOISE_REL * level
        d = np.nan_to_num((z - level) / noise)
        self.mean += ALPHA * (np.clip(d, -6.0, 3.0) - self.mean)
        trusted = self.support >= SUPPORT
        if self.gate is None:
            return np.zeros(len(z), dtype=bool)
        return trusted & ((d < -self.gate) | ((self.mean < -self.mean_gate) & (d < -SIDE)))

    def learn(self, z: np.ndarray, accepted: np.ndarray, median: np.ndarray) -> None:
        """Refine the floors with reading ``z`` ((n,) counts) where ``accepted`` ((n,) bool, the
        watcher's verdict: not failed); ``median`` ((n,)): the median of the sensor's last five
        raw readings, which restarts an estimate it lies below while it has little support."""
        level, support = self.level, self.support
        noise = IR_NOISE_STD_COUNTS + IR_NOISE_REL * np.nan_to_num(level, nan=median)
        restart = accepted & (support < SUPPORT) & ~(median >= level - RESTART * noise)  # NaN level: the first reading
        level[restart] = median[restart]
        support[restart] = 0.0
        inside = accepted & ~restart & (np.abs(z - level) <= BAND * noise)
        support += inside
        level += np.where(inside, (z - level) / np.clip(support, 1.0, MEMORY), 0.0)


def reference_features(z: np.ndarray, rows: np.ndarray, hist: np.ndarray, raw: np.ndarray, floor: np.ndarray,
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
    # would without updates, so a detector that lost the signal lets it back in
    aged = 1.0 / np.sqrt(1.0 + 0.5 * flag_run * flag_run)
    f = np.empty((len(FEATURES), n))
    f[F.counts] = z
    f[F.previous] = prev
    f[F.previous_masked] = rows[PREV_MASKED]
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
