"""The IR ring's prediction at other poses, and the localiser that corrects odometry with it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cell.world import World
from robots.ir import IRRing
from robots.khepera import Encoders, Khepera
from robots.localise import IRLocaliser

EAST_WALL_X = 0.6
"""Inner face of the default arena's east wall (m)."""
Y = -1.2


@pytest.fixture
def world():
    with World(seed=5) as w:
        yield w


def along_the_wall(world, gap_m: float = 0.03):
    """A Khepera heading north beside the east wall, its right side ``gap_m`` from it."""
    robot = Khepera(world.client)
    radius = robot.config.body_diameter / 2
    robot.reset_pose((EAST_WALL_X - radius - gap_m, Y, math.pi / 2))
    world.step()
    return robot, IRRing(robot, rng=world.generator("agv/ir"))


def test_the_prediction_at_the_robots_own_pose_is_its_reading_and_its_derivative_the_finite_difference(world):
    robot, ring = along_the_wall(world, 0.02)
    pose = robot.pose()
    counts, jac = ring.predict_at(pose)
    assert counts == pytest.approx(ring.mean_counts(), abs=0.5)
    facing = int(np.argmax(counts))
    assert counts[facing] > 200, "a sensor must face the wall"
    h = np.array([5e-4, 5e-4, 5e-3])  # several steps of the curve's 0.05 mm grid
    fd = np.empty(3)
    for k in range(3):
        step = h * np.eye(3)[k]
        fd[k] = (ring.mean_counts_at((pose + step)[None])[0][facing]
                 - ring.mean_counts_at((pose - step)[None])[0][facing]) / (2 * h[k])
    assert jac[facing] == pytest.approx(fd, rel=0.1, abs=100)
    # moving toward the wall (+x) raises the facing sensor's counts
    assert jac[facing, 0] > 1e3


def drive(world, robot, localiser, encoders, ring, seconds: float, reading=None):
    """Drive straight north at 40 mm/s; feed the localiser encoders every 25 ms and IR every 50 ms."""
    robot.apply(np.array([5.0, 5.0]))
    steps = round(seconds / world.dt_s)
    for i in range(1, steps + 1):
        world.step()
        if i % round(0.025 / world.dt_s) == 0:
            localiser.advance(encoders.counts())
        if i % round(0.05 / world.dt_s) == 0:
            localiser.expect()
            z = ring.counts()
            localiser.correct(z if reading is None else reading(z))


def test_the_ir_ring_corrects_a_wrong_start_across_the_wall_not_along_it(world):
    robot, ring = along_the_wall(world)
    encoders = Encoders(robot)
    true = robot.pose()
    wrong = true + np.array([-0.003, 0.002, 0.0])  # 3 mm too far from the wall, 2 mm behind
    localiser = IRLocaliser(ring, robot.config.axle_width, encoders.counts(), wrong)
    localiser.cov = np.diag([0.003**2, 0.003**2, 0.002**2])  # it knows it is unsure
    drive(world, robot, localiser, encoders, ring, 1.0)
    now = robot.pose()
    across = abs(localiser.pose[0] - now[0])
    odometry_across = abs(localiser.odometry.pose[0] - now[0])
    assert odometry_across > 0.0025, "dead reckoning keeps the start's error"
    assert across < 0.0007, f"the wall's distance is measured: {across * 1e3:.2f} mm off"
    assert localiser.corrections > 10


def test_a_covered_sensor_does_not_pull_the_estimate(world):
    robot, ring = along_the_wall(world)
    encoders = Encoders(robot)
    localiser = IRLocaliser(ring, robot.config.axle_width, encoders.counts(), robot.pose())
    facing = int(np.argmax(ring.mean_counts()))

    def covered(z):
        z = z.copy()
        z[facing] = 1020.0  # a white cover: as if the wall were touching
        return z

    drive(world, robot, localiser, encoders, ring, 1.0, covered)
    assert abs(localiser.pose[0] - robot.pose()[0]) < 0.0005


def test_the_expected_readings_deviation_covers_a_post_edge_the_derivative_does_not_see(world):
    c = world.client
    robot = Khepera(c)
    robot.reset_pose((0.0, Y, 0.0))
    box = c.createCollisionShape(c.GEOM_BOX, halfExtents=[0.01, 0.01, 0.03])
    c.createMultiBody(0, box, basePosition=[0.07, Y + 0.012, 0.03])  # a post whose edge one ray grazes
    world.step()
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    pose = robot.pose()
    counts, jac = ring.predict_at(pose)
    beside = ring.mean_counts_at(pose + np.array([[0.0, -0.001, 0.0], [0.0, 0.001, 0.0]]))
    jump = np.abs(beside - counts).max(axis=0)
    edge = int(np.argmax(jump))
    assert jump[edge] > 20, "a ray must leave the post within a millimetre across"
    localiser = IRLocaliser(ring, robot.config.axle_width, Encoders(robot).counts(), pose)
    localiser.cov = np.diag([0.001**2, 0.001**2, 0.001**2])
    _, spread = localiser.expect()
    linear = math.sqrt(jac[edge] @ localiser.cov @ jac[edge])
    assert spread[edge] > max(2 * linear, jump[edge] / 2)


def test_the_expected_readings_deviation_on_a_wall_is_the_linearised_one(world):
    robot, ring = along_the_wall(world, 0.02)
    localiser = IRLocaliser(ring, robot.config.axle_width, Encoders(robot).counts(), robot.pose())
    localiser.cov = np.diag([0.0005**2, 0.0005**2, 0.002**2])
    counts, jac = ring.predict_at(robot.pose())
    facing = int(np.argmax(counts))
    _, spread = localiser.expect()
    linear = math.sqrt(jac[facing] @ localiser.cov @ jac[facing])
    assert linear > 5
    assert spread[facing] == pytest.approx(linear, rel=0.2)


def test_one_cast_for_the_estimate_and_its_sigma_points_gives_the_numbers_of_the_casts_apart(world):
    c = world.client
    robot = Khepera(c)
    robot.reset_pose((0.0, Y, 0.0))
    box = c.createCollisionShape(c.GEOM_BOX, halfExtents=[0.01, 0.01, 0.03])
    post = c.createMultiBody(0, box, basePosition=[0.07, Y + 0.012, 0.03])  # one ray grazes its edge
    world.step()
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    ring.set_reflectivity(post, 0.3)
    pose = robot.pose() + np.array([0.0004, -0.0003, 0.002])
    others = pose + np.random.default_rng(3).normal(0.0, [0.001, 0.001, 0.01], size=(6, 3))
    counts, jac, around = ring.predict_around(pose, others)
    alone_counts, alone_jac = ring.predict_at(pose)
    apart = ring.mean_counts_at(others)
    assert np.abs(apart - alone_counts).max() > 20, "the sigma points must read differently"
    assert counts.tobytes() == alone_counts.tobytes() and jac.tobytes() == alone_jac.tobytes()
    assert around.tobytes() == apart.tobytes()
    assert ring.predict_around(pose, others[:1])[2].tobytes() == ring.mean_counts_at(others[:1]).tobytes()
