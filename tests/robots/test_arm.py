"""The arm and its grasp approach: build by name, IK, the speed limit, and the phases of a grasp
at stations s1 and s2."""

from __future__ import annotations

import numpy as np
import pybullet
import pytest
from pydantic import ValidationError

from cell.config import LayoutConfig, PartConfig, PhysicsConfig, WorldConfig, period_steps
from common.errors import ConfigError
from common.streams import WRENCH
from cell.world import World
from robots.arm import Arm, ArmConfig, down_orientation
from robots.cartesian_path import CartesianPath, Segment
from robots.grasp_skill import GraspApproach, GraspConfig, GraspTarget

BLOCK = 0.05


def _targets(world: World, stations: tuple[str, ...]) -> list[GraspTarget]:
    out = []
    for name in stations:
        x, y, z = world.layout.stations[name]
        out.append(GraspTarget(f"at_{name}", (x, y, z + BLOCK), BLOCK))
    return out


def _run(world: World, arm: Arm, skill, max_s: float = 30.0, every=None, sensor=None) -> list[np.ndarray]:
    """Tick like the Twin: plan and apply every control period, step, sample the wrist sensor
    every 5 steps and feed it to the skill. Returns the wrist readings (counts)."""
    steps = period_steps(arm.config.control_period_ms, world.dt_ns, "arm.control_period_ms")
    readings = []
    while not skill.done and world.t_ns < max_s * 1e9:
        if world.tick % steps == 0:
            arm.apply(skill.plan(world.t_ns))
            if every is not None:
                every(world, arm, skill)
        world.step()
        if sensor is not None and world.tick % 5 == 0:
            reading = sensor.sample(world.t_ns)
            readings.append(reading)
            skill.observe(sensor.stream, world.t_ns, reading)
    return readings


def test_config_errors_name_the_key():
    with pytest.raises(ValidationError, match="gripper"):
        ArmConfig(gripper="wsg50")
    with pytest.raises(ValidationError, match="max_speed"):
        ArmConfig(max_speed=-0.1)
    with pytest.raises(ValidationError, match="home"):
        ArmConfig(home=(0.0, 0.0))
    with World(seed=0) as world:
        with pytest.raises(ValueError, match=r"arm\.sensor_joint: no 'wrist_ft'"):
            Arm(world.client, ArmConfig(sensor_joint="wrist_ft"), dt_ns=world.dt_ns)
        with pytest.raises(ValueError, match=r"arm\.finger_links: no link 'pad'"):
            Arm(world.client, ArmConfig(finger_links=("pad", "panda_rightfinger")), dt_ns=world.dt_ns)
        with pytest.raises(ValueError, match=r"arm\.home: .* outside the joint limits"):
            Arm(world.client, ArmConfig(home=(0.0, -0.785, 0.0, 0.5, 0.0, 1.571, 0.785)), dt_ns=world.dt_ns)
    with World(WorldConfig(physics=PhysicsConfig(rate_hz=240)), seed=0) as world:
        with pytest.raises(ConfigError, match=r"arm\.control_period_ms"):
            period_steps(10.0, world.dt_ns, "arm.control_period_ms")


def test_joints_are_found_by_name():
    with World(seed=0) as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        names = [world.client.getJointInfo(arm.body, j)[1].decode() for j in arm.arm_joints]
        assert names == list(arm.config.arm_joints)
        assert world.client.getJointInfo(arm.body, arm.sensor_joint)[1] == b"panda_hand_joint"
        np.testing.assert_allclose(arm.state().q, arm.config.home, atol=1e-9)


def test_building_arms_leaves_no_model_file_behind(tmp_path, monkeypatch):
    # a worker process of a sweep or a dataset generator exits without running exit handlers, so
    # the model file must be gone as soon as the arm is loaded, not when the process ends
    import robots.arm_model
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(robots.arm_model, "_MODELS", {})
    with World(seed=0) as world:
        first = Arm(world.client, dt_ns=world.dt_ns)
        second = Arm(world.client, ArmConfig(base_xyz=(0.1, 0.6, 0.4)), dt_ns=world.dt_ns)
        assert world.client.getNumJoints(first.body) == world.client.getNumJoints(second.body) > 7
    assert list(tmp_path.iterdir()) == []


def test_apply_rejects_malformed_commands():
    with World(seed=0) as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        with pytest.raises(ValueError, match="arm command"):
            arm.apply(np.zeros(7))
        with pytest.raises(ValueError, match="arm command"):
            arm.apply(np.array([0.0] * 7 + [np.nan]))


