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
:attr:`robots.khepera.KheperaConfig.sensor_groove_depth`). It sees through an opening, a fan of
``rays_per_sensor`` rays spread over ±``cone_half_angle_deg`` in the plane of the ring, all cast
with ONE ``rayTestBatch`` per update for the whole ring, in the robot's frame. Each ray gives
counts for the surface it meets; the sensor reads their mean weighted by ``cos(angle from the
axis) ** weight_power``, so a post or a corner between two sensors is seen by both, more by the
one that looks nearer to it, and a small object at the edge of the opening reads weaker than a
wall at the same distance.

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

Surfaces reflect like the white paper of the calibration (the cell's walls are white) unless a
body is given a reflectivity (:meth:`IRRing.set_reflectivity`, 1 = white paper): the returned
light falls with the square of the distance, so a surface of reflectivity ``r`` at distance
``d`` reads as white paper at ``d / sqrt(r)`` (a darker object reads as if farther). The sensor
has no notion of ambient light sources.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field, field_validator, model_validator
from scipy.interpolate import PchipInterpolator

from common.config import Strict
from common.devices import IR_FULL_SCALE, IR_NOISE_REL, IR_NOISE_STD_COUNTS, KHEPERA
from common.streams import IR
from robots.khepera import Khepera

__all__ = ["CALIBRATION", "IRConfig", "IRRing", "calibration_curve"]

CALIBRATION: tuple[tuple[float, int], ...] = KHEPERA.calibration
"""K-Team calibration against white paper: (distance from the sensor in mm, counts)."""

MAX_COUNTS = int(IR_FULL_SCALE)
"""The largest reading (counts, :data:`common.devices.IR_FULL_SCALE`)."""
_GRID_MM = 0.05
"""Resolution of the precomputed curve (mm); a distance reads the nearest grid point."""
_NOISE_BLOCK = 256
"""Readings' worth of noise drawn from the generator at a time."""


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


class IRRing:
    """Eight IR proximity sensors on a Khepera: ``sample(t_ns)`` -> ``agv/ir`` (8,) counts.

    Args:
        robot: the Khepera the ring is mounted on (its client and body).
        config: poses, opening, calibration, noise.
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
        self.ray_angles_deg = spread
        """Angle of each ray of a sensor's fan from its axis ((k,) deg)."""
        weights = np.cos(np.radians(spread)) ** c.weight_power
        self.ray_weights = weights / weights.sum()
        """Weight of each ray in a sensor's reading ((k,), summing to 1)."""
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
        """Noise-free counts of each sensor against white paper square on, on a 0.05 mm grid ((8, G))."""
        self._ray_table = _deconvolve(self._table, spread, self.ray_weights)
        """Counts of one ray meeting white paper on the same grid ((8, G)): the fan of rays on a
        white wall square on reads :attr:`_table`."""
        self._local_from = np.asarray(self._from)
        """Each ray's start in the robot frame ((8 k, 3) m); :attr:`_local_dir` its unit direction."""
        self._local_dir = (np.asarray(self._to) - self._local_from) / self._length_m
        # the slope over +-0.5 mm: the per-ray curve's grid steps and the small ripples the
        # deconvolution leaves average out, as they do in a sensor's fan of rays
        half = round(0.5 / _GRID_MM)
        padded = np.pad(self._ray_table, ((0, 0), (half, half)), mode="edge")
        self._ray_slope = (padded[:, 2 * half:] - padded[:, :-2 * half]) / (2 * half * _GRID_MM * 1e-3)
        """d counts / d distance of one ray ((8, G), counts per m), for :meth:`predict_at`."""
        self._rows = np.arange(n)
        self._top_index = len(grid) - 1
        self._reflectivity: dict[int, float] = {}
        self._noise: list[list[float]] = []
        self._noise_row = 0

    def set_reflectivity(self, body: int, reflectivity: float) -> None:
        """Make ``body`` reflect ``reflectivity`` times as much IR as white paper (0 < r <= 4;
        1 = white paper, the default of every body; about 0.1-0.3 for dark grey or black plastic)."""
        if not 0 < reflectivity <= 4:
            raise ValueError(f"reflectivity: must be in (0, 4] (1 = white paper), got {reflectivity}")
        if reflectivity == 1:
            self._reflectivity.pop(body, None)
        else:
            self._reflectivity[body] = 1.0 / math.sqrt(reflectivity)

    def _cast(self) -> list:
        """The one ``rayTestBatch`` of an update: every ray, in the robot's base frame."""
        return self._ray_batch(
            self._from, self._to, parentObjectUniqueId=self.robot.body, parentLinkIndex=-1, numThreads=1
        )

    def ray_distances(self) -> tuple[np.ndarray, np.ndarray]:
        """Distance along every ray to the surface it meets ((8, k) m; max_range_m if none) and
        that surface's body id ((8, k); -1 if none). One ``rayTestBatch``."""
        hits = self._cast()
        frac = np.array([h[2] for h in hits]).reshape(self._shape)
        bodies = np.array([h[0] for h in hits]).reshape(self._shape)
        return self._start_offset + frac * self._length_m, bodies

    def distances(self) -> np.ndarray:
        """Distance from each sensor to the nearest surface in its opening ((8,) m; max_range_m if none)."""
        return self.ray_distances()[0].min(axis=1)

    def expected(self, distance_m: np.ndarray) -> np.ndarray:
        """Noise-free counts of each sensor facing white paper square on at ``distance_m``
        ((8,) m): the calibration curve ((8,) float).

        Read from the precomputed curve at the nearest 0.05 mm (at most ~1.5 counts off the curve
        where it is steepest, well inside the noise; exact at the calibration distances).
        """
        index = np.minimum(np.rint(np.asarray(distance_m) * (1e3 / _GRID_MM)).astype(np.intp), self._top_index)
        return self._table[self._rows, index]

    def mean_counts(self) -> np.ndarray:
        """The noise-free reading now: each sensor's weighted mean of its rays' counts ((8,) float)."""
        return self._means(self._cast())

    def _means(self, hits: list) -> np.ndarray:
        """Each sensor's weighted mean of its rays' counts for the hits of one cast ((8,) float)."""
        d = self._start_offset + np.array([h[2] for h in hits]) * self._length_m
        if self._reflectivity:
            bodies = np.array([h[0] for h in hits])
            for body, stretch in self._reflectivity.items():
                d[bodies == body] *= stretch
        index = np.minimum(np.rint(d * (1e3 / _GRID_MM)).astype(np.intp), self._top_index).reshape(-1, *self._shape)
        means = self._ray_table[self._rows[:, None], index] @ self.ray_weights
        return means[0] if len(means) == 1 else means

    def predict_at(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The noise-free reading at another pose of the robot ((3,) x, y, yaw, world frame) and
        its derivative with respect to the pose: ``(counts (8,), jacobian (8, 3))``, counts per m
        and per rad. One ``rayTestBatch`` (the rays of :meth:`mean_counts_at`); the derivative is
        exact for the surfaces the rays meet, from each hit's normal: a ray from ``o`` along
        ``u`` meets a plane of normal ``n`` at ``d = n.(q - o) / n.u``, so moving the pose by
        ``(dx, dy, dyaw)`` moves ``d`` by ``-(n.do + d n.du) / n.u``. A ray that meets nothing
        has no derivative; nor does one switching from one surface to another (a post's edge)."""
        return self.predict_around(pose, np.empty((0, 3)))[:2]

    def predict_around(self, pose: np.ndarray, others: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`predict_at` at ``pose`` and :meth:`mean_counts_at` at ``others`` ((m, 3)), the
        rays of every pose in ONE ``rayTestBatch``: ``(counts (8,), jacobian (8, 3), readings
        (m, 8))``, the same numbers as the two calls give apart."""
        pose = np.asarray(pose, dtype=float).reshape(3)
        others = np.asarray(others, dtype=float).reshape(-1, 3)
        hits, start, direction = self._cast_at(np.concatenate([pose[None], others]))
        rays = start.shape[1]
        counts, jac = self._derivative(pose, hits[:rays], start[:1], direction[:1])
        around = self._means(hits[rays:]).reshape(len(others), -1) if len(others) else np.empty((0, len(counts)))
        return counts, jac, around

    def _derivative(self, pose: np.ndarray, hits: list, start: np.ndarray, direction: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray]:
        """The reading and its derivative of :meth:`predict_at` from the hits of the rays cast
        from ``pose`` and their starts and unit directions ((1, 8 k, 3))."""
        frac = np.array([h[2] for h in hits])
        along = frac * self._length_m
        d = self._start_offset + along
        stretch = np.ones_like(d)
        if self._reflectivity:
            bodies = np.array([h[0] for h in hits])
            for body, s in self._reflectivity.items():
                stretch[bodies == body] = s
        index = np.minimum(np.rint(d * stretch * (1e3 / _GRID_MM)).astype(np.intp), self._top_index).reshape(self._shape)
        rows = self._rows[:, None]
        counts = self._ray_table[rows, index] @ self.ray_weights
        normal = np.array([h[4][:2] if h[0] >= 0 else (0.0, 0.0) for h in hits])
        u = direction.reshape(-1, 3)[:, :2]
        arm = start.reshape(-1, 3)[:, :2] - pose[:2]  # from the robot's centre to each ray's start
        nu = np.einsum("ij,ij->i", normal, u)
        facing = nu < -0.05  # a hit met at a grazing angle has no useful derivative
        safe = np.where(facing, nu, -1.0)
        perp_arm = np.stack([-arm[:, 1], arm[:, 0]], axis=1)
        perp_u = np.stack([-u[:, 1], u[:, 0]], axis=1)
        dd = np.empty((len(d), 3))
        dd[:, 0] = -normal[:, 0] / safe
        dd[:, 1] = -normal[:, 1] / safe
        dd[:, 2] = -(np.einsum("ij,ij->i", normal, perp_arm) + along * np.einsum("ij,ij->i", normal, perp_u)) / safe
        dd[~facing] = 0.0
        slope = self._ray_slope[rows, index].reshape(-1) * stretch  # counts per m of true distance
        jac = (slope[:, None] * dd).reshape(*self._shape, 3)
        return counts, np.einsum("nkj,k->nj", jac, self.ray_weights)

    def _cast_at(self, poses: np.ndarray) -> tuple[list, np.ndarray, np.ndarray]:
        """Cast the ring's rays from ``poses`` ((m, 3)) in the world frame: the hits, and the
        rays' starts and unit directions ((m, 8 k, 3))."""
        z = self.client.getBasePositionAndOrientation(self.robot.body)[0][2]
        c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
        lx, ly, lz = self._local_from.T
        dx, dy = self._local_dir[:, 0], self._local_dir[:, 1]
        start = np.empty((len(poses), len(lx), 3))
        start[..., 0] = poses[:, :1] + c * lx - s * ly
        start[..., 1] = poses[:, 1:2] + s * lx + c * ly
        start[..., 2] = z + lz
        direction = np.zeros_like(start)
        direction[..., 0] = c * dx - s * dy
        direction[..., 1] = s * dx + c * dy
        end = start + self._length_m * direction
        hits = self._ray_batch(start.reshape(-1, 3).tolist(), end.reshape(-1, 3).tolist(), numThreads=1)
        return hits, start, direction

    def mean_counts_at(self, poses: np.ndarray) -> np.ndarray:
        """The noise-free readings the ring would give at other poses of the robot ((m, 3) x, y,
        yaw in the world frame) -> (m, 8) counts: the rays of :meth:`mean_counts` cast from each
        pose in the world frame, all in one ``rayTestBatch``, at the body's current height and
        with the body level. The robot's own body is still where it is: a ray from a pose a few
        millimetres off starts outside it and points away from it, so it never meets it."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        hits = self._cast_at(poses)[0]
        return self._means(hits).reshape(len(poses), -1)

    def counts(self) -> np.ndarray:
        """A healthy reading now: the fan's weighted mean, noise, whole counts in 0..1023 ((8,) float)."""
        means = self._means(self._cast()).tolist()
        noise = self._next_noise()
        a, b = self.config.noise_std_counts, self.config.noise_rel
        # eight values: a plain loop is several times cheaper than a chain of numpy calls
        return np.array([min(max(round(m + z * (a + b * m)), 0), MAX_COUNTS) for m, z in zip(means, noise)],
                        dtype=float)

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


def _deconvolve(table: np.ndarray, angles_deg: np.ndarray, weights: np.ndarray, max_iterations: int = 20) -> np.ndarray:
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
