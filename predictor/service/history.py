"""The ``history`` watcher, for any stream: a constant-velocity Kalman prediction from the
stream's own masked history, gated at a number of the innovation's standard deviations."""

from __future__ import annotations

import numpy as np

from common.streams import Stream
from predictor.service.kalman import ConstantVelocity
from predictor.service.protocol import Watcher, register_watcher
from predictor.service.settings import ServiceSettings

__all__ = ["HistoryWatcher"]


@register_watcher("history")
class HistoryWatcher(Watcher):
    """Kalman-gated expectation from the stream's own masked history.

    Attributes (from the settings ``history_*``): ``gate``, standard deviations of the innovation
    beyond which a value is failed; ``floor``, an absolute margin added to the gate (unit), so a
    filter that has settled to a tiny variance does not flag rounding; the filter's white-noise
    acceleration variance ``q`` (unit²/s³) and measurement variance ``r`` (unit²).
    """

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        gate, q, r, floor = self.filter_settings(settings)
        self.gate, self.floor = gate, floor
        self.kf = ConstantVelocity(stream.size, stream.period_ms * 1e-3, q, r)
        self.restart_after = 4
        """Consecutive flags after which an element's filter restarts from the value it reads
        (a filter that lost the signal would otherwise flag every value after)."""
        self.run = np.zeros(stream.size)

    @staticmethod
    def filter_settings(settings: ServiceSettings) -> tuple[float, float, float, float]:
        """``(gate, q, r, floor)`` of this watcher's filter, from the settings."""
        return settings.history_gate, settings.history_q, settings.history_r, settings.history_floor

    def reset_history(self) -> None:
        """A new episode: the filter starts again from the next value."""
        self.kf.reset()

    def observe(self, t_ns, v, invalid):
        return self._gate(v, invalid)

    def _gate(self, v: np.ndarray, invalid: np.ndarray):
        """The Kalman gate on ``v``; the expected value is the prediction, within the stream's range."""
        kf = self.kf
        x, s = kf.predict()
        started = kf.started
        dev = np.abs(v - x)
        with np.errstate(invalid="ignore"):
            failed = invalid | (started & (dev > self.gate * np.sqrt(s) + self.floor))
        expected = np.where(started, x, np.where(invalid, 0.5 * (self.low + self.high), v))
        expected = np.clip(expected, self.low, self.high)
        kf.update(np.where(failed, expected, v), ~failed)
        self.run = np.where(failed, self.run + 1, 0)
        lost = (self.run >= self.restart_after) & ~invalid
        if lost.any():  # the filter lost the signal: it restarts from the next value
            kf.started = kf.started & ~lost
            self.run[lost] = 0
        with np.errstate(invalid="ignore"):
            score = np.where(invalid, 1.0, np.minimum(1.0, dev / (self.gate * np.sqrt(s) + self.floor) * 0.5))
        return failed, expected, np.where(np.isfinite(score), score, 1.0)
