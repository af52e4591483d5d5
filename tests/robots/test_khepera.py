"""The Khepera II body, drive and encoders: physics at 240 Hz, device units, configuration errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from cell.config import PhysicsConfig, period_steps
from common.errors import ConfigError
from cell.probes import Probe
from cell.twin import Twin
from cell.world import World
from robots.khepera import (
    PULSE_M,
    SPEED_UNIT_MPS,
    Encoders,
    Khepera,
    KheperaConfig,
    mps_to_units,
)
from robots.khepera_position import PositionController

START = (0.0, -1.2, 0.0)
"""Centre of the default arena, facing +x."""


@pytest.fixture
def world():
    with World(seed=0) as w:
        yield w


def settle(world: World, steps: int = 24, *hooks) -> None:
    """Step the world ``steps`` times through a Twin with no unit (and ``hooks``)."""
    Twin(world, (), hooks=hooks).run(steps, until=lambda twin: False)


def wrap(angle: float) -> float:
    return math.remainder(angle, 2 * math.pi)


def test_rests_level_and_does_not_hop_while_driving(world):
    robot = Khepera(world.client, pose=START)
    r = robot.config.wheel_radius
    settle(world, 240)
    assert abs(robot.height() - r) < 5e-5
    assert robot.tilt() < 1e-3
    robot.apply(np.array([40.0, 40.0]))  # 0.32 m/s
    probe = Probe(lambda twin: (robot.height(), robot.tilt()))
    settle(world, 240, probe)
    heights, tilts = zip(*probe.values)
    assert max(heights) - r < 1e-4, "the robot left the floor"
    assert min(heights) - r > -2e-4, "the wheels sank into the floor"
    resting_on_a_caster = robot.config.caster_lift / robot.config.caster_offset
    # Pulling away tips it back onto a caster; the contact may give by a tenth of a millimetre.
    assert max(tilts) < resting_on_a_caster + 0.1e-3 / robot.config.caster_offset, "it pitches beyond its caster"


def test_straight_command_drives_straight_at_the_commanded_speed(world):
    robot = Khepera(world.client, pose=START)
    settle(world)
    units = mps_to_units(0.1)
    assert units == pytest.approx(12.5)
    before = robot.pose()
    robot.apply(np.array([units, units]))
    settle(world, 24)  # 0.1 s to get up to speed
    mid = robot.pose()
    settle(world, 240)  # 1 s at cruise
    after = robot.pose()
    assert after[0] - mid[0] == pytest.approx(0.1, rel=0.01)
    assert abs(after[1] - before[1]) < 5e-4, "lateral drift over 0.1 m"
    assert abs(wrap(after[2] - before[2])) < math.radians(0.2)


def test_in_place_rotation_stays_in_place_and_turns_by_the_wheel_travel(world):
    robot = Khepera(world.client, pose=START)
    settle(world)
    before, travel0 = robot.pose(), robot.wheel_travel()
    robot.apply(np.array([-10.0, 10.0]))  # ±0.08 m/s
    settle(world, 240)
    robot.apply(np.zeros(2))
    settle(world, 24)
    after, travel = robot.pose(), robot.wheel_travel() - travel0
    assert travel[1] == pytest.approx(-travel[0], rel=0.01)
    turned = (after[2] - before[2]) % (2 * math.pi)
    expected = ((travel[1] - travel[0]) / robot.config.axle_width) % (2 * math.pi)
    assert turned == pytest.approx(expected, abs=math.radians(2))
    assert math.hypot(after[0] - before[0], after[1] - before[1]) < 1e-3


def test_encoder_counts_match_wheel_travel_at_0_08_mm_per_pulse(world):
    robot = Khepera(world.client, pose=START)
    encoders = Encoders(robot)
    settle(world)
    counts0, pose0 = encoders.counts(), robot.pose()
    robot.apply(np.array([25.0, 25.0]))  # 0.2 m/s
    settle(world, 240)
    robot.apply(np.zeros(2))
    settle(world, 24)
    reading = encoders.sample(world.t_ns)
    assert reading.shape == (2,) and np.array_equal(reading, np.floor(reading))
    driven = math.hypot(*(robot.pose()[:2] - pose0[:2]))
    pulses = reading - counts0
    assert driven > 0.19
    assert pulses * PULSE_M == pytest.approx([driven, driven], rel=0.005)
    assert pulses == pytest.approx(driven / 0.08e-3, rel=0.005)


def test_encoders_count_backwards(world):
    robot = Khepera(world.client, pose=START)
    encoders = Encoders(robot)
    settle(world)
    robot.apply(np.array([-12.5, -12.5]))
    settle(world, 120)
    assert np.all(encoders.sample(world.t_ns) < -100)


def test_speed_commands_beyond_the_configured_top_are_clipped_and_recorded(world):
    robot = Khepera(world.client, pose=START)
    top = robot.config.max_units
    assert top == pytest.approx(0.5 / SPEED_UNIT_MPS)
    robot.apply(np.array([10.0, -10.0]), t_ns=5)
    assert robot.clipped.count == 0
    robot.apply(np.array([127.0, -30.0]), t_ns=7)
    assert np.array_equal(robot.command, [top, -30.0])
    assert robot.clipped.count == 1 and robot.clipped.last_t_ns == 7
    assert np.array_equal(robot.clipped.last_requested, [127.0, -30.0])
    with pytest.raises(ValueError, match="agv/wheel_cmd"):
        robot.apply(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="agv/wheel_cmd"):
        robot.apply(np.array([1.0, 2.0, 3.0]))


def test_position_increment_reaches_its_target_on_a_speed_limited_profile(world):
    config = KheperaConfig()
    robot = Khepera(world.client, config, pose=START)
    encoders = Encoders(robot)
    steps = period_steps(config.control_period_ms, world.dt_ns, "agv.control_period_ms")
    settle(world)
    counts0 = encoders.counts()
    controller = PositionController(config, counts0)
    controller.start(np.array([2500, 2500]))  # 200 mm
    peak = 0.0
    while not controller.done and world.tick < 240 * 10:
        command = controller.update(encoders.counts())
        peak = max(peak, float(np.max(np.abs(command))))
        robot.apply(command)
        settle(world, steps)
    assert controller.done
    assert np.all(np.abs(encoders.counts() - counts0 - 2500) <= config.position.tolerance_pulses + 1)
    cruise = mps_to_units(config.position.max_speed_mps)
    assert cruise <= peak <= cruise * 1.15, "the move is not speed-limited to the profile's cruise speed"


def test_unknown_key_and_out_of_range_speeds_name_the_key():
    with pytest.raises(ValidationError, match="wheel_diamter"):
        KheperaConfig(wheel_diamter=0.015)
    with pytest.raises(ValidationError, match="speed_range_mps"):
        KheperaConfig(speed_range_mps=(0.02, 1.5))  # above 127 units
    with pytest.raises(ValidationError, match="speed_range_mps"):
        KheperaConfig(speed_range_mps=(0.3, 0.1))
    with pytest.raises(ValidationError, match=r"position\.max_speed_mps"):
        KheperaConfig(position={"max_speed_mps": 0.9})
    with pytest.raises(ValidationError, match="axle_width"):
        KheperaConfig(axle_width=0.09)
    with pytest.raises(ValidationError, match="motor_torque"):
        KheperaConfig(motor_torque=-1.0)
    with pytest.raises(ValidationError, match="sensor_groove_depth"):
        KheperaConfig(sensor_groove_depth=0.02)


def test_a_control_period_off_the_physics_grid_is_a_config_error():
    config = KheperaConfig(control_period_ms=10.0)
    with pytest.raises(ConfigError, match="agv.control_period_ms"):
        period_steps(config.control_period_ms, PhysicsConfig().dt_ns, "agv.control_period_ms")


def test_two_fresh_worlds_drive_the_robot_bit_identically():
    from robots.ir import IRRing

    def run(seed: int) -> tuple[str, list[np.ndarray]]:
        with World(seed=seed) as world:
            robot = Khepera(world.client, pose=(0.45, -1.2, 0.2))
            ring = IRRing(robot, rng=world.generator("agv/ir"))
            drive = Probe(lambda twin: robot.apply(np.array([10.0 + twin.world.tick % 7, 8.0 - twin.world.tick % 5])),
                          every=6, when="before")
            reads = Probe(lambda twin: ring.sample(twin.world.t_ns), every=12)
            settle(world, 360, drive, reads)
            return world.state_hash(), reads.values

    (hash_a, reads_a), (hash_b, reads_b) = run(5), run(5)
    assert hash_a == hash_b
    assert all(np.array_equal(a, b) for a, b in zip(reads_a, reads_b))
    assert any(np.any(r > 150) for r in reads_a), "the run should come near the wall"
