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
with ONE ``rayTestBatch`` per update for the whole ring, in the robot's frame; the readings at
other poses of the robot (:meth:`IRRing.predict_around`, the localiser's) leave out of their batch
the rays that provably meet nothing (:mod:`robots.ray_cast`). Each ray gives
counts for the surface it meets; the sensor reads their mean weighted by ``cos(angle from the
axis) ** weight_power``, so a post or a corner between two sensors is seen by both, more by the
one that looks nearer to it, and a small object at the edge of the opening reads weaker than a
wall at the same distance.

Surfaces reflect like the white paper of the calibration (the cell's walls are white) unless a
body is given a reflectivity (:meth:`IRRing.set_reflectivity`, 1 = white paper): the returned
light falls with the square of the distance, so a surface of reflectivity ``r`` at distance
``d`` reads as white paper at ``d / sqrt(r)`` (a darker object reads as if farther). The sensor
has no notion of ambient light sources.

The sensor's response to distance (the K-Team calibration, the ambient floor, the noise) is
:mod:`robots.ir_device`; the ring casts its rays through :class:`robots.ray_cast.RayCaster`.
"""

from __future__ import annotations

import math

import numpy as np

from common.streams import IR
from robots.ir_device import CALIBRATION, GRID_MM, MAX_COUNTS, IRConfig, calibration_curve, deconvolve
from robots.khepera import Khepera
from robots.ray_cast import RayCaster

__all__ = ["CALIBRATION", "MAX_COUNTS", "IRConfig", "IRRing", "calibration_curve"]

_NOISE_BLOCK = 256
"""Readings' worth of noise drawn from the generator at a time."""
_PERP = np.array([-1.0, 1.0])
"""Times a plane vector read backwards (y, x): the vector turned a quarter to the left (-y, x)."""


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
        self._local_from = np.asarray(start.tolist())
        """Each ray's start in the robot frame ((8 k, 3) m); :attr:`_local_to` its end."""
        self._local_to = np.asarray((start + (c.max_range_m - self._start_offset) * ray_dir).tolist())
        self._shape = (n, k)
        self._length_m = c.max_range_m - self._start_offset
        grid = np.arange(0.0, c.max_range_m * 1e3 + GRID_MM, GRID_MM)
        self._table = np.stack([calibration_curve(c, f, grid) for f in self.floor])
        """Noise-free counts of each sensor against white paper square on, on a 0.05 mm grid ((8, G))."""
        self._ray_table = deconvolve(self._table, spread, self.ray_weights)
        """Counts of one ray meeting white paper on the same grid ((8, G)): the fan of rays on a
        white wall square on reads :attr:`_table`."""
        self._caster = RayCaster(self.client, robot.body, self._local_from, self._local_to, self._length_m)
        # the slope over +-0.5 mm: the per-ray curve's grid steps and the small ripples the
        # deconvolution leaves average out, as they do in a sensor's fan of rays
        half = round(0.5 / GRID_MM)
        padded = np.pad(self._ray_table, ((0, 0), (half, half)), mode="edge")
        self._ray_slope = (padded[:, 2 * half:] - padded[:, :-2 * half]) / (2 * half * GRID_MM * 1e-3)
        """d counts / d distance of one ray ((8, G), counts per m), for :meth:`predict_at`."""
        self._rows = np.arange(n)
        self._row_start = (self._rows * len(grid))[:, None]
        """Where each sensor's row of :attr:`_ray_table` and :attr:`_ray_slope` starts in them
        flattened ((8, 1)): a gather of one index per ray, cheaper than a row and column each."""
        self._ray_table_flat, self._ray_slope_flat = self._ray_table.ravel(), self._ray_slope.ravel()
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

    def _cast(self) -> tuple[np.ndarray, np.ndarray | None]:
        """The one ``rayTestBatch`` of an update, in the robot's base frame: every ray's hit
        fraction and, where a body's reflectivity is set, body (:meth:`robots.ray_cast.RayCaster.cast_local`)."""
        return self._caster.cast_local(bodies=bool(self._reflectivity))

    def ray_distances(self) -> tuple[np.ndarray, np.ndarray]:
        """Distance along every ray to the surface it meets ((8, k) m; max_range_m if none) and
        that surface's body id ((8, k); -1 if none). One ``rayTestBatch``."""
        frac, bodies = self._caster.cast_local()
        return self._start_offset + frac.reshape(self._shape) * self._length_m, bodies.reshape(self._shape)

    def distances(self) -> np.ndarray:
        """Distance from each sensor to the nearest surface in its opening ((8,) m; max_range_m if none)."""
        return self.ray_distances()[0].min(axis=1)

    def expected(self, distance_m: np.ndarray) -> np.ndarray:
        """Noise-free counts of each sensor facing white paper square on at ``distance_m``
        ((8,) m): the calibration curve ((8,) float).

        Read from the precomputed curve at the nearest 0.05 mm (at most ~1.5 counts off the curve
        where it is steepest, well inside the noise; exact at the calibration distances).
        """
        index = np.minimum(np.rint(np.asarray(distance_m) * (1e3 / GRID_MM)).astype(np.intp), self._top_index)
        return self._table[self._rows, index]

    def mean_counts(self) -> np.ndarray:
        """The noise-free reading now: each sensor's weighted mean of its rays' counts ((8,) float)."""
        return self._means(*self._cast())

    def _means(self, frac: np.ndarray, bodies: np.ndarray) -> np.ndarray:
        """Each sensor's weighted mean of its rays' counts for the hit fractions and bodies of one
        cast ((8 k m,) each) -> (8,) float for one pose, (m, 8) for several."""
        d = self._start_offset + frac * self._length_m
        if self._reflectivity:
            for body, stretch in self._reflectivity.items():
                d[bodies == body] *= stretch
        index = np.minimum(np.rint(d * (1e3 / GRID_MM)).astype(np.intp), self._top_index).reshape(-1, *self._shape)
        means = self._ray_table_flat.take(index + self._row_start) @ self.ray_weights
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
        (frac, bodies, normal), start, direction = self._cast_at(np.concatenate([pose[None], others]))
        rays = start.shape[1]
        counts, jac = self._derivative(pose, frac[:rays], bodies[:rays], normal[:rays], start[:1], direction[:1])
        around = (self._means(frac[rays:], bodies[rays:]).reshape(len(others), -1) if len(others)
                  else np.empty((0, len(counts))))
        return counts, jac, around

    def _derivative(self, pose: np.ndarray, frac: np.ndarray, bodies: np.ndarray, normal: np.ndarray,
                    start: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reading and its derivative of :meth:`predict_at` from the hit fractions, bodies and
        normals ((8 k,), (8 k,), (8 k, 3)) of the rays cast from ``pose`` and their starts and
        unit directions ((1, 8 k, 3))."""
        along = frac * self._length_m
        d = self._start_offset + along
        stretch = None  # every body white paper: a stretch of 1, which changes no number
        if self._reflectivity:
            stretch = np.ones_like(d)
            for body, s in self._reflectivity.items():
                stretch[bodies == body] = s
            d = d * stretch
        index = np.minimum(np.rint(d * (1e3 / GRID_MM)).astype(np.intp), self._top_index).reshape(self._shape)
        index = index + self._row_start
        counts = self._ray_table_flat.take(index) @ self.ray_weights
        dd = np.zeros((len(d), 3))
        hit = np.flatnonzero(bodies >= 0)  # a ray that meets nothing has no derivative
        if len(hit):
            dd[hit] = self._displacement(pose, normal[hit, :2], start.reshape(-1, 3)[hit, :2],
                                         direction.reshape(-1, 3)[hit, :2], along[hit])
        slope = self._ray_slope_flat.take(index).reshape(-1)
        if stretch is not None:
            slope = slope * stretch  # counts per m of true distance
        jac = (slope[:, None] * dd).reshape(*self._shape, 3)
        return counts, np.einsum("nkj,k->nj", jac, self.ray_weights)

    @staticmethod
    def _displacement(pose: np.ndarray, normal: np.ndarray, start: np.ndarray, u: np.ndarray, along: np.ndarray
                      ) -> np.ndarray:
        """How the distance along each ray that meets a surface moves with the pose ((h, 3), m per m
        and per rad), from the surfaces' normals, the rays' starts and unit directions in the plane
        ((h, 2) each) and the distances along them ((h,)); zero for a hit met at a grazing angle."""
        arm = start - pose[:2]  # from the robot's centre to each ray's start
        nu = np.einsum("ij,ij->i", normal, u)
        facing = nu < -0.05  # a hit met at a grazing angle has no useful derivative
        safe = np.where(facing, nu, -1.0)
        perp_arm = arm[:, ::-1] * _PERP  # (-y, x): exact, as a product by -1 and 1 is
        perp_u = u[:, ::-1] * _PERP
        dd = np.empty((len(nu), 3))
        dd[:, 0] = -normal[:, 0] / safe
        dd[:, 1] = -normal[:, 1] / safe
        dd[:, 2] = -(np.einsum("ij,ij->i", normal, perp_arm) + along * np.einsum("ij,ij->i", normal, perp_u)) / safe
        dd[~facing] = 0.0
        return dd

    def _cast_at(self, poses: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
        """Cast the ring's rays from ``poses`` ((m, 3)) in the world frame: the hit fractions,
        bodies and normals ((m 8 k,), (m 8 k,), (m 8 k, 3)), and the rays' starts and unit
        directions ((m, 8 k, 3)) (:meth:`robots.ray_cast.RayCaster.cast_from`)."""
        return self._caster.cast_from(poses)

    def mean_counts_at(self, poses: np.ndarray) -> np.ndarray:
        """The noise-free readings the ring would give at other poses of the robot ((m, 3) x, y,
        yaw in the world frame) -> (m, 8) counts: the rays of :meth:`mean_counts` cast from each
        pose in the world frame, all in one ``rayTestBatch``, at the body's current height and
        with the body level. The robot's own body is still where it is: a ray from a pose a few
        millimetres off starts outside it and points away from it, so it never meets it."""
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        frac, bodies, _ = self._cast_at(poses)[0]
        return self._means(frac, bodies).reshape(len(poses), -1)

    def counts(self) -> np.ndarray:
        """A healthy reading now: the fan's weighted mean, noise, whole counts in 0..1023 ((8,) float)."""
        means = self._means(*self._cast()).tolist()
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
