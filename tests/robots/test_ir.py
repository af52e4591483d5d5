"""The IR ring: the K-Team calibration curve against a wall, the ambient floor, one ray batch per update."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest
from pydantic import ValidationError

from cell.config import PhysicsConfig, period_steps
from common.devices import ir_noise_std
from common.errors import ConfigError
from cell.world import World
from robots.ir import CALIBRATION, IRConfig, IRRing, calibration_curve
from robots.khepera import Khepera

ARENA_CENTRE = (0.0, -1.2)
EAST_WALL_X = 0.6
"""Inner face of the default arena's east wall (m): centre 0 + 1.2 / 2."""
SAMPLES = 12


@pytest.fixture
def world():
    with World(seed=3) as w:
        yield w


def face_wall(robot: Khepera, ring: IRRing, sensor: int, distance_m: float) -> None:
    """Place the robot so that ``sensor`` looks straight at the east wall from ``distance_m``."""
    yaw = -math.radians(ring.config.headings_deg[sensor])
    ox, oy, _ = ring.origins[sensor]
    c, s = math.cos(yaw), math.sin(yaw)
    x = EAST_WALL_X - distance_m - (c * ox - s * oy)
    y = ARENA_CENTRE[1] - (s * ox + c * oy)
    robot.reset_pose((x, y, yaw))


def test_the_curve_passes_through_the_calibration_and_decreases_to_the_floor():
    config = IRConfig()
    table_mm = np.array([d for d, _ in CALIBRATION])
    table_counts = np.array([c for _, c in CALIBRATION])
    assert calibration_curve(config, 60.0, table_mm) == pytest.approx(table_counts)
    d = np.linspace(0.0, 400.0, 8001)
    curve = calibration_curve(config, 60.0, d)
    assert np.all(np.diff(curve) <= 1e-9), "the curve must be monotone non-increasing"
    assert np.all(curve[d <= 8.0] == 1023)
    assert curve[-1] == pytest.approx(60.0, abs=0.1)


@pytest.mark.parametrize("sensor", range(8))
def test_a_sensor_facing_white_wall_reads_the_k_team_table_within_noise(world, sensor):
    robot = Khepera(world.client)
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    for distance_mm, counts in CALIBRATION:
        face_wall(robot, ring, sensor, distance_mm * 1e-3)
        assert ring.distances()[sensor] == pytest.approx(distance_mm * 1e-3, abs=1e-5)
        assert ring.expected(ring.distances())[sensor] == pytest.approx(counts, abs=1.0)
        reads = np.array([ring.sample(world.t_ns)[sensor] for _ in range(SAMPLES)])
        sigma = ir_noise_std(counts)
        assert np.all(np.abs(reads - counts) <= 4 * sigma + 1), (distance_mm, reads)
        # The mean agrees within its standard error; at 8 mm, clipping at 1023 pulls it down.
        clip_bias = sigma * 0.4 if counts == 1023 else 0.0
        assert abs(reads.mean() + clip_bias - counts) <= 4 * sigma / math.sqrt(SAMPLES) + 1, (distance_mm, reads)


def test_far_from_everything_every_sensor_reads_its_ambient_floor(world):
    robot = Khepera(world.client, pose=(*ARENA_CENTRE, 0.3))
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    lo, hi = ring.config.ambient_counts
    assert np.all((ring.floor >= lo) & (ring.floor <= hi))
    reads = np.array([ring.sample(world.t_ns) for _ in range(200)])
    assert np.all(ring.distances() == pytest.approx(ring.config.max_range_m))
    assert np.all((reads >= 35) & (reads <= 100)), "far readings should look like the dissertation's 48-100"
    assert reads.mean(axis=0) == pytest.approx(ring.floor, abs=1.5)
    sigma = ir_noise_std(ring.floor)
    assert reads.std(axis=0) == pytest.approx(sigma, rel=0.2), "the noise has the device's spread"


def test_on_a_still_scene_the_noise_is_the_devices_that_the_service_expects(world):
    """Readings of a still scene spread about the noise-free reading by ``ir_noise_std`` of it
    (the device's noise, :mod:`common.devices`, which the service's IR detector expects): near
    (a wall at 20 mm, about 450 counts) and far (the ambient floor)."""
    robot = Khepera(world.client)
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    face_wall(robot, ring, 2, 0.02)
    mean = ring.mean_counts()
    assert 400 < mean[2] < 500 and mean.max() < 900, mean  # nothing clipped at the full scale
    reads = np.array([ring.sample(world.t_ns) for _ in range(1000)])
    ratio = (reads - mean).std(axis=0) / ir_noise_std(mean)
    assert ratio == pytest.approx(np.ones(8), abs=0.08), ratio
    assert ((reads - mean) / ir_noise_std(mean)).std() == pytest.approx(1.0, abs=0.03)


