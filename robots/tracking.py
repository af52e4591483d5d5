"""Driving the Khepera along paths: increment sequences, odometry, and waypoint tracking.

Three small pieces, each called once per control period with plain arrays:

- :class:`SequenceRunner` plays an increment sequence (``robots.trajectories``) through the
  robot's position mode, row after row;
- :class:`Odometry` dead-reckons the pose from encoder counts with the unicycle model;
- :class:`WaypointTracker` follows a reference built from waypoints (:class:`WaypointReference`:
  turn in place towards the next waypoint, then drive straight to it) with the tracking law of
  Kanayama, Kimura, Miyazaki and Noguchi, "A stable tracking control method for an autonomous
  mobile robot" (ICRA 1990), plus one heading-feedback term so that in-place turns, where the
  reference speed is zero and the original law has no heading feedback, are corrected too.

Every controller returns the speed command ((2,) Khepera units, left and right) that the cell
hands to :meth:`robots.khepera.Khepera.apply`.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from pydantic import Field

from common.config import Strict
from robots.khepera import PULSE_M, SPEED_UNIT_MPS, KheperaConfig
from robots.khepera_position import PositionController
from robots.trajectories import arc_pose

__all__ = [
    "Odometry",
    "SequenceRunner",
    "TrackerConfig",
    "WaypointReference",
    "WaypointTracker",
    "wheel_speeds",
]


class SequenceRunner:
    """Feeds the rows of an increment sequence to a position controller, one after the other.

    Args:
        controller: the robot's position mode (it owns the targets).
        rows: (n, 2) increments in pulses (left, right).
    """

    def __init__(self, controller: PositionController, rows: np.ndarray) -> None:
        self.controller = controller
        self.rows = np.asarray(rows, dtype=np.int64)
        self.row = -1
        """Index of the row under way (-1 before the first)."""

    @property
    def finished(self) -> bool:
        """Every row has been started and the last move has ended."""
        return self.row >= len(self.rows) - 1 and self.controller.done

    def update(self, counts: np.ndarray) -> np.ndarray:
        """One control period: start the next row if the last one ended; the speed command ((2,) units)."""
        if self.controller.done and self.row < len(self.rows) - 1:
            self.row += 1
            self.controller.start(self.rows[self.row])
        return self.controller.update(counts)


class Odometry:
    """Dead reckoning from encoder counts: each update moves the pose along one arc.

    Args:
        axle_width: track width (m).
        counts: the counts at the start pose ((2,) pulses).
        pose: the start pose (x, y, yaw), world frame (m, m, rad).
        pulse_m: wheel travel per pulse (m).
    """

    def __init__(self, axle_width: float, counts: np.ndarray, pose: np.ndarray = (0.0, 0.0, 0.0),
                 pulse_m: float = PULSE_M) -> None:
        self.axle_width = axle_width
        self.pulse_m = pulse_m
        left, right = (float(v) for v in counts)
        self._counts = (left, right)
        self.pose = np.array(pose, dtype=float).reshape(3)
        """The pose estimate (x, y, yaw), world frame (m, m, rad); yaw accumulates (unwrapped)."""

    @property
    def counts(self) -> np.ndarray:
        """The counts of the last update ((2,) pulses)."""
        return np.array(self._counts)

    def update(self, counts: np.ndarray) -> np.ndarray:
        """Advance by the counts since the last update; the new pose estimate (x, y, yaw).

        ``counts`` are (2,) pulses (left, right); they may be fractional (a masked stream's
        expected values), not NaN.
        """
        left, right = (float(v) for v in counts)
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"odometry: encoder counts must be finite, got {(left, right)}")
        last_left, last_right = self._counts
        self._counts = (left, right)
        x, y, th = arc_pose(
            float(self.pose[0]), float(self.pose[1]), float(self.pose[2]),
            (left - last_left) * self.pulse_m, (right - last_right) * self.pulse_m, self.axle_width,
        )
        self.pose = np.array([x, y, th])
        return self.pose


def wheel_speeds(v: float, w: float, axle_width: float, max_speed: float) -> np.ndarray:
    """Unicycle speeds -> wheel speeds ((2,) m/s, left and right), scaled down together so
    neither exceeds ``max_speed`` (the curvature is kept)."""
    half = w * axle_width / 2
    left, right = v - half, v + half
    top = max(abs(left), abs(right))
    if top > max_speed:
        left, right = left * max_speed / top, right * max_speed / top
    return np.array([left, right])


class TrackerConfig(Strict):
    """Reference speeds and gains of the waypoint tracker (SI units)."""

    speed_mps: float = Field(0.1, gt=0)
    """Reference speed on straight legs (m/s); must lie in the robot's speed_range_mps."""
    turn_rate_rad_s: float = Field(2.0, gt=0)
    """Reference rate of in-place turns (rad/s)."""
    k_x: float = Field(3.0, ge=0)
    """Kanayama gain on the along-track error (1/s)."""
    k_y: float = Field(400.0, ge=0)
    """Kanayama gain on the cross-track error (1/m²)."""
    k_theta: float = Field(20.0, ge=0)
    """Kanayama gain on the heading error, scaled by the reference speed (1/m)."""
    k_heading: float = Field(6.0, ge=0)
    """Heading feedback independent of the reference speed (1/s): corrects in-place turns."""
    tolerance_m: float = Field(0.002, gt=0)
    """The goal is reached when the reference has ended and the position error is below this (m)..."""
    tolerance_rad: float = Field(0.01, gt=0)
    """... and the heading error below this (rad)."""


@dataclass(frozen=True)
class _Leg:
    t0: float
    duration: float
    pose0: tuple[float, float, float]
    v: float
    w: float


