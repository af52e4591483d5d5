"""The robots as the Twin drives them: the arm with its grasp skill, the AGV with its path.

Each unit composes a robot, its sensors and its controller, and answers the Twin's
``plan / apply / observe / done`` (see :class:`cell.twin.Unit`). Configs for both live
here too, so a mission names them under ``arm:`` and ``agv:``.
"""

from __future__ import annotations

import math
from typing import Callable, Optional

import numpy as np
from pydantic import Field, model_validator

from cell.config import period_steps
from cell.twin import SensorSlot
from cell.world import World
from common.config import Strict
from common.errors import ConfigError
from common.streams import ENCODERS, IR, JOINT_CMD, WHEEL_CMD, WRENCH
from robots.arm import Arm, ArmConfig
from robots.cartesian_path import CartesianPath
from robots.grasp_skill import GraspApproach, GraspConfig, GraspTarget
from robots.ir import IRConfig, IRRing
from robots.khepera import Encoders, Khepera, KheperaConfig
from robots.khepera_position import PositionController
from robots.localise import IRLocaliser, LocaliserConfig
from robots.tracking import Odometry, SequenceRunner, TrackerConfig, WaypointReference, WaypointTracker
from robots.trajectories import SEQUENCES, unicycle_poses

__all__ = ["APPROACH_PHASE", "IDLE_PHASE", "AgvSpec", "AgvUnit", "ArmSpec", "ArmUnit"]

APPROACH_PHASE = ("approach", (1,))
"""The skill phase of an approach to a grasp, and the problem its windows serve (LP1)."""
IDLE_PHASE = ("idle", ())
"""The skill phase of an arm that approaches no grasp (transit, release, retreat, between episodes)."""


