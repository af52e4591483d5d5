"""The ``wrench`` watcher of the wrist force/torque stream: flags and masks sensor faults, and
hands the masked wrench to the grasp monitor (:mod:`predictor.service.grasp_monitor`, through
:class:`~predictor.service.wrench_front.MonitorFront`), which opens, collects and classifies the
grasp windows on it.

Evidence, per reading (six channels, counts):

- **The expected wrench from the joint commands** (:class:`~predictor.service.wrench_model.
  ServoWrench`): the tool's weight rotated by the pose and its inertia under the servo's motion,
  with what the watcher learns of its cell (:class:`~predictor.service.wrench_learner.
  WrenchLearner`: the sensor's offsets, the share of the inertial load the sensor reads, the
  healthy spread) and the payload (a part at the tool point, learned while the fingers hold).
  Each channel's expected error is its noise (:data:`common.devices.WRIST_FT`),
  ``wrench_floor``, ``wrench_model_error`` times the predicted inertial load, and the learned
  spread. Without joint commands (a replay of LP windows) there is no model of the arm, and the
  watcher only fails what no healthy sensor gives (non-finite or out of range, all six channels
  zero, a held or replayed reading): a contact then reaches the monitor unchanged.
- **A channel beyond ``wrench_gate``** deviations is failed, unless the reading is a plausible
  **contact** (:func:`~predictor.service.wrench_checks.point_contact`): a force through the
  fingers or a held part, with at most ``wrench_contact_torsion`` of its torque along it, not
  pulling the tool along its axis unless the fingers hold, not the expectation amplified or
  reversed on every channel, and grown since the last reading by no more than
  ``wrench_contact_stiffness`` times the tool's speed (and the fingers') plus
  ``wrench_contact_margin``. A contact passes unmasked so the monitor opens its window; while it
  lasts, a channel is failed where it jumps beyond that bound and off the model; it ends when the
  reading is back at the model or small; a grasp that settles while the fingers hold joins the
  offsets until they open.
- **The six channels together** (:func:`~predictor.service.wrench_checks.siblings`): gross
  channels that read the expectation times one factor fail every channel (a gain, a sign flip),
  as do all six read that way with a factor outside 0..1, and four or more gross channels with no
  common offset (noise on the amplifier); all zero, or one common offset, fail the channels they
  explain better; with no common change the other channels get the closer gate
  ``wrench_gate_flagged``, as does a channel whose previous value was failed.
- **The stream's own history** (:class:`~predictor.service.wrench_checks.ReplayTest`): a
  reading equal in all six channels to one of the last eight, ``wrench_repeat`` times in a row at
  the same lag, is held or replayed (stuck, delay) and failed whole; so is a single such reading
  off the model beyond the gate where the expectation moved by more than the gate since the
  reading it repeats (the model moved, the reading did not). At a lag above one the stream is
  late (:class:`~predictor.service.wrench_checks.LateStream`): its readings are failed whole for
  ``wrench_delay_hold`` readings, for as long as they fit the expectation of ``lag`` readings
  before better than their own (by ``wrench_delay_margin``), until the evidence that they fit
  their own passes ``wrench_delay_on_time``.

Learning feedback (``learn``) undoes what a reading the feedback says was failed taught. A failed
channel is replaced by the expectation kept to the range of the last accepted readings (in
contact, by the last accepted value).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np

from common.devices import WRIST_FT
from common.streams import JOINT_CMD, Stream
from predictor.service.protocol import Listener, register_watcher
from predictor.service.settings import ServiceSettings
from predictor.service.wrench_checks import LateStream, ReplayTest, point_contact, siblings
from predictor.service.wrench_contact import ContactTracker
from predictor.service.wrench_front import MonitorFront
from predictor.service.wrench_learner import WrenchLearner
from predictor.service.wrench_model import ServoWrench

__all__ = ["WrenchWatcher", "point_contact"]


def _floats(attr: str, doc: str) -> property:
    """An array property over the learner's list of Python floats ``attr`` (what the fast path reads)."""
    return property(lambda self: np.array(getattr(self.learner, attr)),
                    lambda self, value: setattr(self.learner, attr, np.asarray(value, dtype=float).tolist()), doc=doc)


