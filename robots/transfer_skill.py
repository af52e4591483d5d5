"""The transfer of a held part: a straight move with the fingers closed on it, watched by the
real robot's failure-detection rule, that yields an LP window (UCI LP2, LP3 and part of LP5).

An episode starts with the part already held (:func:`hold_part`: the arm put at rest
kinematically with its open fingers around the part at the height of the pads, the part placed
between them), not with a pick. The skill (:class:`MonitoredTransfer`) first holds the arm
still with the gripper commanded shut for ``settle_s`` (the force-limited fingers close on the
part and its weight comes onto the pads), then moves the tool point in a straight horizontal
line to the goal at the drawn speed, the fingers shut all the way. From the first reading of
the move on, the detection rule of :class:`robots.grasp_skill.MonitoredApproach` applies
unchanged (:data:`common.devices.LP_RULE`: the baseline of the move's first 3 readings, a
window of 15 readings 21 ms apart opened by the first reading 20 force or 30 torque counts
away from it); without a detection the window is the last 15 readings before the move ends.

The real normal transfer windows hold no trend a motion would leave (the tool and the part,
1.37 kg, at the move's 0.3 m/s² load the wrist by a few counts): a reading level of 79
counts of Fz (the hand and the held part), offsets that differ from one episode to the next, and
a vibration several times stronger than the approach's, whose peak falls anywhere in the window
(sample 6 [1..10] in the real file); the window of a normal move is the last readings of its
cruise. :data:`TRANSFER_SENSOR` is the wrist sensor calibrated to them.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from robots.arm import Arm, ArmConfig, down_orientation
from robots.ft_sensor import FTSensorConfig
from robots.cartesian_path import CartesianPath, Segment
from robots.grasp_skill import DetectorConfig, MonitoredApproach

__all__ = ["GRIP_HEIGHT", "TRANSFER_ARM", "TRANSFER_SENSOR", "MonitoredTransfer", "hold_part", "part_in_tool"]

TRANSFER_SENSOR = FTSensorConfig(
    period_ms=21.0,
    bias_counts=(-2.2, -2.4, 0.0, -7.5, -18.0, -6.5),
    bias_spread_counts=(1.0, 0.8, 0.6, 7.5, 6.5, 3.6),
    noise_std_counts=(0.4, 0.4, 1.0, 4.0, 4.0, 3.6),
    vibration_counts=(2.2, 4.6, 4.0),
    vibration_levers_m=(0.16, 0.18),
    vibration_scale=(0.6, 1.2),
)
"""The wrist sensor calibrated to the 20 real normal LP2 windows (a transfer): per channel the
window means' median (-2.6, -2.7, 79, -6, -18, -6.5 counts) and spread (1.0, 0.9, 0.7, 7.6, 6.8,
3.7) and the median spread within a window (2.5, 5.0, 4.5, 11.1, 5.5, 3.7), with the vibration's
lateral forces read as torque (within a window Tx follows -1.8 Fy, Ty follows +1.6 Fx: levers
of 0.18 and 0.16 m). Fz's level is the tool's and the held part's weight (no offset of its
own, a small spread). 21 ms sampling (1 kHz physics)."""

TRANSFER_ARM = ArmConfig(visuals=False, ft=TRANSFER_SENSOR, max_accel=0.3, ik_every=1, grip_force=25.0)
"""The arm of staged transfers: no visual meshes, the transfer-calibrated wrist sensor, an IK
step every control period, a 0.3 m/s² ramp at the start of a move, and a 25 N grip. The start
of a ramp loads the wrist with a transient of Fx (the servo taking up the step of
acceleration): noise-free, about 7 counts at 0.3 m/s², 11-13 at 0.5 and 20-25 at 1 m/s², past
the 20-count rule, which the real normal transfers never tripped."""

GRIP_HEIGHT = 0.0375
"""How far below the part's top face the tool point is (m) when the part is held: the top
seated against the palm (3.8 cm above the tool point), so that the palm as well as the pads
holds it against turning."""


def hold_part(arm: Arm, part: int, size: Sequence[float], tool_xyz: Sequence[float], yaw: float = 0.0) -> np.ndarray:
    """Put ``arm`` at rest with its tool point at ``tool_xyz`` (world, m), pointing down, the
    fingers open by the part's width around it, and ``part`` (a box of extent ``size``, m, its y
    across the fingers) between the pads, ``GRIP_HEIGHT`` below its top, at rest (kinematically,
    no physics step). Returns the arm's hold command (8,): the joints and a shut gripper, which
    squeezes the part with the fingers' grip force."""
    client = arm.client
    quat = down_orientation(client, yaw)
    q = arm.reset_pose(np.asarray(tool_xyz, dtype=float), quat, float(size[1]))
    centre = np.asarray(tool_xyz, dtype=float) + (0.0, 0.0, GRIP_HEIGHT - size[2] / 2)
    client.resetBasePositionAndOrientation(part, centre.tolist(), client.getQuaternionFromEuler((0.0, 0.0, yaw)))
    client.resetBaseVelocity(part, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return np.concatenate([q, [0.0]])


def part_in_tool(arm: Arm, part: int) -> tuple[np.ndarray, np.ndarray]:
    """The part's position (3,) m and orientation (4,) x y z w in the tool frame now."""
    client = arm.client
    tool = client.getLinkState(arm.body, arm.tool_link)
    inv = client.invertTransform(tool[4], tool[5])
    pos, orn = client.getBasePositionAndOrientation(part)
    rel = client.multiplyTransforms(inv[0], inv[1], pos, orn)
    return np.array(rel[0]), np.array(rel[1])


class MonitoredTransfer(MonitoredApproach):
    """A held part moved in a straight line to ``goal``, watched by the detection rule.

    Until ``start_ns`` the skill holds the arm still with ``hold`` (the command of
    :func:`hold_part`) and ignores the wrist; from ``start_ns`` (a control period's start) it runs
    a ``transfer`` segment to ``goal`` at ``speed`` with the gripper shut, then ``hold_s`` at
    the goal; readings, the detection and the window are :class:`MonitoredApproach`'s.

    Args:
        arm: the arm holding the part.
        goal: (3,) tool point at the end of the move, world frame (m).
        speed: cruise speed (m/s).
        hold: (8,) the command that holds the part before the move.
        start_ns: when the move starts (simulated ns).
        detector: the detection rule (default the real robot's).
        yaw: the tool's rotation about world z (rad).
        hold_s: time held at the goal (s).
    """

    def __init__(self, arm: Arm, goal: Sequence[float], speed: float, hold: np.ndarray, start_ns: int,
                 detector: DetectorConfig | None = None, yaw: float = 0.0, hold_s: float = 0.3) -> None:
        super().__init__(arm, goal, speed, 0.0, detector, yaw, hold_s)
        quat = tuple(down_orientation(arm.client, yaw))
        goal = tuple(float(v) for v in goal)
        self.path = CartesianPath(arm, [
            Segment("transfer", goal, quat, speed, 0.0),
            Segment("hold", goal, quat, speed, 0.0, hold_s),
        ], tolerance=0.5, timeout_s=0.0)
        self.start_ns = int(start_ns)
        self._hold = np.asarray(hold, dtype=float)

    def plan(self, t_ns: int) -> np.ndarray:
        """The hold command before ``start_ns``, the path's after."""
        if t_ns < self.start_ns:
            return self._hold
        return self.path.plan(t_ns)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        """Readings before the move are not part of it; after, as :meth:`MonitoredApproach.observe`,
        except that without a detection the move's monitored part ends where it starts to
        slow down: a normal window is the last readings of the cruise."""
        if t_ns < self.start_ns:
            return
        super().observe(stream, t_ns, value)
        path = self.path
        if self.detected_at is None and self.motion_end is None and path.started_ns is not None and path.index == 0:
            seg = path.segments[0]
            length = float(np.linalg.norm(np.asarray(seg.goal) - path.start))
            ramp_ns = round(min(seg.speed, float(np.sqrt(length * path.accel))) / path.accel * 1e9)
            if t_ns - path.started_ns >= path.motion_ns - ramp_ns:
                self.motion_end = len(self.readings)
