"""The ``counter`` watcher: counters such as the encoder pulses (``agv/encoders``), the next
value extrapolated from the last two healthy ones (a constant rate), gated at a fixed step; a
few operations per value."""

from __future__ import annotations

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
    the stream's unit) and ``counter_restart_after`` (consecutive flags after which the
    extrapolation restarts from the value read).
    """

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        gate = self.gate = settings.counter_gate
        self.restart_after = settings.counter_restart_after
        self._inv2g = 0.5 / gate
        self.reset_history()

    def reset_history(self) -> None:
        self._last: list[float] | None = None
        """The last healthy value (Python floats: the common case below makes no numpy call)."""
        self._rate = [0.0] * self.stream.size
        self.run = np.zeros(self.stream.size)
        self._running = False

    def observe(self, t_ns, v, invalid):
        if self._last is None:
            start = np.where(invalid, np.minimum(np.maximum(0.0, self.low), self.high), v)
            self._last = start.tolist()
            return invalid.copy(), start, invalid * 1.0
        if not self._running and invalid is self.nothing:
            # the common case, element by element on Python floats (two values: several times
            # cheaper than numpy calls): every value within the gate of the extrapolation
            values, lasts = v.tolist(), self._last
            guess = [a + b for a, b in zip(lasts, self._rate)]
            gate = self.gate
            if all(abs(x - g) <= gate for x, g in zip(values, guess)):  # NaN fails the comparison
                self._rate = [x - a for x, a in zip(values, lasts)]
                self._last = values
                k = self._inv2g
                return self.nothing, np.array(guess), np.array([min(abs(x - g) * k, 1.0) for x, g in zip(values, guess)])
        last, rate = np.array(self._last), np.array(self._rate)
        expected = last + rate
        dev = np.abs(v - expected)
        failed = ~(dev <= self.gate)  # NaN and out-of-range values are far from any expectation
        if failed.any() or invalid.any():
            failed |= invalid
            self._running = True
            self.run = np.where(failed, self.run + 1, 0)
            lost = (self.run >= self.restart_after) & ~invalid
            if lost.any():  # the counter moved on for good: follow it
                failed = failed & ~lost
                self.run[lost] = 0
            healthy = np.where(failed, expected, v)
            # a value taken after a restart keeps the rate from before: the step from the
            # extrapolation to it is the jump the counter made, not its rate
            rate = np.where(failed | lost, rate, healthy - last)
            expected = np.minimum(np.maximum(expected, self.low), self.high)
        else:
            if self._running:
                self.run[:] = 0
                self._running = False
            healthy = v
            rate = v - last
        self._last, self._rate = healthy.tolist(), rate.tolist()
        return failed, expected, np.fmin(dev * self._inv2g, 1.0)
