"""Per-stream detectors: what the service runs for one stream on every value.

A watcher answers ``observe(t_ns, value, invalid) -> (failed, expected, score)`` for one
value of its stream (``invalid``: NaN, infinite or outside the valid range, already flagged by
the service), may be told the planner's desired command (``plan``) and learns from feedback
(``learn``) after the value was masked. ``step()`` is a learning step, called every K feedback
values, off the hot path. ``state()``/``load()`` give and take its named arrays.

* :class:`CommandWatcher` — commands (``agv/wheel_cmd``, ``arm/joint_cmd``): with the desired
  command shared for the same tick, a value away from it by more than ``tolerance`` is failed
  and the desired one is expected; without it, a constant-velocity Kalman prediction from the
  stream's own masked history (for the wheels, of the command plus the controller's gain times
  the encoder counts), gated at ``gate`` standard deviations.
* :class:`HistoryWatcher` — the Kalman gate on its own, for any stream.
* :class:`StepWatcher` — counters (``agv/encoders``): the next value extrapolated from the last
  two healthy ones (a constant rate), gated at a fixed step; a few operations per value.
"""

from __future__ import annotations

import numpy as np

from common.streams import Stream
from predictor.service.kalman import ConstantVelocity

__all__ = ["CommandWatcher", "HistoryWatcher", "StepWatcher", "Watcher", "none_failed"]

_NONE_FAILED: dict[int, np.ndarray] = {}


def none_failed(size: int) -> np.ndarray:
    """The shared read-only all-False mask of ``size`` elements.

    The service passes it as ``invalid`` when every element is valid, and a watcher returns it
    as ``failed`` when it flags nothing: the service then tells a healthy value by identity and
    skips the masking (the hot path's common case, without a numpy call).
    """
    mask = _NONE_FAILED.get(size)
    if mask is None:
        mask = _NONE_FAILED[size] = np.zeros(size, dtype=bool)
        mask.flags.writeable = False
    return mask


