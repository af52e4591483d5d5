"""The servo wrench model against its first, plainer computation (one joint at a time, the servo
on numpy, one einsum and one cross product per load), kept here as the reference: every table,
state and row the watcher reads is the same to the bit, for held and interpolated targets and
for commands on time, early and late."""

from __future__ import annotations

import math

import numpy as np
import pytest

from predictor.service.wrench_model import FLANGE_D, GRAVITY, HAND_YAW, PANDA_DH, ServoWrench, panda_fk

READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.08])
CMD_NS = 50_000_004


def reference_fk(q):
    q = np.atleast_2d(np.asarray(q, dtype=float))
    n = len(q)
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    A = np.zeros((n, 4, 4))
    A[:, 3, 3] = 1.0
    for (a, d, alpha), theta in zip(PANDA_DH, q.T):
        ca, sa = math.cos(alpha), math.sin(alpha)
        ct, st = np.cos(theta), np.sin(theta)
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 0, 3] = ct, -st, 0.0, a
        A[:, 1, 0], A[:, 1, 1], A[:, 1, 2], A[:, 1, 3] = st * ca, ct * ca, -sa, -d * sa
        A[:, 2, 0], A[:, 2, 1], A[:, 2, 2], A[:, 2, 3] = st * sa, ct * sa, ca, d * ca
        T = T @ A
    c, s = math.cos(HAND_YAW), math.sin(HAND_YAW)
    hand = np.array([[c, -s, 0.0, 0.0], [s, c, 0.0, 0.0], [0.0, 0.0, 1.0, FLANGE_D], [0.0, 0.0, 0.0, 1.0]])
    T = T @ hand
    return T[:, :3, :3], T[:, :3, 3]


class ReferenceServo(ServoWrench):
    """The model as first written: what the faster computation must give."""

    def _com(self, qs):
        rot, origin = reference_fk(qs)
        return rot, origin + rot @ self.com

    def _run(self, n):
        q, v = self.q, self.v
        vt = (self.target - self.start) / (self.period_steps * self.dt)
        kp_dt, kd, dt = self.kp / self.dt, self.kd, self.dt
        start, span, steps = self.start, self.target - self.start, self.period_steps
        out = np.empty((n, 7))
        for k in range(n):
            goal = start + span * min(1.0, (k + 1) / steps) if self.interpolated else self.target
            v = v + kd * (vt - v) + kp_dt * (goal - q)
            q = q + v * dt
            out[k] = q
        return out

    def command(self, t_ns, command):
        q_cmd = np.asarray(command[:7], dtype=float)
        step = round(t_ns / self.dt_ns)
        if self.q is None:
            self.q, self.v = q_cmd.copy(), np.zeros(7)
            _, c = self._com(q_cmd[None])
            self.tail = np.vstack([c, c])
            self.start = self.target = q_cmd
            self._opening = float(command[7])
        elif step - (self.first - 1) > 0:
            self.period_steps = step - (self.first - 1)
            self._advance(self.period_steps)
        self.finger_speed = abs(float(command[7]) - self._opening) / (self.period_steps * self.dt)
        self._opening = float(command[7])
        self.start, self.target = self.target, q_cmd
        self.first = step + 1
        qs = self._run(self.period_steps + 2)
        rot, com = self._com(qs)
        points = np.vstack([self.tail, com])
        acc = (points[2:] - 2 * points[1:-1] + points[:-2]) / self.dt**2
        vel = (points[2:] - points[1:-1]) / self.dt
        force = self.mass * np.einsum("nji,nj->ni", rot, GRAVITY - acc)
        self.table = np.hstack([force, np.cross(self.com, force)]) * self.per_count
        inertial = -self.mass * np.einsum("nji,nj->ni", rot, acc)
        self.inertia = np.hstack([inertial, np.cross(self.com, inertial)]) * self.per_count
        self.dynamic = self.mass * np.linalg.norm(acc, axis=1) * self.per_count[0]
        self.velocity = np.einsum("nji,nj->ni", rot, vel)
        weight = np.einsum("nji,j->ni", rot, GRAVITY)
        self.payload = np.hstack([weight, np.cross(self.tool_point, weight)]) * self.per_count
        self.rows, self.dynamic_list = self.table.tolist(), self.dynamic.tolist()
        self.inertia_rows, self.payload_rows = self.inertia.tolist(), self.payload.tolist()
        self._states, self._points = qs, points


ARRAYS = ("table", "inertia", "payload", "velocity", "dynamic", "_states", "_points", "tail", "q", "v")
PLAIN = ("rows", "inertia_rows", "payload_rows", "dynamic_list", "finger_speed", "first", "period_steps")


@pytest.mark.parametrize("interpolated", [False, True])
def test_the_model_gives_the_reference_computation_to_the_bit(interpolated):
    rng = np.random.default_rng(5)
    new, old = ServoWrench(240.0, 4.0, 1.0, interpolated), ReferenceServo(240.0, 4.0, 1.0, interpolated)
    t = 0
    for k in range(120):
        t += int(rng.choice([CMD_NS, CMD_NS, 54_166_671, 41_666_670, 2 * CMD_NS]))  # on time, late, early, one missed
        command = READY + rng.standard_normal(8) * 0.05 * (k % 7 != 0)  # now and then the same command again
        new.command(t, command)
        old.command(t, command)
        for name in ARRAYS:
            a, b = getattr(new, name), getattr(old, name)
            assert a.shape == b.shape and np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes(), name
        for name in PLAIN:
            assert getattr(new, name) == getattr(old, name), name


def test_the_hand_frame_gives_the_reference_one_to_the_bit():
    rng = np.random.default_rng(1)
    for n in (1, 3, 14, 26):
        q = rng.uniform(-3, 3, (n, 7)) * (rng.random((n, 7)) < 0.7)  # zero angles too
        for a, b in zip(panda_fk(q), reference_fk(q)):
            assert a.tobytes() == b.tobytes()
