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
command listener) and finds the hand's frame at every servo step of the period (one batch of
forward kinematics); the wrench of a step is predicted when a wrench sample first asks for it
(:class:`LazyRows`): a period has a dozen steps, and two or three samples read one each.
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
_FIXED = np.zeros((7, 1, 4, 4))
"""Per joint, the entries of its transform that do not depend on its angle (joint-major: each
joint's transforms of a batch lie together)."""
_FIXED[..., 0, 3] = _A[:, None]
_FIXED[..., 1, 2], _FIXED[..., 1, 3] = -_SA[:, None], (-_D * _SA)[:, None]
_FIXED[..., 2, 2], _FIXED[..., 2, 3] = _CA[:, None], (_D * _CA)[:, None]
_FIXED[..., 3, 3] = 1.0
_CS = np.stack([_CA, _SA], axis=-1)[:, None]
"""Per joint, the cosine and the sine of its twist (7, 1, 2): the factors of rows 1 and 2 of its transform."""
_EYE = np.eye(4)[None]
_GRAVITY = GRAVITY.tolist()


def panda_fk(q: np.ndarray, work: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The hand (sensor) frame of joint configurations ``q`` ((n, 7) rad), base frame:
    rotations (n, 3, 3) and origins (n, 3) m. The seven joints' transforms are built at once
    (7, n, 4, 4) and chained joint by joint (the chain's order sets the rounding). ``work``: a
    dict the caller keeps, where the transforms' buffer of each batch size is kept between calls."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        q = q[None]
    n = len(q)
    A = None if work is None else work.get(n)
    if A is None:
        A = np.repeat(_FIXED, n, axis=1)
        if work is not None:
            work[n] = A
    ct, st = np.cos(q).T, np.sin(q).T  # (7, n): per joint
    A[..., 0, 0] = ct
    np.negative(st, out=A[..., 0, 1])
    np.multiply(st[..., None], _CS, out=A[..., 1:3, 0])
    np.multiply(ct[..., None], _CS, out=A[..., 1:3, 1])
    T = A[0] + 0.0  # the identity times joint 1's transform (a signed zero comes out unsigned)
    for j in range(1, 7):
        T = T @ A[j]
    T = T @ _HAND
    return T[:, :3, :3], T[:, :3, 3]


class LazyRows(dict):
    """One quantity of the servo model's table, a row per servo step of the period, each
    computed on its first read: indexed as a list of :func:`len` rows (``-1``: the last) and
    kept as a dict from the index, so a row read again costs a dict look-up. Row ``k`` (0 <= k
    < n) is ``fill(k)[field]``, as an array where ``array`` (a bound method, so that a copy of
    the model fills its own rows; it may store the row in its sibling columns too); ``shape``:
    the whole table's, as an array (``np.asarray`` builds it, :meth:`tolist` lists it)."""

    __hash__ = None  # type: ignore[assignment]

    def __init__(self, fill, field: int, width: tuple[int, ...], array: bool = False) -> None:
        super().__init__()
        self._fill, self._field, self._width, self._array = fill, field, width, array
        self._n = 0

    def __iter__(self):
        return (self[k] for k in range(self._n))

    def __len__(self) -> int:
        return self._n

    def __missing__(self, k: int):
        n = self._n
        if not -n <= k < n:
            raise IndexError(f"servo model row {k} out of range 0..{n - 1}")
        i = k % n
        value = self.get(i)
        if value is None:
            value = self._fill(i)[self._field]
            if self._array:
                value = np.array(value)
        self[k] = self[i] = value
        return value

    @property
    def shape(self) -> tuple[int, ...]:
        return (self._n, *self._width)

    def tolist(self) -> list:
        """Every row, as Python floats."""
        return [r.tolist() if isinstance(r, np.ndarray) else r for r in (self[k] for k in range(self._n))]

    def __array__(self, dtype=None, copy=None):
        rows = [self[k] for k in range(self._n)]
        return np.array(rows, dtype=dtype).reshape(self.shape) if rows else np.zeros(self.shape, dtype=dtype)

    def __eq__(self, other) -> bool:
        return self.tolist() == (other.tolist() if hasattr(other, "tolist") else list(other))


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
        self._dt2 = self.dt**2
        w = 2 * math.pi * frequency_hz
        self.kp, self.kd = (w * self.dt) ** 2, 2 * damping * w * self.dt
        self.interpolated = interpolated
        self.mass, self.com = mass_kg, np.asarray(com_m, dtype=float)
        self.tool_point = np.asarray(WRIST_FT.tool_point_m, dtype=float)
        self.per_count = 1.0 / WRIST_FT.resolution
        self._com_list, self._tool_list = self.com.tolist(), self.tool_point.tolist()
        self._per_count = self.per_count.tolist()
        self._fk_work: dict = {}
        read = self._read
        self._columns = (LazyRows(read, 0, (6,)), LazyRows(read, 1, (6,)), LazyRows(read, 2, (6,)),
                         LazyRows(read, 3, ()), LazyRows(read, 4, (3,), array=True), LazyRows(read, 0, (6,), array=True),
                         LazyRows(read, 1, (6,), array=True), LazyRows(read, 2, (6,), array=True))
        """The table's columns (:meth:`_table`), each a :class:`LazyRows`:

        - :attr:`rows`: the predicted wrench (counts, no sensor offset) after each servo step of
          the period, as Python floats (:attr:`table`: as arrays);
        - :attr:`inertia_rows`: its inertial part (counts), what the servo model alone predicts
          (:attr:`inertia`: as arrays);
        - :attr:`payload_rows`: the wrench of one kilogram held at the tool point (counts;
          :attr:`payload`: as arrays);
        - :attr:`dynamic_list` (also :attr:`dynamic`): the inertial part of the predicted force
          (counts), how far the prediction leans on the servo model;
        - :attr:`velocity`: the tool's velocity, sensor frame (m/s), as arrays."""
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
        self.finger_speed = 0.0
        """How fast the gripper opening changes over the present period (m/s)."""
        self._states = np.zeros((0, 7))
        self._points = np.zeros((0, 3))
        self._rot = np.zeros((0, 3, 3))
        self._opening = 0.0
        self._read_step: int | None = None
        """The servo step of the last row read (or expected to be read: :meth:`_prefetch`)."""
        self._read_every = 0
        """The steps between two rows read, as last seen (0: not seen yet)."""
        self._table(0)

    def _table(self, n: int) -> None:
        """A new table of ``n`` rows, each computed when it is first read (:meth:`_floats`)."""
        for column in self._columns:
            column.clear()
            column._n = n
        (self.rows, self.inertia_rows, self.payload_rows, self.dynamic_list, self.velocity, self.table, self.inertia,
         self.payload) = self._columns
        self.dynamic = self.dynamic_list
        self._rows_floats: dict[int, tuple] = {}

    def command(self, t_ns: int, command: np.ndarray) -> None:
        """A joint command (8,: 7 joints rad, opening m) that takes effect at ``t_ns``: the servo
        state is brought to its step, then run over the period it will hold for (the gap between
        the last two commands) and a little beyond, and the hand's frame found at every step;
        the wrench of a step is predicted when a reading first asks for it."""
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
        self._rot, com = self._com(qs)
        self._states, self._points = qs, np.concatenate((self.tail, com))
        self._table(len(qs))
        self._prefetch()

    def _prefetch(self) -> None:
        """Compute now the rows the wrench samples will read in this period, where they keep a
        cadence (a sample every :attr:`_read_every` steps since the last one read): a sample
        then only looks its row up. A row read off the cadence is computed when it is read."""
        every, last = self._read_every, self._read_step
        if not every or last is None:
            return
        first, end = self.first, self.first + self.period_steps
        step = last + every
        if step < first:
            step += (first - step + every - 1) // every * every
        while step < end:
            self._floats(step - first)
            last, step = step, step + every
        self._read_step = last

    def _read(self, k: int) -> tuple:
        """Row ``k``'s floats (:meth:`_floats`) for a reading that did not find it computed: its
        step sets the cadence :meth:`_prefetch` follows."""
        step = self.first + k
        if self._read_step is not None and step > self._read_step:
            self._read_every = step - self._read_step
        self._read_step = step
        return self._floats(k)

    # the table's rows, each on its first read ------------------------------------------------
    def _floats(self, k: int) -> tuple:
        """Row ``k`` of the table on Python floats: the predicted wrench, its inertial part and
        a kilogram's weight at the tool point (counts, six values each), the inertial force
        (counts) and the tool's velocity (sensor frame, m/s); stored in :attr:`rows`,
        :attr:`inertia_rows`, :attr:`payload_rows` and :attr:`dynamic_list` at once. The arithmetic
        of the table built at once in numpy, to the bit: the second and first differences of the
        centre of mass over the servo steps, ``R^T u`` summed row 0's term first (as
        ``np.einsum`` sums), each force times its factor, ``c x F`` as ``np.cross`` (``c_y F_z -
        c_z F_y``, ...), each channel times its counts per unit, the norm as ``np.linalg.norm``."""
        out = self._rows_floats.get(k)
        if out is not None:
            return out
        (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = self._points[k:k + 3].tolist()
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._rot[k].tolist()  # R's rows: R^T u = u0 a + u1 b + u2 c
        dt, dt2, mass, g = self.dt, self._dt2, self.mass, _GRAVITY[2]
        ax, ay, az = (x2 - 2 * x1 + x0) / dt2, (y2 - 2 * y1 + y0) / dt2, (z2 - 2 * z1 + z0) / dt2
        vx, vy, vz = (x2 - x1) / dt, (y2 - y1) / dt, (z2 - z1) / dt
        lx, ly, lz = 0.0 - ax, 0.0 - ay, g - az  # g - a
        load = (a0 * lx + b0 * ly + c0 * lz) * mass, (a1 * lx + b1 * ly + c1 * lz) * mass, (a2 * lx + b2 * ly + c2 * lz) * mass
        inertial = ((a0 * ax + b0 * ay + c0 * az) * -mass, (a1 * ax + b1 * ay + c1 * az) * -mass,
                    (a2 * ax + b2 * ay + c2 * az) * -mass)
        weight = a0 * 0.0 + b0 * 0.0 + c0 * g, a1 * 0.0 + b1 * 0.0 + c1 * g, a2 * 0.0 + b2 * 0.0 + c2 * g
        velocity = [a0 * vx + b0 * vy + c0 * vz, a1 * vx + b1 * vy + c1 * vz, a2 * vx + b2 * vy + c2 * vz]
        pc0, pc1, pc2, pc3, pc4, pc5 = self._per_count
        wrenches = []
        for (f0, f1, f2), (l0, l1, l2) in ((load, self._com_list), (inertial, self._com_list), (weight, self._tool_list)):
            wrenches.append([f0 * pc0, f1 * pc1, f2 * pc2, (l1 * f2 - l2 * f1) * pc3, (l2 * f0 - l0 * f2) * pc4,
                             (l0 * f1 - l1 * f0) * pc5])
        dynamic = mass * math.sqrt(ax * ax + ay * ay + az * az) * pc0
        out = self._rows_floats[k] = (*wrenches, dynamic, velocity)
        dict.__setitem__(self.rows, k, out[0])
        dict.__setitem__(self.inertia_rows, k, out[1])
        dict.__setitem__(self.payload_rows, k, out[2])
        dict.__setitem__(self.dynamic_list, k, dynamic)
        return out

    # the servo --------------------------------------------------------------------------------
    def _com(self, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rot, origin = panda_fk(qs, self._fk_work)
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
            append = column.append
            if shares is None:
                for _ in range(n):
                    v = v + kd * (vt - v) + kp_dt * (target - q)
                    q = q + v * dt
                    append(q)
            else:
                for share in shares:
                    v = v + kd * (vt - v) + kp_dt * (start + d * share - q)
                    q = q + v * dt
                    append(q)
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
