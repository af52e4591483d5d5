"""The arm's grasp skills: the grasp approach, the press, and the monitored approach of the LP1
recordings, each a Cartesian path (:mod:`robots.cartesian_path`).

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
from dataclasses import dataclass
from typing import Sequence

import numpy as np
from pydantic import Field

from common.config import Strict
from common.devices import LP_RULE
from common.streams import WRENCH
from robots.arm import Arm, down_orientation
from robots.cartesian_path import CartesianPath, Segment

__all__ = [
    "DetectorConfig",
    "GraspApproach",
    "GraspConfig",
    "GraspTarget",
    "MonitoredApproach",
    "press_path",
]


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
        return [o["made"] for o in self.outcomes]

    @property
    def outcomes(self) -> list[dict]:
        """The skill's own outcome of each approach ended so far, in order: ``index`` (from 1),
        ``part``, ``start_ns`` (when its approach segment began), ``made`` (the fingers closed on
        the part) and ``stopped`` (the guard ended the approach); known when the grasp segment
        ends, or when the guard stops the approach."""
        out, starts = [], {}
        n, c = len(self.PHASES), self.config
        for record in self.path.records:
            target = record.index // n
            if record.name == "approach":
                starts[target] = record.t_start_ns
            stopped = record.name == "approach" and target in self.blocked
            if record.name == "grasp" or stopped:
                width, opening = self.targets[target].width, record.state.opening
                made = not stopped and c.min_grip_fraction * width <= opening <= width + c.max_grip_excess
                out.append({"index": len(out) + 1, "part": self.targets[target].name,
                            "start_ns": int(starts.get(target, record.t_start_ns)), "made": bool(made),
                            "stopped": stopped})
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
