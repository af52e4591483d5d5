"""Grasp verdicts from the wrist force/torque stream, as the real robot's monitor gave them.

The monitor takes a baseline of the wrench when it arms (the mean of its first
``baseline_samples`` samples, 3, then fixed, as the real robot took F0, T0 at the start of a
motion). The first later sample whose force deviates from it by more than ``onset_counts``
(the norm of the Fx, Fy, Fz deviation) or whose torque deviates by more than ``torque_counts``
starts a window: the rule of the real robot's monitor (:class:`robots.grasp_skill.DetectorConfig`,
20 counts, 3.3 N, and 30 counts, 0.5 N·m). The window collects ``window`` samples at the stream's period (the
onset sample first, as in the UCI LP files: 15 samples, 21 ms apart), is classified by a window
classifier (:mod:`predictor.window`, any kind) and becomes a ``grasp_verdict`` event with the
class and the probabilities. After a window the monitor waits for the wrench to stay within the
thresholds of its baseline for ``settle`` samples, then arms again with a new baseline.

Where the service also sees the arm's joint commands, a motion that starts from rest (the command
moves after staying the same for ``still`` control periods) arms the monitor at once, its
baseline from the samples that follow: the real robot took F0, T0 at the start of each motion,
and a baseline taken while the arm rested between two approaches can lie a few counts off it
(after the arm was put at a new start, or the previous approach's contact relaxed).

An onset can also be given from outside (:meth:`GraspMonitor.trigger`), for windows whose onset
the real robot's monitor already chose (replaying the LP files).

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
        onset_counts: force deviation (norm) from the baseline that starts a window (counts).
        torque_counts: torque deviation (norm) from the baseline that starts a window (counts).
        window: samples per window.
        settle: quiet samples before the monitor arms again.
        baseline_samples: samples the baseline averages over when the monitor arms.
        still: control periods an arm joint command must stay the same before a change of it
            counts as a motion starting from rest (:meth:`command`).
    """

    def __init__(self, stream: Stream, onset_counts: float = 20.0, window: int = 15, settle: int = 10,
                 baseline_samples: int = 3, torque_counts: float = 30.0, still: int = 3) -> None:
        super().__init__(stream)
        self.onset_counts, self.window_len, self.settle, self.baseline_samples = onset_counts, window, settle, baseline_samples
        self.torque_counts, self.still = torque_counts, still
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
        self._command: list[float] | None = None
        self._still = 0

    def collecting_since(self) -> int | None:
        """When the window being collected started (ns), or None if none is."""
        return None if self.collecting is None else self.start_ns

    def command(self, t_ns: int, command: np.ndarray) -> None:
        """The arm's joint command for ``t_ns`` (masked), seen before the wrench samples it moves:
        a command that moves after staying the same for ``still`` periods starts a motion from
        rest, and the monitor arms with a new baseline from the next samples (unless it is
        collecting a window)."""
        c = command.tolist()
        if c == self._command:
            self._still += 1
            return
        if self._still >= self.still and self.collecting is None:
            self.armed, self.baseline, self.quiet = True, None, []
        self._command, self._still = c, 0

    def trigger(self, t_ns: int) -> None:
        """Start a window with the next sample (an onset chosen outside the service)."""
        self.collecting, self.start_ns = [], t_ns

    def observe(self, t_ns, v, invalid):
        failed = invalid.copy()
        masked = np.where(invalid, self.last_good, v)
        self.last_good = masked
        if self.collecting is not None:
            self._collect(t_ns, masked)
        elif self.baseline is None:  # arming: the baseline is the mean of the first quiet samples
            self.quiet.append(masked.copy())
            if len(self.quiet) >= self.baseline_samples:
                self.baseline = np.mean(self.quiet, axis=0)
        else:
            dev = masked - self.baseline
            if float(dev[:3] @ dev[:3]) > self.onset_counts**2 or float(dev[3:] @ dev[3:]) > self.torque_counts**2:
                if self.armed:
                    self.collecting, self.start_ns = [], t_ns
                    self._collect(t_ns, masked)
                self.calm = 0
            elif not self.armed:
                self.calm += 1
                if self.calm >= self.settle:  # settled after a window: take a new baseline
                    self.armed, self.baseline, self.quiet = True, None, []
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
