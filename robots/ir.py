"""The Khepera II ring of eight infrared proximity sensors.

Layout (robot frame: x forward, y left; angles in degrees, counter-clockwise from x): the K-Team
numbering and headings (six front, two rear), with the angular positions on the body used by
the KiKS Khepera simulator:

====== ============ ========= =================
sensor where         heading   position on body
====== ============ ========= =================
0      left           +90        +68
1      front-left     +45        +43
2      front          +10        +13
3      front          -10        -13
4      front-right    -45        -43
5      right          -90        -68
6      back-right    -170       -158
7      back-left     +170       +158
====== ============ ========= =================

Each sensor sits on the rim of the body at mid-height, in the body's sensor groove (see
:attr:`robots.khepera.KheperaConfig.sensor_groove_depth`). Its distance to the nearest surface in a
cone (``rays_per_sensor`` rays spread over ±``cone_half_angle_deg``; the nearest hit counts) is
measured with ONE ``rayTestBatch`` per update for all sensors, cast in the robot's frame.

Distance -> counts follows the K-Team calibration against white paper (counts 0 far .. 1023
near): 1023 at 8 mm or less, 1000 @ 10, 450 @ 20, 275 @ 30, 190 @ 40, 150 @ 50, 125 @ 60,
110 @ 70, 100 @ 80, 90 @ 90, 80 @ 100 mm. Between the points the curve is the monotone cubic
(PCHIP, Fritsch-Carlson) interpolant, so it passes through every point and is decreasing
everywhere; beyond the last point it decays exponentially to the sensor's ambient floor, drawn
once per sensor from ``ambient_counts`` (the dissertation's far sensors read 48-100). A healthy
reading adds Gaussian noise of standard deviation ``noise_std_counts + noise_rel * counts`` and
rounds to whole counts in 0..1023.

Every surface reflects like the white paper of the calibration (the cell's walls are white);
the sensor has no notion of colour or of ambient light sources.
"""

from __future__ import annotations


import numpy as np
from pydantic import Field, field_validator, model_validator
from scipy.interpolate import PchipInterpolator

from common.config import Strict
from common.streams import IR
from robots.khepera import Khepera

__all__ = ["CALIBRATION", "IRConfig", "IRRing", "calibration_curve"]

CALIBRATION: tuple[tuple[float, int], ...] = (
    (8.0, 1023),
    (10.0, 1000),
    (20.0, 450),
    (30.0, 275),
    (40.0, 190),
    (50.0, 150),
    (60.0, 125),
    (70.0, 110),
    (80.0, 100),
    (90.0, 90),
    (100.0, 80),
)
"""K-Team calibration against white paper: (distance from the sensor in mm, counts)."""

MAX_COUNTS = 1023
_GRID_MM = 0.05
"""Resolution of the precomputed curve (mm); a distance reads the nearest grid point."""
_NOISE_BLOCK = 256
"""Readings' worth of noise drawn from the generator at a time."""


class IRConfig(Strict):
    """The IR ring: poses, ray cone, calibration and noise (angles in degrees, lengths in m unless named)."""

    period_ms: float = Field(IR.period_ms, gt=0)
    """Sampling period (ms); a whole number of physics steps (12 at 240 Hz). The device refreshes
    its ring every 20 ms; the host reads it at its own rate, 20 Hz by default."""
    headings_deg: tuple[float, ...] = (90.0, 45.0, 10.0, -10.0, -45.0, -90.0, -170.0, 170.0)
    """Direction each sensor looks in, robot frame (deg, counter-clockwise from forward)."""
    positions_deg: tuple[float, ...] = (68.0, 43.0, 13.0, -13.0, -43.0, -68.0, -158.0, 158.0)
    """Where each sensor sits on the rim of the body, robot frame (deg)."""
    rays_per_sensor: int = Field(1, ge=1, le=15)
    """Rays in each sensor's cone (1 = the axis only). A ray that starts next to the robot's own
    cylinder costs a few microseconds (Bullet's convex ray test against the cylinder, which a
    collision filter mask does not skip), so the default is the axis alone."""
    cone_half_angle_deg: float = Field(15.0, ge=0, lt=90)
    """Half-angle of the cone the rays spread over (deg)."""
    max_range_m: float = Field(0.25, gt=0.1)
    """Length of each ray from the sensor (m); beyond it the sensor reads its ambient floor."""
    calibration: tuple[tuple[float, int], ...] = CALIBRATION
    """(distance mm, counts) points, distances increasing and counts decreasing."""
    ambient_counts: tuple[float, float] = (50.0, 80.0)
    """Range each sensor's ambient floor is drawn from, once (counts); at most the last calibration count."""
    ambient_decay_mm: float = Field(20.0, gt=0)
    """Length over which the curve decays from the last calibration point to the floor (mm)."""
    noise_std_counts: float = Field(3.0, ge=0)
    """Constant part of the noise standard deviation (counts)."""
    noise_rel: float = Field(0.02, ge=0)
    """Part of the noise standard deviation proportional to the reading."""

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


