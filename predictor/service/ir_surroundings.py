"""Free space around the AGV learned from its own IR readings, where no map is known: the most
an IR sensor can read where its rays have been seen clear.

Dead reckoning from the masked encoder counts places the robot in its odometry frame; each IR
reading the watcher accepts as healthy then tells, ray by ray, how far its fan is clear: a
sensor's reading is the weighted mean of its rays' counts (:class:`common.devices.KheperaRing`),
so a ray meeting a white surface at distance ``d`` adds at least ``w (c(d) - floor)`` to it
(``c``: the calibration curve, ``w``: the ray's weight), and a reading ``z`` leaves each ray clear
to the distance where ``c(d) = floor + (z - floor + 2 noise) / w``. The clear cells go into a grid
(:data:`CELL_M` cells in the odometry frame) as a bit per sensor that saw them clear, with the
distance driven when they were last cleared; a cell counts for a sensor's test only when another
sensor cleared it (but within :data:`NEAR_M` of the sensor, which only it sees), and only for
:data:`HORIZON_M` of travel after, so one failed sensor that went unnoticed (a cap read as
ambient) cannot clear its own view, and dead reckoning's drift stays small.

Before a reading is judged, each ray of each sensor looks along the grid to the first cell not
known clear (less :data:`MARGIN_M` for the odometry's error and the cells); a white surface there, on every ray, reads
``bound = sum_r w_r c(d_r)``, the most the sensor can read where the grid is right. A reading
above ``bound`` by ``gate`` noise deviations is failed: a wrong value, a drift or a gain that
reads an obstacle where the robot has seen none. The surfaces are taken to be white (as the
cell's walls are): a darker one reads as white paper farther away, so an ambient reading clears
less of it than of white, and the test is no stricter there.
"""

from __future__ import annotations

import math

import numpy as np

from common.devices import ENCODER_PULSE_M, KHEPERA, KheperaRing, ir_noise_std

__all__ = ["CELL_M", "GRID_CELLS", "STEP_M", "Surroundings"]

CELL_M = 0.01
"""Grid cell (m)."""
GRID_CELLS = 256
"""Cells along each side of the grid, centred on the start pose (2.56 m)."""
MARGIN_M = 0.01
"""Distance taken off each ray's clear reach before it bounds the reading (m): the odometry's
error and the grid's cells."""
NEAR_M = 0.015
"""Length of each ray's start that only its own sensor sees, where the sensor's own clearing counts (m)."""
HORIZON_M = 0.3
"""Travel after which a cell's clearing is forgotten (m): dead reckoning drifts with the distance
driven, and a post seen again a lap later lies a few millimetres off where it was cleared."""
STEP_M = 0.01
"""Spacing of the points sampled along each ray (m)."""