class WaypointReference:
    """A unicycle-feasible reference through waypoints: turn in place to face the next one, drive straight.

    Args:
        start: the start pose (x, y, yaw), world frame (m, m, rad).
        waypoints: (n, 2) positions to visit in order, world frame (m).
        speed: reference speed on straight legs (m/s).
        turn_rate: reference rate of in-place turns (rad/s).
        final_yaw: optional heading to turn to at the last waypoint (rad).
    """

    def __init__(
        self,
        start: tuple[float, float, float],
        waypoints: np.ndarray,
        speed: float,
        turn_rate: float,
        final_yaw: float | None = None,
    ) -> None:
        pts = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        if not np.all(np.isfinite(pts)):
            raise ValueError("waypoints must be finite")
        legs: list[_Leg] = []
        t = 0.0
        x, y, th = (float(v) for v in start)

        def turn_to(heading: float) -> None:
            nonlocal t, th
            dth = math.atan2(math.sin(heading - th), math.cos(heading - th))
            if abs(dth) > 1e-9:
                legs.append(_Leg(t, abs(dth) / turn_rate, (x, y, th), 0.0, math.copysign(turn_rate, dth)))
                t += abs(dth) / turn_rate
                th += dth

        for px, py in pts:
            dist = math.hypot(px - x, py - y)
            if dist < 1e-9:
                continue
            turn_to(math.atan2(py - y, px - x))
            legs.append(_Leg(t, dist / speed, (x, y, th), speed, 0.0))
            t += dist / speed
            x, y = float(px), float(py)
        if final_yaw is not None:
            turn_to(final_yaw)
        self.waypoints = pts
        """(n, 2) the waypoints given (m, world frame)."""
        self.legs = tuple(legs)
        self.duration = t
        """Time to the end of the reference (s)."""
        self.goal = np.array([x, y, th])
        """The last reference pose (x, y, yaw)."""
        self._ends = [leg.t0 + leg.duration for leg in legs]

    def sample(self, t: float) -> tuple[np.ndarray, float, float]:
        """The reference at time ``t`` (s): pose (x, y, yaw), speed v (m/s), turn rate w (rad/s)."""
        (x, y, th), v, w = self.sample_tuple(t)
        return np.array([x, y, th]), v, w

    def sample_tuple(self, t: float) -> tuple[tuple[float, float, float], float, float]:
        """:meth:`sample` as plain floats, for the control loop."""
        index = bisect.bisect_right(self._ends, t)
        if index >= len(self.legs):
            x, y, th = self.goal
            return (float(x), float(y), float(th)), 0.0, 0.0
        leg = self.legs[index]
        tau = max(0.0, t - leg.t0)
        x, y, th = leg.pose0
        return (x + leg.v * tau * math.cos(th), y + leg.v * tau * math.sin(th), th + leg.w * tau), leg.v, leg.w


class WaypointTracker:
    """Kanayama tracking of a :class:`WaypointReference`, giving wheel speed commands.

    With the error ``(e_x, e_y, e_theta)`` of the reference pose in the robot frame, the law is::

        v = v_r cos(e_theta) + k_x e_x
        w = w_r + v_r (k_y e_y + k_theta sin(e_theta)) + k_heading sin(e_theta)

    (the last term is the addition for in-place turns). Wheel speeds follow from ``(v, w)`` and the
    track width, scaled down together to the robot's top speed.

    Args:
        reference: the path in time.
        robot: the robot's config (track width, speed range, control period).
        config: reference speeds and gains.
    """

    def __init__(self, reference: WaypointReference, robot: KheperaConfig, config: TrackerConfig | None = None) -> None:
        self.reference = reference
        self.robot = robot
        self.config = config or TrackerConfig()
        lo, hi = robot.speed_range_mps
        if not lo <= self.config.speed_mps <= hi:
            raise ValueError(
                f"tracker.speed_mps: {self.config.speed_mps} m/s is outside the robot's speed_range_mps {(lo, hi)}"
            )
        self._period_s = robot.control_period_ms * 1e-3
        self.t = 0.0
        """Time along the reference (s)."""
        self._error = (0.0, 0.0, 0.0)

    @property
    def error(self) -> np.ndarray:
        """The last error (e_x, e_y, e_theta) of the reference in the robot frame (m, m, rad)."""
        return np.array(self._error)

    @property
    def done(self) -> bool:
        """The reference has ended and the robot is within tolerance of the goal."""
        c = self.config
        e_x, e_y, e_th = self._error
        ended = self.t >= self.reference.duration
        return ended and math.hypot(e_x, e_y) < c.tolerance_m and abs(e_th) < c.tolerance_rad

    def update(self, pose: np.ndarray) -> np.ndarray:
        """One control period from the pose estimate (x, y, yaw); the speed command ((2,) units)."""
        c = self.config
        self.t += self._period_s
        (rx, ry, rth), v_r, w_r = self.reference.sample_tuple(self.t)
        x, y, th = (float(v) for v in pose)
        dx, dy = rx - x, ry - y
        cos_t, sin_t = math.cos(th), math.sin(th)
        e_th = math.atan2(math.sin(rth - th), math.cos(rth - th))
        e_x, e_y = cos_t * dx + sin_t * dy, -sin_t * dx + cos_t * dy
        self._error = (e_x, e_y, e_th)
        if self.done:
            return np.zeros(2)
        v = v_r * math.cos(e_th) + c.k_x * e_x
        w = w_r + v_r * (c.k_y * e_y + c.k_theta * math.sin(e_th)) + c.k_heading * math.sin(e_th)
        return wheel_speeds(v, w, self.robot.axle_width, self.robot.speed_range_mps[1]) / SPEED_UNIT_MPS
