"""The robots as the Twin drives them: the arm with its grasp skill, the AGV with its path.

Each unit composes a robot, its sensors and its controller, and answers the Twin's
``plan / apply / observe / done`` (see :class:`cell.twin.Unit`). Configs for both live
here too, so a mission names them under ``arm:`` and ``agv:``.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np
from pydantic import Field, model_validator

from cell.config import period_steps
from cell.twin import SensorSlot
from cell.world import World
from robots.arm import Arm, ArmConfig
from robots.config import Strict
from robots.grasp import GraspApproach, GraspConfig, GraspTarget
from robots.ir import IRConfig, IRRing
from robots.khepera import Encoders, Khepera, KheperaConfig, PositionController
from robots.sensors import Corrupter, identity
from robots.tracking import Odometry, SequenceRunner, TrackerConfig, WaypointReference, WaypointTracker
from robots.trajectories import SEQUENCES, unicycle_poses

__all__ = ["AgvSpec", "AgvUnit", "ArmSpec", "ArmUnit"]


class ArmSpec(Strict):
    """The arm, its skill and what it should do."""

    robot: ArmConfig = ArmConfig()
    grasp: GraspConfig = GraspConfig()
    parts: tuple[str, ...] = Field(("block1",), min_length=1)
    """Parts to approach, in order (names from ``world.layout.parts``); a name may repeat."""


class AgvSpec(Strict):
    """The AGV, its sensors and its path: a named increment sequence or waypoints."""

    robot: KheperaConfig = KheperaConfig()
    ir: IRConfig = IRConfig()
    start: tuple[float, float, float] = (-0.3, -1.2, 0.0)
    """Start pose (x m, y m, yaw rad), world frame; inside the arena."""
    sequence: Optional[str] = "m_shaped"
    """Name of an increment sequence (``m_shaped``, ``labyrinth``), or null to follow ``waypoints``."""
    waypoints: Optional[tuple[tuple[float, float], ...]] = None
    """Positions to visit in order (m, world frame), when ``sequence`` is null."""
    tracker: TrackerConfig = TrackerConfig()

    @model_validator(mode="after")
    def _one_path(self) -> "AgvSpec":
        if (self.sequence is None) == (self.waypoints is None):
            raise ValueError("give exactly one of sequence and waypoints (set sequence: null to use waypoints)")
        if self.sequence is not None and self.sequence not in SEQUENCES:
            raise ValueError(f"sequence {self.sequence!r} is not one of {sorted(SEQUENCES)}")
        if self.waypoints is not None and not self.waypoints:
            raise ValueError("waypoints: give at least one")
        lo, hi = self.robot.speed_range_mps
        if not lo <= self.tracker.speed_mps <= hi:
            raise ValueError(f"tracker.speed_mps: {self.tracker.speed_mps} m/s is outside robot.speed_range_mps {(lo, hi)}")
        return self


class ArmUnit:
    """The arm running grasp approaches on named parts; ``arm/wrench`` is its sensor."""

    name = "arm"
    command_stream = "arm/joint_cmd"

    def __init__(self, world: World, spec: ArmSpec, key: str = "arm", corrupt_wrench: Corrupter = identity) -> None:
        layout = world.layout
        for i, part in enumerate(spec.parts):
            if part not in layout.parts:
                raise ValueError(f"{key}.parts.{i}: no part {part!r} in the layout (parts: {sorted(layout.parts)})")
        self.control_steps = period_steps(spec.robot.control_period_ms, world.dt_ns, f"{key}.robot.control_period_ms")
        ft_steps = period_steps(spec.robot.ft.period_ms, world.dt_ns, f"{key}.robot.ft.period_ms")
        self.arm = Arm(world.client, spec.robot, world.dt_ns)
        self.wrench = self.arm.wrist_sensor(world.generator("arm/wrench"), corrupt_wrench)
        self.sensors = (SensorSlot(self.wrench, ft_steps),)
        sizes = {p.name: p.size for p in world.config.layout.parts}
        self.skill = GraspApproach(self.arm, [_target(world, name, sizes[name]) for name in spec.parts], spec.grasp)
        self.last_wrench: np.ndarray | None = None
        """The last masked ``arm/wrench`` reading ((6,) counts)."""

    def plan(self, t_ns: int) -> np.ndarray:
        return self.skill.plan(t_ns)

    def apply(self, command: np.ndarray) -> None:
        self.arm.apply(command)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        self.last_wrench = value
        self.skill.observe(stream, t_ns, value)

    @property
    def done(self) -> bool:
        return self.skill.done

    def summary(self) -> dict:
        grasps = self.skill.grasps
        return {"approaches": len(grasps), "grasps_made": int(sum(grasps)), "phase": self.skill.phase}


def _target(world: World, name: str, size: tuple[float, float, float]) -> GraspTarget:
    """The part's top face where it rests now, and its width across the fingers."""
    pos, orn = world.client.getBasePositionAndOrientation(world.layout.parts[name])
    yaw = world.client.getEulerFromQuaternion(orn)[2]
    return GraspTarget(name, (pos[0], pos[1], pos[2] + size[2] / 2), width=size[1], yaw=yaw)


