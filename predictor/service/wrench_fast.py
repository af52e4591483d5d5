"""The wrench watcher's readings on Python floats (six values: cheaper than a chain of numpy
calls), for :class:`~predictor.service.wrench.WrenchWatcher`.

:class:`FloatPath` judges a finite reading after the first readings: a healthy one (every
channel within its gate: the gate, or the closer one where the previous reading was failed) in
one pass with the learning (:meth:`~predictor.service.wrench_learner.WrenchLearner.judge_and_learn`),
and a reading beyond the gate, held or replayed, of a stream followed as late, or in contact, with
the tests of the numpy path in the same order and the same arithmetic. The sums of products in
:func:`~predictor.service.wrench_checks.factor` and in the tests that a payload, a softer servo
or a contact explain the reading stay numpy's own (``np.dot``: BLAS, whose fused multiply-adds
Python's floats cannot give), so every verdict is the numpy path's to the bit (a test keeps the
two equal: the watcher's ``fast`` off takes the numpy path for every reading).
"""

from __future__ import annotations

import math

import numpy as np

from predictor.service.wrench_checks import lagging
from predictor.service.wrench_floats import clip_to_range, siblings_floats
from predictor.service.wrench_state import WrenchState

__all__ = ["FloatPath"]


class FloatPath(WrenchState):
    """The wrench watcher's float path (:meth:`_fast`); its numpy path and the rest of the
    judgment are :class:`~predictor.service.wrench.WrenchWatcher`'s."""

    def _fast(self, t_ns: int, v: np.ndarray):
        """A finite reading past the first readings: the verdict, the learning and the monitor's
        step, as :meth:`_observe` gives them."""
        m = self.model
        k = round(t_ns / m.dt_ns) - m.first
        rows = m.rows
        if not 0 <= k < len(rows):
            k = len(rows) - 1
        x = v.tolist()
        replay = self.replays.step(x, True)  # it keeps x, as the recent range and the monitor do
        judge = not replay and not self.late.left  # the one pass can take it
        if self.touch.active:
            if not (replay or not any(x)):
                return self._in_contact(t_ns, x, k)
            self.touch.active, judge = False, False  # a held, replayed or dead stream is no contact
        nothing = self.nothing
        flagged = self.prev_flags is not nothing
        gates = [self.gate_flagged if p else self.gate for p in self.prev_flags.tolist()] if flagged else self._gates
        if judge:
            dyn = self.model_error * m.dynamic_list[k]
            inr = m.inertia_rows[k]
            judged = self.learner.judge_and_learn(x, rows[k], inr, m.payload_rows[k], self.fingers.payload_kg,
                                                  dyn * dyn, gates, self.gate)
            if judged is not None:
                # accepted: the offsets and the spread learnt from it (as _accept)
                e, d, score = judged
                self.level = level = v.copy()
                self.recent.readings.append(x)
                self.late.expected.append(e)
                self._inert_row = inr
                self.prev_dev = d  # a tuple: the numpy path reads it as an array
                if flagged:  # as the numpy path, which took every reading after a flag
                    self.prev_flags, self.prev_peak = nothing, max(0.0, self.prev_peak - self.gate)
                self.monitor.watch(t_ns, level, x)  # the monitor keeps the copy (neither changes it)
                return nothing, np.array(e), np.array(score)
        return self._beyond(t_ns, v, x, k, gates, replay)

    def _beyond(self, t_ns: int, v: np.ndarray, x: list[float], k: int, gates: list[float], replay: bool):
        """A reading of :meth:`_fast` beyond its gate on some channel, held or replayed, or of a
        stream followed as late (:meth:`~predictor.service.wrench_checks.LateStream.step_floats`)."""
        m, learner, gate = self.model, self.learner, self.gate
        e, var, d, inr = self._on_floats(x, k)
        sd = [math.sqrt(s) for s in var]
        r = [abs(a) / s for a, s in zip(d, sd)]
        late = self.late.step_floats(x, e, var)
        if late:
            gates = [self.gate_flagged] * 6
        if self.replays.run and any(ri > gate for ri in r) and self.late.moved(np.array(e), np.array(sd),
                                                                               self.replays.lag, gate):
            replay = True  # the model moved, the reading did not: held or late
        gross = [ri > c for ri, c in zip(r, gates)]
        scores = [1.0 if 1.0 < ri / gate else ri / gate for ri in r]
        if not replay and not late and True not in gross:
            return self._accepted(t_ns, v, np.array(d), np.array(e), scores)
        dead = not any(x)  # a loaded tool never reads zero on all six channels
        if not (replay or dead or late):
            d_a, var_a = np.array(d), np.array(var)
            if self.fingers.holding and self.fingers.changes(d_a, var_a, self._payload_row, gate):
                change = self._payload_row * self.fingers.taken
                return self._accepted(t_ns, v, d_a - change, np.array(e) + change, scores)
            if lagging(d_a, var_a, self.gain * np.asarray(inr), gate):
                return self._accepted(t_ns, v, d_a, np.array(e), scores)  # a softer servo than the model's
            if self.touch.starts_floats(d, e, var, m.velocity[k], m.finger_speed, self.prev_dev,
                                        self.prev_peak <= 2 * gate):
                self.level = v.copy()
                self.prev_dev = d_a
                self.prev_flags = self.nothing
                self.contact_found(t_ns)
                self.monitor.observe(t_ns, v, self.nothing)
                return self.nothing, np.array(e), np.array(scores)
            failed = [a or b for a, b in zip(gross, siblings_floats(x, e, d, r, sd, gross, gate, self.gate_flagged))]
            near = self.cap * gate
            learner.learn(d, inr, [not f for f in failed], [ri <= near for ri in r])
        else:
            failed = [True] * 6  # a dead amplifier, a held, replayed or late reading: every channel
            if replay and self.replays.lag > 1:
                self.late.found(self.replays.lag)
        guess = clip_to_range(e, learner.total, inr, self.recent.readings, self._share)
        masked = [g if f else a for f, g, a in zip(failed, guess, x)]
        flags = np.array(failed)
        self.prev_flags = flags
        self.prev_peak = max(ri for ri, f in zip(r, failed) if f)
        self.failed_readings.append((t_ns, x))
        masked_a = np.array(masked)
        self.monitor.watch(t_ns, masked_a.copy(), masked, replaced=True)
        return flags, masked_a, np.array([1.0 if f else s for f, s in zip(failed, scores)])

    def _in_contact(self, t_ns: int, x: list[float], k: int):
        """A reading of :meth:`_fast` while a contact lasts: the channels that jump beyond the
        contact's bound and off the model are failed and hold the last accepted value
        (:meth:`~predictor.service.wrench_contact.ContactTracker.step_floats`)."""
        m, learner, gate = self.model, self.learner, self.gate
        e, var, d, inr = self._on_floats(x, k)
        r = [abs(a) / math.sqrt(s) for a, s in zip(d, var)]
        self.late.step_floats(x, e, var)  # followed in contact too (its verdict is the contact's)
        level = self.level.tolist()
        failed, settled = self.touch.step_floats([a - b for a, b in zip(x, level)], d, r, var, m.velocity[k],
                                                 m.finger_speed, self.fingers.holding)
        if settled is not None:  # the grasp settled: its load joins the offsets
            learner.offset = [o + s for o, s in zip(learner.offset, settled)]
            self.prev_dev = [0.0] * 6
        else:
            prev = self.prev_dev.tolist() if isinstance(self.prev_dev, np.ndarray) else self.prev_dev
            self.prev_dev = [p if f else a for f, p, a in zip(failed, prev, d)]
        any_failed = True in failed
        if any_failed:
            guess = level if self.touch.active else clip_to_range(e, learner.total, inr, self.recent.readings,
                                                                  self._share)
            expected = [g if f else a for f, g, a in zip(failed, guess, x)]
        else:
            expected = x
        self.level = np.array(expected)  # the masked reading
        self.prev_flags = np.array(failed) if any_failed else self.nothing
        self.prev_peak = max(ri for ri, f in zip(r, failed) if f) if any_failed and not self.touch.active else 0.0
        self.monitor.watch(t_ns, self.level, expected, replaced=any_failed)  # neither changes it
        scores = [1.0 if f else (1.0 if 1.0 < ri / gate else ri / gate) for f, ri in zip(failed, r)]
        return self.prev_flags, np.array(expected), np.array(scores)

    def _on_floats(self, x: list[float], k: int) -> tuple[list[float], list[float], list[float], list[float]]:
        """``(expected, variance, deviation, inertial row)`` per channel of reading ``x`` at the
        model's row ``k`` (the payload held, the learned offsets and gains, the servo model's own
        error), on floats; the rows are kept for the checks after it, and the expectation for the
        late-stream test."""
        m, learner = self.model, self.learner
        mass, dyn = self.fingers.payload_kg, self.model_error * m.dynamic_list[k]
        dyn2 = dyn * dyn
        inr = m.inertia_rows[k]
        e = [ri + (gi - 1.0) * ii + mass * pa + oi
             for ri, ii, pa, oi, gi in zip(m.rows[k], inr, m.payload_rows[k], learner.offset, learner.gain)]
        var = [t + dyn2 for t in learner.total]
        d = [a - b for a, b in zip(x, e)]
        self._inert_row = inr
        self._payload_row = m.payload[k]
        self.late.expected.append(e)
        return e, var, d, inr

    def _accepted(self, t_ns: int, v: np.ndarray, d: np.ndarray, e: np.ndarray, scores: list[float]):
        """A reading of :meth:`_beyond` that a payload, a softer servo or nothing at all explains."""
        self._accept(v, d)
        self.prev_flags, self.prev_peak = self.nothing, max(0.0, self.prev_peak - self.gate)
        self.monitor.observe(t_ns, v, self.nothing)
        return self.nothing, e, np.array(scores)
