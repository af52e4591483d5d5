"""The watcher protocol: what the service runs for one stream, and the registry that names them.

A watcher is built as ``WATCHERS[name](stream, settings)`` (the catalogue entry and the
service's :class:`~predictor.service.settings.ServiceSettings`) and answers, for one value of its
stream, ``observe(t_ns, value, invalid) -> (failed, expected, score)`` (``invalid``: NaN,
infinite or outside the valid range, already flagged by the service). Around that:

* ``plan(t_ns, desired)``: the planner's desired command, shared before the fault layer;
* ``expect(t_ns, expected, std)``: an expected value from outside the service (checked by the
  service for shape and finiteness); a watcher that takes none raises ServiceError;
* ``learn(t_ns, failed, kind)``: feedback for the last value, after it was masked; ``step()``
  is a learning step, off the hot path;
* ``reset_history()``: forget recent values (a new episode), keep what was learned;
* ``take_events()``: the events decided since the last call (grasp verdicts);
* ``state(prefix) -> {name: array}`` and ``load(arrays, prefix)``: what it learned, as named
  arrays;
* ``report() -> {key: figures}``: entries of its own for the service's report, beside the
  per-stream tallies the service keeps.

Two declarations let the service wire watchers together without knowing any stream:

* :attr:`Watcher.listens`: the streams whose *masked* values this watcher wants to hear. When
  one of them is registered, the service calls :meth:`Watcher.connect` with its name, and calls
  what that returns with every masked value of that stream, right after its verdict;
* :attr:`Watcher.feedback_topics`: the event topics whose learning feedback this watcher takes
  (:meth:`Watcher.feedback`), such as the staged grasp outcomes;
* :attr:`Watcher.plan_topics`: the topics of :data:`PLAN_TOPICS` whose word from the planner
  this watcher takes (:meth:`Watcher.share`), such as the arm's skill phase.

A watcher that classifies windows declares :attr:`Watcher.classifies_windows` and implements
``set_classifier``, ``classifier``, ``trigger`` and ``outcomes``; the service routes
:meth:`~predictor.service.core.PredictorService.set_classifier` and
:meth:`~predictor.service.core.PredictorService.trigger_window` to it.

A new watcher is a module with a class registered under a stable name
(``@register_watcher("name")``); a stream picks it by its catalogue entry's ``watcher``, or a
mission by ``ServiceSettings.watchers``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from common.events import Event
from common.registry import Registry
from common.streams import PHASE_EVENTS, Stream
from predictor.service.verdict import ServiceError

if TYPE_CHECKING:  # the settings module imports nothing of this one; the name is for annotations
    from predictor.service.settings import ServiceSettings

__all__ = ["Listener", "PLAN_TOPICS", "WATCHERS", "Watcher", "none_failed", "register_watcher"]

PLAN_TOPICS: tuple[str, ...] = (PHASE_EVENTS,)
"""Topics a planner shares through the service's ``plan`` beside the desired commands (event
data, not stream values): the arm's skill phase. A service with no watcher that takes one
ignores it."""

Listener = Callable[[int, np.ndarray], None]
"""What a watcher hears another stream with: ``(t_ns, masked value)``."""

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
    """The protocol, with the defaults of a watcher that learns nothing and hears nothing;
    subclasses implement :meth:`observe`.

    Args:
        stream: the catalogue entry.
        settings: the service's settings.
    """

    listens: tuple[str, ...] = ()
    """Streams whose masked values this watcher hears (see :meth:`connect`)."""
    feedback_topics: tuple[str, ...] = ()
    """Event topics whose learning feedback this watcher takes (see :meth:`feedback`)."""
    plan_topics: tuple[str, ...] = ()
    """Topics of :data:`PLAN_TOPICS` this watcher takes from the planner (see :meth:`share`)."""
    classifies_windows: bool = False
    """Whether this watcher classifies windows of its stream with a settable classifier."""
    problems: tuple[int, ...] = (1,)
    """The UCI problems whose windows it classifies, if it does (``set_classifier(c, problem)``
    for those other than 1)."""

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        self.stream = stream
        low, high = stream.bounds
        self.low, self.high = low.reshape(-1), high.reshape(-1)
        self.nothing = none_failed(stream.size)
        """``failed`` of a value with no element flagged (see :func:`none_failed`)."""

    # the hot path ----------------------------------------------------------------------------
    def observe(self, t_ns: int, v: np.ndarray, invalid: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(failed, expected, score)`` of value ``v`` (flat, the stream's unit) at ``t_ns``."""
        raise NotImplementedError

    def plan(self, t_ns: int, desired: np.ndarray) -> None:
        """The planner's desired value for ``t_ns`` (a command's); ignored by default."""

    def share(self, topic: str, t_ns: int, data: Any) -> None:
        """The planner's word on a topic of :attr:`plan_topics` at ``t_ns`` (the event's data)."""

    def expect(self, t_ns: int, expected: np.ndarray, std: np.ndarray) -> None:
        """An expected value for the next observe at ``t_ns`` with its error's deviation (flat,
        checked by the service); a watcher that takes none raises ServiceError."""
        raise ServiceError(f"{self.stream.name}: its detector takes no outside expectation")

    # wiring ----------------------------------------------------------------------------------
    def connect(self, stream: str) -> Listener | None:
        """Called once a stream of :attr:`listens` is registered with the service: what to call
        with each of that stream's masked values, or None to hear nothing of it."""
        return None

    def feedback(self, topic: str, t_ns: int, data: Mapping[str, Any]) -> None:
        """Learning feedback on an event topic of :attr:`feedback_topics` (the event's data)."""

    # learning --------------------------------------------------------------------------------
    def learn(self, t_ns: int, failed: np.ndarray, kind: np.ndarray) -> None:
        """Feedback for the last value: which elements were failed, and each one's fault kind."""

    def step(self) -> None:
        """A learning step (off the hot path)."""

    def reset_history(self) -> None:
        """Forget recent values (a new episode); keep what was learned."""

    def take_events(self) -> Sequence[Event]:
        """Events decided since the last call."""
        return ()

    def report(self) -> dict[str, Any]:
        """Entries of this watcher's own for the service's report (none by default)."""
        return {}

    # windows ---------------------------------------------------------------------------------
    def set_classifier(self, classifier: Any) -> None:
        """Classify windows with ``classifier`` (None: windows without a class)."""
        raise ServiceError(f"{self.stream.name}: its detector classifies no windows")

    def trigger(self, t_ns: int) -> None:
        """Start a window with the next value (an onset chosen outside the service)."""
        raise ServiceError(f"{self.stream.name}: its detector classifies no windows")

    # state -----------------------------------------------------------------------------------
    def state(self, prefix: str) -> dict[str, np.ndarray]:
        """What it learned, as arrays named ``prefix + name``."""
        return {}

    def load(self, arrays: Mapping[str, np.ndarray], prefix: str) -> None:
        """Take back what :meth:`state` gave (KeyError for a missing array, ValueError for one
        that does not fit)."""


WATCHERS: Registry[Callable[[Stream, "ServiceSettings"], Watcher]] = Registry("watcher")
"""Watcher classes by stable name (a catalogue entry's ``watcher``)."""

register_watcher = WATCHERS.register
"""Decorator: ``@register_watcher("ir")`` registers a watcher class under its name."""
