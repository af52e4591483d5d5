"""The localiser's rays and readings on their lean paths: bit for bit what the plain formulas give.

The plain formulas here are the textbook ones, one axis and one numpy call at a time: the rays
placed by ``q + Rz(yaw) l``, each reading gathered row by column, the derivative's perpendiculars
stacked.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from cell.world import World
from robots.ir import GRID_MM, IRRing
from robots.khepera import Khepera

EAST_WALL_X = 0.6
Y = -1.2


@pytest.fixture
def world():
    with World(seed=3) as w:
        yield w


def _ring_by_a_post(world, reflectivity: float | None = None):
    c = world.client
    robot = Khepera(c)
    robot.reset_pose((EAST_WALL_X - 0.06, Y, 0.4))
    box = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.01, 0.01, 0.03])
    post = c.createMultiBody(0, box, basePosition=[EAST_WALL_X - 0.12, Y + 0.07, 0.03])
    world.step()
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    if reflectivity is not None:
        ring.set_reflectivity(post, reflectivity)
    return robot, ring


def _placed(caster, poses: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """The rays' starts and directions from ``poses``, one axis at a time."""
    c, s = np.cos(poses[:, 2])[:, None], np.sin(poses[:, 2])[:, None]
    lx, ly, lz = caster.start.T
    dx, dy = caster.direction[:, 0], caster.direction[:, 1]
    start = np.empty((len(poses), len(lx), 3))
    start[..., 0] = poses[:, :1] + c * lx - s * ly
    start[..., 1] = poses[:, 1:2] + s * lx + c * ly
    start[..., 2] = z + lz
    direction = np.zeros_like(start)
    direction[..., 0] = c * dx - s * dy
    direction[..., 1] = s * dx + c * dy
    return start, direction


def _plain_reading(ring, pose, frac, bodies, normal, start, direction):
    """The reading at ``pose`` and its derivative from one cast's hits, by the plain formulas."""
    along = frac * ring._length_m
    d = ring._start_offset + along
    stretch = np.ones_like(d)
    for body, s in ring._reflectivity.items():
        stretch[bodies == body] = s
    index = np.minimum(np.rint(d * stretch * (1e3 / GRID_MM)).astype(np.intp), ring._top_index).reshape(ring._shape)
    rows = ring._rows[:, None]
    counts = ring._ray_table[rows, index] @ ring.ray_weights
    dd = np.zeros((len(d), 3))
    hit = np.flatnonzero(bodies >= 0)
    n, o, u, a = normal[hit, :2], start.reshape(-1, 3)[hit, :2], direction.reshape(-1, 3)[hit, :2], along[hit]
    arm = o - pose[:2]
    nu = np.einsum("ij,ij->i", n, u)
    facing = nu < -0.05
    safe = np.where(facing, nu, -1.0)
    perp_arm = np.stack([-arm[:, 1], arm[:, 0]], axis=1)
    perp_u = np.stack([-u[:, 1], u[:, 0]], axis=1)
    part = np.empty((len(nu), 3))
    part[:, 0] = -n[:, 0] / safe
    part[:, 1] = -n[:, 1] / safe
    part[:, 2] = -(np.einsum("ij,ij->i", n, perp_arm) + a * np.einsum("ij,ij->i", n, perp_u)) / safe
    part[~facing] = 0.0
    dd[hit] = part
    slope = ring._ray_slope[rows, index].reshape(-1) * stretch
    jac = (slope[:, None] * dd).reshape(*ring._shape, 3)
    return counts, np.einsum("nkj,k->nj", jac, ring.ray_weights)


def _plain_means(ring, frac, bodies):
    d = ring._start_offset + frac * ring._length_m
    for body, stretch in ring._reflectivity.items():
        d[bodies == body] *= stretch
    index = np.minimum(np.rint(d * (1e3 / GRID_MM)).astype(np.intp), ring._top_index).reshape(-1, *ring._shape)
    return ring._ray_table[ring._rows[:, None], index] @ ring.ray_weights


def test_the_rays_are_placed_as_the_plain_formula_places_them(world):
    robot, ring = _ring_by_a_post(world)
    rng = np.random.default_rng(8)
    z = world.client.getBasePositionAndOrientation(robot.body)[0][2]
    for _ in range(20):
        poses = robot.pose() + rng.normal(0.0, [0.002, 0.002, 0.5], size=(7, 3))
        _, start, direction = ring._caster.cast_from(poses)
        plain_start, plain_direction = _placed(ring._caster, poses, z)
        assert start.tobytes() == plain_start.tobytes()
        assert direction.tobytes() == plain_direction.tobytes()


@pytest.mark.parametrize("reflectivity", [None, 0.3])
def test_the_reading_its_derivative_and_the_sigma_readings_are_the_plain_formulas(world, reflectivity):
    robot, ring = _ring_by_a_post(world, reflectivity)
    rng = np.random.default_rng(2)
    met = 0
    for _ in range(20):
        pose = robot.pose() + rng.normal(0.0, [0.001, 0.001, 0.05])
        others = pose + rng.normal(0.0, [0.001, 0.001, 0.01], size=(6, 3))
        counts, jac, around = ring.predict_around(pose, others)
        poses = np.concatenate([pose[None], others])
        (frac, bodies, normal), start, direction = ring._caster.cast_from(poses)
        rays = start.shape[1]
        plain_counts, plain_jac = _plain_reading(ring, pose, frac[:rays], bodies[:rays], normal[:rays],
                                                 start[:1], direction[:1])
        assert counts.tobytes() == plain_counts.tobytes()
        assert jac.tobytes() == plain_jac.tobytes()
        assert around.tobytes() == _plain_means(ring, frac[rays:], bodies[rays:]).reshape(6, -1).tobytes()
        met += int((np.abs(jac).sum(axis=1) > 0).sum())
    assert met >= 20, "sensors must see the wall and the post"


def test_a_ring_reading_is_the_plain_gather_of_its_rays(world):
    _, ring = _ring_by_a_post(world, 0.5)
    frac, bodies = ring._caster.cast_local()
    assert ring.mean_counts().tobytes() == _plain_means(ring, frac, bodies)[0].tobytes()
    assert math.isfinite(float(ring.mean_counts().sum()))