@pytest.mark.parametrize("rate_hz", [240, 1000])
def test_ik_holds_a_pose_at_any_rate(rate_hz):
    with World(WorldConfig(physics=PhysicsConfig(rate_hz=rate_hz)), seed=0) as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        goal, quat = np.array([0.55, 0.15, 0.55]), down_orientation(world.client, 0.3)
        path = CartesianPath(arm, [Segment("hold", tuple(goal), tuple(quat), 0.2, 0.02, 1.5)])
        _run(world, arm, path)
        state = arm.state()
    assert np.linalg.norm(state.tool_xyz - goal) < 0.001
    angle = 2 * np.arccos(min(1.0, abs(float(np.dot(state.tool_quat, quat)))))
    assert angle < 0.01
    assert state.opening == pytest.approx(0.02, abs=0.002)


def test_segments_respect_the_speed_limit():
    with World(seed=0) as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        with pytest.raises(ValueError, match="max_speed"):
            CartesianPath(arm, [Segment("fast", (0.5, 0.0, 0.6), (1.0, 0.0, 0.0, 0.0), 0.5, 0.08)])
        with pytest.raises(ValueError, match="wider than the gripper"):
            GraspApproach(arm, [GraspTarget("big", (0.55, 0.0, 0.45), 0.09)])
        speeds, last = [], []

        def record(world, arm, skill):
            xyz = arm.state().tool_xyz
            if last:
                speeds.append(np.linalg.norm(xyz - last[-1]) / (arm.config.control_period_ms * 1e-3))
            last.append(xyz)

        config = GraspConfig(transit_speed=0.15, approach_speed=0.04)
        _run(world, arm, GraspApproach(arm, _targets(world, ("s1",)), config), every=record)
    assert max(speeds) <= 0.15 * 1.1, f"tool speed up to {max(speeds):.3f} m/s for a 0.15 m/s limit"
    assert max(speeds) >= 0.15 * 0.8, "the transit runs near its speed"


def test_grasp_approach_at_both_stations():
    layout = LayoutConfig(parts=(PartConfig(name="block1", station="s1"), PartConfig(name="block2", station="s2")))
    with World(WorldConfig(layout=layout), seed=0) as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        skill = GraspApproach(arm, _targets(world, ("s1", "s2")))
        seen = []

        def phases(world, arm, skill):
            if not seen or seen[-1] != (skill.phase, skill.target):
                seen.append((skill.phase, skill.target))

        _run(world, arm, skill, every=phases, sensor=arm.wrist_sensor(world.generator("arm/wrench")))
        where = world.client.getBasePositionAndOrientation
        parts = {name: np.array(where(body)[0]) for name, body in world.layout.parts.items()}
        stations = world.layout.stations
    assert skill.done and skill.phase == "done"
    names = [r.name for r in skill.path.records]
    assert names == list(GraspApproach.PHASES) * 2
    assert all(r.reached for r in skill.path.records), [(r.name, r.reached) for r in skill.path.records]
    assert [p for p, _ in seen] == list(GraspApproach.PHASES) * 2 + ["done"]
    assert skill.grasps == [True, True]
    for record in skill.path.records:
        if record.name == "grasp":
            assert BLOCK * 0.8 < record.state.opening < BLOCK * 1.1
    for part, station in (("block1", "s1"), ("block2", "s2")):
        assert np.linalg.norm(parts[part][:2] - np.array(stations[station][:2])) < 0.01, "parts stay on their stations"


def test_grasp_on_an_empty_station_is_not_made():
    with World(seed=0) as world:  # the default layout has no part at s2
        arm = Arm(world.client, dt_ns=world.dt_ns)
        skill = GraspApproach(arm, _targets(world, ("s2",)), GraspConfig(release_time_s=0.1))
        _run(world, arm, skill)
    assert skill.grasps == [False]


def _side_landing(guard: float | None):
    """Aimed 3.5 cm to the side of block1, one open finger comes down on its top."""
    with World(seed=0) as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        sensor = arm.wrist_sensor(world.generator("arm/wrench"))
        x, y, z = world.layout.stations["s1"]
        target = GraspTarget("block1", (x, y + 0.035, z + BLOCK), BLOCK)
        skill = GraspApproach(arm, [target], GraspConfig(guard_force=guard))
        seen = []

        def phases(world, arm, skill):
            if not seen or seen[-1] != skill.phase:
                seen.append(skill.phase)

        readings = np.array(_run(world, arm, skill, every=phases, sensor=sensor))
        block = np.array(world.client.getBasePositionAndOrientation(world.layout.parts["block1"])[0])
    push = (np.median(readings[:40, 2]) - readings[:, 2]) * arm.config.ft.force_resolution
    return skill, seen, push, block, (x, y, z)