class Surroundings:
    """The odometry pose and the grid of clear cells of one robot's IR ring.

    The per-reading work is a few numpy calls on every sample point at once: the points' cells
    from one rotation of a precomputed ``(2, n k p)`` array, the grid read with one gather per
    array, each ray's first cell not known clear found by one ``argmin`` (a column of False
    closes every ray), and the bound read from tables of the calibration curve at each point's
    distance (a ray's clear reach is one of ``p + 1`` distances).

    Args:
        ring: the ring's geometry and calibration (:data:`common.devices.KHEPERA`).
        gate: noise deviations above the bound that fail a reading.

    Attributes:
        pose: the odometry pose (x, y, yaw) in its own frame (m, m, rad; the first counts heard: the origin).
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
        # the same twice over, for both world coordinates at once: x + c px - s py, y + s px + c py
        self._pxx = np.stack((self.px, self.px))
        self._pyy = np.stack((self.py, self.py))
        self._rotation = tuple(np.zeros((2, 1, 1)) for _ in range(3))  # offset, px's and py's factors
        self.bits = np.repeat((1 << np.arange(n)).astype(np.uint8), k)[:, None]
        self.others = ~self.bits
        # a ray's first NEAR_M only its own sensor sees: its own clearing counts there
        self.mask = np.where(s[None, :] <= NEAR_M, np.uint8(255), self.others)
        self._point_bits = np.ascontiguousarray(np.broadcast_to(self.bits, self.mask.shape))
        self.n, self.k = n, k
        d_mm, c = (np.array(v, dtype=float) for v in zip(*ring.calibration))
        self._d_mm, self._c = d_mm, c
        self._d_rev, self._c_rev = d_mm[::-1].copy(), c[::-1].copy()
        # a ray clear to its i-th point (p: to its end) bounds the reading with white paper at
        # reach[i]; the calibration curve there, its decay to the floor, and which of the two holds
        reach = np.append(np.maximum(s - MARGIN_M, 0.0), ring.max_range_m)
        reach_mm = reach * 1e3
        self._near = np.interp(reach_mm, d_mm, c)
        self._decay = np.exp(-(reach_mm - d_mm[-1]) / ring.ambient_decay_mm)
        self._beyond = reach_mm > d_mm[-1]
        self._known = np.zeros((n * k, len(s) + 1), dtype=bool)  # the last column stays False
        self.clear = np.zeros((GRID_CELLS, GRID_CELLS), dtype=np.uint8)
        self.when = np.full((GRID_CELLS, GRID_CELLS), -np.inf)
        """Per cell, the odometer's reading when it was last cleared (m)."""
        self._clear_flat, self._when_flat = self.clear.reshape(-1), self.when.reshape(-1)
        self.odometer = 0.0
        """Distance driven, the two wheels' mean (m)."""
        self.pose = (0.0, 0.0, 0.0)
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
            self.pose = (x + d * math.cos(mid), y + d * math.sin(mid), th + dth)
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
        excess = np.maximum(z - floor, 0.0) + 2 * ir_noise_std(z)
        per_ray = floor[:, None] + excess[:, None] / self.weights[None, :]  # counts a ray may add to
        c = self._c
        # the calibration curve inverted (decreasing counts: interpolate on the reversed table)
        d_mm = np.interp(per_ray, self._c_rev, self._d_rev)
        top = per_ray <= c[-1]  # within the tail: invert the decay to the floor
        if top.any():  # rare: a sensor reading within a few counts of a floor below the curve's end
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
        off, rx, ry = self._rotation
        off[0, 0, 0], off[1, 0, 0], rx[0, 0, 0], rx[1, 0, 0], ry[0, 0, 0], ry[1, 0, 0] = x, y, c, s, -s, c
        g = off + rx * self._pxx
        g += ry * self._pyy  # x - s py as x + (-s) py: the same rounding
        g /= CELL_M
        cell = np.floor(g, out=g).astype(np.int64)
        cell += GRID_CELLS // 2
        inside = cell.view(np.uint64) < GRID_CELLS  # a negative index wraps to a large one
        on = inside[0] & inside[1]
        idx = cell[0] * GRID_CELLS
        idx += cell[1]
        return (idx if on.all() else np.where(on, idx, 0)), on

    def bound(self, floor: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
        """``(bound (n,) counts, cells)``: the most each sensor reads where the grid is right, and
        the sample points' cells at the current pose (for :meth:`see`)."""
        idx, on = cells = self._cells()
        closed = self._known
        known = closed[:, :-1]
        np.not_equal(self._clear_flat.take(idx) & self.mask, 0, out=known)
        known &= on
        known &= self._when_flat.take(idx) >= self.odometer - HORIZON_M
        # the first point of each ray not known clear (the closing column: clear to its end)
        first = closed.argmin(axis=1).reshape(self.n, self.k)
        f = floor[:, None]
        tail = f + (self._c[-1] - f) * self._decay[first]
        counts = np.maximum(np.where(self._beyond[first], tail, self._near[first]), f)
        return (counts * self.weights[None, :]).sum(axis=1), cells

    def above(self, z: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """Per sensor, whether reading ``z`` lies above ``bound`` by more than ``gate`` noise deviations."""
        return z > bound + self.gate * ir_noise_std(bound)

    def see(self, z: np.ndarray, accepted: np.ndarray, floor: np.ndarray, cells) -> None:
        """Clear the cells that reading ``z`` ((n,) counts) shows clear, for the sensors
        ``accepted`` ((n,) bool) whose ambient ``floor`` is known (finite; NaN: not yet)."""
        known = np.isfinite(floor)
        use = accepted & known
        if not use.any():
            return
        idx, on = cells
        reach = self.clear_to(z, np.where(known, floor, 0.0)).reshape(-1, 1)  # (n k, 1)
        mark = self.s <= reach
        if not on.all():
            mark &= on
        if not use.all():
            mark &= np.repeat(use, self.k)[:, None]
        cleared = idx[mark]
        np.bitwise_or.at(self._clear_flat, cleared, self._point_bits[mark])
        self._when_flat[cleared] = self.odometer
