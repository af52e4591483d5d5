"""The ``counter`` watcher: counters such as the encoder pulses (``agv/encoders``), the next
value extrapolated from the last two healthy ones (a constant rate), gated at a fixed step; a
few operations per value.

After a flag the gate grows as the extrapolation's error can (the rate changes by at most the
gate per reading: h readings after the last healthy value, gate (1 + 2 + ... + h)), and a value
within it is healthy again, at the mean rate since. A counter outside it is followed again from
the value read only once the values read move on smoothly by themselves (second difference
within the gate, ``counter_restart_after`` readings in a row): a counter that jumped for good (a
wheel that slipped, a crash that stopped it) is followed at the rate of its own readings, while
wrong values drawn anew at every sample (a replaced count) never are, however long they last.
"""

from __future__ import annotations

import math

import numpy as np

from common.streams import Stream
from predictor.service.protocol import Watcher, register_watcher
from predictor.service.settings import ServiceSettings

__all__ = ["StepWatcher"]


@register_watcher("counter")
class StepWatcher(Watcher):
    """Counters such as encoder pulses: the value extrapolated at the last healthy rate; one
    further than ``gate`` (the stream's unit) is failed and replaced by the extrapolation.

    Reads the settings ``counter_gate`` (largest healthy change of the rate between two samples,
    the stream's unit) and ``counter_restart_after`` (smooth readings in a row after which a
    flagged counter is followed from the value read).

    The first value of an episode is taken as read, unconfirmed: until a value agrees with the
    extrapolation from it, one value read that agrees with the one before it (within the gate)
    is enough to follow the counter from there (the start was the wrong one).
    """

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self._low, self._high = self.low.tolist(), self.high.tolist()
        gate = self.gate = settings.counter_gate
        self.restart_after = settings.counter_restart_after
        self._inv2g = 0.5 / gate
        self.reset_history()

    def reset_history(self) -> None:
        n = self.stream.size
        self._last: list[float] | None = None
        """The last healthy value (Python floats: the common case below makes no numpy call)."""
        self._rate = [0.0] * n
        self._raw = [math.nan] * n
        """The last value read, as read (NaN for a missing one)."""
        self._raw2 = [math.nan] * n
        """The one before it."""
        self._smooth = [0] * n
        """Per element, flagged readings in a row that continued the values read before them."""
        self._gap = [0] * n
        """Per element, flagged readings since its last healthy value."""
        self._anchor = [0.0] * n
        """Per element, its last healthy value."""
        self._confirmed = [False] * n
        """Per element, whether a value has agreed with the extrapolation since the episode began."""
        self._running = False

    def observe(self, t_ns, v, invalid):
        if self._last is None:
            start = np.where(invalid, np.minimum(np.maximum(0.0, self.low), self.high), v)
            self._last = start.tolist()
            self._anchor = list(self._last)
            self._raw = np.where(invalid, np.nan, v).tolist()
            return invalid.copy(), start, invalid * 1.0
        if not self._running and invalid is self.nothing:
            # the common case, element by element on Python floats (two values: several times
            # cheaper than numpy calls): every value within the gate of the extrapolation
            values, lasts = v.tolist(), self._last
            guess = [a + b for a, b in zip(lasts, self._rate)]
            gate = self.gate
            if all(abs(x - g) <= gate for x, g in zip(values, guess)):  # NaN fails the comparison
                self._rate = [x - a for x, a in zip(values, lasts)]
                self._last = self._anchor = values
                self._raw2, self._raw = self._raw, values
                self._confirmed = [True] * len(values)
                k = self._inv2g
                return self.nothing, np.array(guess), np.array([min(abs(x - g) * k, 1.0) for x, g in zip(values, guess)])
        return self._slow(v, invalid)

    def _slow(self, v: np.ndarray, invalid: np.ndarray):
        """A value with an element failed or invalid, or read while some element is flagged."""
        gate, values = self.gate, v.tolist()
        bad = invalid.tolist()
        self._last, self._anchor = list(self._last), list(self._anchor)  # the common case shares one list
        failed, expected, score = [], [], []
        running = False
        for i, (x, last, rate, r1, r2) in enumerate(zip(values, self._last, self._rate, self._raw, self._raw2)):
            e = last + rate
            dev = abs(x - e)
            h = self._gap[i] + 1  # readings since the last healthy value
            # the rate changes by at most the gate per reading: h readings on, the counter lies
            # within gate (1 + 2 + ... + h) of the extrapolation
            fail = bad[i] or not dev <= gate * h * (h + 1) / 2  # NaN is far from any expectation
            followed = False
            if bad[i]:
                self._smooth[i] = 0
            elif fail or h > 1:
                if self._confirmed[i]:
                    smooth = abs(x - 2 * r1 + r2) <= gate  # False while either earlier reading is NaN
                    need = self.restart_after
                else:
                    smooth, need = abs(x - r1) <= gate, 1
                self._smooth[i] = self._smooth[i] + 1 if smooth else 0
                if self._smooth[i] >= need:  # the counter moved on by itself: follow it at its own rate
                    fail, followed = False, True
            if fail:
                self._last[i] = e  # the extrapolation carries on at the rate from before
                self._gap[i] += 1
            else:
                # after a gap, the rate of the readings that moved on smoothly, else the mean rate
                # since the last healthy value
                self._last[i], self._rate[i] = x, (x - r1) if followed else (x - self._anchor[i]) / h
                self._anchor[i] = x
                self._confirmed[i] = True
                self._smooth[i] = 0
                self._gap[i] = 0
            running |= fail
            failed.append(fail)
            expected.append(min(max(e, self._low[i]), self._high[i]))
            score.append(1.0 if bad[i] else min(dev * self._inv2g, 1.0))
        self._raw2 = self._raw
        self._raw = [math.nan if b else x for x, b in zip(values, bad)]
        self._running = running
        return np.array(failed), np.array(expected), np.array(score)