def test_guard_stops_an_approach_that_lands_on_the_part():
    """The wrist senses the push, the approach ends there and the arm retreats without grasping;
    unguarded, the same approach drives on to the grasp depth and pushes several times harder."""
    skill, seen, push, block, (x, y, z) = _side_landing(15.0)
    assert seen == ["pregrasp", "approach", "retreat", "done"]
    assert skill.blocked == [0] and skill.grasps == [False]
    approach = next(r for r in skill.path.records if r.name == "approach")
    assert not approach.reached
    assert skill.outcomes == [{"index": 1, "part": "block1", "start_ns": approach.t_start_ns, "made": False,
                               "stopped": True}]
    assert approach.state.tool_xyz[2] > z + BLOCK - 0.02 + 0.005, "stopped above the grasp depth"
    # the stop takes effect at the next control period (50 ms at 50 mm/s against one 5 kN/m pad)
    assert 15.0 < push.max() < 40.0, f"peak push {push.max():.1f} N against a 15 N guard"
    assert abs(block[0] - x) < 0.01 and abs(block[1] - y) < 0.01
    unguarded, seen, push_unguarded, _, _ = _side_landing(None)
    assert "grasp" in seen and unguarded.blocked == []
    assert push_unguarded.max() > 2 * push.max()


def test_guard_is_quiet_on_a_clean_approach_and_can_be_off():
    with World(seed=0) as world:
        arm = Arm(world.client, dt_ns=world.dt_ns)
        sensor = arm.wrist_sensor(world.generator("arm/wrench"))
        skill = GraspApproach(arm, _targets(world, ("s1",)), GraspConfig(guard_force=5.0))
        _run(world, arm, skill, sensor=sensor)
    assert skill.blocked == [] and skill.grasps == [True]
    approach = next(r for r in skill.path.records if r.name == "approach")
    assert skill.outcomes == [{"index": 1, "part": "at_s1", "start_ns": approach.t_start_ns, "made": True,
                               "stopped": False}]


@pytest.mark.parametrize(("guard", "blocked"), [(5.0, [0]), (None, [])])
def test_a_push_during_the_approach_stops_it_unless_the_guard_is_off(guard, blocked):
    """In the approach phase, a reading 1000 counts (165 N) below the first one of the approach
    trips a 5 N guard and ends the approach; with the guard off the same readings change nothing."""
    from cell.twin import Twin
    from cell.robot_units import ArmUnit

    with World(seed=0) as world:
        targets = _targets(world, ("s1",))
        unit = ArmUnit(world, ArmConfig(ft={"period_ms": 20.833333}),
                       lambda arm: GraspApproach(arm, targets, GraspConfig(guard_force=guard)))
        skill = unit.skill
        Twin(world, (unit,)).run(round(10 / world.dt_s), until=lambda twin: skill.phase == "approach")
        assert skill.phase == "approach"
        rest = np.array([-1.0, -1.0, 60.0, -3.0, -1.0, 0.0])
        skill.observe(WRENCH.name, world.t_ns, rest)
        skill.observe(WRENCH.name, world.t_ns + 1, rest - [0, 0, 1000, 0, 0, 0])
        assert skill.blocked == blocked


def test_grasp_on_a_part_wider_than_expected_is_not_made():
    """Fingers held apart by more than the part's stated width have not closed on that part."""
    with World(seed=0) as world:  # block1 is 5 cm wide; the target says 3 cm
        arm = Arm(world.client, dt_ns=world.dt_ns)
        x, y, z = world.layout.stations["s1"]
        skill = GraspApproach(arm, [GraspTarget("block1", (x, y, z + BLOCK), 0.03)], GraspConfig(release_time_s=0.1))
        _run(world, arm, skill)
    grasp = next(r for r in skill.path.records if r.name == "grasp")
    assert grasp.state.opening > 0.03 + skill.config.max_grip_excess
    assert skill.grasps == [False]


def test_fingertip_pads_reach_past_the_fingers():
    with World(seed=0) as world:
        padded = Arm(world.client, dt_ns=world.dt_ns)
        depth = padded.fingertip_depth()
        collisions = world.client.getCollisionShapeData(padded.body, padded.finger_links[0])
    with World(seed=0) as world:
        bare = Arm(world.client, ArmConfig(pads=False, pad_stiffness=None), dt_ns=world.dt_ns)
        bare_depth = bare.fingertip_depth()
        dynamics = world.client.getDynamicsInfo(bare.body, bare.finger_links[0])
    assert depth - bare_depth == pytest.approx(ArmConfig().pad_protrusion, abs=1e-6)
    geometry = {shape[2] for shape in collisions}  # getCollisionShapeData: geometry type
    assert geometry == {pybullet.GEOM_MESH, pybullet.GEOM_SPHERE}, "a mesh and a sphere on each finger"
    stiffness = dynamics[9]  # getDynamicsInfo: contact stiffness
    assert stiffness == pytest.approx(30000.0), "without pad_stiffness the model's own contact stays"


