"""The dissertation's increment sequences, the unicycle model, and waypoint tracking in the world."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

import experiments
from cell.probes import Probe
from cell.twin import Twin
from cell.robot_units import AgvSpec, AgvUnit
from cell.world import World
from robots.khepera import PULSE_M, KheperaConfig
from robots.tracking import TrackerConfig, WaypointReference, WaypointTracker, wheel_speeds
from robots.trajectories import LABYRINTH, M_SHAPED, SEQUENCES, arc_step, unicycle_poses

START = (0.0, -1.2, 0.0)
END_TOLERANCE_M = 1.5e-3
END_TOLERANCE_RAD = math.radians(1.5)


def angle_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


def drive_sequence(rows: np.ndarray, config: KheperaConfig) -> tuple[np.ndarray, np.ndarray]:
    """The true pose at the start of each row and at the end ((n + 1, 3)), and the pulses counted."""
    drive = experiments.drive_sequence(rows, config, START, seed=0, max_s=30.0)
    return drive.checkpoints, drive.pulses


def test_the_sequences_are_the_dissertations_numbers():
    assert SEQUENCES["m_shaped"] is M_SHAPED and SEQUENCES["labyrinth"] is LABYRINTH
    assert M_SHAPED.left == (-150, 200, 150, 200, -150, 200, 150, 200, -150)
    assert M_SHAPED.right == (150, 200, -150, 200, 150, 200, -150, 200, 150)
    assert LABYRINTH.left == (200, -124, 200, -124, 150, -124, 150, -124, 100, -124, 100, -124, 20, 20, 10)
    assert LABYRINTH.right == (200, 124, 200, 124, 150, 124, 150, 124, 100, 124, 100, 124, 20, 20, 10)
    assert M_SHAPED.rows.shape == (9, 2) and LABYRINTH.rows.shape == (15, 2)


def test_the_unicycle_model_turns_in_place_and_drives_straight_by_the_pulse_unit():
    b = KheperaConfig().axle_width
    poses = unicycle_poses(np.array([[-150, 150], [200, 200]]), b)
    assert poses[1] == pytest.approx([0.0, 0.0, 2 * 150 * PULSE_M / b])
    heading = poses[1][2]
    assert poses[2] == pytest.approx([200 * PULSE_M * math.cos(heading), 200 * PULSE_M * math.sin(heading), heading])
    assert math.degrees(poses[1][2]) == pytest.approx(26.14, abs=0.01)


def test_an_arc_step_agrees_with_fine_integration():
    pose, sl, sr, b = np.array([0.1, -0.2, 0.7]), 0.03, 0.05, 0.0526
    fine = pose.copy()
    n = 20000
    for _ in range(n):
        ds, dth = (sl + sr) / 2 / n, (sr - sl) / b / n
        fine = fine + [ds * math.cos(fine[2] + dth / 2), ds * math.sin(fine[2] + dth / 2), dth]
    assert arc_step(pose, sl, sr, b) == pytest.approx(fine, abs=1e-9)


@pytest.mark.parametrize("sequence", [M_SHAPED, LABYRINTH], ids=lambda s: s.name)
def test_simulated_sequence_ends_where_the_unicycle_model_says(sequence):
    config = KheperaConfig()
    simulated, counts = drive_sequence(sequence.rows, config)
    model = unicycle_poses(sequence.rows, config.axle_width, START)
    assert simulated.shape == model.shape
    position_error = np.hypot(*(simulated[:, :2] - model[:, :2]).T)
    heading_error = np.array([angle_error(a, b) for a, b in zip(simulated[:, 2], model[:, 2])])
    assert position_error[-1] < END_TOLERANCE_M and heading_error[-1] < END_TOLERANCE_RAD
    assert position_error.max() < END_TOLERANCE_M and heading_error.max() < END_TOLERANCE_RAD
    # The encoders end where the increments say, within the position mode's tolerance.
    target = sequence.rows.sum(axis=0)
    assert np.all(np.abs(counts - target) <= config.position.tolerance_pulses + 2)


def test_waypoint_tracking_drives_a_square_and_comes_back():
    config = KheperaConfig()
    start = (-0.15, -1.35, 0.0)
    corners = np.array([[0.15, -1.35], [0.15, -1.05], [-0.15, -1.05], [-0.15, -1.35]])
    with World(seed=0) as world:
        reference = WaypointReference(start, corners, speed=0.1, turn_rate=2.0, final_yaw=0.0)
        spec = AgvSpec(robot=config, start=start, sequence=None, waypoints=tuple(map(tuple, corners)))
        unit = AgvUnit(world, spec, reference=reference)
        # after each command went out: how far the robot is from the reference at the tracker's time
        stray = Probe(lambda twin: math.hypot(*(unit.robot.pose()[:2] - reference.sample(unit.tracker.t)[0][:2])),
                      every=unit.control_steps, when="before")
        twin = Twin(world, (unit,), hooks=(stray,))
        twin.run(240 * 30)
        assert twin.done, "the tracker did not reach the goal"
        end, odometry, worst = unit.robot.pose(), unit.odometry, max(stray.values)
    assert reference.duration == pytest.approx(1.2 / 0.1 + 2 * math.pi / 2.0)
    assert math.hypot(*(end[:2] - np.array(start[:2]))) < 6e-3
    assert angle_error(end[2], 0.0) < math.radians(1.5)
    assert worst < 10e-3, "the robot strays from the reference"
    assert math.hypot(*(odometry.pose[:2] - end[:2])) < 5e-3, "odometry drifts from the truth"
    assert unit.robot.clipped.count == 0


def test_wheel_speeds_keep_the_curvature_when_scaled_to_the_top_speed():
    speeds = wheel_speeds(1.0, 10.0, 0.05, 0.5)
    assert np.max(np.abs(speeds)) == pytest.approx(0.5)
    v, w = speeds.mean(), (speeds[1] - speeds[0]) / 0.05
    assert w / v == pytest.approx(10.0)


def test_tracker_speed_outside_the_robot_range_is_an_error_naming_the_key():
    reference = WaypointReference((0, 0, 0), np.array([[0.1, 0.0]]), speed=0.7, turn_rate=1.0)
    with pytest.raises(ValueError, match="tracker.speed_mps"):
        WaypointTracker(reference, KheperaConfig(), TrackerConfig(speed_mps=0.7))
    with pytest.raises(ValidationError, match="k_x"):
        TrackerConfig(k_x=-1.0)
    with pytest.raises(ValidationError, match="lookahead"):
        TrackerConfig(lookahead=0.05)