def test_one_ray_batch_per_update_for_all_sensors_and_rays(world):
    calls = []

    class CountingClient:
        def __init__(self, client):
            self._client = client

        def __getattr__(self, name):
            return getattr(self._client, name)

        def rayTestBatch(self, *args, **kwargs):
            calls.append(len(args[0]))
            return self._client.rayTestBatch(*args, **kwargs)

    robot = Khepera(CountingClient(world.client), pose=(*ARENA_CENTRE, 0.0))
    ring = IRRing(robot, IRConfig(rays_per_sensor=5), rng=world.generator("agv/ir"))
    for _ in range(3):
        ring.sample(world.t_ns)
    assert calls == [40, 40, 40]


def test_the_cone_sees_an_obstacle_off_the_axis(world):
    narrow = Khepera(world.client)
    axis_only = IRRing(narrow, IRConfig(rays_per_sensor=1), rng=world.generator("axis"))
    cone = IRRing(narrow, IRConfig(rays_per_sensor=7, cone_half_angle_deg=20), rng=world.generator("cone"))
    face_wall(narrow, axis_only, 2, 0.03)  # sensor 2 faces the wall square on, 30 mm off
    square_on = cone.distances()[2]
    assert square_on == pytest.approx(0.03, abs=1e-5)
    # Turn the robot by 15 degrees: the axis now meets the wall obliquely,
    # while a ray of the cone is still square on.
    x, y, yaw = narrow.pose()
    narrow.reset_pose((x, y, yaw + math.radians(15)))
    assert axis_only.distances()[2] > cone.distances()[2]


def test_readings_are_repeatable_by_seed():
    def readings(seed):
        with World(seed=seed) as w:
            robot = Khepera(w.client, pose=(0.55, -1.2, 0.0))  # 50 mm from the east wall
            ring = IRRing(robot, rng=w.generator("agv/ir"))
            return [ring.sample(w.t_ns) for _ in range(5)]

    a, b, c = readings(1), readings(1), readings(2)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))
    first = a[0]
    assert first.shape == (8,) and first.max() > 200, "the east wall is seen"
    assert np.all(first == np.rint(first)) and np.all((first >= 0) & (first <= 1023))


def test_bad_ir_configuration_names_the_key():
    with pytest.raises(ValidationError, match="rays_per_sensor"):
        IRConfig(rays_per_sensor=0)
    with pytest.raises(ValidationError, match="ambient_counts"):
        IRConfig(ambient_counts=(50.0, 120.0))
    with pytest.raises(ValidationError, match="headings_deg"):
        IRConfig(headings_deg=(90.0, 45.0))
    with pytest.raises(ValidationError, match="calibration"):
        IRConfig(calibration=((10.0, 500), (20.0, 900)))
    with pytest.raises(ValidationError, match="noise_sdt_counts"):
        IRConfig(noise_sdt_counts=3.0)
    with pytest.raises(ValueError, match="Generator"):
        IRRing(object())


def test_an_ir_period_off_the_physics_grid_is_a_config_error_naming_the_key():
    dt_ns = PhysicsConfig().dt_ns
    assert period_steps(IRConfig().period_ms, dt_ns, "agv.ir.period_ms") == 12
    with pytest.raises(ConfigError, match="agv.ir.period_ms"):
        period_steps(IRConfig(period_ms=20.0).period_ms, dt_ns, "agv.ir.period_ms")


def test_without_noise_a_reading_is_the_rounded_weighted_mean_of_the_rays(world):
    robot = Khepera(world.client, pose=(0.52, -1.21, 0.3))  # near the east wall, at an angle
    quiet = IRConfig(noise_std_counts=0.0, noise_rel=0.0, rays_per_sensor=3)
    ring = IRRing(robot, quiet, rng=world.generator("agv/ir"))
    reading = ring.sample(world.t_ns)
    assert np.array_equal(reading, np.clip(np.rint(ring.mean_counts()), 0, 1023))
    assert reading.max() > 150 and reading.min() < 100
    # The fan's mean lies between what its nearest and its farthest ray alone would read.
    rays, _ = ring.ray_distances()
    near, far = ring.expected(rays.min(axis=1)), ring.expected(rays.max(axis=1))
    assert np.all((ring.mean_counts() <= near + 2) & (ring.mean_counts() >= far - 2))


