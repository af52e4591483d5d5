"""The UCI problems a wrench window is classified for, from the skill phase the controller shares.

The arm's controller shares its phase on ``arm/phase`` (:data:`common.streams.PHASE_EVENTS`) at
each phase change, as ``{"phase": "approach" | "transfer" | "place" | "idle", "problems": [...]}``:
the approach to a grasp serves LP1, the transfer of a held part LP2, LP3 (where the part ends
up) and LP5, the approach to the ungrasp position LP4 and LP5, idle none. A window is classified
with the classifier of every problem its phase serves (:class:`ProblemClassifiers`); without a
phase (no sharing, old logs, LP files replayed) it is problem 1's, as the grasp monitor always did.

This module holds the phase's reading (:func:`read_phase`), each problem's classifier, set or
loaded on first use (:class:`Deferred`), and one window's per-problem verdicts.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, Optional

import numpy as np

from common.streams import PHASE_EVENTS
from predictor.datasets import LP_CLASSES
from predictor.service.verdict import ServiceError

__all__ = ["NO_PHASE", "PHASES", "PROBLEM_CLASSES", "Deferred", "ProblemClassifiers", "no_failure", "read_labels",
           "read_phase"]

PHASES: dict[str, tuple[int, ...]] = {"approach": (1,), "transfer": (2, 3, 5), "place": (4, 5), "idle": ()}
"""The problems each skill phase serves (what ``problems`` says when a phase event omits it)."""

NO_PHASE: tuple[int, ...] = (1,)
"""The problems of a window opened before any phase was shared: LP1's, the monitor's own."""

PROBLEM_CLASSES: dict[int, tuple[str, ...]] = {n: LP_CLASSES[f"lp{n}.data"] for n in range(1, 6)}
"""Each problem's classes, as its UCI file spells them."""


def no_failure(problem: int) -> str:
    """The class of ``problem`` that says nothing failed (``ok`` in LP3, ``normal`` elsewhere):
    what a staged outcome whose phase opened no window reads as."""
    return PROBLEM_CLASSES[problem][0]


def read_phase(data: Any) -> tuple[str, tuple[int, ...]]:
    """``(phase, problems)`` of an ``arm/phase`` event's data; ServiceError naming the topic and
    the key for anything else (an unknown phase, problems that are not UCI problem numbers)."""
    if not isinstance(data, Mapping):
        raise ServiceError(f"{PHASE_EVENTS}: expected {{'phase': ..., 'problems': [...]}}, got {type(data).__name__}")
    phase = data.get("phase")
    if phase not in PHASES:
        raise ServiceError(f"{PHASE_EVENTS}: phase {phase!r} is not one of {', '.join(PHASES)}")
    problems = data.get("problems", PHASES[phase])
    if isinstance(problems, (str, bytes)) or not hasattr(problems, "__iter__"):
        raise ServiceError(f"{PHASE_EVENTS}: problems must be a list of problem numbers, got {problems!r}")
    out = []
    for p in problems:
        if isinstance(p, bool) or not isinstance(p, (int, np.integer)) or int(p) not in PROBLEM_CLASSES:
            raise ServiceError(f"{PHASE_EVENTS}: problems: {p!r} is not one of {', '.join(map(str, PROBLEM_CLASSES))}")
        if int(p) not in out:
            out.append(int(p))
    return str(phase), tuple(out)


def read_labels(data: Mapping[str, Any]) -> dict[int, str]:
    """A staged outcome's classes by problem: its ``labels`` (problem -> class; keys numbers or
    their strings, as a log gives them back), else its ``class`` or ``label`` as problem 1's; {}
    for an outcome with neither."""
    labels = data.get("labels")
    if isinstance(labels, Mapping):
        out = {}
        for key, value in labels.items():
            try:
                problem = int(key)
            except (TypeError, ValueError):
                continue
            if problem in PROBLEM_CLASSES and value is not None:
                out[problem] = str(value)
        return out
    staged = data.get("class", data.get("label"))
    return {} if staged is None else {1: str(staged)}


class Deferred:
    """A classifier read on first use: ``load()`` is called once, when a phase first names its
    problem (not on a sample's path), and its result kept.

    Args:
        load: returns the classifier (raises a located error for a file that cannot be used).
        where: what it reads (a file), for messages.
    """

    def __init__(self, load: Callable[[], Any], where: str) -> None:
        self.load, self.where = load, where

    def __repr__(self) -> str:
        return f"Deferred({self.where})"


class ProblemClassifiers:
    """The window classifier of each problem: set, read on first use, or None (no class)."""

    def __init__(self) -> None:
        self._by_problem: dict[int, Any] = {}

    def set(self, problem: int, classifier: Any) -> None:
        """Classify ``problem``'s windows with ``classifier`` (a :class:`Deferred`, or None)."""
        if problem not in PROBLEM_CLASSES:
            raise ServiceError(f"problem {problem!r} is not one of {', '.join(map(str, PROBLEM_CLASSES))}")
        self._by_problem[problem] = classifier

    def peek(self, problem: int) -> Any:
        """The classifier set for ``problem`` as it stands (a :class:`Deferred` not read yet)."""
        return self._by_problem.get(problem)

    def get(self, problem: int) -> Any:
        """``problem``'s classifier, read now if it was deferred; None without one."""
        c = self._by_problem.get(problem)
        if isinstance(c, Deferred):
            c = self._by_problem[problem] = c.load()
        return c

    def verdicts(self, window: np.ndarray, problems: tuple[int, ...]) -> list[dict[str, Any]]:
        """One window's verdict per problem: ``{"problem", "class", "probabilities"}`` (class
        None and no probabilities where the problem has no classifier)."""
        out = []
        for p in problems:
            classifier = self.get(p)
            entry: dict[str, Any] = {"problem": p, "class": None, "probabilities": {}}
            if classifier is not None:
                proba = classifier.predict_proba(window[None])[0]
                classes = list(classifier.classes)
                entry["class"] = classes[int(np.argmax(proba))]
                entry["probabilities"] = {c: float(q) for c, q in zip(classes, proba)}
            out.append(entry)
        return out

    @staticmethod
    def first(entries: list[dict[str, Any]]) -> dict[str, Any]:
        """The verdict a window's top-level fields carry: its first problem's (LP1's without a
        phase, LP2's in a transfer, LP4's in a place); none in an idle phase."""
        return dict(entries[0]) if entries else {"problem": None, "class": None, "probabilities": {}}