@register_watcher("wrench")
class WrenchWatcher(MonitorFront):
    """The ``arm/wrench`` watcher: sensor faults flagged against the wrench expected from the
    joint commands, contacts told from faults, and the grasp monitor on the masked wrench.

    From the settings: ``wrench_*`` (gates, floor, model error, the servo, the contact bounds,
    repeats, learning rate) and everything the grasp monitor reads.
    """

    listens = (JOINT_CMD.name,)

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self.model = ServoWrench(settings.wrench_servo_hz, settings.wrench_servo_frequency_hz,
                                 settings.wrench_servo_damping, settings.wrench_interpolated)
        s = settings
        self.gate, self.gate_flagged = s.wrench_gate, s.wrench_gate_flagged
        self.base_var = np.square(np.array(WRIST_FT.noise_std_counts)) + s.wrench_floor**2
        self.model_error = s.wrench_model_error
        self.replays = ReplayTest(s.wrench_repeat)
        self.touch = ContactTracker(s, stream.period_ms * 1e-3)
        self._zero = np.zeros(6)
        self._base_var = self.base_var.tolist()
        self.fast = True
        """Whether the common case runs on Python floats (:meth:`_fast`); off, every reading takes
        the numpy path (the tests compare the two)."""
        self._replay_seen: bool | None = None
        self.late = LateStream(s.wrench_delay_hold, s.wrench_delay_on_time, s.wrench_delay_margin, s.wrench_gate)
        lateral, axial = s.wrench_replace_lateral, s.wrench_replace_axial
        self.replace_inertia = np.array([lateral, lateral, axial, lateral, lateral, axial])
        self.cap = s.wrench_spread_cap
        self.learner = WrenchLearner(s, self._base_var)
        self._inert_row = [0.0] * 6
        self.knows = False
        """Whether it has learned anything (read a wrench, or loaded what an earlier run learned)."""
        self._payload_row = np.zeros(6)
        self._taken = 0.0
        self.payload_max, self.payload_hold = s.wrench_payload_max_kg, s.wrench_payload_hold
        self.reset_history()

    offset = _floats("offset", "The sensor's offsets against the model (6,) counts, learned from accepted readings.")
    gain = _floats("gain", "Per channel, the learned share of the servo model's inertial load the sensor reads (6,).")

    @property
    def spread(self) -> np.ndarray:
        """The learned variance of healthy residuals beyond the noise (6,) counts²
        (:class:`~predictor.service.wrench_learner.WrenchLearner`)."""
        return np.array(self.learner.spread)

    @spread.setter
    def spread(self, value) -> None:
        self.learner.set_spread(value)

    def connect(self, stream: str) -> Listener | None:
        """The arm's joint commands: the servo model runs on them, and the monitor hears them."""
        return self.command

    def command(self, t_ns: int, command: np.ndarray) -> None:
        opening = float(command[7])
        if self._opening is not None and opening != self._opening:
            self.grip = self.payload_hold  # the fingers move: a part may be taken or let go
            if opening > self._opening and (self.touch.held.any() or self.payload_kg):
                # they open: what they held goes, and its load with it
                self.offset, self.payload_kg = self.offset - self.touch.held, 0.0
                self.touch.held = np.zeros(6)
        self._opening = opening
        self._widest = max(self._widest, opening)
        self.closed = opening < self._widest - 1e-4
        self.model.command(t_ns, command)
        self.monitor.command(t_ns, command)

    def reset_history(self) -> None:
        self.model.reset()
        self.monitor.reset_history()
        self.seen = 0
        self.setting_ns: int | None = None
        """When the last reading that set the offsets came (ns)."""
        self.level: np.ndarray | None = None
        """The last accepted reading (counts)."""
        self.prev_flags = self.nothing
        self.prev_peak = 0.0
        """The largest deviation of the last reading's failed channels (0: none failed, or in
        contact): a contact may start after a mild flag (a slow push crossing the gate on one
        channel first), not after a gross one (a fault in progress)."""
        self.prev_dev = np.zeros(6)
        self.touch.reset()
        self.payload_kg = 0.0
        """The part held at the tool point (kg), learned after the fingers move."""
        self.grip = 0
        """Readings left during which a change of the payload is learned."""
        self._opening: float | None = None
        self._widest = 0.0
        self.closed = False
        """Whether the fingers are commanded closer than their widest opening (a part may be held)."""
        self.replays.reset()
        self.recent: deque[list[float]] = deque(maxlen=16)
        """The last accepted readings (counts): the range a replacement keeps to."""
        self.late.reset()

    # learning --------------------------------------------------------------------------------
    def learn(self, t_ns: int, failed: np.ndarray, kind: np.ndarray) -> None:
        """A reading the feedback says was failed does not teach the offsets; one of the first
        readings, which set them, starts the setting over (a fault from the first reading on
        would otherwise stand as the sensor's offset)."""
        if failed.any():
            self.learner.undo()
            if t_ns == self.setting_ns:
                self.seen = 0
        self.learner.undo_state = None

    def state(self, prefix: str) -> dict[str, np.ndarray]:
        """The offsets, the spread and the inertial share, once it has learned them (a watcher
        that has read no wrench holds nothing: the first readings of the next run set them)."""
        if not self.knows:
            return {}
        return {prefix + "offset": self.offset.copy(), prefix + "spread": self.spread.copy(), prefix + "gain": self.gain.copy()}

    def load(self, arrays: Mapping[str, np.ndarray], prefix: str) -> None:
        """The offsets and spread of a file written by this watcher; a file written while the
        grasp monitor watched the wrench holds none, and the first readings set them."""
        if prefix + "offset" not in arrays and prefix + "spread" not in arrays:
            return
        offset, spread = (np.asarray(arrays[prefix + k], dtype=float) for k in ("offset", "spread"))
        if offset.shape != (6,) or spread.shape != (6,):
            raise ValueError(f"{prefix}offset, {prefix}spread: expected 6 values each")
        self.offset, self.spread = offset, spread
        self.knows = True
        if prefix + "gain" in arrays:
            gain = np.asarray(arrays[prefix + "gain"], dtype=float)
            if gain.shape != (6,):
                raise ValueError(f"{prefix}gain: expected 6 values")
            self.gain = gain

    # the hot path ----------------------------------------------------------------------------
    def _expected(self, t_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """(expected counts, their error's variance, the tool's velocity in the sensor frame, the
        fingers' speed m/s), from the joint commands."""
        m = self.model
        row = m.row(t_ns)
        if row is None:
            row = len(m.table) - 1  # past the period: the arm holds its last command
        dyn = self.model_error * float(m.dynamic[row])
        self._inert_row = m.inertia_rows[row]
        self._payload_row = m.payload[row]
        e = m.table[row] + (self.gain - 1.0) * m.inertia[row] + self.payload_kg * m.payload[row] + self.offset
        return e, self.base_var + self.spread + dyn * dyn, m.velocity[row], m.finger_speed

    def observe(self, t_ns, v, invalid):
        finite = invalid is self.nothing
        if self.model.q is None:
            return self._unmodelled(t_ns, v, invalid, finite)
        if self.grip:
            self.grip -= 1
        if not self.late.left and finite and self.fast and self.seen >= 3 and not self.touch.active and self.prev_flags is self.nothing:
            verdict = self._fast(t_ns, v)
            if verdict is not None:
                return verdict
            return self._observe(t_ns, v, invalid, finite, replay=self._replay_seen)
        return self._observe(t_ns, v, invalid, finite)

    def _fast(self, t_ns: int, v: np.ndarray):
        """The common case on Python floats (six values: cheaper than a chain of numpy calls):
        out of contact, nothing failed before, every channel within its gate and no held
        reading. The same arithmetic, in the same order, as :meth:`_observe` (a test keeps the
        two equal; the judgment and the learning in one pass,
        :meth:`~predictor.service.wrench_learner.WrenchLearner.judge_and_learn`). None when the
        reading needs the numpy path, ``_replay_seen`` then the replay test's result on it."""
        self._replay_seen = None
        m = self.model
        k = round(t_ns / m.dt_ns) - m.first
        rows = m.rows
        if not 0 <= k < len(rows):
            k = len(rows) - 1
        row, inr, pay, dyn = rows[k], m.inertia_rows[k], m.payload_rows[k], self.model_error * m.dynamic_list[k]
        x = v.tolist()
        if self.replays.step(tuple(x), True):
            self._replay_seen = True
            return None
        self._replay_seen = False
        judged = self.learner.judge_and_learn(x, row, inr, pay, self.payload_kg, dyn * dyn, self.gate)
        if judged is None:
            return None
        # accepted: the offsets and the spread learnt from it (as _accept)
        e, d, score = judged
        self.level = v.copy()
        self.recent.append(x)
        self.late.expected.append(e)
        self._inert_row = inr
        self.prev_dev = d  # a list: the numpy path reads it as an array
        self.monitor.observe(t_ns, v, self.nothing)
        return self.nothing, np.array(e), np.array(score)

    def _observe(self, t_ns, v, invalid, finite, replay=None):
        """The numpy path: every case with joint commands (``replay``: the replay test's result
        when it has run)."""
        if self.level is None:
            if not finite:
                return self._pass(t_ns, v, invalid)
            self.level = v.copy()
        e, var, vel, fingers = self._expected(t_ns)
        self.late.expected.append(e)
        if self.seen < 3:  # the first readings set the offsets (the monitor's F0, T0)
            if not finite:
                return self._pass(t_ns, v, invalid)
            self.offset = self.offset + (v - e) / (self.seen + 1)
            self.seen += 1
            self.setting_ns = t_ns
            self.knows = True
            self.level = v.copy()
            self.monitor.observe(t_ns, v, self.nothing)
            return self.nothing, v, np.zeros(6)
        d = v - e
        sd = np.sqrt(var)
        with np.errstate(invalid="ignore"):
            r = np.abs(d) / sd
        r = np.where(np.isfinite(r), r, np.inf)
        if replay is None:
            replay = self.replays(v, finite)
        late = self.late.step(v, e, var)
        if self.touch.active and (replay or not v.any()):
            self.touch.active = False  # a held, replayed or dead stream is no contact
        if self.touch.active:
            failed, settled = self.touch.step(v - self.level, d, r, var, vel, fingers, invalid, self.closed or self.grip > 0)
            if settled is not None:  # the grasp settled: its load joins the offsets
                self.offset, self.prev_dev = self.offset + settled, np.zeros(6)
            else:
                self.prev_dev = np.where(failed, self.prev_dev, d)
            accepted = True
        else:
            gate = self.gate_flagged if late else np.where(self.prev_flags, self.gate_flagged, self.gate)
            gross = (r > gate) | invalid
            if self.replays.run and (r > self.gate).any() and self.late.moved(e, sd, self.replays.lag, self.gate):
                replay = True  # the model moved, the reading did not: held or late
            if not gross.any() and not replay and not late:
                self._accept(v, d)
                self.prev_flags = self.nothing
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, e, np.minimum(r / self.gate, 1.0)
            dead = finite and not v.any()  # a loaded tool never reads zero on all six channels
            if ((self.grip or self.closed) and finite and not replay and not dead and not late
                    and self._payload_changes(d, var)):
                change = self._payload_row * self._taken
                self._accept(v, d - change)
                self.prev_flags = self.nothing
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, e + change, np.minimum(r / self.gate, 1.0)
            if (not invalid.any() and not replay and not dead and not late and self.prev_peak <= 2 * self.gate
                    and self.touch.starts(d, e, var, vel, fingers, self.prev_dev)):
                self.level = v.copy()
                self.prev_dev = d
                self.prev_flags = self.nothing
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, e, np.minimum(r / self.gate, 1.0)
            failed = gross | siblings(v, e, d, r, sd, gross, self.gate, self.gate_flagged)
            if dead:  # a dead amplifier: every channel
                failed = np.ones(6, dtype=bool)
            if replay:  # a held or late reading is late on every channel
                failed = np.ones(6, dtype=bool)
                if self.replays.lag > 1:
                    self.late.found(self.replays.lag)
            elif late:
                failed = np.ones(6, dtype=bool)
            elif not dead:
                known = np.isfinite(d)
                self._learn(d.tolist(), (known & ~failed).tolist(), (known & (r <= self.cap * self.gate)).tolist())
            accepted = False
        expected = np.where(failed, self.level if self.touch.active else self._replacement(e), v)
        masked = np.where(failed, expected, v)
        if accepted:
            self.level = masked.copy()
        self.prev_flags = failed if failed.any() else self.nothing
        self.prev_peak = float(r[failed].max()) if failed.any() and not self.touch.active else 0.0
        self.monitor.observe(t_ns, masked, self.nothing, replaced=bool(failed.any()))
        return (failed if failed.any() else self.nothing), expected, np.where(failed, 1.0, np.minimum(r / self.gate, 1.0))

    def _replacement(self, e: np.ndarray) -> np.ndarray:
        """What a failed channel is replaced by out of contact: the expectation, kept within 3
        deviations (the noise and the learned spread) plus a share of the model's inertial load
        (``wrench_replace_axial`` along the tool axis, ``wrench_replace_lateral`` across it) of the
        range the last accepted readings spanned: a servo transient the model predicts shows (the
        grasp monitor opens its window on it as on the healthy wrench), one it over-predicts
        shows no more load than the healthy stream did."""
        if not self.recent:
            return e
        seen = np.array(self.recent)
        margin = 3.0 * np.sqrt(self.base_var + self.spread) + self.replace_inertia * np.abs(self._inert_row)
        return np.clip(e, seen.min(axis=0) - margin, seen.max(axis=0) + margin)

    def _unmodelled(self, t_ns, v, invalid, finite):
        """A reading without joint commands (a replay of LP windows, a robot that shares none):
        with no model of the arm a contact cannot be told from a fault, so only what no healthy
        sensor gives is failed: a non-finite or out-of-range channel, all six channels at zero (a
        loaded tool never reads that), and a reading held or replayed (``wrench_repeat`` times
        at the same lag, where the noise must move it). The rest, contacts included, reaches the
        monitor unchanged. A failed channel is replaced by the last accepted reading."""
        replay = self.replays(v, finite)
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
        self.recent.append(v.tolist())
        self._learn(d.tolist())
        self.prev_dev = d

    def _learn(self, d: list[float], teach: list[bool] | None = None, near: list[bool] | None = None) -> None:
        """The learner takes a judged reading's residuals ``d`` (see :mod:`predictor.service.wrench_learner`)."""
        self.learner.learn(d, self._inert_row, teach, near)

    def _payload_changes(self, d: np.ndarray, var: np.ndarray) -> bool:
        """After the fingers moved: whether the residual ``d`` is a part taken or let go at the
        tool point (a change of the held mass, within 0 .. ``wrench_payload_max_kg`` in all, that
        leaves every channel within the gate); if so the payload takes it (``_taken``: the change, kg)."""
        u = self._payload_row
        w = 1.0 / var
        uu = float(u * w @ u)
        if uu <= 0.0:
            return False
        taken = float(d * w @ u) / uu
        mass = self.payload_kg + taken
        if not 0.0 <= mass <= self.payload_max:
            return False
        if not (np.abs(d - taken * u) <= self.gate * np.sqrt(var)).all():
            return False
        self.payload_kg, self._taken = mass, taken
        return True
