"""The ``wrench`` watcher of the wrist force/torque stream: flags and masks sensor faults, and
hands the masked wrench to the grasp monitor (:mod:`predictor.service.grasp_monitor`), which
opens, collects and classifies the grasp windows on it.

Evidence, per reading (six channels, counts):

- **The expected wrench from the joint commands** (:class:`~predictor.service.wrench_model.
  ServoWrench`): the tool's weight rotated by the pose and its inertia under the servo's motion,
  plus the sensor's offsets, learned from the readings it accepts (the first three set them, as
  the real monitor took F0, T0; then a running mean). Each channel's expected error is its noise
  (:data:`common.devices.WRIST_FT`), ``wrench_floor``, ``wrench_model_error`` times the
  predicted inertial load, and the learned spread of the residual. Without joint commands (a
  replay of LP windows) there is no model of the arm, and the watcher only fails what no healthy
  sensor gives (non-finite or out of range, all six channels zero, a held or replayed reading):
  a contact then reaches the monitor unchanged.
- **A channel beyond ``wrench_gate``** deviations is failed, unless the reading is a plausible
  **contact**: a point load at the fingers (its torque about the sensor is ``p x F`` for a point
  ``p`` on the tool, nothing along the force), pushing rather than pulling the tool along its
  axis, and grown since the last reading by no more than a contact's stiffness bound allows for
  the tool's motion into it (``wrench_contact_stiffness`` times the commanded speed against the
  force, the fingers' speed, plus ``wrench_contact_margin``). A contact passes unmasked so the
  monitor opens its window; while it lasts, a channel is failed where it jumps beyond that bound.
  A sensor fault is none of these: a bias or a gain on every channel puts torque along the
  force, a pull along the axis or a step at rest breaks the other two.
- **The six channels together**: the channels beyond the gate are fitted by one common change
  (all read zero, a common scale, a common offset); a channel within the gate that fits that
  change better than the expectation is failed too; with no common change (noise, wrong values)
  the other channels get the closer gate ``wrench_gate_flagged``, as does a channel whose
  previous value was failed.
- **The stream's own history**: a reading equal in all six channels to one of the last eight,
  ``wrench_repeat`` times in a row at the same lag, is held or replayed (stuck, delay); its
  channels off the expectation by more than 1.5 deviations are failed.

Learning feedback (``learn``) undoes the offset update of a reading the feedback says was
failed. A failed channel is replaced by the expectation (in contact, by the last accepted
value).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from typing import Any, Optional

import numpy as np

from common.devices import WRIST_FT
from common.events import Event
from common.streams import GRASP_EVENTS, JOINT_CMD, Stream
from predictor.service.grasp_monitor import GraspMonitor
from predictor.service.protocol import Listener, Watcher, register_watcher
from predictor.service.settings import ServiceSettings
from predictor.service.wrench_model import ServoWrench

__all__ = ["WrenchWatcher", "point_contact"]

_RF, _RT = WRIST_FT.force_resolution, WRIST_FT.torque_resolution
_TOOL_Z = (0.0, 0.2)
"""Where along the tool axis a contact on the tool can act (m, sensor frame)."""
_TOOL_R = 0.08
"""How far off the tool axis a contact can act (m)."""


def point_contact(d: np.ndarray, torque_tol: float) -> bool:
    """Whether a wrench change ``d`` (6,) counts is a force at one point of the tool: its torque
    about the sensor has nothing along the force (within ``torque_tol`` N·m), and the point lies
    on the tool (within ``_TOOL_R`` of its axis, along it in ``_TOOL_Z``)."""
    F = d[:3] * _RF
    T = d[3:] * _RT
    f2 = float(F @ F)
    if f2 < 1e-6:
        return False
    f = math.sqrt(f2)
    along = float(T @ F) / f
    if abs(along) > torque_tol + 0.1 * float(np.sqrt(T @ T)):
        return False
    p0 = np.cross(F, T) / f2  # the point nearest the sensor's origin on the line of action
    u = F / f
    if abs(u[2]) < 1e-3:
        return _TOOL_Z[0] <= p0[2] <= _TOOL_Z[1] and math.hypot(p0[0], p0[1]) <= _TOOL_R
    lo, hi = sorted(((_TOOL_Z[0] - p0[2]) / u[2], (_TOOL_Z[1] - p0[2]) / u[2]))
    # the point on the line nearest the axis, within the tool's length
    lam = -(p0[0] * u[0] + p0[1] * u[1]) / max(u[0] ** 2 + u[1] ** 2, 1e-12)
    lam = min(max(lam, lo), hi)
    p = p0 + lam * u
    return math.hypot(p[0], p[1]) <= _TOOL_R


def _floats(attr: str, doc: str) -> property:
    """An array property kept as the list of Python floats ``attr`` (what the fast path reads)."""
    return property(lambda self: np.array(getattr(self, attr)),
                    lambda self, value: setattr(self, attr, np.asarray(value, dtype=float).tolist()), doc=doc)


@register_watcher("wrench")
class WrenchWatcher(Watcher):
    """The ``arm/wrench`` watcher: sensor faults flagged against the wrench expected from the
    joint commands, contacts told from faults, and the grasp monitor on the masked wrench.

    From the settings: ``wrench_*`` (gates, floor, model error, the servo, the contact bounds,
    repeats, learning rate) and everything the grasp monitor reads.
    """

    listens = (JOINT_CMD.name,)
    feedback_topics = (GRASP_EVENTS,)
    classifies_windows = True

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self.monitor = GraspMonitor(stream, settings)
        self.model = ServoWrench(settings.wrench_servo_hz, settings.wrench_servo_frequency_hz,
                                 settings.wrench_servo_damping, settings.wrench_interpolated)
        s = settings
        self.gate, self.gate_flagged = s.wrench_gate, s.wrench_gate_flagged
        self.base_var = np.square(np.array(WRIST_FT.noise_std_counts)) + s.wrench_floor**2
        self.model_error = s.wrench_model_error
        self.stiffness, self.margin = s.wrench_contact_stiffness, s.wrench_contact_margin
        self.repeat, self.rate = s.wrench_repeat, s.wrench_learn_rate
        self.period_s = stream.period_ms * 1e-3
        self.torque_tol = 4.0 * math.sqrt(float(self.base_var[3:].max())) * _RT
        self._zero = np.zeros(6)
        self._base_var = self.base_var.tolist()
        self.fast = True
        """Whether the common case runs on Python floats (:meth:`_fast`); off, every reading takes
        the numpy path (the tests compare the two)."""
        self._replay_seen: bool | None = None
        self._offset, self._spread = [0.0] * 6, [0.0] * 6  # Python floats: the fast path's
        self.reset_history()

    offset = _floats("_offset", "The sensor's offsets against the model (6,) counts, learned from accepted readings.")
    spread = _floats("_spread", "The learned variance of accepted readings' residuals beyond the noise (6,) counts².")

    # the grasp monitor's side ----------------------------------------------------------------
    @property
    def classifier(self):
        return self.monitor.classifier

    def set_classifier(self, classifier: Any) -> None:
        self.monitor.set_classifier(classifier)

    @property
    def outcomes(self) -> list[tuple[Optional[str], str]]:
        return self.monitor.outcomes

    def trigger(self, t_ns: int) -> None:
        self.monitor.trigger(t_ns)

    def feedback(self, topic: str, t_ns: int, data: Mapping[str, Any]) -> None:
        self.monitor.feedback(topic, t_ns, data)

    def take_events(self) -> list[Event]:
        return self.monitor.take_events()

    def report(self) -> dict[str, Any]:
        return self.monitor.report()

    def connect(self, stream: str) -> Listener | None:
        """The arm's joint commands: the servo model runs on them, and the monitor hears them."""
        return self.command

    def command(self, t_ns: int, command: np.ndarray) -> None:
        self.model.command(t_ns, command)
        self.monitor.command(t_ns, command)

    def reset_history(self) -> None:
        self.model.reset()
        self.monitor.reset_history()
        self.seen = 0
        self.level: np.ndarray | None = None
        """The last accepted reading (counts)."""
        self.prev_flags = self.nothing
        self.prev_dev = np.zeros(6)
        self.contact = False
        self.calm = 0
        self.history: deque[tuple[float, ...]] = deque(maxlen=8)
        self.replay_lag, self.replay_run = 0, 0
        self._undo: tuple[np.ndarray, np.ndarray] | None = None

    # learning --------------------------------------------------------------------------------
    def learn(self, t_ns: int, failed: np.ndarray, kind: np.ndarray) -> None:
        """A reading the feedback says was failed does not teach the offsets."""
        if self._undo is not None and failed.any():
            self.offset, self.spread = self._undo
        self._undo = None

    def state(self, prefix: str) -> dict[str, np.ndarray]:
        return {prefix + "offset": self.offset.copy(), prefix + "spread": self.spread.copy()}

    def load(self, arrays: Mapping[str, np.ndarray], prefix: str) -> None:
        """The offsets and spread of a file written by this watcher; a file written while the
        grasp monitor watched the wrench holds none, and the first readings set them."""
        if prefix + "offset" not in arrays and prefix + "spread" not in arrays:
            return
        offset, spread = (np.asarray(arrays[prefix + k], dtype=float) for k in ("offset", "spread"))
        if offset.shape != (6,) or spread.shape != (6,):
            raise ValueError(f"{prefix}offset, {prefix}spread: expected 6 values each")
        self.offset, self.spread = offset, spread

    # the hot path ----------------------------------------------------------------------------
    def _expected(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(expected counts, their error's variance, the tool's velocity in the sensor frame, the
        fingers' speed m/s), from the joint commands."""
        m = self.model
        row = m.row(t_ns)
        if row is None:
            row = len(m.table) - 1  # past the period: the arm holds its last command
        dyn = self.model_error * float(m.dynamic[row])
        return m.table[row] + self.offset, self.base_var + self.spread + dyn * dyn, m.velocity[row], m.finger_speed

    def observe(self, t_ns, v, invalid):
        finite = invalid is self.nothing
        if self.model.q is None:
            return self._unmodelled(t_ns, v, invalid, finite)
        if finite and self.fast and self.seen >= 3 and not self.contact and self.prev_flags is self.nothing:
            verdict = self._fast(t_ns, v)
            if verdict is not None:
                return verdict
            return self._observe(t_ns, v, invalid, finite, replay=self._replay_seen)
        return self._observe(t_ns, v, invalid, finite)

    def _fast(self, t_ns: int, v: np.ndarray):
        """The common case on Python floats (six values: cheaper than a chain of numpy calls):
        out of contact, nothing failed before, every channel within its gate and no held
        reading. The same arithmetic, in the same order, as :meth:`_observe` (a test keeps the
        two equal). None when the reading needs the numpy path; ``_replay_seen`` is then set
        when the replay test has already run on it, else None."""
        self._replay_seen = None
        m = self.model
        k = round(t_ns / m.dt_ns) - m.first
        rows = m.rows
        if not 0 <= k < len(rows):
            k = len(rows) - 1
        row, dyn = rows[k], self.model_error * m.dynamic_list[k]
        dyn2 = dyn * dyn
        x = v.tolist()
        off, spr, base = self._offset, self._spread, self._base_var
        gate = self.gate
        e, d, r = [0.0] * 6, [0.0] * 6, [0.0] * 6
        for i in range(6):
            ei = row[i] + off[i]
            di = x[i] - ei
            ri = abs(di) / math.sqrt(base[i] + spr[i] + dyn2)
            if not ri <= gate:
                return None
            e[i], d[i], r[i] = ei, di, ri
        if self._replay(v, True):
            self._replay_seen = True
            return None
        # accepted: the offsets and the spread learn from it (as _accept)
        self.level = v.copy()
        self._undo = (off, spr)
        a = self.rate
        self._offset = [o + a * di for o, di in zip(off, d)]
        self._spread = [s + a * (max(di * di - b, 0.0) - s) for s, di, b in zip(spr, d, base)]
        self.prev_dev = d  # a list: the numpy path reads it as an array
        self.monitor.observe(t_ns, v, self.nothing)
        return self.nothing, np.array(e), np.array([min(ri / gate, 1.0) for ri in r])

    def _observe(self, t_ns, v, invalid, finite, replay=None):
        """The numpy path: every case with joint commands (``replay``: the replay test's result
        when it has run)."""
        if self.level is None:
            if not finite:
                return self._pass(t_ns, v, invalid)
            self.level = v.copy()
        e, var, vel, fingers = self._expected(t_ns)
        if self.seen < 3:  # the first readings set the offsets (the monitor's F0, T0)
            if not finite:
                return self._pass(t_ns, v, invalid)
            self.offset = self.offset + (v - e) / (self.seen + 1)
            self.seen += 1
            self.level = v.copy()
            self.monitor.observe(t_ns, v, self.nothing)
            return self.nothing, v, np.zeros(6)
        d = v - e
        sd = np.sqrt(var)
        with np.errstate(invalid="ignore"):
            r = np.abs(d) / sd
        r = np.where(np.isfinite(r), r, np.inf)
        if replay is None:
            replay = self._replay(v, finite)
        if self.contact and (replay or not v.any()):
            self.contact = False  # a held, replayed or dead stream is no contact
        if self.contact:
            failed, accepted = self._in_contact(v, d, r, vel, fingers, invalid)
        else:
            gate = np.where(self.prev_flags, self.gate_flagged, self.gate)
            gross = (r > gate) | invalid
            if not gross.any() and not replay:
                self._accept(v, d)
                self.prev_flags = self.nothing
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, e, np.minimum(r / self.gate, 1.0)
            dead = finite and not v.any()  # a loaded tool never reads zero on all six channels
            if (not invalid.any() and not replay and not dead and not self.prev_flags.any()
                    and self._contact_starts(d, vel, fingers)):
                self.contact, self.calm = True, 0
                self.level = v.copy()
                self.prev_dev = d
                self.prev_flags = self.nothing
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, e, np.minimum(r / self.gate, 1.0)
            failed = gross | self._siblings(v, e, d, r, gross)
            if dead:
                failed = r > 1.0
            if replay:
                failed = failed | (r > 1.5) if self.replay_lag > 1 else np.ones(6, dtype=bool)
            accepted = False
        expected = np.where(failed, self.level if self.contact else e, v)
        masked = np.where(failed, expected, v)
        if accepted:
            self.level = masked.copy()
        self.prev_flags = failed if failed.any() else self.nothing
        self.monitor.observe(t_ns, masked, self.nothing)
        return (failed if failed.any() else self.nothing), expected, np.where(failed, 1.0, np.minimum(r / self.gate, 1.0))

    def _unmodelled(self, t_ns, v, invalid, finite):
        """A reading without joint commands (a replay of LP windows, a robot that shares none):
        with no model of the arm a contact cannot be told from a fault, so only what no healthy
        sensor gives is failed: a non-finite or out-of-range channel, all six channels at zero (a
        loaded tool never reads that), and a reading held or replayed (``wrench_repeat`` times
        at the same lag, where the noise must move it). The rest, contacts included, reaches the
        monitor unchanged. A failed channel is replaced by the last accepted reading."""
        replay = self._replay(v, finite)
        dead = finite and not v.any()
        if not (replay or dead or not finite):
            self.level = v.copy()
            self.monitor.observe(t_ns, v, self.nothing)
            return self.nothing, v, self._zero
        failed = np.ones(6, dtype=bool) if (replay or dead) else invalid.copy()
        level = self.level if self.level is not None else np.zeros(6)
        masked = np.where(failed, level, v)
        self.prev_flags = failed
        self.monitor.observe(t_ns, masked, self.nothing)
        return failed, masked, failed.astype(float)

    def _pass(self, t_ns, v, invalid):
        """A reading before any valid one: its invalid channels replaced by the stream's middle."""
        masked = np.where(invalid, 0.0, v)
        self.monitor.observe(t_ns, masked, self.nothing)
        return invalid.copy(), masked, invalid.astype(float)

    def _accept(self, v: np.ndarray, d: np.ndarray) -> None:
        """A reading judged healthy out of contact: it teaches the offsets and the spread."""
        self.level = v.copy()
        self._undo = (self.offset, self.spread)
        a = self.rate
        self.offset = self.offset + a * d
        excess = np.maximum(d * d - self.base_var, 0.0)
        self.spread = self.spread + a * (excess - self.spread)
        self.prev_dev = d

    def _bound(self, dev_force: np.ndarray, vel: np.ndarray, fingers: float) -> float:
        """How much a contact force may grow in one sample (N), pushed along ``dev_force``."""
        f = float(np.sqrt(dev_force @ dev_force))
        into = 0.0 if f == 0 else max(0.0, -float(vel @ dev_force) / f)
        across = 0.0 if f == 0 else fingers * abs(float(dev_force[1])) / f  # the fingers close along y
        return self.stiffness * (into + across) * self.period_s + self.margin

    def _contact_starts(self, d: np.ndarray, vel: np.ndarray, fingers: float) -> bool:
        """A deviation that a contact on the tool explains (see the module docstring)."""
        if not point_contact(d, self.torque_tol):
            return False
        force = d[:3] * _RF
        if force[2] > 0.3 * float(np.sqrt(force @ force)) + self.margin:
            return False  # a pull along the tool axis: nothing on the fingers pulls
        grown = (d[:3] - self.prev_dev[:3]) * _RF
        return float(np.sqrt(grown @ grown)) <= self._bound(force, vel, fingers)

    def _in_contact(self, v, d, r, vel, fingers, invalid):
        """A reading while a contact lasts: a channel that jumps beyond the contact's bound from
        the last accepted value is failed; the contact ends once the reading is back within the
        gate for three readings."""
        jump = v - self.level
        force = d[:3] * _RF
        bound_n = self._bound(force, vel, fingers)
        bound = np.empty(6)
        bound[:3] = bound_n / _RF + 3.0
        bound[3:] = bound_n * _TOOL_Z[1] / _RT + 3.0
        with np.errstate(invalid="ignore"):
            failed = invalid | ~(np.abs(jump) <= bound)
        if not failed.any() and not point_contact(d, self.torque_tol) and (r > self.gate).any():
            failed = r > self.gate  # no longer a load at one point: the channels off the model
        if (r <= self.gate).all():
            self.calm += 1
            if self.calm >= 3:
                self.contact = False
        else:
            self.calm = 0
        self.prev_dev = np.where(failed, self.prev_dev, d)
        return failed, True

    def _siblings(self, v, e, d, r, gross) -> np.ndarray:
        """Channels within the gate that the gross channels' common change explains better than
        the expectation does, or, with no common change, those beyond the closer gate."""
        others = ~gross
        if not others.any():
            return self.nothing
        g = gross & np.isfinite(v)
        if g.any():
            vg, eg, dg = v[g], e[g], d[g]
            candidates = []
            if (vg == 0).all():
                candidates.append(np.zeros(6))
            big = np.abs(eg) > (2.0 if g.sum() >= 2 else 20.0)
            if big.any():
                f = vg[big] / eg[big]
                med = float(np.median(f))
                if np.ptp(f) <= 0.2 * abs(med) + 0.1:
                    candidates.append(med * e)
            if g.sum() >= 2 and np.ptp(dg) <= 0.1 * float(np.abs(dg).max()):
                candidates.append(e + float(np.median(dg)))
            if candidates:
                out = np.zeros(6, dtype=bool)
                for h in candidates:
                    out |= others & (np.abs(v - h) < np.abs(d)) & (r > 1.0)
                return out
        with np.errstate(invalid="ignore"):
            return others & (r > self.gate_flagged)

    def _replay(self, v: np.ndarray, finite: bool) -> bool:
        """Whether this reading repeats, at the same lag as the ones before it, one of the last
        eight readings in all six channels (a held or replayed stream)."""
        if not finite:
            self.replay_run = 0
            self.history.append(tuple(v.tolist()))
            return False
        row = tuple(v.tolist())
        lag = 0
        for k, past in enumerate(reversed(self.history), start=1):
            if past == row:
                lag = k
                break
        self.history.append(row)
        if lag and (lag == self.replay_lag or self.replay_run == 0):
            self.replay_lag, self.replay_run = lag, self.replay_run + 1
        else:
            self.replay_lag, self.replay_run = lag, (1 if lag else 0)
        return self.replay_run >= self.repeat
