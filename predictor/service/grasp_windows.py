"""The grasp monitor's windows: one collected window, its verdict event, and an approach's tail.

A window is either opened by an onset (:class:`~predictor.service.grasp_monitor.GraspMonitor`'s
rule, a backdated contact or a trigger) or, for an approach in which the monitor opened none,
closed at the approach's end (:class:`PhaseTail`): the last ``window`` masked samples of the
approach phase, as the robot records a normal approach's LP window ("the last ``window``
readings before the approach's motion ends", :class:`robots.grasp_skill.MonitoredApproach`).
Both are classified the same way (:func:`verdict`); the verdict of a window closed at a phase's
end says so (``"onset": false`` in its data; a verdict without the key is an onset's).
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

import numpy as np

from common.events import Event
from common.streams import PREDICTOR_EVENTS
from predictor.service.grasp_problems import PHASES, ProblemClassifiers
from predictor.service.window_repair import RepairSettings, judge_window

__all__ = ["PhaseTail", "Window", "completed", "read_window", "verdict"]


class Window(NamedTuple):
    """A window collected and not yet classified, with what its verdict reads of that moment."""

    start_ns: int
    t_ns: int
    """When its first sample came and when it closed (ns): its last sample, or its phase's end."""
    window: np.ndarray
    """The samples as collected (window, 6) counts."""
    phase: str | None
    problems: tuple[int, ...]
    index: int
    classifiers: ProblemClassifiers
    """The classifier of each of its problems when it was completed."""
    repair: RepairSettings | None
    """How it is repaired before it is classified (None: classified as collected)."""
    onset: bool = True
    """Whether an onset opened it (False: it closed at its approach phase's end)."""


def completed(start_ns: int, t_ns: int, samples: np.ndarray, phase: str | None, problems: tuple[int, ...], index: int,
              classifiers: ProblemClassifiers, repair: RepairSettings | None, onset: bool = True) -> Window:
    """A window just completed, with the classifier of each of its problems at this moment (a
    deferred one read now, as a verdict would) and ``repair`` for an approach's window (LP1's
    alone; None otherwise)."""
    now = ProblemClassifiers()
    for p in problems:
        now.set(p, classifiers.get(p))
    repair = repair if problems == PHASES["approach"] else None
    return Window(start_ns, t_ns, samples, phase, problems, index, now, repair, onset)


def verdict(w: Window) -> Event:
    """The event for one collected window: its verdict for every problem its phase serves, the
    first one's at the top level; an approach's window repaired first (:func:`read_window`); a
    window closed at its phase's end marked ``"onset": False``."""
    window = w.window
    if w.repair is not None:
        window = read_window(window, w.repair, w.classifiers.get(1))
    data: dict = {"window_start_ns": int(w.start_ns), "samples": len(window), "index": w.index}
    entries = w.classifiers.verdicts(window, w.problems)
    data.update(ProblemClassifiers.first(entries))
    data.update({"phase": w.phase, "verdicts": entries})
    if not w.onset:
        data["onset"] = False
    return Event(PREDICTOR_EVENTS, w.t_ns, "grasp_verdict", "predictor/service", data)


def read_window(window: np.ndarray, repair: RepairSettings, classifier) -> np.ndarray:
    """The approach window the classifier reads: the repaired one where the repair changed a
    sample and either its evidence of a fault is beyond any healthy window's (``certain``) or the
    classifier is surer of its class on it than on the window as collected (a repair of a
    healthy window's odd sample, which a classifier fitted on healthy windows reads as they come,
    gives way to the window as collected)."""
    judged = judge_window(window, repair)
    repaired = judged.window
    if classifier is None or judged.evidence > repair.certain or np.array_equal(repaired, window):
        return repaired
    sure = classifier.predict_proba(np.stack([repaired, window])).max(axis=1)
    return repaired if sure[0] > sure[1] else window


class PhaseTail:
    """The last ``window`` masked samples of the approach phase under way while the monitor has
    opened no window in it: what is classified when the phase ends.

    :attr:`samples` is a bounded deque of ``(t_ns, (6,) counts)`` during such a phase, None
    otherwise (no phase shared, a phase that does not serve LP1, or a window opened in it).
    """

    def __init__(self, window: int) -> None:
        self.window = window
        self.samples: deque[tuple[int, np.ndarray]] | None = None

    def start(self, problems: tuple[int, ...]) -> None:
        """A phase starts: its tail is kept when it serves LP1 (an approach)."""
        self.samples = deque(maxlen=self.window) if 1 in problems else None

    def opened(self) -> None:
        """A window opened in the phase: its end closes none."""
        self.samples = None

    def clear(self) -> None:
        """Forget the samples so far (a new episode), still watching the phase."""
        if self.samples is not None:
            self.samples.clear()

    def since(self) -> int | None:
        """When the tail's first sample came (ns): the window its phase's end would close starts
        there; None without one."""
        return self.samples[0][0] if self.samples else None

    def close(self) -> tuple[int, np.ndarray] | None:
        """At the phase's end: (its first sample's time ns, (window, 6) counts), or None (no
        tail, or fewer than ``window`` samples: the robot records no window either)."""
        samples, self.samples = self.samples, None
        if samples is None or len(samples) < self.window:
            return None
        return samples[0][0], np.array([v for _, v in samples])
