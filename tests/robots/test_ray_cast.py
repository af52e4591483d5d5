"""The ring's ray batches with the rays that meet nothing left out: Bullet's results for every ray."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from cell.world import World
from robots.ir import IRRing
from robots.khepera import Khepera
from robots.ray_cast import RayCaster

Y = -1.2
EAST_WALL_X = 0.6
"""Inner face of the default arena's east wall (m)."""


@pytest.fixture
def world():
    with World(seed=7) as w:
        yield w


def every_ray(caster: RayCaster, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Bullet's results for every ray from ``poses``, all cast: fractions, bodies, normals, and
    which rays the caster cast."""
    cast = []
    original = caster._cast

    def spy(start, end, marked, **frame):
        cast.append(marked.copy())
        return original(start, end, marked, **frame)

    caster._cast = spy
    try:
        _, start, direction = caster.cast_from(poses)
    finally:
        caster._cast = original
    start = start.reshape(-1, 3)
    end = start + caster.length * direction.reshape(-1, 3)
    hits = caster.client.rayTestBatch(start.tolist(), end.tolist(), numThreads=1)
    return (np.array([h[2] for h in hits]), np.array([h[0] for h in hits]), np.array([h[4] for h in hits]),
            cast[0])


def poses_near(pose: np.ndarray, offsets) -> np.ndarray:
    return np.asarray(pose, dtype=float) + np.asarray(offsets, dtype=float)


@pytest.mark.parametrize("offsets, some_left_out", [
    ([(0.0, 0.0, 0.0)], True),
    ([(0.0004, -0.0003, 0.002), (0.0014, -0.0003, 0.002), (-0.0006, -0.0003, 0.002), (0.0004, 0.0007, -0.01)], True),
    ([(0.0, 0.0, 0.0), (0.06, 0.0, 0.0), (0.0, -0.05, 0.3)], False),  # poses this far apart: every ray cast
])
def test_the_batch_with_rays_left_out_gives_bullets_result_for_every_ray(world, offsets, some_left_out):
    c = world.client
    robot = Khepera(c)
    robot.reset_pose((EAST_WALL_X - 0.06, Y, 0.3))
    box = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.01, 0.01, 0.03])
    c.createMultiBody(0, box, basePosition=[EAST_WALL_X - 0.15, Y + 0.08, 0.03])
    world.step()
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    poses = poses_near(robot.pose(), offsets)
    (frac, bodies, normal), _, _ = ring._caster.cast_from(poses)
    all_frac, all_bodies, all_normal, cast = every_ray(ring._caster, poses)
    assert cast.any() and (not cast.all()) == some_left_out
    assert (all_bodies >= 0).sum() >= 10, "the wall and the post must be met"
    assert frac.tobytes() == all_frac.tobytes()
    assert bodies.tobytes() == all_bodies.tobytes()
    assert normal.tobytes() == all_normal.tobytes()


def test_at_poses_all_round_a_post_and_a_corner_every_ray_gets_bullets_result(world):
    c = world.client
    robot = Khepera(c)
    box = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.01, 0.01, 0.03])
    post = (EAST_WALL_X - 0.12, Y - 0.45)  # near the arena's south-east corner
    c.createMultiBody(0, box, basePosition=[*post, 0.03])
    rng = np.random.default_rng(11)
    ring, cast_some = None, 0
    for _ in range(40):
        x, y = post[0] + rng.uniform(-0.09, 0.12), post[1] + rng.uniform(-0.12, 0.09)
        if abs(x - post[0]) < 0.05 and abs(y - post[1]) < 0.05:
            continue  # the body would overlap the post
        robot.reset_pose((x, y, rng.uniform(-math.pi, math.pi)))
        ring = ring or IRRing(robot, rng=world.generator("agv/ir"))
        poses = poses_near(robot.pose(), rng.normal(0.0, [0.001, 0.001, 0.005], size=(7, 3)))
        (frac, bodies, normal), _, _ = ring._caster.cast_from(poses)
        all_frac, all_bodies, all_normal, cast = every_ray(ring._caster, poses)
        cast_some += bool(cast.any() and not cast.all())
        assert frac.tobytes() == all_frac.tobytes() and bodies.tobytes() == all_bodies.tobytes()
        assert normal.tobytes() == all_normal.tobytes()
    assert cast_some >= 10


def test_rays_from_a_pose_far_off_meet_the_robots_own_body_and_are_cast(world):
    robot = Khepera(world.client)
    robot.reset_pose((0.0, Y, 0.0))
    world.step()
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    poses = poses_near(robot.pose(), [(0.0, 0.0, 0.0), (-0.1, 0.0, 0.0)])
    (frac, bodies, _), _, _ = ring._caster.cast_from(poses)
    all_frac, all_bodies, _, cast = every_ray(ring._caster, poses)
    assert (all_bodies == robot.body).any(), "rays from 10 cm behind the robot meet its body"
    assert not cast[:len(cast) // 2].any(), "nothing is near the robot where it is"
    assert frac.tobytes() == all_frac.tobytes() and bodies.tobytes() == all_bodies.tobytes()


def test_the_ring_and_the_localiser_read_the_same_with_and_without_rays_left_out(world):
    c = world.client
    robot = Khepera(c)
    robot.reset_pose((EAST_WALL_X - 0.055, Y, math.pi / 2))
    world.step()
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    pose = robot.pose() + np.array([0.0003, 0.0002, 0.001])
    others = pose + np.random.default_rng(3).normal(0.0, [0.001, 0.001, 0.01], size=(6, 3))
    kept = ring.predict_around(pose, others)
    caster = ring._caster
    caster._near_others = lambda start, *_: np.ones(len(start), dtype=bool)
    caster._shift = lambda poses, *_: np.full(len(poses), np.inf)
    every = ring.predict_around(pose, others)
    assert kept[0].max() > 300, "a sensor must face the wall"
    for a, b in zip(kept, every):
        assert a.tobytes() == b.tobytes()


def test_a_shape_the_caster_cannot_bound_is_an_error(world):
    c = world.client
    box = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.01, 0.01, 0.01])
    body = c.createMultiBody(1.0, box, basePosition=[0.0, Y, 0.02])
    with pytest.raises(ValueError, match="does not bound"):
        RayCaster(c, body, np.zeros((1, 3)), np.ones((1, 3)), 1.0)
