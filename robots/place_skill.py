"""The place skill: a held part carried straight down to its ungrasp position, watched by the
real robot's failure-detection rule, and the wrist sensor's vibration while the arm moves.

:class:`MonitoredPlace` is the approach of the UCI LP4 windows. The arm holds the part (fingers
closed on it, force-limited) at rest at the start pose, then moves straight down to the ungrasp
pose, then opens the fingers. It records every ``arm/wrench`` reading from ``rest_s`` before the
motion starts; the baseline F0, T0 is the mean of the first recorded readings, taken at rest, and
the first later reading that deviates from it by more than the rule's thresholds
(:data:`common.devices.LP_RULE`) opens the window: that reading and the ``window - 1`` after it.
Without a detection, the window is the first ``window`` readings: the rest, then the start of the
motion, where the real normal windows of LP4 are (quiet for about 8 samples, then the motion's
vibration).

:class:`MovingVibration` adds to the wrist sensor of :mod:`robots.ft_sensor` a structure-borne
vibration that acts only while the tool moves: the real LP4 windows are quiet to a count at rest and
vibrate by several counts once the arm moves, where the LP1 sensor model vibrates throughout (its
windows are all taken in motion).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from common.streams import WRENCH
from robots.arm import COMMAND_SIZE, Arm, down_orientation
from robots.ft_sensor import FTSensorConfig, WristFTSensor
from robots.cartesian_path import CartesianPath, Segment
from robots.grasp_skill import DetectorConfig

__all__ = ["MonitoredPlace", "MovingVibration", "PLACE_SENSOR", "PLACE_VIBRATION", "Vibration"]


PLACE_SENSOR = FTSensorConfig(
    period_ms=21.0,
    bias_counts=(-2.0, 1.0, -57.0, 4.0, -6.0, 0.0),
    bias_spread_counts=(1.0, 0.6, 5.0, 1.5, 1.5, 0.8),
    noise_std_counts=(0.3, 0.3, 0.6, 0.4, 0.4, 0.3),
)
"""The wrist sensor of the place windows, calibrated to the 24 real normal windows of LP4 (rest
Fx Fy Fz Tx Ty Tz = -2 1 19 4 -6 0 counts with the part held, two recording runs 11 counts apart in
Fz; spread within the rest samples under one count). The Fz offset takes the held part's weight
(+72 counts for the hand, fingers and a 0.2 kg part) down to the real rest: the sensor was
zeroed with a load on it. Its vibration is :data:`PLACE_VIBRATION`, while the tool moves."""


@dataclass(frozen=True)
class Vibration:
    """Structure-borne vibration of the moving arm on the wrist sensor (as
    :class:`robots.ft_sensor.FTSensorConfig`'s ``vibration_*``, at full speed).

    Attributes:
        counts: standard deviation of the white vibration force, Fx Fy Fz (counts), at level 1.
        levers_m: how far below the sensor the lateral forces act (m): Fx's (read as Ty), Fy's (as Tx).
        scale: range of the per-episode level (uniform).
        full_speed: tool speed (m/s) from which the vibration is whole; below it, in proportion.
    """

    counts: tuple[float, float, float]
    levers_m: tuple[float, float]
    scale: tuple[float, float]
    full_speed: float


PLACE_VIBRATION = Vibration(counts=(1.0, 1.0, 5.0), levers_m=(0.25, 0.2), scale=(0.4, 1.4), full_speed=0.02)
"""The vibration of the real LP4 normal windows once the arm moves: a median deviation of 4-8
counts in Fz, 2-3 in the torques."""


class MovingVibration:
    """A wrist sensor (:class:`robots.ft_sensor.WristFTSensor`) with the vibration of the moving
    tool added: ``min(1, v / full_speed)`` times :class:`Vibration` at this episode's level, ``v``
    the speed of the link after the sensor joint (m/s). The level and the vibration are drawn from
    the sensor's own generator. ``sample(t_ns)`` -> ``arm/wrench`` (6,) counts."""

    def __init__(self, sensor: WristFTSensor, vibration: Vibration) -> None:
        self.sensor, self.vibration = sensor, vibration
        self.stream = sensor.stream
        c = sensor.config
        self.level = float(sensor.rng.uniform(*vibration.scale))
        """This episode's vibration level."""
        lever_x, lever_y = (c.lever_counts(v) for v in vibration.levers_m)
        vx, vy, vz = (self.level * v for v in vibration.counts)
        self._moving = np.array([
            [vx, 0.0, 0.0, 0.0, lever_x * vx, 0.0],
            [0.0, vy, 0.0, -lever_y * vy, 0.0, 0.0],
            [0.0, 0.0, vz, 0.0, 0.0, 0.0],
        ])
        """(3, 6): unit white vibration forces (Fx Fy Fz) -> counts, at full speed."""
        self._link_state = sensor.client.getLinkState
        self._saturation = c.saturation_counts

    def speed(self) -> float:
        """The tool's speed now (m/s): the link after the sensor joint."""
        return float(np.linalg.norm(self._link_state(self.sensor.body, self.sensor.joint, computeLinkVelocity=1)[6]))

    def sample(self, t_ns: int) -> np.ndarray:
        """A healthy reading (6,) whole counts: the sensor's, plus the vibration of the moving tool."""
        base = self.sensor.sample(t_ns)
        level = min(1.0, self.speed() / self.vibration.full_speed)
        if level <= 0.0:
            return base
        shake = self.sensor.rng.standard_normal(3) @ self._moving * level
        s = self._saturation
        return np.clip(np.rint(base + shake), -s, s)


class MonitoredPlace:
    """One straight approach down to an ungrasp pose with a held part, watched by the detection
    rule, that yields an LP window (see the module docstring).

    Args:
        arm: the arm, holding the part at its start pose.
        goal: (3,) tool point at the ungrasp pose, world frame (m).
        speed: approach speed (m/s).
        move_ns: simulated time at which the motion starts (the arm holds its start until then).
        rest_s: readings are recorded from this long before the motion starts (s).
        hold: (8,) the arm command that holds the start pose, fingers closed on the part.
        opening: the gripper opening of the release after the approach (m).
        detector: the detection rule (default the real robot's).
        yaw: the tool's rotation about world z (rad).
        release_time_s: time for the fingers to open at the ungrasp pose (s).
        watch_s: the rule watches this long after the planned motion has ended, the fingers
            still closed (s): the servo lags the plan, and the tool reaches the ungrasp pose (or
            something near it) later.

    Attributes:
        readings: every recorded reading, in order ((6,) counts each).
        detected_at: index into :attr:`readings` of the detection (None: none).
        motion_end: index into :attr:`readings` of the first reading after the rule stopped
            watching (``watch_s`` after the planned motion's end).
    """

    def __init__(self, arm: Arm, goal: Sequence[float], speed: float, move_ns: int, rest_s: float,
                 hold: np.ndarray, opening: float, detector: DetectorConfig | None = None, yaw: float = 0.0,
                 release_time_s: float = 0.3, watch_s: float = 0.3) -> None:
        self.arm = arm
        self.detector = detector or DetectorConfig()
        quat = tuple(down_orientation(arm.client, yaw))
        goal = tuple(float(v) for v in goal)
        self.path = CartesianPath(arm, [
            Segment("approach", goal, quat, speed, 0.0, watch_s),
            Segment("release", goal, quat, speed, opening, release_time_s),
        ], tolerance=0.5, timeout_s=0.0)
        self.hold = np.asarray(hold, dtype=float)
        if self.hold.shape != (COMMAND_SIZE,):
            raise ValueError(f"hold: expected an ({COMMAND_SIZE},) arm command, got shape {self.hold.shape}")
        self.move_ns = int(move_ns)
        self.record_ns = self.move_ns - round(rest_s * 1e9)
        self.watch_ns = round(watch_s * 1e9)
        self.readings: list[np.ndarray] = []
        self.detected_at: int | None = None
        self.motion_end: int | None = None
        self._baseline: np.ndarray | None = None

    @property
    def phase(self) -> str:
        """``rest`` until the motion starts, then the path's phase (``approach``, ``release``, ``done``)."""
        return "rest" if self.path.started_ns is None else self.path.phase

    @property
    def moving(self) -> bool:
        """The motion has started."""
        return self.path.started_ns is not None

    @property
    def done(self) -> bool:
        """The window is complete: a detection and the readings after it, or the end of the watch
        with a window's readings."""
        if self.detected_at is not None:
            return len(self.readings) >= self.detected_at + self.detector.window
        return self.motion_end is not None and len(self.readings) >= self.detector.window

    def plan(self, t_ns: int) -> np.ndarray:
        """The hold command until ``move_ns``, then the path's (8,) command (the approach holds at
        the ungrasp pose while the rule watches, then the release opens the fingers)."""
        if t_ns < self.move_ns:
            return self.hold
        return self.path.plan(t_ns)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        """Keep an ``arm/wrench`` reading (counts) from ``record_ns`` on; apply the detection rule."""
        if stream != WRENCH.name or t_ns < self.record_ns:
            return
        path = self.path
        if self.detected_at is None and self.motion_end is None and path.started_ns is not None:
            if t_ns - path.started_ns >= path.motion_ns + self.watch_ns:
                self.motion_end = len(self.readings)
        self.readings.append(np.asarray(value, dtype=float))
        if self.detected_at is None:
            self._baseline, fired = self.detector.watch(self.readings, self._baseline)
            if fired and self.motion_end is None:
                self.detected_at = len(self.readings) - 1

    def window(self) -> np.ndarray | None:
        """(window, 6) counts: from the detection on, or the first readings without one; None if
        the approach has not produced one (yet)."""
        w = self.detector.window
        start = self.detected_at if self.detected_at is not None else 0
        out = self.readings[start:start + w]
        return np.array(out) if len(out) == w else None

    def summary(self) -> dict:
        return {"readings": len(self.readings), "detected_at": self.detected_at, "motion_end": self.motion_end,
                "phase": self.phase}