class AgvUnit:
    """The Khepera II on an increment sequence (position mode) or on waypoints (Kanayama tracking).

    Sensors: ``agv/encoders`` every control period (the controllers' feedback) and ``agv/ir``
    at its own period.
    """

    name = "agv"
    command_stream = "agv/wheel_cmd"

    def __init__(
        self,
        world: World,
        spec: AgvSpec,
        key: str = "agv",
        corrupt_ir: Corrupter = identity,
        corrupt_encoders: Corrupter = identity,
    ) -> None:
        self.spec = spec
        self.control_steps = period_steps(spec.robot.control_period_ms, world.dt_ns, f"{key}.robot.control_period_ms")
        ir_steps = period_steps(spec.ir.period_ms, world.dt_ns, f"{key}.ir.period_ms")
        self.robot = Khepera(world.client, spec.robot, spec.start)
        self.encoders = Encoders(self.robot, corrupt_encoders)
        self.ir = IRRing(self.robot, spec.ir, world.generator("agv/ir"), corrupt_ir)
        self.sensors = (SensorSlot(self.encoders, self.control_steps), SensorSlot(self.ir, ir_steps))
        self.counts = self.encoders.counts()
        """The last masked encoder counts ((2,) pulses): the controllers' feedback."""
        self.last_ir: np.ndarray | None = None
        """The last masked IR reading ((8,) counts)."""
        self.odometry: Odometry | None = None
        """Dead reckoning on the masked counts, the waypoint tracker's pose estimate."""
        if spec.sequence is not None:
            rows = SEQUENCES[spec.sequence].rows
            self.runner: SequenceRunner | None = SequenceRunner(PositionController(spec.robot, self.counts), rows)
            self.tracker: WaypointTracker | None = None
            self.expected_end = unicycle_poses(rows, spec.robot.axle_width, spec.start)[-1]
        else:
            reference = WaypointReference(
                spec.start, np.asarray(spec.waypoints), spec.tracker.speed_mps, spec.tracker.turn_rate_rad_s
            )
            self.runner = None
            self.tracker = WaypointTracker(reference, spec.robot, spec.tracker)
            self.odometry = Odometry(spec.robot.axle_width, self.counts, np.asarray(spec.start, dtype=float))
            self.expected_end = reference.goal
        self.finished_at_ns: int | None = None

    def plan(self, t_ns: int) -> np.ndarray:
        if self.runner is not None:
            command = self.runner.update(self.counts)
            finished = self.runner.finished
        else:
            command = self.tracker.update(self.odometry.pose)
            finished = self.tracker.done
        if finished and self.finished_at_ns is None:
            self.finished_at_ns = t_ns
        return command

    def apply(self, command: np.ndarray) -> None:
        self.robot.apply(command)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        if stream == self.encoders.stream:
            self.counts = value
            if self.odometry is not None:
                self.odometry.update(value)
        else:
            self.last_ir = value

    @property
    def done(self) -> bool:
        return self.finished_at_ns is not None

    def summary(self) -> dict:
        pose = self.robot.pose()
        exp = self.expected_end
        dyaw = math.atan2(math.sin(pose[2] - exp[2]), math.cos(pose[2] - exp[2]))
        return {
            "path": self.spec.sequence or f"{len(self.spec.waypoints)} waypoints",
            "end_pose": pose.tolist(),
            "model_end_pose": [float(exp[0]), float(exp[1]), float(exp[2])],
            "position_error_m": float(math.hypot(pose[0] - exp[0], pose[1] - exp[1])),
            "yaw_error_rad": float(dyaw),
            "speed_clips": self.robot.clipped.count,
        }


