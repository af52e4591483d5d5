"""The ``command`` watcher: a command (``arm/joint_cmd``) against the planner's desired one.

With the desired command shared for the same tick, a value away from it by more than
``command_tolerance`` is failed and the desired one is expected; without it, a constant-velocity
Kalman prediction from the stream's own masked history (:class:`~predictor.service.history.
HistoryWatcher`), gated at ``command_gate`` standard deviations. The wheel commands' watcher
(:mod:`predictor.service.wheel`) builds on it.
"""

from __future__ import annotations

import numpy as np

from common.streams import Stream
from predictor.service.history import HistoryWatcher
from predictor.service.protocol import register_watcher
from predictor.service.settings import ServiceSettings

__all__ = ["CommandWatcher"]


@register_watcher("command")
class CommandWatcher(HistoryWatcher):
    """A command: the shared desired command when there is one for this tick, else the Kalman gate.

    Reads the settings ``command_tolerance`` (largest |observed - desired| still healthy, the
    stream's unit) and ``command_gate``, ``command_q``, ``command_r``, ``command_floor`` (the
    fallback's Kalman gate, see :class:`HistoryWatcher`).
    """

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self.tolerance = settings.command_tolerance
        self.feedback_gain = 0.0
        """The controller's gain on the feedback it closes its loop on (command units per feedback
        unit), where a subclass judges the command through that feedback; 0: the command alone."""
        self.fitted_gate: float | None = None
        """The gate fitted on a dataset of commands (``celltwin service fit --wheel``), kept in the
        model file; None: the settings' gate."""
        self.restart_after = 1  # holding a prediction against a moving command runs away
        self._all = np.ones(self.low.shape, dtype=bool)
        self._stale = False
        self._last = np.zeros(self.low.shape)
        self._expected = self._last
        self._desired: np.ndarray | None = None
        self._desired_list: list[float] = []
        self._desired_t = -1
        self._zeros = np.zeros(self.low.shape)
        self._zeros.flags.writeable = False

    @staticmethod
    def filter_settings(settings: ServiceSettings) -> tuple[float, float, float, float]:
        return settings.command_gate, settings.command_q, settings.command_r, settings.command_floor

    def plan(self, t_ns: int, desired: np.ndarray) -> None:
        d = np.asarray(desired, dtype=float).reshape(-1)
        if d.shape != self.low.shape or not np.isfinite(d).all():
            self._desired = None  # a missing or malformed set-point is no evidence; fall back
            return
        self._desired, self._desired_t, self._desired_list = d, t_ns, d.tolist()
        self._expected = np.minimum(np.maximum(d, self.low), self.high)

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
            if self._stale:  # the filter restarts from the last healthy command it was shown
                self.kf.reset()
                self.kf.update(self._last, self._all)
                self._stale = False
            return self._gate(v, invalid)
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
