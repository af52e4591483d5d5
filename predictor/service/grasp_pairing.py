"""Grasp verdicts paired with the staged outcomes that a supervisor confirms (learning feedback).

The grasp monitor (:mod:`predictor.service.grasp_monitor`) decides verdicts, one per window with
a class for every problem its phase served; the cell reports each phase's staged outcome on
``arm/grasp``, with its class for every problem it serves (``labels``; an approach's ``label``
is problem 1's). :class:`GraspPairing` keeps both until it can pair them, bounded, and hands
each verdict out once (:meth:`GraspPairing.take`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, Optional

import numpy as np

from common.events import Event
from predictor.service.grasp_problems import no_failure

__all__ = ["GraspPairing", "verdict_classes"]


def verdict_classes(verdict: Event) -> dict[int, Optional[str]]:
    """A verdict's class per problem (its ``verdicts``; a verdict without them, problem 1's
    ``class``)."""
    entries = verdict.data.get("verdicts")
    if entries is None:
        return {1: verdict.data.get("class")}
    return {int(e["problem"]): e.get("class") for e in entries}


class GraspPairing:
    """Verdicts and staged outcomes, paired in order: :attr:`outcomes` holds ``(predicted,
    staged)`` class of every problem-1 outcome, the predicted None where no verdict was of its
    approach (or its verdict had no LP1 class); :attr:`by_problem` the same per problem."""

    def __init__(self) -> None:
        self.by_problem: dict[int, list[tuple[Optional[str], str]]] = {}
        """Per problem, (predicted, staged) class of every outcome labelled for it, in order."""
        self.matched: dict[int, list[bool]] = {}
        """Per problem, whether each of those outcomes was paired with a verdict."""
        self._pending: list[Event] = []
        """Grasp verdicts decided and not yet paired with a staged outcome (feedback)."""
        self._awaiting: list[tuple[int, int, dict[int, str]]] = []
        """Staged outcomes (approach start, outcome time, class per problem) not yet paired."""
        self._undelivered: list[Event] = []
        """Grasp verdicts decided and not yet handed out by :meth:`take`."""

    @property
    def outcomes(self) -> list[tuple[Optional[str], str]]:
        """(predicted, staged) class of every problem-1 outcome, in order."""
        return self.by_problem.get(1, [])

    def collect(self, verdicts: Iterable[Event]) -> None:
        """Verdicts just decided: to be handed out, and to be paired."""
        verdicts = list(verdicts)
        self._undelivered.extend(verdicts)
        self._pending.extend(verdicts)
        del self._pending[:-16]  # bounded: verdicts never confirmed are dropped

    def staged(self, start_ns: int, t_ns: int, labels: Mapping[int, str]) -> None:
        """A staged outcome at ``t_ns`` of the approach (or phase) that started at ``start_ns``
        (-1: unknown), with its class per problem."""
        self._awaiting.append((start_ns, t_ns, dict(labels)))

    def take(self) -> list[Event]:
        """The verdicts collected since the last call."""
        events, self._undelivered = self._undelivered, []
        return events

    def pair(self, since: int | None) -> None:
        """Pair each staged outcome, oldest first, with the verdict whose window started during
        its approach (from the approach's start to the outcome): the service's own onset may
        come a few samples after the robot's, so its verdict may be decided after the outcome
        arrives, and the outcome waits for it while the monitor is collecting a window that
        started at ``since`` (ns; None: none is), or an approach phase still under way will close
        one at its end from ``since`` on (the cell reports an outcome before its phase changes).
        An outcome without a verdict of its approach
        is paired with none; verdicts whose window started before the approach are left
        unpaired. Each problem the outcome is labelled for takes the verdict's class for it."""
        while self._awaiting:
            start, end, labels = self._awaiting[0]
            pending = self._pending
            while pending and pending[0].data.get("window_start_ns", end) < start:
                pending.pop(0)  # from before this approach: no outcome claims it
            if pending and pending[0].data.get("window_start_ns", end) <= end:
                predicted, matched = verdict_classes(pending.pop(0)), True
            elif since is not None and start <= since <= end:
                return  # its verdict is on the way
            else:
                predicted, matched = {}, False
            self._awaiting.pop(0)
            for problem, staged in labels.items():
                self.by_problem.setdefault(problem, []).append((predicted.get(problem), staged))
                self.matched.setdefault(problem, []).append(matched)

    def report(self) -> dict[str, Any]:
        """The service report's entries: ``grasp`` for problem 1, ``{"windows": outcomes,
        "accuracy"}`` with an outcome without a verdict counted as missed (as it always was);
        ``grasp_lp<N>`` for each other problem with outcomes, :meth:`figures`."""
        out: dict[str, Any] = {}
        for problem, pairs in sorted(self.by_problem.items()):
            if not pairs:
                continue
            if problem == 1:
                out["grasp"] = {"windows": len(pairs), "accuracy": float(np.mean([p == t for p, t in pairs]))}
            else:
                out[f"grasp_lp{problem}"] = self.figures(problem)
        return out

    def figures(self, problem: int) -> dict[str, Any]:
        """``{"outcomes", "windows", "accuracy", "recall"}`` of ``problem``'s outcomes: those
        paired with a verdict (``windows``); the accuracy over every outcome, one without a
        verdict read as the problem's no-failure class (the service saw nothing wrong: ``ok`` in
        LP3, ``normal`` elsewhere), a verdict without a class as missed; per staged class, the
        share read right."""
        pairs, matched = self.by_problem.get(problem, []), self.matched.get(problem, [])
        read = [p if m else no_failure(problem) for (p, _), m in zip(pairs, matched)]
        hits = [p == t for p, (_, t) in zip(read, pairs)]
        recall = {c: float(np.mean([h for h, (_, t) in zip(hits, pairs) if t == c]))
                  for c in dict.fromkeys(t for _, t in pairs)}
        return {"outcomes": len(pairs), "windows": sum(matched),
                "accuracy": float(np.mean(hits)) if hits else None, "recall": recall}
