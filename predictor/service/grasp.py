"""Grasp verdicts from the wrist force/torque stream, as the real robot's monitor gave them.

The monitor keeps a baseline of the force (the mean of the quiet samples before an onset); the
first sample whose force differs from it by more than ``onset_counts`` in any of Fx, Fy, Fz
starts a window, which collects ``window`` samples at the stream's period (the onset sample
first, as in the UCI LP files: 15 samples, 21 ms apart), is classified by a window classifier
(:mod:`predictor.window`, any kind) and becomes a ``grasp_verdict`` event with the class and
the probabilities. After a window the monitor waits for the force to settle back within the
threshold for ``settle`` samples before it arms again. An onset can also be given from outside
(:meth:`GraspMonitor.trigger`), for windows whose onset the real robot's monitor already chose
(replaying the LP files).

The wrench values themselves are only checked for being finite and in range (contact makes the
force jump by design, so a history gate would flag every grasp); a bad sample is replaced by
the last good one.
"""

from __future__ import annotations

import numpy as np

from common.events import Event
from common.streams import PREDICTOR_EVENTS, Stream
from predictor.service.watchers import Watcher

__all__ = ["GraspMonitor"]


class GraspMonitor(Watcher):
    """The ``arm/wrench`` watcher: bad-sample masking, onset detection, windows and verdicts.

    Args:
        stream: the catalogue entry.
        onset_counts: force deviation from the baseline that starts a window (counts).
        window: samples per window.
        settle: quiet samples before the monitor arms again.
        baseline_samples: quiet samples the baseline averages over.
    """

    def __init__(self, stream: Stream, onset_counts: float = 30.0, window: int = 15, settle: int = 10,
                 baseline_samples: int = 20) -> None:
        super().__init__(stream)
        self.onset_counts, self.window_len, self.settle, self.baseline_samples = onset_counts, window, settle, baseline_samples
        self.classifier = None
        """A :class:`predictor.window.WindowClassifier`, or None (windows are reported without a class)."""
        self.events: list[Event] = []
        self.verdicts = 0
        self.reset_history()

    def reset_history(self) -> None:
        self.last_good = np.zeros(self.stream.size)
        self.baseline = None
        self.quiet: list[np.ndarray] = []
        self.collecting: list[np.ndarray] | None = None
        self.start_ns = 0
        self.calm = self.settle
        self.armed = True

    def trigger(self, t_ns: int) -> None:
        """Start a window with the next sample (an onset chosen outside the service)."""
        self.collecting, self.start_ns = [], t_ns

    def observe(self, t_ns, v, invalid):
        failed = invalid.copy()
        masked = np.where(invalid, self.last_good, v)
        self.last_good = masked
        if self.collecting is not None:
            self._collect(t_ns, masked)
        else:
            force = masked[:3]
            if self.baseline is None:
                self.baseline = force.copy()
            deviation = np.abs(force - self.baseline).max()
            if self.armed and deviation > self.onset_counts:
                self.collecting, self.start_ns = [], t_ns
                self._collect(t_ns, masked)
            elif deviation <= self.onset_counts:
                self.calm += 1
                if self.calm >= self.settle:
                    self.armed = True
                self.quiet.append(force.copy())
                if len(self.quiet) > self.baseline_samples:
                    self.quiet.pop(0)
                self.baseline = np.mean(self.quiet, axis=0)
            else:
                self.calm = 0
        return failed, masked, failed.astype(float)

    def _collect(self, t_ns: int, masked: np.ndarray) -> None:
        self.collecting.append(masked.copy())
        if len(self.collecting) < self.window_len:
            return
        window = np.array(self.collecting)
        self.collecting = None
        self.armed, self.calm = False, 0
        self.events.append(self.verdict(self.start_ns, t_ns, window))

    def verdict(self, start_ns: int, t_ns: int, window: np.ndarray) -> Event:
        """The event for one collected window ((window, 6) counts)."""
        self.verdicts += 1
        data: dict = {"window_start_ns": int(start_ns), "samples": len(window), "index": self.verdicts}
        if self.classifier is not None:
            proba = self.classifier.predict_proba(window[None])[0]
            classes = list(self.classifier.classes)
            data.update({"class": classes[int(np.argmax(proba))],
                         "probabilities": {c: float(p) for c, p in zip(classes, proba)}})
        else:
            data.update({"class": None, "probabilities": {}})
        return Event(PREDICTOR_EVENTS, t_ns, "grasp_verdict", "predictor/service", data)

    def take_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out
