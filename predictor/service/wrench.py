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
  ``wrench_contact_margin`` (after a gross flag: ``wrench_contact_resume`` failed readings in a
  row that follow one another so, the tool moving). A contact passes unmasked so the monitor
  opens its window; while it lasts, a channel is failed where it jumps beyond that bound and off
  the model; it ends when the reading is back at the model or small; a grasp that settles
  between closed fingers joins the offsets until they open.
- **A servo softer than the model** (:func:`~predictor.service.wrench_checks.lagging`): a
  reading beyond the gate whose residual is a share (0..1) of the model's inertial load taken
  away, every channel then within the gate, is the arm starting or stopping more gently than
  the model has it, and is accepted as read (it teaches the inertial share).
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

import numpy as np

from predictor.service.protocol import register_watcher
from predictor.service.wrench_checks import lagging, point_contact, siblings
from predictor.service.wrench_fast import FloatPath

__all__ = ["WrenchWatcher", "point_contact"]


@register_watcher("wrench")
class WrenchWatcher(FloatPath):
    """The ``arm/wrench`` watcher: sensor faults flagged against the wrench expected from the
    joint commands, contacts told from faults, and the grasp monitor on the masked wrench (its
    state, the commands and the learning: :class:`~predictor.service.wrench_state.WrenchState`).
    """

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
        e = m.table[row] + (self.gain - 1.0) * m.inertia[row] + self.fingers.payload_kg * m.payload[row] + self.offset
        return e, self.base_var + self.spread + dyn * dyn, m.velocity[row], m.finger_speed

    def observe(self, t_ns, v, invalid):
        finite = invalid is self.nothing
        if self.model.q is None:
            return self._unmodelled(t_ns, v, invalid, finite)
        if self.fingers.grip:
            self.fingers.grip -= 1
        if self.fast and finite and self.seen >= 3 and (self.prev_flags is self.nothing or self.closer):
            return self._fast(t_ns, v)
        return self._observe(t_ns, v, invalid, finite)

    def _observe(self, t_ns, v, invalid, finite):
        """The numpy path: every reading with joint commands that :meth:`_fast` does not take (a
        non-finite value, the first readings), and every one with ``fast`` off."""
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
        replay = self.replays(v, finite)
        late = self.late.step(v, e, var)
        if self.touch.active and (replay or not v.any()):
            self.touch.active = False  # a held, replayed or dead stream is no contact
        if self.touch.active:
            failed, settled = self.touch.step(v - self.level, d, r, var, vel, fingers, invalid, self.fingers.holding)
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
                self.prev_flags, self.prev_peak = self.nothing, max(0.0, self.prev_peak - self.gate)
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, e, np.minimum(r / self.gate, 1.0)
            dead = finite and not v.any()  # a loaded tool never reads zero on all six channels
            if (self.fingers.holding and finite and not replay and not dead and not late
                    and self.fingers.changes(d, var, self._payload_row, self.gate)):
                change = self._payload_row * self.fingers.taken
                self._accept(v, d - change)
                self.prev_flags, self.prev_peak = self.nothing, max(0.0, self.prev_peak - self.gate)
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, e + change, np.minimum(r / self.gate, 1.0)
            if (finite and not replay and not dead and not late
                    and lagging(d, var, self.gain * np.asarray(self._inert_row), self.gate)):
                self._accept(v, d)  # the servo moved the arm more softly than the model: no fault
                self.prev_flags, self.prev_peak = self.nothing, max(0.0, self.prev_peak - self.gate)
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, e, np.minimum(r / self.gate, 1.0)
            if (not invalid.any() and not replay and not dead and not late
                    and self.touch.starts(d, e, var, vel, fingers, self.prev_dev, self.prev_peak <= 2 * self.gate)):
                self.level = v.copy()
                self.prev_dev = d
                self.prev_flags = self.nothing
                self.contact_found(t_ns)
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
        expected = np.where(failed, self.level if self.touch.active else self.recent.clip(e, self.base_var + self.spread, self._inert_row), v)
        masked = np.where(failed, expected, v)
        if accepted:
            self.level = masked.copy()
        self.prev_flags = failed if failed.any() else self.nothing
        self.prev_peak = float(r[failed].max()) if failed.any() and not self.touch.active else 0.0
        if failed.any() and not self.touch.active:
            self.failed_readings.append((t_ns, v.tolist()))
        self.monitor.observe(t_ns, masked, self.nothing, replaced=bool(failed.any()))
        return (failed if failed.any() else self.nothing), expected, np.where(failed, 1.0, np.minimum(r / self.gate, 1.0))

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
