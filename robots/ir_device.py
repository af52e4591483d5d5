"""The Khepera II IR sensor's response: its config, the calibration curve, and the per-ray curve.

Distance -> counts follows the K-Team calibration against white paper (counts 0 far .. 1023
near): 1023 at 8 mm or less, 1000 @ 10, 450 @ 20, 275 @ 30, 190 @ 40, 150 @ 50, 125 @ 60,
110 @ 70, 100 @ 80, 90 @ 90, 80 @ 100 mm. Between the points the curve is the monotone cubic
(PCHIP, Fritsch-Carlson) interpolant, so it passes through every point and is decreasing
everywhere; beyond the last point it decays exponentially to the sensor's ambient floor, drawn
once per sensor from ``ambient_counts`` (the dissertation's far sensors read 48-100). A healthy
reading adds Gaussian noise of standard deviation ``noise_std_counts + noise_rel * counts`` and
rounds to whole counts in 0..1023.

The per-ray response is the calibration curve corrected once, at construction, so that a white
wall met square on reads the K-Team table exactly: the fan's off-axis rays meet such a wall
farther away (``d / cos(angle)``), and the correction (a fixed-point deconvolution on the
0.05 mm grid) lifts the per-ray curve by what they lose.

The ring of eight such sensors on the robot, and its rays, are :mod:`robots.ir`.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, field_validator, model_validator
from scipy.interpolate import PchipInterpolator

from common.config import Strict
from common.devices import IR_FULL_SCALE, IR_NOISE_REL, IR_NOISE_STD_COUNTS, KHEPERA
from common.streams import IR

__all__ = ["CALIBRATION", "GRID_MM", "IRConfig", "MAX_COUNTS", "calibration_curve", "deconvolve"]

CALIBRATION: tuple[tuple[float, int], ...] = KHEPERA.calibration
"""K-Team calibration against white paper: (distance from the sensor in mm, counts)."""

MAX_COUNTS = int(IR_FULL_SCALE)
"""The largest reading (counts, :data:`common.devices.IR_FULL_SCALE`)."""
GRID_MM = 0.05
"""Resolution of the precomputed curves (mm); a distance reads the nearest grid point."""


class IRConfig(Strict):
    """The IR ring: poses, ray cone, calibration and noise (angles in degrees, lengths in m unless named)."""

    period_ms: float = Field(IR.period_ms, gt=0)
    """Sampling period (ms); a whole number of physics steps (12 at 240 Hz). The device refreshes
    its ring every 20 ms; the host reads it at its own rate, 20 Hz by default."""
    headings_deg: tuple[float, ...] = KHEPERA.headings_deg
    """Direction each sensor looks in, robot frame (deg, counter-clockwise from forward)."""
    positions_deg: tuple[float, ...] = KHEPERA.positions_deg
    """Where each sensor sits on the rim of the body, robot frame (deg)."""
    rays_per_sensor: int = Field(KHEPERA.rays_per_sensor, ge=1, le=15)
    """Rays in each sensor's opening (1 = the axis only), evenly spread over the half-angle. A
    ray that starts next to the robot's own cylinder costs a few microseconds (Bullet's convex
    ray test against the cylinder, which a collision filter mask does not skip)."""
    cone_half_angle_deg: float = Field(KHEPERA.cone_half_angle_deg, ge=0, lt=60)
    """Half-angle of the opening the rays spread over (deg)."""
    weight_power: float = Field(KHEPERA.weight_power, ge=0, le=10)
    """Each ray's counts weigh ``cos(angle from the axis) ** weight_power`` in the reading
    (0: a plain mean; larger: a narrower effective opening)."""
    max_range_m: float = Field(KHEPERA.max_range_m, gt=0.1, le=2.0)
    """Length of each ray from the sensor (m); beyond it the sensor reads its ambient floor."""
    calibration: tuple[tuple[float, int], ...] = CALIBRATION
    """(distance mm, counts) points, distances increasing and counts decreasing."""
    ambient_counts: tuple[float, float] = (50.0, 80.0)
    """Range each sensor's ambient floor is drawn from, once (counts); at most the last calibration count."""
    ambient_decay_mm: float = Field(KHEPERA.ambient_decay_mm, gt=0)
    """Length over which the curve decays from the last calibration point to the floor (mm)."""
    noise_std_counts: float = Field(IR_NOISE_STD_COUNTS, ge=0)
    """Constant part of the noise standard deviation (counts; the device's,
    :data:`common.devices.IR_NOISE_STD_COUNTS`, by default)."""
    noise_rel: float = Field(IR_NOISE_REL, ge=0)
    """Part of the noise standard deviation proportional to the reading (the device's,
    :data:`common.devices.IR_NOISE_REL`, by default)."""

    @field_validator("calibration")
    @classmethod
    def _calibration(cls, v: tuple[tuple[float, int], ...]) -> tuple[tuple[float, int], ...]:
        dist = [d for d, _ in v]
        counts = [c for _, c in v]
        if len(dist) < 2 or any(b <= a for a, b in zip(dist, dist[1:])) or dist[0] <= 0:
            raise ValueError("distances must be > 0 and strictly increasing")
        if any(b > a for a, b in zip(counts, counts[1:])) or counts[0] > MAX_COUNTS or counts[-1] < 0:
            raise ValueError("counts must be non-increasing and within 0..1023")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "IRConfig":
        if len(self.headings_deg) != len(self.positions_deg) or not self.headings_deg:
            raise ValueError("headings_deg and positions_deg must give one angle per sensor, the same number")
        dist = [d for d, _ in self.calibration]
        counts = [c for _, c in self.calibration]
        lo, hi = self.ambient_counts
        if not 0 <= lo <= hi <= counts[-1]:
            raise ValueError(
                f"ambient_counts must satisfy 0 <= min <= max <= {counts[-1]} (the last calibration count)"
            )
        if self.max_range_m * 1e3 <= dist[-1]:
            raise ValueError(f"max_range_m must reach beyond the last calibration distance ({dist[-1]} mm)")
        return self

    @property
    def n_sensors(self) -> int:
        return len(self.headings_deg)


