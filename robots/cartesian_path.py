"""The arm's Cartesian path: speed-limited straight-line segments of the tool point.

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
something (a part, an obstacle) keeps it away; its record says which. The skills
(:mod:`robots.grasp_skill`, :mod:`robots.place_skill`, :mod:`robots.transfer_skill`) are paths.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from robots.arm import COMMAND_SIZE, Arm, ArmState

__all__ = ["CartesianPath", "Segment", "SegmentRecord", "slerp", "trapezoid", "trapezoid_duration"]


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
