"""The healthy wrist wrench predicted from the arm's joint commands: a numpy model of the Panda's
kinematics, of its joint servo and of the tool's load, for the wrench watcher
(:mod:`predictor.service.wrench`).

What a real cell has, and nothing of the simulator: the commands the controller sent
(``arm/joint_cmd``), the arm's published kinematics (Franka's modified Denavit-Hartenberg
parameters, the flange and the hand's mounting), the servo law the controller runs and the tool
on the sensor (:data:`common.devices.WRIST_FT`: mass, centre of mass).

- **Servo.** Each joint follows its position target with the arm's critically damped servo, as
  :mod:`robots.arm` sets it: per servo step ``v <- v + kd (v_target - v) + kp (q_target - q) / dt``
  and ``q <- q + v dt``, with ``kp = (w dt)^2``, ``kd = 2 z w dt``; the target velocity is the
  change of target over the control period. A target held for the whole period (the default)
  makes the tool jerk once per period; an interpolated one moves it smoothly. The gravity sag is
  compensated by the controller, so the model leaves it out.
- **Load.** The sensor reads the tool's weight and inertia: ``F = m R^T (g - a)`` in the sensor
  frame, ``T = c x F`` about its origin (``a``: the acceleration of the tool's centre of mass,
  second differences of its position over servo steps; ``R``: the hand's orientation), in
  counts. Angular accelerations are left out (their torque is below a count here).

:class:`ServoWrench` runs the servo over each control period when its command arrives (the
command listener, off the wrench's hot path) and keeps the predicted wrench at every servo step
of the period, so a wrench sample only looks its step up.
"""

from __future__ import annotations

import math

import numpy as np

from common.devices import WRIST_FT

__all__ = ["PANDA_DH", "ServoWrench", "panda_fk"]

PANDA_DH = np.array([
    # a (m), d (m), alpha (rad): Craig's modified convention, joint 1 .. 7 (Franka's datasheet)
    [0.0, 0.333, 0.0],
    [0.0, 0.0, -math.pi / 2],
    [0.0, 0.316, math.pi / 2],
    [0.0825, 0.0, math.pi / 2],
    [-0.0825, 0.384, -math.pi / 2],
    [0.0, 0.0, math.pi / 2],
    [0.088, 0.0, math.pi / 2],
])
"""The Panda's kinematics: per joint ``a``, ``d``, ``alpha`` (the joint angle is ``theta``)."""
FLANGE_D = 0.107
"""The flange's distance along joint 7's axis (m)."""
HAND_YAW = -math.pi / 4
"""The hand's rotation about the flange's axis (rad): the sensor frame."""
GRAVITY = np.array([0.0, 0.0, -9.81])
"""Gravity in the arm's base frame (m/s²): the base stands upright."""


_A, _D, _ALPHA = PANDA_DH.T
_CA = np.array([math.cos(alpha) for alpha in _ALPHA])
_SA = np.array([math.sin(alpha) for alpha in _ALPHA])
_HAND = np.array([[math.cos(HAND_YAW), -math.sin(HAND_YAW), 0.0, 0.0], [math.sin(HAND_YAW), math.cos(HAND_YAW), 0.0, 0.0],
                  [0.0, 0.0, 1.0, FLANGE_D], [0.0, 0.0, 0.0, 1.0]])
"""The hand's frame in the flange's (joint 7's) frame."""
_FIXED = np.zeros((1, 7, 4, 4))
_FIXED[..., 0, 3] = _A
_FIXED[..., 1, 2], _FIXED[..., 1, 3] = -_SA, -_D * _SA
_FIXED[..., 2, 2], _FIXED[..., 2, 3] = _CA, _D * _CA
_FIXED[..., 3, 3] = 1.0
_CS = np.stack([_CA, _SA], axis=-1)
"""Per joint, the cosine and the sine of its twist (7, 2): the factors of rows 1 and 2 of its transform."""
_EYE = np.eye(4)[None]
_FORCES = [0, 1, 3]
"""Of the four vectors :meth:`ServoWrench.command` turns into the sensor frame, those its three forces scale."""
_CROSS_A, _CROSS_B = [1, 2, 0], [2, 0, 1]
"""The components of a cross product's two terms: (c x F)_i = c_A[i] F_B[i] - c_B[i] F_A[i]."""