# --- coupled fingers, smooth commands, reset -------------------------------------------------


def _twin_grasp(offset: float, mimic: bool = True, interpolate: bool = True, until: str = "release"):
    """One grasp on block1 at 1 kHz through the Twin, aimed ``offset`` m beside it along the
    fingers' closing direction. Returns per step (phase, Fz N, block xyz, finger positions)."""
    from cell.probes import Probe
    from cell.twin import Twin
    from cell.robot_units import ArmUnit

    with World(WorldConfig(physics=PhysicsConfig(rate_hz=1000)), seed=0) as world:
        x, y, z = world.layout.stations["s1"]
        target = GraspTarget("block1", (x, y + offset, z + BLOCK), BLOCK)
        config = ArmConfig(visuals=False, finger_mimic=mimic, ft={"period_ms": 21.0})
        unit = ArmUnit(world, config, lambda arm: GraspApproach(arm, [target], GraspConfig(release_time_s=0.1)),
                       interpolate=interpolate)
        c, arm, block = world.client, unit.arm, world.layout.parts["block1"]
        probe = Probe(lambda twin: (
            unit.skill.phase, unit.wrench.wrench()[2], c.getBasePositionAndOrientation(block)[0],
            [c.getJointState(arm.body, j)[0] for j in arm.finger_joints], arm.state().tool_xyz,
        ))
        Twin(world, (unit,), hooks=(probe,)).run(20_000, until=lambda twin: unit.skill.phase == until)
    return probe.values, (x, y, z)


def test_coupled_fingers_hold_a_part_centred():
    """Aimed 6 mm beside the block, the closing fingers stay mirror images of each other and
    centre the block between them; the grasp does not lift it."""
    values, (x, y, z) = _twin_grasp(0.006)
    phase, _, block, fingers, tool = values[-2]  # the last step of the grasp
    assert phase == "grasp"
    assert abs(fingers[0] - fingers[1]) < 2e-4, f"fingers at {fingers} m"
    assert abs(block[1] - tool[1]) < 1.5e-3, f"block at y {block[1]:.4f}, between the fingers at {tool[1]:.4f}"
    rest = values[0][2][2]
    lift = max(v[2][2] for v in values) - rest
    assert lift < 2e-4, f"the grasp lifts the block by {lift * 1e3:.2f} mm"


def test_independent_fingers_are_not_centred():
    """Two independent finger motors: the block is not centred (what the coupling fixes)."""
    values, _ = _twin_grasp(0.006, mimic=False)
    _, _, block, fingers, tool = values[-2]
    assert abs(fingers[0] - fingers[1]) > 1e-3 or abs(block[1] - tool[1]) > 1.5e-3


def test_interpolated_targets_remove_the_control_rate_sawtooth():
    """Held for a 50 ms period, each new target jolts the wrist force (1.5 N per update at 1 kHz);
    moved along at every step, the cruise of the approach is smooth."""
    def jumps(interpolate):
        values, _ = _twin_grasp(0.0, interpolate=interpolate, until="grasp")
        fz = np.array([v[1] for v in values if v[0] == "approach"])
        cruise = fz[200:-400]  # past the start of the move and before its end
        return np.abs(np.diff(cruise)).max()

    held, smooth = jumps(False), jumps(True)
    assert held > 1.0, f"without interpolation the largest step change is {held:.2f} N"
    assert smooth < 0.3, f"with interpolation the largest step change is {smooth:.2f} N"


def test_reset_pose_puts_the_tool_there_at_rest():
    with World(WorldConfig(physics=PhysicsConfig(rate_hz=1000)), seed=0) as world:
        arm = Arm(world.client, ArmConfig(visuals=False), dt_ns=world.dt_ns)
        goal, quat = np.array([0.55, -0.15, 0.5]), down_orientation(world.client, 0.0)
        arm.reset_pose(goal, quat, 0.06)
        for _ in range(200):
            world.step()
        state = arm.state()
        with pytest.raises(ValueError, match="reset_pose"):
            arm.reset_pose(np.array([3.0, 0.0, 0.5]), quat, 0.06)
    assert np.linalg.norm(state.tool_xyz - goal) < 2e-3, "the servo holds the pose it was put in"
    assert state.opening == pytest.approx(0.06, abs=1e-3)
