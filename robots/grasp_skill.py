"""Cartesian skills of the arm: speed-limited straight-line segments, and the grasp approach.

A :class:`CartesianPath` runs a list of :class:`Segment`s. Each segment moves the tool point in
a straight line, world frame, from where the previous segment ended to its goal, speeding up and
slowing down at the arm's ``max_accel`` and cruising at the segment's speed (at most the arm's
``max_speed``), turning the tool to the goal orientation on the way, sets the gripper opening,
then holds for ``dwell_s``. The path is a function of time: at each control period
:meth:`CartesianPath.plan` returns the arm command (7 joint targets, the gripper opening) that
follows the desired tool pose, taking one IK step every ``ik_every`` periods and interpolating
the joint targets in between; it never steps physics and has no other side effect than
advancing its own phase. A segment ends once its motion and
dwell are over and the tool is within ``tolerance`` of the goal, or ``timeout_s`` later if
something (a part, an obstacle) keeps it away; its record says which.

The grasp approach (:class:`GraspApproach`) is a path built per part: ``pregrasp`` (open, above
the part at ``pregrasp_height``), ``approach`` (straight down at ``approach_speed`` until the
pads straddle the part), ``grasp`` (close the fingers, force-limited), then ``release`` (open)
and ``retreat`` (back up to the pre-grasp pose), so that approaches can follow one another; a
guard on the wrist force ends an approach that runs into something. A grasp is made when the
fingers, closed on the part, stay apart by at least ``min_grip_fraction`` of the part's width
and by no more than the width plus ``max_grip_excess``. The approach is speed- and
acceleration-limited, and compliant through the arm's servo (see :mod:`robots.arm`) and the
fingers' contact stiffness.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from pydantic import Field

from common.config import Strict
from common.devices import LP_RULE
from common.streams import WRENCH
from robots.arm import COMMAND_SIZE, Arm, ArmState, down_orientation

__all__ = [
    "CartesianPath",
    "DetectorConfig",
    "GraspApproach",
    "GraspConfig",
    "GraspTarget",
    "MonitoredApproach",
    "Segment",
    "SegmentRecord",
    "press_path",
    "slerp",
    "trapezoid",
    "trapezoid_duration",
]


@dataclass(frozen=True)
class Segment:
    """One straight-line move of the tool point.

    Attributes:
        name: phase name (``pregrasp``, ``approach``...).
        goal: (3,) tool point at the end, world frame (m).
        quat: (4,) tool orientation at the end, world frame (x y z w).
        speed: speed along the line (m/s).
        opening: gripper opening during the segment (m).
        dwell_s: time to hold at the goal once there (s).
    """

    name: str
    goal: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    speed: float
    opening: float
    dwell_s: float = 0.0


@dataclass(frozen=True)
class SegmentRecord:
    """How a segment went.

    Attributes:
        name: the segment's phase name.
        index: its place in the path.
        t_start_ns, t_end_ns: simulated times it started and ended (ns).
        reached: the tool ended within tolerance of the goal (False: timed out).
        state: the arm when the segment ended.
    """

    name: str
    index: int
    t_start_ns: int
    t_end_ns: int
    reached: bool
    state: ArmState


class CartesianPath:
    """Runs segments in order; ``plan(t_ns)`` gives the arm command of the present control period.

    Args:
        arm: the arm to command.
        segments: the moves, in order.
        tolerance: distance (m) from the goal at which a segment counts as reached.
        timeout_s: how long after its motion and dwell a segment waits for the tool to arrive (s).
    """

    def __init__(self, arm: Arm, segments: Sequence[Segment], tolerance: float = 0.003, timeout_s: float = 1.0) -> None:
        if not segments:
            raise ValueError("a Cartesian path needs at least one segment")
        limit = arm.config.max_speed
        for s in segments:
            if not 0 < s.speed <= limit:
                raise ValueError(f"segment {s.name!r}: speed {s.speed} m/s must lie in (0, arm.max_speed = {limit}]")
        self.arm = arm
        self.accel = arm.config.max_accel
        self.segments = tuple(segments)
        self.tolerance = tolerance
        self.timeout_ns = round(timeout_s * 1e9)
        self.records: list[SegmentRecord] = []
        self._index = 0
        self._t0: int | None = None
        self._start: np.ndarray | None = None
        self._start_quat: np.ndarray | None = None
        self._motion_ns = self._end_ns = 0
        self._settled = False
        self._issued = False
        self._queue: deque[np.ndarray] = deque()
        self._period_ns = round(arm.config.control_period_ms * 1e6)
        self._last = np.concatenate([arm.home, [arm.config.max_opening]])

    @property
    def done(self) -> bool:
        """Every segment has ended."""
        return self._index >= len(self.segments)

    @property
    def phase(self) -> str:
        """Name of the segment under way (``done`` after the last)."""
        return "done" if self.done else self.segments[self._index].name

    @property
    def index(self) -> int:
        """Index of the segment under way (``len(segments)`` when done)."""
        return self._index

    @property
    def started_ns(self) -> int | None:
        """When the segment under way started (ns; None before the first)."""
        return self._t0

    @property
    def motion_ns(self) -> int:
        """How long the segment under way moves (ns), its dwell left out."""
        return self._motion_ns

    @property
    def start(self) -> np.ndarray | None:
        """Where the segment under way started: the tool point (3,) m."""
        return self._start

    def desired_pose(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, float]:
        """Tool point (3,) m, orientation (4,) and fraction of the line covered, at ``t_ns``
        in the segment under way (which must have started)."""
        seg = self.segments[self._index]
        goal = np.asarray(seg.goal)
        length = float(np.linalg.norm(goal - self._start))
        elapsed = (t_ns - self._t0) * 1e-9
        frac = 1.0 if length == 0 else trapezoid(length, seg.speed, self.accel, elapsed) / length
        quat = slerp(self._start_quat, np.asarray(seg.quat), frac)
        return self._start + frac * (goal - self._start), quat, frac

    def plan(self, t_ns: int) -> np.ndarray:
        """The arm command (8,) for the control period starting at ``t_ns``: 7 joint targets (rad)
        and the gripper opening (m). After the last segment it holds the last command.

        Every ``arm.config.ik_every`` control periods it reads the arm and takes one IK step to
        the desired pose at the middle of the last period of the coming block; the periods of the
        block get joint targets interpolated linearly from the last command to that one (a
        straight Cartesian line to well under a millimetre at these spacings). While a segment
        dwells at its goal, once the goal's targets are out, it repeats them without reading the
        arm (the servo holds them)."""
        if self.done:
            return self._last
        state = None
        if self._t0 is None:
            state = self.arm.state()
            self._begin(t_ns, state.tool_xyz, state.tool_quat)
        if t_ns - self._t0 >= self._end_ns:
            state = self.arm.state() if state is None else state
            index = self._index
            self._advance(t_ns, state)
            if self.done:
                return self._last
            if self._index != index:
                self._queue.clear()
        elif self._settled and not self._queue:
            return self._last
        if not self._queue:
            state = self.arm.state() if state is None else state
            self._plan_block(t_ns, state)
        command = np.empty(COMMAND_SIZE)
        command[:7] = self._queue.popleft()
        command[7] = self.segments[self._index].opening
        self._last = command
        self._issued = True
        return command

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        """A plain path takes no sensor feedback (the grasp skill's guard does)."""

    def summary(self) -> dict:
        """Segments ended and reached, and the segment under way."""
        return {"segments": len(self.records), "reached": sum(r.reached for r in self.records), "phase": self.phase}

    def interrupt(self, t_ns: int, resume: int) -> None:
        """End the segment under way at ``t_ns``, not reached, and go on with segment ``resume``
        (skipping those in between) from the pose the path had come to."""
        if self.done or self._t0 is None:
            return
        if not self._index < resume <= len(self.segments):
            raise ValueError(f"resume: segment {resume} does not follow segment {self._index}")
        xyz, quat, _ = self.desired_pose(t_ns)
        seg = self.segments[self._index]
        self.records.append(SegmentRecord(seg.name, self._index, self._t0, t_ns, False, self.arm.state()))
        self._index = resume
        self._queue.clear()
        if not self.done:
            self._begin(t_ns, xyz, quat)

    def _plan_block(self, t_ns: int, state: ArmState) -> None:
        """Joint targets for the next ``ik_every`` control periods."""
        m, period = self.arm.config.ik_every, self._period_ns
        aim = t_ns + m * period - period // 2
        xyz, quat, _ = self.desired_pose(aim)
        end = self.arm.ik(xyz, quat, state)
        start = self._last[:7] if self._issued else state.q
        for j in range(1, m + 1):
            self._queue.append(start + (end - start) * (j / m))
        self._settled = aim - self._t0 >= self._motion_ns

    def _begin(self, t_ns: int, xyz: np.ndarray, quat: np.ndarray) -> None:
        """Start the segment under way at ``t_ns`` from tool pose ``xyz``, ``quat``."""
        seg = self.segments[self._index]
        self._t0, self._start, self._start_quat = t_ns, np.asarray(xyz, dtype=float), np.asarray(quat, dtype=float)
        length = float(np.linalg.norm(np.asarray(seg.goal) - self._start))
        self._motion_ns = round(trapezoid_duration(length, seg.speed, self.accel) * 1e9)
        self._end_ns = self._motion_ns + round(seg.dwell_s * 1e9)
        self._settled = False

    def _advance(self, t_ns: int, state: ArmState) -> None:
        """End the segment under way (and any that follow at once) when its time is up and the
        tool has arrived, or the timeout has passed."""
        while not self.done:
            seg = self.segments[self._index]
            goal = np.asarray(seg.goal)
            over_ns = t_ns - self._t0 - self._end_ns
            if over_ns < 0:
                return
            reached = float(np.linalg.norm(state.tool_xyz - goal)) <= self.tolerance
            if not reached and over_ns < self.timeout_ns:
                return
            self.records.append(SegmentRecord(seg.name, self._index, self._t0, t_ns, reached, state))
            self._index += 1
            if not self.done:
                self._begin(t_ns, goal, np.asarray(seg.quat))


class GraspConfig(Strict):
    """The grasp approach: heights, speeds and timings (m, m/s, s)."""

    pregrasp_height: float = Field(0.10, gt=0)
    """Tool point above the part's top face at pre-grasp (m)."""
    grasp_depth: float = Field(0.02, gt=0)
    """Tool point (between the pads) below the part's top face when the fingers close (m)."""
    transit_speed: float = Field(0.2, gt=0)
    """Speed to the pre-grasp pose and back up (m/s)."""
    approach_speed: float = Field(0.05, gt=0)
    """Speed of the straight approach down to the part (m/s)."""
    opening_margin: float = Field(0.03, ge=0)
    """The open gripper is wider than the part by this (m), capped at the arm's max_opening."""
    settle_s: float = Field(0.3, ge=0)
    """The tool holds at the grasp depth this long, fingers open, before they close (s): the
    servo's last fraction of a millimetre of overshoot settles before the part is gripped, so a
    grasp does not lift the part by that much."""
    grasp_time_s: float = Field(0.4, ge=0)
    """Time for the fingers to close on the part (s)."""
    release_time_s: float = Field(0.3, ge=0)
    """Time for the fingers to open before retreating (s)."""
    tolerance: float = Field(0.004, gt=0)
    """Distance from a segment's goal that counts as reached (m)."""
    timeout_s: float = Field(1.0, gt=0)
    """How long a segment waits past its schedule for the tool to arrive (s)."""
    min_grip_fraction: float = Field(0.5, gt=0, le=1)
    """A grasp is made when the closed fingers stay at least this fraction of the part's width
    apart (closed on the part, not on nothing)..."""
    max_grip_excess: float = Field(0.005, ge=0)
    """...and at most this much wider than the part (m) (not held open by something else)."""
    guard_force: float | None = Field(40.0, gt=0)
    """The approach stops, and the arm retreats without grasping, when the wrist senses the tool
    pushed back along its axis by more than this since the approach began (N); null: no guard."""


@dataclass(frozen=True)
class GraspTarget:
    """A part to grasp.

    Attributes:
        name: the part's name.
        top: (3,) centre of the part's top face, world frame (m).
        width: the part's width across the fingers (m).
        yaw: rotation of the part about world z (rad); the fingers close across it.
    """

    name: str
    top: tuple[float, float, float]
    width: float
    yaw: float = 0.0


class GraspApproach:
    """Pre-grasp, approach, grasp, release, retreat, for each target in turn.

    ``plan(t_ns)`` -> (8,) arm command; ``phase`` names the segment under way; ``done`` when
    every target has been approached; ``grasps`` lists, per target approached so far, whether the
    grasp was made.

    Guarded approach: fed the wrist readings through :meth:`observe`, the skill compares each
    ``arm/wrench`` Fz during an approach with the first one of that approach; a fall of more than
    ``guard_force`` (the part or an obstacle pushing the tool back) ends the approach there, and
    the arm retreats with open fingers; that target's grasp is not made.
    """

    PHASES = ("pregrasp", "approach", "grasp", "release", "retreat")

    def __init__(self, arm: Arm, targets: Sequence[GraspTarget], config: GraspConfig | None = None) -> None:
        self.arm = arm
        self.config = c = config or GraspConfig()
        self.targets = tuple(targets)
        if not self.targets:
            raise ValueError("a grasp approach needs at least one target")
        segments = []
        for target in self.targets:
            segments.extend(self._segments(target))
        self.path = CartesianPath(arm, segments, tolerance=c.tolerance, timeout_s=c.timeout_s)
        self.blocked: list[int] = []
        """Indices of the targets whose approach the guard stopped."""
        self._force_resolution = arm.config.ft.force_resolution
        self._baseline: tuple[int, float] | None = None
        """(path segment index, Fz counts) at the start of the approach under way."""

    def _segments(self, target: GraspTarget) -> list[Segment]:
        c, arm = self.config, self.arm
        if target.width >= arm.config.max_opening:
            raise ValueError(
                f"part {target.name!r}: {target.width} m is wider than the gripper opens ({arm.config.max_opening} m)"
            )
        x, y, z = target.top
        quat = tuple(down_orientation(arm.client, target.yaw))
        above = (x, y, z + c.pregrasp_height)
        at = (x, y, z - c.grasp_depth)
        open_ = min(arm.config.max_opening, target.width + c.opening_margin)
        return [
            Segment("pregrasp", above, quat, c.transit_speed, open_),
            Segment("approach", at, quat, c.approach_speed, open_, c.settle_s),
            Segment("grasp", at, quat, c.approach_speed, 0.0, c.grasp_time_s),
            Segment("release", at, quat, c.approach_speed, open_, c.release_time_s),
            Segment("retreat", above, quat, c.transit_speed, open_),
        ]

    @property
    def done(self) -> bool:
        return self.path.done

    @property
    def phase(self) -> str:
        """The phase under way: one of :attr:`PHASES`, or ``done``."""
        return self.path.phase

    @property
    def target(self) -> GraspTarget | None:
        """The target being approached (None when done)."""
        if self.done:
            return None
        return self.targets[self.path.index // len(self.PHASES)]

    @property
    def grasps(self) -> list[bool]:
        """Per target whose grasp phase has ended (or whose approach the guard stopped): the
        fingers closed on the part."""
        out = []
        n = len(self.PHASES)
        for record in self.path.records:
            target = record.index // n
            if record.name == "grasp":
                width, opening = self.targets[target].width, record.state.opening
                c = self.config
                out.append(c.min_grip_fraction * width <= opening <= width + c.max_grip_excess)
            elif record.name == "approach" and target in self.blocked:
                out.append(False)
        return out

    def summary(self) -> dict:
        """Approaches begun, grasps made, approaches the guard stopped, and the phase under way."""
        grasps = self.grasps
        return {"approaches": len(grasps), "grasps_made": int(sum(grasps)), "blocked": len(self.blocked),
                "phase": self.phase}

    def plan(self, t_ns: int) -> np.ndarray:
        """The arm command (8,) for the control period starting at ``t_ns`` (see CartesianPath.plan)."""
        return self.path.plan(t_ns)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        """Feed a sensor reading to the guard: ``arm/wrench`` (6,) counts; other streams, and
        readings with a non-finite Fz, are ignored."""
        guard = self.config.guard_force
        if stream != WRENCH.name or guard is None or self.phase != "approach":
            return
        fz = float(value[2])
        if not math.isfinite(fz):
            return
        index = self.path.index
        if self._baseline is None or self._baseline[0] != index:
            self._baseline = (index, fz)
            return
        if (self._baseline[1] - fz) * self._force_resolution > guard:
            target = index // len(self.PHASES)
            self.blocked.append(target)
            self.path.interrupt(t_ns, target * len(self.PHASES) + self.PHASES.index("retreat"))


def press_path(arm: Arm, top: tuple[float, float, float], depth: float, speed: float = 0.01,
               clearance: float = 0.01, hold_s: float = 0.5, transit_speed: float = 0.1) -> CartesianPath:
    """Closed fingers pressed straight down on a surface: ``above`` (fingertips ``clearance`` m over
    ``top``, world frame), ``press`` (down at ``speed`` m/s until the fingertips would be ``depth`` m
    below ``top``), ``hold`` (for ``hold_s`` s). The compliant pads stop the fingertips short of the
    commanded depth; the contact force then follows pad stiffness times penetration.

    The fingertips' depth below the tool point is read now, so call it with the tool pointing down
    (the ready posture does)."""
    tip = arm.fingertip_depth()
    x, y, z = top
    quat = tuple(down_orientation(arm.client, 0.0))
    return CartesianPath(arm, [
        Segment("above", (x, y, z + tip + clearance), quat, transit_speed, 0.0, 0.3),
        Segment("press", (x, y, z + tip - depth), quat, speed, 0.0),
        Segment("hold", (x, y, z + tip - depth), quat, speed, 0.0, hold_s),
    ], tolerance=depth + 0.01)


def trapezoid(length: float, speed: float, accel: float, t: float) -> float:
    """Distance (m) covered after ``t`` s along a ``length`` m line, starting and ending at rest,
    accelerating at ``accel`` m/s² up to ``speed`` m/s (or less, if the line is short)."""
    peak = min(speed, float(np.sqrt(length * accel)))
    ramp = peak / accel
    cruise = (length - peak * ramp) / peak
    if t <= 0:
        return 0.0
    if t < ramp:
        return 0.5 * accel * t * t
    if t < ramp + cruise:
        return 0.5 * peak * ramp + peak * (t - ramp)
    left = 2 * ramp + cruise - t
    return length if left <= 0 else length - 0.5 * accel * left * left


def trapezoid_duration(length: float, speed: float, accel: float) -> float:
    """Time (s) the :func:`trapezoid` profile takes to cover ``length`` m."""
    if length <= 0:
        return 0.0
    peak = min(speed, float(np.sqrt(length * accel)))
    return peak / accel + length / peak


def slerp(q0: np.ndarray, q1: np.ndarray, frac: float) -> np.ndarray:
    """Spherical interpolation between unit quaternions (x y z w), ``frac`` in [0, 1]."""
    if frac >= 1.0:
        return q1
    dot = float(np.dot(q0, q1))
    if dot < 0:
        q1, dot = -q1, -dot
    if dot > 0.9995:
        q = q0 + frac * (q1 - q0)
        return q / np.linalg.norm(q)
    theta = np.arccos(dot)
    return (np.sin((1 - frac) * theta) * q0 + np.sin(frac * theta) * q1) / np.sin(theta)


class DetectorConfig(Strict):
    """The failure-detection rule of a monitored approach, as on the real robot: a deviation of the
    wrist reading from its value at the start of the motion (counts of the F/T sensor). The
    defaults are the real robot's rule, :data:`common.devices.LP_RULE`."""

    force_counts: float = Field(LP_RULE.force_counts, gt=0)
    """Detection when the force deviation |F - F0| exceeds this (counts; 20 = 3.3 N)."""
    torque_counts: float = Field(LP_RULE.torque_counts, gt=0)
    """...or the torque deviation |T - T0| exceeds this (counts; 30 = 0.5 N·m)."""
    baseline_samples: int = Field(LP_RULE.baseline_samples, ge=1)
    """Readings averaged into F0, T0 at the start of the approach."""
    window: int = Field(LP_RULE.window, ge=1)
    """Readings in a window (the UCI LP files: 15, 21 ms apart)."""

    def watch(self, readings: list[np.ndarray], baseline: np.ndarray | None) -> tuple[np.ndarray | None, bool]:
        """The rule after the last of ``readings`` (a motion's, in order, (6,) counts each):
        ``(baseline, fired)``. The baseline F0, T0 is the mean of the first ``baseline_samples``
        readings (``baseline`` until there are that many, then kept); the rule fires on a later
        reading whose force or torque deviates from it by more than the thresholds."""
        n = len(readings)
        if n == self.baseline_samples:
            return np.mean(readings, axis=0), False
        if n < self.baseline_samples:
            return baseline, False
        dev = readings[-1] - baseline
        return baseline, float(dev[:3] @ dev[:3]) > self.force_counts**2 or float(dev[3:] @ dev[3:]) > self.torque_counts**2


class MonitoredApproach:
    """One straight approach down to a grasp pose, watched by the failure-detection rule, that
    yields an LP window (what the real robot recorded).

    The skill drives the tool from where it stands to ``goal`` at ``speed`` with the gripper
    ``opening``, then closes the fingers (``grasp``). Every ``arm/wrench`` reading (counts) fed to
    :meth:`observe` during the approach is kept. The baseline F0, T0 is the mean of the first
    ``baseline_samples`` readings; the first later reading whose force or torque deviates from it
    by more than the thresholds is the detection, and the window is that reading and the
    ``window - 1`` after it. The arm keeps driving after a detection (no guard stops it): the
    skill is :attr:`done` once the window is full. Without a detection the window is the last
    ``window`` readings before the approach's motion ends (a normal approach), and the skill is
    done then (what follows, closing the fingers, is not part of an LP window).

    Attributes:
        readings: every reading observed during the approach, in order ((6,) counts each).
        detected_at: index into :attr:`readings` of the detection (None: none).
        motion_end: index into :attr:`readings` of the first reading after the motion ended.
    """

    def __init__(self, arm: Arm, goal: Sequence[float], speed: float, opening: float,
                 detector: DetectorConfig | None = None, yaw: float = 0.0, grasp_time_s: float = 0.3) -> None:
        self.arm = arm
        self.detector = detector or DetectorConfig()
        quat = tuple(down_orientation(arm.client, yaw))
        goal = tuple(float(v) for v in goal)
        self.path = CartesianPath(arm, [
            Segment("approach", goal, quat, speed, opening),
            Segment("grasp", goal, quat, speed, 0.0, grasp_time_s),
        ], tolerance=0.5, timeout_s=0.0)
        self.readings: list[np.ndarray] = []
        self.detected_at: int | None = None
        self.motion_end: int | None = None
        self._baseline: np.ndarray | None = None

    @property
    def phase(self) -> str:
        return self.path.phase

    @property
    def done(self) -> bool:
        if self.detected_at is not None:
            return len(self.readings) >= self.detected_at + self.detector.window
        return self.motion_end is not None or self.path.done

    def plan(self, t_ns: int) -> np.ndarray:
        return self.path.plan(t_ns)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        """Keep an ``arm/wrench`` reading (counts) of the approach; apply the detection rule."""
        if stream != WRENCH.name:
            return
        path = self.path
        if self.detected_at is None:
            if self.motion_end is not None or path._t0 is None:
                return
            if path.index > 0 or t_ns - path._t0 >= path._motion_ns:
                self.motion_end = len(self.readings)
                return
        self.readings.append(np.asarray(value, dtype=float))
        if self.detected_at is None:
            self._baseline, fired = self.detector.watch(self.readings, self._baseline)
            if fired:
                self.detected_at = len(self.readings) - 1

    def window(self) -> np.ndarray | None:
        """(window, 6) counts: from the detection on, or the last readings of a normal approach's
        motion; None if the approach has not produced one (yet)."""
        w = self.detector.window
        if self.detected_at is not None:
            out = self.readings[self.detected_at:self.detected_at + w]
        elif self.motion_end is not None and self.motion_end >= w:
            out = self.readings[self.motion_end - w:self.motion_end]
        else:
            return None
        return np.array(out) if len(out) == w else None

    def summary(self) -> dict:
        return {"readings": len(self.readings), "detected_at": self.detected_at, "motion_end": self.motion_end,
                "phase": self.phase}