class ArmSpec(Strict):
    """The arm, its skill and what it should do."""

    robot: ArmConfig = ArmConfig()
    grasp: GraspConfig = GraspConfig()
    parts: tuple[str, ...] = Field(("block1",), min_length=1)
    """Parts to approach, in order (names from ``world.layout.parts``); a name may repeat."""
    interpolate: bool = False
    """Joint targets set at every physics step along the line between control updates, the second
    finger mimicking the first (the real gripper's coupling, as the LP1 generator runs it); it
    costs about 4 µs per physics step, 0.02 of the default mission's tick ratio to bare stepping.
    False: targets change once per control period and both fingers have their own motors."""

    @model_validator(mode="after")
    def _reachable(self) -> "ArmSpec":
        top = self.robot.max_speed
        for key in ("transit_speed", "approach_speed"):
            speed = getattr(self.grasp, key)
            if speed > top:
                raise ValueError(f"grasp.{key}: {speed} m/s is above robot.max_speed ({top} m/s)")
        if self.grasp.pregrasp_height > 0.5:
            raise ValueError(f"grasp.pregrasp_height: {self.grasp.pregrasp_height} m is out of the arm's reach (at most 0.5)")
        return self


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
    localise: bool = True
    """Estimate the pose from the encoders and the IR ring against the map (the arena as laid
    out, :class:`robots.localise.IRLocaliser`), and expect each IR reading from it: the masker is
    shown the expectation before the ring is read (``predictor.share_expected``). On by default:
    without it the service judges each reading on its history and the ring alone, and finds fewer
    failed IR values at more false alarms (docs/service.md gives the figures); false for an AGV
    whose map is not known."""
    localiser: LocaliserConfig = LocaliserConfig()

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
    """The arm running a skill (grasp approaches on named parts, or any Cartesian path);
    ``arm/wrench`` is its sensor.

    Build it from a mission's spec with :meth:`from_spec`, or directly with a skill of your own
    (``skill(arm) -> GraspApproach | CartesianPath``) for an experiment or a scenario.

    Args:
        world: the world to build the arm in.
        config: the arm and its F/T sensor.
        skill: builds the skill from the arm once it exists.
        key: the config's key path, for errors (``arm``).
        interpolate: set the joint targets at every physics step along the line between control
            updates, the second finger mimicking the first (:meth:`robots.arm.Arm.interpolator`);
            off: targets change once per control period, both fingers on their own motors.
    """

    name = "arm"
    command_stream = JOINT_CMD.name

    def __init__(self, world: World, config: ArmConfig, skill: Callable[[Arm], GraspApproach | CartesianPath],
                 key: str = "arm", interpolate: bool = False) -> None:
        self.control_steps = period_steps(config.control_period_ms, world.dt_ns, f"{key}.robot.control_period_ms")
        ft_steps = (max(1, round(WRENCH.period_ms * 1e6 / world.dt_ns)) if config.ft.period_ms is None
                    else period_steps(config.ft.period_ms, world.dt_ns, f"{key}.robot.ft.period_ms"))
        # no period given: the device's 21 ms to the nearest whole number of physics steps
        self.arm = Arm(world.client, config, dt_ns=world.dt_ns)
        self.wrench = self.arm.wrist_sensor(world.generator(self.wrench_stream))
        self.sensors = (SensorSlot(self.wrench, ft_steps),)
        self.skill = skill(self.arm)
        self.hooks = (self.arm.interpolator(),) if interpolate else ()
        """The arm's per-step target interpolator (and finger mimic), unless ``interpolate`` is off."""
        self._told = (0, 0)
        """(segments ended, outcomes taken) at the last :meth:`take_outcomes`."""

    wrench_stream = WRENCH.name

    @classmethod
    def from_spec(cls, world: World, spec: ArmSpec, key: str = "arm") -> "ArmUnit":
        """Grasp approaches on the spec's parts, in order; unknown parts are a ConfigError naming the key."""
        layout = world.layout
        for i, part in enumerate(spec.parts):
            if part not in layout.parts:
                raise ConfigError(f"{key}.parts.{i}: no part {part!r} in the layout (parts: {sorted(layout.parts)})")
        sizes = {p.name: p.size for p in world.config.layout.parts}
        for i, part in enumerate(spec.parts):
            if sizes[part][1] >= spec.robot.max_opening:
                raise ConfigError(
                    f"{key}.parts.{i}: part {part!r} is {sizes[part][1]} m wide, wider than the gripper opens "
                    f"({spec.robot.max_opening} m)"
                )
        targets = [_target(world, name, sizes[name]) for name in spec.parts]
        return cls(world, spec.robot, lambda arm: GraspApproach(arm, targets, spec.grasp), key, spec.interpolate)

    def plan(self, t_ns: int) -> np.ndarray:
        return self.skill.plan(t_ns)

    def apply(self, command: np.ndarray) -> None:
        self.arm.apply(command)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        self.skill.observe(stream, t_ns, value)

    @property
    def done(self) -> bool:
        return self.skill.done

    @property
    def phase(self) -> tuple[str, tuple[int, ...]] | None:
        """The skill phase the Twin shares with the masker: :data:`APPROACH_PHASE` while a grasp
        approach descends to its grasp pose (the motion the robot's failure-detection rule
        watches, whose windows LP1 holds), :data:`IDLE_PHASE` in its other segments; None for a
        skill without grasp approaches (a Cartesian path), which shares no phase."""
        if not isinstance(self.skill, GraspApproach):
            return None
        return APPROACH_PHASE if self.skill.phase == "approach" else IDLE_PHASE

    def take_outcomes(self) -> list[dict]:
        """The skill's own outcomes (:attr:`robots.grasp_skill.GraspApproach.outcomes`) of the
        approaches ended since the last call; none for a skill without grasp approaches."""
        if not isinstance(self.skill, GraspApproach):
            return []
        ended, taken = self._told
        if len(self.skill.path.records) == ended:
            return []
        outcomes = self.skill.outcomes
        self._told = (len(self.skill.path.records), len(outcomes))
        return outcomes[taken:]

    def summary(self) -> dict:
        return self.skill.summary()


def _target(world: World, name: str, size: tuple[float, float, float]) -> GraspTarget:
    """The part's top face where it rests now, and its width across the fingers."""
    pos, orn = world.client.getBasePositionAndOrientation(world.layout.parts[name])
    yaw = world.client.getEulerFromQuaternion(orn)[2]
    return GraspTarget(name, (pos[0], pos[1], pos[2] + size[2] / 2), width=size[1], yaw=yaw)