def panda_fk(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hand (sensor) frame of joint configurations ``q`` ((n, 7) rad), base frame:
    rotations (n, 3, 3) and origins (n, 3) m. The seven joints' transforms are built at once
    (n, 7, 4, 4) and chained joint by joint (the chain's order sets the rounding)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = len(q)
    ct, st = np.cos(q), np.sin(q)
    A = np.repeat(_FIXED, n, axis=0)  # the entries that do not depend on the joint angle
    A[..., 0, 0], A[..., 0, 1] = ct, -st
    A[..., 1:3, 0] = st[..., None] * _CS
    A[..., 1:3, 1] = ct[..., None] * _CS
    T = np.repeat(_EYE, n, axis=0)
    for j in range(7):
        T = T @ A[:, j]
    T = T @ _HAND
    return T[:, :3, :3], T[:, :3, 3]


class ServoWrench:
    """The wrench the sensor reads without contact, predicted from the joint commands.

    Args:
        servo_hz: the servo's rate (Hz; the twin's physics rate).
        frequency_hz, damping: the servo's natural frequency (Hz) and damping ratio.
        interpolated: the controller moves the targets along the line between two commands at
            every servo step (the twin's ``arm.interpolate``), instead of holding each for the
            whole period.
        mass_kg, com_m: the tool's mass and centre of mass (sensor frame, m).
    """

    def __init__(self, servo_hz: float, frequency_hz: float, damping: float, interpolated: bool = False,
                 mass_kg: float = WRIST_FT.tool_mass_kg, com_m=WRIST_FT.tool_com_m) -> None:
        self.dt_ns = 1e9 / servo_hz
        self.dt = 1.0 / servo_hz
        w = 2 * math.pi * frequency_hz
        self.kp, self.kd = (w * self.dt) ** 2, 2 * damping * w * self.dt
        self.interpolated = interpolated
        self.mass, self.com = mass_kg, np.asarray(com_m, dtype=float)
        self.tool_point = np.asarray(WRIST_FT.tool_point_m, dtype=float)
        self.per_count = 1.0 / WRIST_FT.resolution
        levers = np.stack([self.com, self.com, self.tool_point])
        """Where the three forces of :meth:`command` act (the tool's centre of mass twice, the tool point)."""
        self._levers_a, self._levers_b = levers[:, None, _CROSS_A], levers[:, None, _CROSS_B]
        self._force_factors = np.array([self.mass, -self.mass, 1.0])[:, None, None]
        self.reset()

    def reset(self) -> None:
        """Forget the commands and the servo's state (a new episode)."""
        self.q: np.ndarray | None = None
        """Joint positions (7,) at the present servo step (rad); None before the first command."""
        self.v = np.zeros(7)
        self.tail = np.zeros((2, 3))
        """The tool's centre of mass at servo steps ``step - 1`` and ``step`` (m, base frame)."""
        self.start = self.target = np.zeros(7)
        self.period_steps = 1
        self.first = 0
        """The servo step of the first row of :attr:`table` (the step after the last command's)."""
        self.table = np.zeros((0, 6))
        self.inertia = np.zeros((0, 6))
        self.inertia_rows: list[list[float]] = []
        self.payload = np.zeros((0, 6))
        self.payload_rows: list[list[float]] = []
        """Predicted wrench (counts, no sensor offset) after each servo step of the period."""
        self.velocity = np.zeros((0, 3))
        """The tool's velocity, sensor frame (m/s), after each servo step of the period."""
        self.dynamic = np.zeros(0)
        self.rows: list[list[float]] = []
        self.dynamic_list: list[float] = []
        self.finger_speed = 0.0
        """How fast the gripper opening changes over the present period (m/s)."""
        self._states = np.zeros((0, 7))
        self._points = np.zeros((0, 3))
        self._opening = 0.0

    def command(self, t_ns: int, command: np.ndarray) -> None:
        """A joint command (8,: 7 joints rad, opening m) that takes effect at ``t_ns``: the servo
        state is brought to its step, then run over the period it will hold for (the gap between
        the last two commands) and a little beyond, and the wrench predicted at every step."""
        q_cmd = np.asarray(command[:7], dtype=float)
        step = round(t_ns / self.dt_ns)
        if self.q is None:  # the first command: the arm rests on it
            self.q, self.v = q_cmd.copy(), np.zeros(7)
            _, c = self._com(q_cmd[None])
            self.tail = np.vstack([c, c])
            self.start = self.target = q_cmd
            self._opening = float(command[7])
        else:
            gap = step - (self.first - 1)
            if gap > 0:
                self.period_steps = gap
                self._advance(gap)
        period_s = self.period_steps * self.dt
        self.finger_speed = abs(float(command[7]) - self._opening) / period_s
        self._opening = float(command[7])
        self.start, self.target = self.target, q_cmd
        self.first = step + 1
        qs = self._run(self.period_steps + 2)
        rot, com = self._com(qs)
        points = np.vstack([self.tail, com])
        acc = (points[2:] - 2 * points[1:-1] + points[:-2]) / self.dt**2
        vel = (points[2:] - points[1:-1]) / self.dt
        # R^T of four vectors at once: g - a (the load), a (its inertial part), the velocity, g
        # (a kilogram's weight), each (n, 3) in the sensor frame
        frame = np.einsum("nji,nkj->nki", rot, np.stack([GRAVITY - acc, acc, vel, np.broadcast_to(GRAVITY, acc.shape)], axis=1))
        n = len(qs)
        wrench = np.empty((3, n, 6))  # the load, its inertial part and a kilogram's weight (N, N·m)
        f = wrench[:, :, :3]
        f[...] = frame[:, _FORCES].transpose(1, 0, 2) * self._force_factors  # m (g - a), -m a, g
        # c x F, c x F, tool point x W (np.cross's arithmetic: c_y F_z - c_z F_y, ...)
        wrench[:, :, 3:] = self._levers_a * f[..., _CROSS_B] - self._levers_b * f[..., _CROSS_A]
        self.table, self.inertia, self.payload = wrench * self.per_count
        """:attr:`table` (the predicted wrench, counts), :attr:`inertia` (its inertial part: what
        the servo model alone predicts) and :attr:`payload` (the wrench of one kilogram held at
        the tool point, counts), at each step."""
        self.dynamic = self.mass * np.linalg.norm(acc, axis=1) * self.per_count[0]
        """The inertial part of the predicted force at each step (counts): how far the
        prediction leans on the servo model."""
        self.velocity = np.ascontiguousarray(frame[:, 2])
        self.rows, self.dynamic_list = self.table.tolist(), self.dynamic.tolist()
        self.inertia_rows, self.payload_rows = self.inertia.tolist(), self.payload.tolist()
        """:attr:`table`, :attr:`dynamic`, :attr:`inertia` and :attr:`payload` as Python floats,
        for the watcher's fast path."""
        self._states, self._points = qs, points

    def _com(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rot, origin = panda_fk(qs)
        return rot, origin + rot @ self.com

    def _run(self, n: int) -> np.ndarray:
        """Positions (n, 7) after each of ``n`` servo steps of the present command, from the
        present state (which it leaves as it is); joint by joint on Python floats (the joints
        are independent: cheaper than numpy calls on seven values, the same arithmetic)."""
        steps, dt, kd = self.period_steps, self.dt, self.kd
        kp_dt = self.kp / dt
        span = self.target - self.start
        shares = [min(1.0, (k + 1) / steps) for k in range(n)] if self.interpolated else None
        columns = []
        for q, v, vt, start, d, target in zip(self.q.tolist(), self.v.tolist(), (span / (steps * dt)).tolist(),
                                              self.start.tolist(), span.tolist(), self.target.tolist()):
            column = []
            for k in range(n):
                goal = start + d * shares[k] if shares is not None else target
                v = v + kd * (vt - v) + kp_dt * (goal - q)
                q = q + v * dt
                column.append(q)
            columns.append(column)
        return np.array(columns).T.copy()

    def _advance(self, m: int) -> None:
        """Bring the state ``m`` steps on, along the present command (its table's states)."""
        if m > len(self._states):  # a late command: run the rest
            extra = m - len(self._states)
            self.q, self.v = self._states[-1], (self._states[-1] - self._states[-2]) / self.dt
            more = self._run(extra)
            states = np.vstack([self._states, more])
            _, com = self._com(more)
            points = np.vstack([self._points, com])
        else:
            states, points = self._states, self._points
        prev = states[m - 2] if m >= 2 else self.q
        self.q, self.v = states[m - 1], (states[m - 1] - prev) / self.dt
        self.tail = points[m:m + 2].copy()

    def row(self, t_ns: int) -> int | None:
        """The row of :attr:`table` for a reading at ``t_ns`` (the state after the step that
        ended then), or None where the model has none (no command yet, or past the table)."""
        if self.q is None:
            return None
        k = round(t_ns / self.dt_ns) - self.first
        return k if 0 <= k < len(self.table) else None