def add_post(world, xy, radius=0.0075, height=0.05) -> int:
    """A static vertical cylinder (a post) standing on the floor at ``xy`` (m)."""
    c = world.client
    shape = c.createCollisionShape(pybullet.GEOM_CYLINDER, radius=radius, height=height)
    return c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, basePosition=(*xy, height / 2))


def test_the_fan_sees_an_off_axis_post_that_one_ray_misses_and_both_neighbours_see_it(world):
    """A 15 mm post between sensors 1 (+45 deg) and 2 (+10 deg), 60 mm from the centre, on neither axis."""
    x0, y0 = ARENA_CENTRE
    robot = Khepera(world.client, pose=(x0, y0, 0.0))
    quiet = {"noise_std_counts": 0.0, "noise_rel": 0.0}
    axis = IRRing(robot, IRConfig(rays_per_sensor=1, **quiet), rng=world.generator("axis"))
    fan = IRRing(robot, IRConfig(**quiet), rng=world.generator("fan"))
    empty_axis, empty_fan = axis.mean_counts(), fan.mean_counts()
    bearing = math.radians(27.5)
    add_post(world, (x0 + 0.060 * math.cos(bearing), y0 + 0.060 * math.sin(bearing)), radius=0.0075)
    assert axis.mean_counts() == pytest.approx(empty_axis), "one ray per sensor misses the post"
    seen = fan.mean_counts() - empty_fan
    assert seen[1] > 20 and seen[2] > 20, f"both neighbours see it: {seen}"
    assert np.all(np.abs(np.delete(seen, [1, 2])) < 1), "the others do not"


def test_the_fan_on_a_white_wall_square_on_reads_the_table(world):
    robot = Khepera(world.client)
    ring = IRRing(robot, IRConfig(noise_std_counts=0.0, noise_rel=0.0), rng=world.generator("agv/ir"))
    assert ring.config.rays_per_sensor > 1
    for distance_mm, counts in CALIBRATION[1:]:
        face_wall(robot, ring, 3, distance_mm * 1e-3)
        assert ring.mean_counts()[3] == pytest.approx(counts, rel=0.01), distance_mm


def test_a_darker_body_reads_as_if_farther(world):
    """Reflectivity r at distance d reads as white paper at d / sqrt(r)."""
    x0, y0 = ARENA_CENTRE
    robot = Khepera(world.client, pose=(x0, y0, 0.0))
    ring = IRRing(robot, IRConfig(noise_std_counts=0.0, noise_rel=0.0), rng=world.generator("agv/ir"))
    c = world.client
    box = c.createMultiBody(0.0, c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(0.01, 0.2, 0.03)),
                            basePosition=(x0 + 0.035 + 0.020 + 0.01, y0, 0.03))  # a face 20 mm ahead
    white = ring.mean_counts()[[2, 3]]
    ring.set_reflectivity(box, 0.25)
    dark = ring.mean_counts()[[2, 3]]
    assert np.all(dark < white - 100)
    c.resetBasePositionAndOrientation(box, (x0 + 0.035 + 0.040 + 0.01, y0, 0.03), (0, 0, 0, 1))
    ring.set_reflectivity(box, 1.0)
    assert ring.mean_counts()[[2, 3]] == pytest.approx(dark, abs=6), "0.25 at 20 mm reads like white at 40 mm"
    with pytest.raises(ValueError, match="reflectivity"):
        ring.set_reflectivity(box, 0.0)


def test_driving_into_a_wall_the_rim_stops_the_robot_and_the_front_sensors_saturate(world):
    robot = Khepera(world.client, pose=(0.45, ARENA_CENTRE[1], 0.0))
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    robot.apply(np.array([12.5, 12.5]))
    for _ in range(3 * 240):
        world.step()
    x = robot.pose()[0]
    assert x == pytest.approx(EAST_WALL_X - robot.config.body_diameter / 2, abs=1e-3)
    reads = np.array([ring.sample(world.t_ns) for _ in range(SAMPLES)])
    assert np.all(reads[:, [2, 3]].mean(axis=0) > 990), "touching the wall reads about 1023"
    assert np.all(reads[:, [6, 7]] < 110), "the rear sensors see nothing"