class AgvUnit:
    """The Khepera II on an increment sequence (position mode) or on waypoints (Kanayama tracking).

    Sensors: ``agv/encoders`` every control period (the controllers' feedback) and ``agv/ir``
    at its own period.

    Args:
        world: the world to build the robot in.
        spec: robot, IR ring, start and path.
        key: the spec's key path, for errors (``agv``).
        rows: increments to play instead of the spec's named sequence ((n, 2) pulses).
        reference: a waypoint reference to track instead of the one built from the spec.
    """

    name = "agv"
    command_stream = WHEEL_CMD.name

    def __init__(self, world: World, spec: AgvSpec, key: str = "agv", rows: np.ndarray | None = None,
                 reference: WaypointReference | None = None) -> None:
        self.spec = spec
        self.control_steps = period_steps(spec.robot.control_period_ms, world.dt_ns, f"{key}.robot.control_period_ms")
        ir_steps = period_steps(spec.ir.period_ms, world.dt_ns, f"{key}.ir.period_ms")
        self.robot = Khepera(world.client, spec.robot, spec.start)
        self.encoders = Encoders(self.robot)
        self.ir = IRRing(self.robot, spec.ir, world.generator(IR.name))
        self.sensors = (SensorSlot(self.encoders, self.control_steps), SensorSlot(self.ir, ir_steps))
        self.hooks = ()
        self.counts = self.encoders.counts()
        """The last masked encoder counts ((2,) pulses): the controllers' feedback."""
        self.odometry: Odometry | None = None
        """Dead reckoning on the masked counts, the waypoint tracker's pose estimate."""
        if reference is None and spec.sequence is not None:
            rows = SEQUENCES[spec.sequence].rows if rows is None else np.asarray(rows)
            self.runner: SequenceRunner | None = SequenceRunner(PositionController(spec.robot, self.counts), rows)
            self.tracker: WaypointTracker | None = None
            self.expected_end = unicycle_poses(rows, spec.robot.axle_width, spec.start)[-1]
        else:
            if reference is None:
                reference = WaypointReference(
                    spec.start, np.asarray(spec.waypoints), spec.tracker.speed_mps, spec.tracker.turn_rate_rad_s
                )
            self.runner = None
            self.tracker = WaypointTracker(reference, spec.robot, spec.tracker)
            self.odometry = Odometry(spec.robot.axle_width, self.counts, np.asarray(spec.start, dtype=float))
            self.expected_end = reference.goal
        self.finished_at_ns: int | None = None
        self.localiser = (IRLocaliser(self.ir, spec.robot.axle_width, self.counts, spec.start, spec.localiser)
                          if spec.localise else None)
        """The pose from the encoders and the IR ring against the map (``spec.localise``)."""
        self._pose_errors: list[tuple[float, float]] = []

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
        """Encoder counts feed the controllers, the odometry and the localiser; the IR ring
        feeds the localiser."""
        if stream == ENCODERS.name:
            if not np.isfinite(value).all():  # a count that did not arrive: the last one stands (counts accumulate,
                value = np.where(np.isfinite(value), value, self.counts)  # so the next one brings the motion)
            self.counts = value
            if self.odometry is not None:
                self.odometry.update(value)
            if self.localiser is not None:
                self.localiser.advance(value)
        elif stream == IR.name and self.localiser is not None:
            self.localiser.correct(value)
            true = self.robot.pose()[:2]
            self._pose_errors.append((math.hypot(*(self.localiser.pose[:2] - true)),
                                      math.hypot(*(self.localiser.odometry.pose[:2] - true))))

    def expect(self, stream: str, t_ns: int) -> tuple[np.ndarray, np.ndarray] | None:
        """The IR reading expected from the localised pose and the map, with its deviation; None
        for other streams or without a localiser."""
        if stream == IR.name and self.localiser is not None:
            return self.localiser.expect()
        return None

    @property
    def done(self) -> bool:
        return self.finished_at_ns is not None

    def summary(self) -> dict:
        pose = self.robot.pose()
        exp = self.expected_end
        dyaw = math.atan2(math.sin(pose[2] - exp[2]), math.cos(pose[2] - exp[2]))
        heading = math.atan2(math.sin(exp[2]), math.cos(exp[2]))  # the model sums its turns: within ±pi
        return {
            "path": self._path_name(),
            "end_pose": pose.tolist(),
            "model_end_pose": [float(exp[0]), float(exp[1]), heading],
            "position_error_m": float(math.hypot(pose[0] - exp[0], pose[1] - exp[1])),
            "yaw_error_rad": float(dyaw),
            "finished": self.done,
            "speed_clips": self.robot.clipped.count,
            **self._localisation(),
        }

    def _localisation(self) -> dict:
        """The localiser's position error against the simulator's pose over its IR readings, and
        that of dead reckoning on the same encoder counts (m)."""
        if not self._pose_errors:
            return {}
        errors = np.array(self._pose_errors)
        return {key: {"median": float(np.median(e)), "p90": float(np.quantile(e, 0.9)), "max": float(e.max())}
                for key, e in (("localisation_error_m", errors[:, 0]), ("dead_reckoning_error_m", errors[:, 1]))}

    def _path_name(self) -> str:
        if self.runner is not None:
            return self.spec.sequence or f"{len(self.runner.rows)} rows"
        n = len(self.tracker.reference.waypoints)
        return f"{n} waypoint{'s' * (n != 1)}"