class IRRing:
    """Eight IR proximity sensors on a Khepera: ``sample(t_ns)`` -> ``agv/ir`` (8,) counts.

    Args:
        robot: the Khepera the ring is mounted on (its client and body).
        config: poses, cone, calibration, noise.
        rng: this sensor's generator (ambient floors at construction, noise per sample).
    """

    stream = IR.name

    def __init__(self, robot: Khepera, config: IRConfig | None = None, rng: np.random.Generator | None = None) -> None:
        if rng is None:
            raise ValueError("IRRing needs its own numpy Generator (world.generator('agv/ir'))")
        self.robot = robot
        self.client = robot.client
        self.config = c = config or IRConfig()
        self.rng = rng
        n, k = c.n_sensors, c.rays_per_sensor
        self.floor = rng.uniform(*c.ambient_counts, size=n)
        """Each sensor's ambient floor ((8,) counts)."""
        rim = robot.config.body_diameter / 2
        z = robot.config.body_centre_z
        self._start_offset = 0.0005
        """Rays start this far (m) along their direction from the rim, clear of the body."""
        spread = np.linspace(-c.cone_half_angle_deg, c.cone_half_angle_deg, k) if k > 1 else np.zeros(1)
        pos = np.radians(np.asarray(c.positions_deg))
        head = np.radians(np.asarray(c.headings_deg))
        self.origins = np.stack([rim * np.cos(pos), rim * np.sin(pos), np.full(n, z)], axis=1)
        """Sensor positions in the robot frame ((8, 3) m)."""
        self.directions = np.stack([np.cos(head), np.sin(head), np.zeros(n)], axis=1)
        """Sensor axes in the robot frame ((8, 3) unit vectors)."""
        ray_head = (head[:, None] + np.radians(spread)[None, :]).ravel()
        ray_dir = np.stack([np.cos(ray_head), np.sin(ray_head), np.zeros(n * k)], axis=1)
        ray_origin = np.repeat(self.origins, k, axis=0)
        start = ray_origin + self._start_offset * ray_dir
        self._from = start.tolist()
        self._to = (start + (c.max_range_m - self._start_offset) * ray_dir).tolist()
        self._shape = (n, k)
        self._ray_batch = self.client.rayTestBatch
        self._length_m = c.max_range_m - self._start_offset
        grid = np.arange(0.0, c.max_range_m * 1e3 + _GRID_MM, _GRID_MM)
        self._table = np.stack([calibration_curve(c, f, grid) for f in self.floor])
        """Noise-free counts of each sensor on a 0.05 mm grid of distances ((8, G))."""
        self._table_lists = self._table.tolist()
        self._rows = np.arange(n)
        self._top_index = len(grid) - 1
        self._noise: list[list[float]] = []
        self._noise_row = 0

    def _cast(self) -> list:
        """The one ``rayTestBatch`` of an update: every ray, in the robot's base frame."""
        return self._ray_batch(
            self._from, self._to, parentObjectUniqueId=self.robot.body, parentLinkIndex=-1, numThreads=1
        )

    def distances(self) -> np.ndarray:
        """Distance from each sensor to the nearest surface in its cone ((8,) m; max_range_m if none).

        One ``rayTestBatch`` for all rays, cast in the robot's base frame.
        """
        hits = self._cast()
        frac = np.array([h[2] for h in hits])
        if self._shape[1] > 1:
            frac = frac.reshape(self._shape).min(axis=1)
        return self._start_offset + frac * self._length_m

    def expected(self, distance_m: np.ndarray) -> np.ndarray:
        """Noise-free counts of each sensor at ``distance_m`` ((8,) m) from its surface ((8,) float).

        Read from the precomputed curve at the nearest 0.05 mm (at most ~1.5 counts off the curve
        where it is steepest, well inside the noise; exact at the calibration distances).
        """
        index = np.minimum(np.rint(np.asarray(distance_m) * (1e3 / _GRID_MM)).astype(np.intp), self._top_index)
        # (counts() reads the same grid point: Python's round and numpy's rint both round half to even.)
        return self._table[self._rows, index]

    def counts(self) -> np.ndarray:
        """A healthy reading now: calibration curve, noise, whole counts in 0..1023 ((8,) float).

        The same as ``expected(distances())`` plus noise, written as one plain loop over the
        sensors: for eight values that is several times cheaper than a chain of numpy calls.
        """
        hits = self._cast()
        n, k = self._shape
        noise = self._next_noise()
        start, length, scale, top = self._start_offset, self._length_m, 1e3 / _GRID_MM, self._top_index
        a, b, tables = self.config.noise_std_counts, self.config.noise_rel, self._table_lists
        out = []
        for i in range(n):
            frac = hits[i][2] if k == 1 else min(h[2] for h in hits[i * k:(i + 1) * k])
            mean = tables[i][min(round((start + frac * length) * scale), top)]
            out.append(min(max(round(mean + noise[i] * (a + b * mean)), 0), MAX_COUNTS))
        return np.array(out, dtype=float)

    def _next_noise(self) -> list[float]:
        """Standard normal draws for one reading ((8,)), taken from blocks drawn ahead."""
        if self._noise_row == len(self._noise):
            self._noise = self.rng.standard_normal((_NOISE_BLOCK, self._shape[0])).tolist()
            self._noise_row = 0
        row = self._noise[self._noise_row]
        self._noise_row += 1
        return row

    def sample(self, t_ns: int) -> np.ndarray:
        """One healthy reading of ``agv/ir`` at simulated time ``t_ns``: (8,) counts, 0 far .. 1023 near."""
        return self.counts()