class Watcher:
    """Base: no learning, no state; subclasses implement :meth:`observe`."""

    def __init__(self, stream: Stream) -> None:
        self.stream = stream
        low, high = stream.bounds
        self.low, self.high = low.reshape(-1), high.reshape(-1)
        self.nothing = none_failed(stream.size)
        """``failed`` of a value with no element flagged (see :func:`none_failed`)."""

    def observe(self, t_ns: int, v: np.ndarray, invalid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def plan(self, t_ns: int, desired: np.ndarray) -> None:
        pass

    def learn(self, t_ns: int, failed: np.ndarray, kind: np.ndarray) -> None:
        pass

    def step(self) -> None:
        pass

    def state(self, prefix: str) -> dict[str, np.ndarray]:
        return {}

    def load(self, arrays, prefix: str) -> None:
        pass


class HistoryWatcher(Watcher):
    """Kalman-gated expectation from the stream's own masked history.

    Args:
        stream: the catalogue entry.
        gate: standard deviations of the innovation beyond which a value is failed.
        q: white-noise acceleration variance of the filter (unit²/s³).
        r: measurement variance (unit²).
        floor: an absolute margin added to the gate (unit), so a filter that has settled to a
            tiny variance does not flag rounding.
    """

    def __init__(self, stream: Stream, gate: float = 8.0, q: float = 1e4, r: float = 1.0, floor: float = 2.0) -> None:
        super().__init__(stream)
        self.gate, self.floor = gate, floor
        self.kf = ConstantVelocity(stream.size, stream.period_ms * 1e-3, q, r)
        self.restart_after = 4
        """Consecutive flags after which an element's filter restarts from the value it reads
        (a filter that lost the signal would otherwise flag every value after)."""
        self.run = np.zeros(stream.size)
        self.reanchor = False
        """At a restart, follow the value read at the filter's rate (True) instead of starting the
        filter afresh from the next value (False)."""

    def observe(self, t_ns, v, invalid):
        return self._gate(v, invalid, 0.0)

    def _gate(self, v: np.ndarray, invalid: np.ndarray, offset: np.ndarray | float):
        """The Kalman gate on ``v + offset`` (the filter runs on the sum); the expected value is
        the prediction less the offset, within the stream's range."""
        kf = self.kf
        x, s = kf.predict()
        started = kf.started
        z = v + offset
        dev = np.abs(z - x)
        with np.errstate(invalid="ignore"):
            failed = invalid | (started & (dev > self.gate * np.sqrt(s) + self.floor))
        expected = np.where(started, x - offset, np.where(invalid, 0.5 * (self.low + self.high), v))
        expected = np.clip(expected, self.low, self.high)
        kf.update(np.where(failed, expected + offset, z), ~failed)
        self.run = np.where(failed, self.run + 1, 0)
        lost = (self.run >= self.restart_after) & ~invalid
        if lost.any():
            if self.reanchor:  # follow the value read from here, at the rate the filter had
                kf.x = np.where(lost, z, kf.x)
            else:
                kf.started = kf.started & ~lost
            self.run[lost] = 0
        with np.errstate(invalid="ignore"):
            score = np.where(invalid, 1.0, np.minimum(1.0, dev / (self.gate * np.sqrt(s) + self.floor) * 0.5))
        return failed, expected, np.where(np.isfinite(score), score, 1.0)


class CommandWatcher(HistoryWatcher):
    """A command: the shared desired command when there is one for this tick, else the Kalman gate.

    Without the desired command, once :meth:`close_loop` is called the gate runs on the command
    plus a gain times the feedback the controller closes its loop on (:meth:`feedback`, the
    latest masked value of that stream). For a proportional controller, ``command = plan_term -
    gain * feedback``, so the sum follows the plan alone: it stays smooth when a disturbance
    makes the controller command a hard catch-up, where the command itself jumps.

    Args:
        stream: the catalogue entry.
        tolerance: largest |observed - desired| still healthy (the stream's unit).
        gate, q, r, floor: the fallback's Kalman gate (see :class:`HistoryWatcher`).
    """

    def __init__(self, stream: Stream, tolerance: float = 1e-6, gate: float = 6.0, q: float = 1e7, r: float = 0.25,
                 floor: float = 1.0) -> None:
        super().__init__(stream, gate=gate, q=q, r=r, floor=floor)
        self.tolerance = tolerance
        self.feedback_gain = 0.0
        self._feedback: np.ndarray | float = 0.0
        self.fitted_gate: float | None = None
        """The gate fitted on a dataset of commands (``celltwin service fit --wheel``), kept in the
        model file; None: the settings' gate."""
        self.restart_after = 1  # in closed loop, holding a prediction against a moving command runs away
        self._all = np.ones(self.low.shape, dtype=bool)
        self._stale = False
        self._last = np.zeros(self.low.shape)
        self._expected = self._last
        self._desired: np.ndarray | None = None
        self._desired_list: list[float] = []
        self._desired_t = -1
        self._zeros = np.zeros(self.low.shape)
        self._zeros.flags.writeable = False

    def plan(self, t_ns: int, desired: np.ndarray) -> None:
        d = np.asarray(desired, dtype=float).reshape(-1)
        if d.shape != self.low.shape or not np.isfinite(d).all():
            self._desired = None  # a missing or malformed set-point is no evidence; fall back
            return
        self._desired, self._desired_t, self._desired_list = d, t_ns, d.tolist()
        self._expected = np.minimum(np.maximum(d, self.low), self.high)

    def close_loop(self, gain: float, gate: float, q: float) -> None:
        """Gate the command plus ``gain`` times the feedback (command units per feedback unit),
        at ``gate`` deviations of a filter with white-noise acceleration ``q``, instead of the
        command alone. After a flag the filter then follows the value read at the rate it had
        (the plan's rate is still good evidence), where on the command alone it restarts from the
        next value (the command may have jumped for good)."""
        self.feedback_gain, self.gate, self.reanchor = gain, gate, True
        kf = self.kf
        self.kf = ConstantVelocity(kf.n, kf.dt, q, kf.r)

    def feedback(self, t_ns: int, value: np.ndarray) -> None:
        """The feedback the controller's next command is computed from (its masked value; kept
        as it is, the product taken only when the fallback needs it)."""
        self._feedback = value

    def reset_history(self) -> None:
        """A new episode: the feedback starts again."""
        self._feedback = 0.0

    def state(self, prefix: str) -> dict[str, np.ndarray]:
        return {} if self.fitted_gate is None else {prefix + "fitted_gate": np.array([self.fitted_gate])}

    def load(self, arrays, prefix: str) -> None:
        if prefix + "fitted_gate" not in arrays:  # none fitted (or a file from before it was kept)
            return
        gate = np.asarray(arrays[prefix + "fitted_gate"], dtype=float).reshape(-1)
        if gate.shape != (1,) or not (np.isfinite(gate[0]) and gate[0] > 0):
            raise ValueError(f"{prefix}fitted_gate: expected one positive number, got {gate.tolist()}")
        self.fitted_gate = float(gate[0])
        if self.feedback_gain == 0:  # fitted on the command alone: not the gate of the sum
            self.gate = self.fitted_gate

    def observe(self, t_ns, v, invalid):
        d = self._desired
        if d is None or self._desired_t != t_ns:
            offset = self.feedback_gain * self._feedback
            if self._stale:  # the filter restarts from the last healthy command it was shown
                self.kf.reset()
                self.kf.update(self._last + offset, self._all)
                self._stale = False
            return self._gate(v, invalid, offset)
        self._desired = None
        # The desired command itself may lie outside the valid range (the robot clips it): a
        # command equal to it is healthy; the masked value is the desired one, clipped.
        expected = self._last = self._expected
        self._stale = True
        tolerance = self.tolerance
        if all(abs(x - y) <= tolerance for x, y in zip(v.tolist(), self._desired_list)):  # NaN fails it
            return self.nothing, expected, self._zeros
        failed = ~(np.abs(v - d) <= tolerance)
        return failed, expected, failed * 1.0


class StepWatcher(Watcher):
    """Counters such as encoder pulses: the value extrapolated at the last healthy rate; one
    further than ``gate`` (the stream's unit) is failed and replaced by the extrapolation.

    Args:
        stream: the catalogue entry.
        gate: largest healthy change of the rate between two samples (the stream's unit).
        restart_after: consecutive flags after which the extrapolation restarts from the value read.
    """

    def __init__(self, stream: Stream, gate: float = 60.0, restart_after: int = 4) -> None:
        super().__init__(stream)
        self.gate, self.restart_after = gate, restart_after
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
