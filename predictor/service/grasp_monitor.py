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

The sample that completes a window only stores it (with its phase, its problems, the classifiers
and the repair's settings of that moment): the window is repaired and classified when the events
are taken (:meth:`GraspMonitor.take_events`, which the Twin calls after the tick's sensors, or a
staged outcome's feedback), off the wrench's ``observe``; the event is the same (its time is
the completing sample's), in the same order.

Where the service also sees the arm's joint commands, a motion that starts from rest (the command
moves after staying the same for ``still`` control periods) arms the monitor at once, its
baseline from the samples that follow: the real robot took F0, T0 at the start of each motion,
and a baseline taken while the arm rested between two approaches can lie a few counts off it
(after the arm was put at a new start, or the previous approach's contact relaxed).

An onset can also be given from outside (:meth:`GraspMonitor.trigger`), for windows whose onset
the real robot's monitor already chose (replaying the LP files).

Behind the wrench watcher (:mod:`predictor.service.wrench`) the monitor reads the masked wrench:
the watcher's guesses (replaced samples) take no part in an arming baseline unless
``grasp_baseline_guesses`` of them come before its readings (a fault covering the stream as a
motion starts: the baseline is then the guesses', not a contact's first readings); a contact the
watcher finds only after failing its first readings hands them over (:meth:`GraspMonitor.backdate`),
so that its window opens where it began; and a fault the feedback finds in the readings that set
the watcher's offsets makes the monitor take its baseline anew (:meth:`GraspMonitor.rebase`).

Where the controller shares its skill phase (``arm/phase``, :mod:`predictor.service.grasp_problems`),
a window is classified for every UCI problem the phase current at its onset serves (approach:
LP1; transfer: LP2, LP3 and LP5; place: LP4 and LP5), each with that problem's classifier; a
phase change starts a motion, so the monitor arms with a new baseline, as at a motion from rest.
Without a phase a window is LP1's, as always. The verdict is one ``grasp_verdict`` event per
window: ``verdicts``, one ``{"problem", "class", "probabilities"}`` per problem served, and at
the top level ``phase`` (None without one) and its first problem's ``problem``, ``class`` and
``probabilities`` (LP1's without a phase, so every reader of LP1 verdicts reads them as before).

An approach phase (one serving LP1) in which the monitor opened no window gets a window all the
same when the phase ends: its last ``window`` masked samples, as the robot records a normal
approach's LP window (the last readings before the approach's motion ends), repaired and
classified as any approach window; its verdict, at the phase change, carries ``"onset": False``
(:mod:`predictor.service.grasp_windows`). So every approach of an arm that shares its phase gets
a verdict with a class. Without a shared phase no window closes at a phase's end.

The staged outcomes a supervisor confirms (the event topic ``arm/grasp``) are this watcher's
learning feedback: each is paired with the verdict of its approach
(:class:`~predictor.service.grasp_pairing.GraspPairing`), and the service's report gets a
``grasp`` entry with the accuracy of the paired LP1 verdicts and, for an outcome labelled for
other problems (its ``labels``), a ``grasp_lp<N>`` entry per problem.

A window of an approach is judged whole before it is classified
(:mod:`predictor.service.window_repair`): runs of samples that break a channel's shape, and that
no contact explains, are repaired from the sound samples around them; the values the monitor
passed on while the window filled stay as they were, only the classifier's input is repaired. The
classifier reads the repaired window where the repair's evidence of a fault is beyond any healthy
window's, or else where it is surer of its class there than on the window as collected: a
classifier fitted on healthy windows reads a healthy window's odd sample as it came, and the
repair would take that away.

The wrench values themselves are only checked for being finite and in range (contact makes the
force jump by design, so a history gate would flag every grasp); a bad sample is replaced by
the last good one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Optional

import numpy as np

from common.devices import LP_RULE
from common.events import Event
from common.streams import GRASP_EVENTS, JOINT_CMD, PHASE_EVENTS, Stream
from predictor.service.grasp_pairing import GraspPairing
from predictor.service.grasp_problems import NO_PHASE, PROBLEM_CLASSES, ProblemClassifiers, read_labels, read_phase
from predictor.service.protocol import Listener, Watcher, register_watcher
from predictor.service.settings import ServiceSettings
from predictor.service.grasp_windows import PhaseTail, Window, completed, verdict
from predictor.service.window_repair import RepairSettings

__all__ = ["GraspMonitor"]


@register_watcher("grasp")
class GraspMonitor(Watcher):
    """The ``arm/wrench`` watcher: bad-sample masking, onset detection, windows and verdicts.

    From the settings: ``onset_counts`` and ``torque_counts``, the force and torque deviations
    (norms, counts) from the baseline that start a window; ``grasp_settle``, quiet samples before
    the monitor arms again; ``grasp_still``, control periods an arm joint command must stay the
    same before a change of it counts as a motion starting from rest (:meth:`command`). From the
    real robot's rule (:data:`common.devices.LP_RULE`): samples per window, and samples the
    baseline averages over when the monitor arms.
    """

    listens = (JOINT_CMD.name,)
    feedback_topics = (GRASP_EVENTS,)
    plan_topics = (PHASE_EVENTS,)
    classifies_windows = True
    problems = tuple(PROBLEM_CLASSES)

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self.onset_counts, self.torque_counts = settings.onset_counts, settings.torque_counts
        self.window_len, self.baseline_samples = LP_RULE.window, LP_RULE.baseline_samples
        self.settle, self.still = settings.grasp_settle, settings.grasp_still
        self.guesses_max = settings.grasp_baseline_guesses
        self.classifiers = ProblemClassifiers()
        """The window classifier of each problem (LP1's is :attr:`classifier`)."""
        self.phase: str | None = None
        """The skill phase last shared (None: none was)."""
        self.phase_problems: tuple[int, ...] = NO_PHASE
        """The problems it serves: those a window opened now is classified for."""
        self._windows: list[Window] = []
        """Windows collected and not yet classified (:meth:`_decide`)."""
        self._events: list[Event] = []
        self.verdicts = 0
        """Windows collected so far (each one's verdict carries its number, ``index``)."""
        self.pairing = GraspPairing()
        self.repair: RepairSettings | None = RepairSettings()
        """How a full window of an approach (LP1's: no phase shared, or the approach phase) is
        judged whole and repaired before it is classified (:mod:`predictor.service.window_repair`);
        None: it is classified as collected. The windows of the other phases are classified as
        collected (the repair's thresholds are set on approach windows)."""
        self.tail = PhaseTail(self.window_len)
        """The approach phase's last samples while it has opened no window (its end closes one)."""
        self._zero = np.zeros(stream.size)
        self._baseline: list[float] = []
        self.reset_history()

    # windows ---------------------------------------------------------------------------------
    @property
    def classifier(self):
        """Problem 1's :class:`predictor.window.WindowClassifier`, or None (its windows are reported
        without a class); set with :meth:`set_classifier`."""
        return self.classifiers.get(1)

    def set_classifier(self, classifier: Any, problem: int = 1) -> None:
        """Classify ``problem``'s windows with ``classifier`` (or a
        :class:`~predictor.service.grasp_problems.Deferred` read when a phase first names it)."""
        self.classifiers.set(problem, classifier)

    def share(self, topic: str, t_ns: int, data: Any) -> None:
        """The arm's skill phase (``arm/phase``): the windows opened from now are classified for
        its problems (each one's classifier read now if it was deferred), and the monitor arms
        with a new baseline unless it is collecting a window (a phase starts a motion). An
        approach phase (one serving LP1) that ends here without a window of its own closes one
        now: its last ``window`` samples (:class:`~predictor.service.grasp_windows.PhaseTail`),
        classified as any window, its verdict at ``t_ns`` marked ``"onset": False``."""
        phase, problems = read_phase(data)
        for p in problems:
            self.classifiers.get(p)
        closed = self.tail.close()
        if closed is not None:
            self.verdicts += 1
            self._windows.append(self._window(closed[0], t_ns, closed[1], self.phase, self.phase_problems, False))
        self.phase, self.phase_problems = phase, problems
        self.tail.start(problems)
        if self.collecting is None:
            self.armed, self.baseline, self.quiet, self.guesses = True, None, [], []

    @property
    def outcomes(self) -> list[tuple[Optional[str], str]]:
        """(predicted, staged) class of every grasp window with feedback, in order."""
        return self.pairing.outcomes

    # wiring and feedback ---------------------------------------------------------------------
    def connect(self, stream: str) -> Listener | None:
        """The arm's joint commands are registered: a motion from rest arms the monitor."""
        return self.command

    def feedback(self, topic: str, t_ns: int, data: Mapping[str, Any]) -> None:
        """A staged outcome (its ``labels`` per problem, or its ``label`` or ``class``, problem
        1's; and ``start_ns``, when its approach started): paired with the verdict of a window
        that started since (:class:`GraspPairing`)."""
        labels = read_labels(data)
        if not labels:
            return
        start = data.get("start_ns")
        self.pairing.staged(-1 if start is None else int(start), int(t_ns), labels)
        # a verdict decided on this very sample counts too: the Twin takes events after the
        # unit's feedback
        self._collect_verdicts()

    def take_events(self) -> list[Event]:
        """Grasp verdicts decided since the last call."""
        self._collect_verdicts()
        return self.pairing.take()

    @property
    def events(self) -> list[Event]:
        """Verdicts decided and not yet collected by the pairing (the windows collected are
        classified now, :meth:`_decide`)."""
        self._decide()
        return self._events

    def _collect_verdicts(self) -> None:
        self._decide()
        verdicts, self._events = self._events, []
        self.pairing.collect(verdicts)
        self.pairing.pair(self.collecting_since() if self.collecting is not None else self.tail.since())

    def report(self) -> dict[str, Any]:
        """``grasp``: LP1's paired outcomes and their accuracy (an outcome without a verdict
        counts as missed), as the monitor always reported it; ``grasp_lp<N>`` for every other
        problem with outcomes (:meth:`GraspPairing.figures`)."""
        return self.pairing.report()

    def reset_history(self) -> None:
        self.last_good = np.zeros(self.stream.size)
        self.baseline = None
        self.quiet: list[np.ndarray] = []
        self.guesses: list[np.ndarray] = []
        self.collecting: list[np.ndarray] | None = None
        self.start_ns = 0
        self.window_phase, self.window_problems = self.phase, self.phase_problems
        self.calm = self.settle
        self.armed = True
        self._command: list[float] | None = None
        self._still = 0
        self.tail.clear()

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
            self.armed, self.baseline, self.quiet, self.guesses = True, None, [], []
        self._command, self._still = c, 0

    def trigger(self, t_ns: int) -> None:
        """Start a window with the next sample (an onset chosen outside the service)."""
        self._open(t_ns)

    def _open(self, t_ns: int) -> None:
        self.collecting, self.start_ns = [], t_ns
        self.window_phase, self.window_problems = self.phase, self.phase_problems
        self.tail.opened()

    def observe(self, t_ns, v, invalid, replaced: bool = False):
        """``replaced``: the watcher in front of the monitor replaced channels of ``v`` (its guess,
        not a reading), or cannot vouch for it; such a sample takes no part in an arming baseline
        (unless ``grasp_baseline_guesses`` of them came before its readings)."""
        if invalid is self.nothing:  # nothing to mask: the value is its own (the service's identity test)
            failed = self.nothing
            masked = v.copy()
        else:
            failed = invalid.copy()
            masked = np.where(invalid, self.last_good, v)
        self.watch(t_ns, masked, None, replaced)
        return failed, masked, (self._zero if failed is self.nothing else failed.astype(float))

    def watch(self, t_ns: int, masked: np.ndarray, x: list[float] | None = None, replaced: bool = False) -> None:
        """The monitor's step on a masked sample (6,) counts, which it may keep (a copy of its
        own: the watcher in front hands its copy over); ``x``: the same values as a list, or None."""
        self.last_good = masked
        tail = self.tail.samples
        if tail is not None:
            tail.append((t_ns, masked))
        if self.collecting is not None:
            self._collect(t_ns, masked)
        elif self.baseline is None:  # arming: the baseline is the mean of the first quiet samples
            if not replaced:
                self.quiet.append(masked.copy())
            else:
                self.guesses.append(masked.copy())
                if len(self.guesses) >= self.guesses_max and len(self.quiet) < self.baseline_samples:
                    self.quiet = self.guesses[-self.baseline_samples:]
            if len(self.quiet) >= self.baseline_samples:
                self.baseline = np.mean(self.quiet, axis=0)
                self._baseline = self.baseline.tolist()
        else:
            # the deviations on Python floats (six values: cheaper than numpy calls), inline (the hot path)
            x, b = masked.tolist() if x is None else x, self._baseline
            f0, f1, f2, t0, t1, t2 = x[0] - b[0], x[1] - b[1], x[2] - b[2], x[3] - b[3], x[4] - b[4], x[5] - b[5]
            if f0 * f0 + f1 * f1 + f2 * f2 > self.onset_counts**2 or t0 * t0 + t1 * t1 + t2 * t2 > self.torque_counts**2:
                if self.armed and self.phase_problems:  # an idle phase yields no window
                    self._open(t_ns)
                    self._collect(t_ns, masked)
                self.calm = 0
            elif not self.armed:
                self.calm += 1
                if self.calm >= self.settle:  # settled after a window: take a new baseline
                    self.armed, self.baseline, self.quiet, self.guesses = True, None, [], []

    def backdate(self, samples: list[tuple[int, list[float]]]) -> None:
        """Readings the watcher failed and now finds to be a contact's first (ns, counts, in
        order, the sample before the present one last): a fault covered the contact's start. With
        the monitor armed and no window open, the first of them that departs from the baseline
        opens the window, the rest follow in it, as they would have had they passed."""
        if self.collecting is not None or self.baseline is None or not self.armed or not self.phase_problems:
            return
        for t_ns, x in samples:
            if self.collecting is not None:
                self._collect(t_ns, np.array(x))
            elif departs(x, self._baseline, self.onset_counts, self.torque_counts):
                self._open(t_ns)
                self._collect(t_ns, np.array(x))

    def rebase(self) -> None:
        """The watcher in front found a fault in readings it passed unjudged: an armed monitor
        with no window open takes its baseline anew."""
        if self.collecting is None and self.armed:
            self.baseline, self.quiet, self.guesses = None, [], []

    def _collect(self, t_ns: int, masked: np.ndarray) -> None:
        self.collecting.append(masked.copy())
        if len(self.collecting) < self.window_len:
            return
        self.verdicts += 1
        self._windows.append(self._window(self.start_ns, t_ns, np.array(self.collecting), self.window_phase,
                                          self.window_problems))
        self.collecting = None
        self.armed, self.calm = False, 0

    def _window(self, start_ns: int, t_ns: int, samples: np.ndarray, phase: str | None, problems: tuple[int, ...],
                onset: bool = True) -> Window:
        """A window just completed, numbered :attr:`verdicts` (:func:`~predictor.service.grasp_windows.completed`)."""
        return completed(start_ns, t_ns, samples, phase, problems, self.verdicts, self.classifiers, self.repair, onset)

    def _decide(self) -> None:
        """The verdicts of the windows collected since the last call, in order."""
        while self._windows:
            self._events.append(verdict(self._windows.pop(0)))


def departs(x: list[float], b: list[float], force: float, torque: float) -> bool:
    """Whether a sample (six floats) departs from the baseline ``b`` by more than ``force`` or
    ``torque`` counts (as :meth:`GraspMonitor.watch` tests it inline)."""
    f0, f1, f2, t0, t1, t2 = x[0] - b[0], x[1] - b[1], x[2] - b[2], x[3] - b[3], x[4] - b[4], x[5] - b[5]
    return f0 * f0 + f1 * f1 + f2 * f2 > force**2 or t0 * t0 + t1 * t1 + t2 * t2 > torque**2