def calibration_curve(config: IRConfig, floor: float, distance_mm: np.ndarray) -> np.ndarray:
    """Noise-free counts at ``distance_mm`` (any shape, mm from the sensor) for a sensor whose
    ambient floor is ``floor`` (counts). Monotone non-increasing in distance."""
    dist = np.array([d for d, _ in config.calibration])
    counts = np.array([c for _, c in config.calibration], dtype=float)
    d = np.asarray(distance_mm, dtype=float)
    near = PchipInterpolator(dist, counts)(np.clip(d, dist[0], dist[-1]))
    far = floor + (counts[-1] - floor) * np.exp(-(d - dist[-1]) / config.ambient_decay_mm)
    return np.where(d <= dist[-1], near, far)


def deconvolve(table: np.ndarray, angles_deg: np.ndarray, weights: np.ndarray, max_iterations: int = 20) -> np.ndarray:
    """Per-ray counts ``g`` on the grid of ``table`` ((n, G)) such that a fan of rays at
    ``angles_deg`` with ``weights``, meeting a flat wall square on at distance ``d`` (each ray at
    ``d / cos(angle)``), reads ``sum_j weights[j] * g(d / cos(angle_j)) ~= table(d)``.

    Fixed-point iteration ``g <- g + (table - A g)`` from ``g = table``: ``A`` averages ``g`` at
    slightly larger distances. The residual falls to below a count in a few steps and then, on the
    discrete grid, grows again (the curve's kink at saturation), so the iteration keeps the
    ``g`` of the smallest residual.
    """
    top = table.shape[1] - 1
    stretch = [np.minimum(np.rint(np.arange(top + 1) / math.cos(math.radians(a))).astype(np.intp), top)
               for a in angles_deg]

    def residual(g: np.ndarray) -> np.ndarray:
        return table - sum(w * g[:, idx] for w, idx in zip(weights, stretch))

    best, g = table, table
    r = residual(g)
    best_err = float(np.abs(r).max())
    for _ in range(max_iterations):
        g = g + r
        r = residual(g)
        err = float(np.abs(r).max())
        if err >= best_err:
            break
        best, best_err = g, err
    return best
