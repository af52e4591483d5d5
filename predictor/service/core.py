"""The predictor service: one object that watches every stream, flags failed values, replaces
them with expected ones, classifies grasps and learns while the cell runs.

:class:`PredictorService` registers streams from the catalogue (:mod:`common.streams`) and
answers ``observe(stream, t_ns, values) -> Verdict`` for one value of one stream. It is also the
Twin's masker (``mask``, ``take_events``, ``plan``, ``feedback``), registered as ``service`` in
:data:`predictor.maskers.MASKERS`, so a mission chooses it with
``predictor: {masker: service, mode: off | flag | mask}``.

Bad input never crashes it: NaN, infinities and values outside the stream's valid range are
flagged and masked; a value of the wrong shape, a non-numeric value or a stream that is unknown
or not registered is a :class:`~predictor.service.verdict.ServiceError` naming the stream; any
other well-formed call gets a verdict. Learning is prequential: a value is judged first, then
the feedback for it (``learn``/``feedback``) is stored, and a learning step runs every
``learn_every`` feedback values, outside ``observe``. Memory is bounded (fixed buffers), and so
is the work per observe (fixed-size arrays, no growing history).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Optional

import numpy as np

from common.events import Event
from common.streams import CATALOGUE, StreamError
from common.streams import stream as catalogue_stream
from predictor.service import watchers as _builtin  # noqa: F401  (registers the built-in watchers)
from predictor.service.protocol import PLAN_TOPICS, WATCHERS, Listener, Watcher, none_failed
from predictor.service.settings import ServiceSettings
from predictor.service.verdict import ServiceError, Verdict

__all__ = ["PredictorService", "ServiceSettings"]

_FLOAT = np.dtype(float)

_verdict = tuple.__new__
"""A :class:`Verdict` made from its six fields in order, without the named tuple's own
``__new__`` (a Python function: one call less per observe)."""


class _Tally:
    """Prequential counts of one stream: verdicts judged against the feedback that followed."""

    __slots__ = ("tp", "fp", "fn", "tn", "curve", "_window")

    def __init__(self) -> None:
        self.tp = self.fp = self.fn = self.tn = 0
        self.curve: list[tuple[int, float]] = []
        """(t_ns, per-value accuracy over the last 200 feedback values) every 200 values."""
        self._window = [0, 0]

    def add(self, t_ns: int, flags: np.ndarray, truth: np.ndarray) -> None:
        tp = int((flags & truth).sum())
        fp = int((flags & ~truth).sum())
        fn = int((~flags & truth).sum())
        self.tp += tp
        self.fp += fp
        self.fn += fn
        self.tn += truth.size - tp - fp - fn
        self._window[0] += truth.size - fp - fn
        self._window[1] += 1
        if self._window[1] >= 200:
            self.curve.append((t_ns, self._window[0] / (self._window[1] * truth.size)))
            self._window = [0, 0]

    def as_dict(self) -> dict[str, Any]:
        pos, neg = self.tp + self.fn, self.fp + self.tn
        return {"tp": self.tp, "fp": self.fp, "fn": self.fn, "tn": self.tn,
                "recall": self.tp / pos if pos else None, "false_alarm": self.fp / neg if neg else None}


class _Slot:
    """A registered stream: its watcher and its checks, looked up once per observe."""

    __slots__ = ("name", "watcher", "low", "high", "low_list", "high_list", "all_valid", "mid", "shape", "last_flags",
                 "tally", "listeners")

    def __init__(self, name: str, watcher: Watcher) -> None:
        s = catalogue_stream(name)
        self.name, self.watcher = name, watcher
        low, high = s.bounds
        self.low, self.high = low.reshape(-1), high.reshape(-1)
        self.low_list, self.high_list = self.low.tolist(), self.high.tolist()
        self.all_valid = none_failed(self.low.size)  # the "invalid" mask of every valid value, shared
        self.mid = 0.5 * (self.low + self.high)
        self.shape = s.shape
        self.last_flags: np.ndarray | None = None
        self.tally = _Tally()
        self.listeners: tuple[Listener, ...] = ()
        """Called with every masked value: the watchers of other streams that listen to this one."""


class PredictorService:
    """Flags and masks failed values of every registered stream; classifies grasps; learns online.

    Each stream is watched by the watcher its catalogue entry names (``Stream.watcher``, or the
    settings' ``watchers``), built from :data:`~predictor.service.protocol.WATCHERS`. The service
    checks every value, keeps the prequential tallies and wires the watchers together as they
    declare (a watcher's ``listens`` and ``feedback_topics``); it knows no stream itself.

    Args:
        settings: a :class:`ServiceSettings` (or the dict of one); default settings if None.
    """

    def __init__(self, settings: ServiceSettings | Mapping[str, Any] | None = None) -> None:
        if settings is None:
            settings = ServiceSettings()
        elif not isinstance(settings, ServiceSettings):
            settings = ServiceSettings.model_validate(dict(settings))
        self.settings = settings
        self._slots: dict[str, _Slot] = {}
        self._topics: dict[str, list[Watcher]] = {}
        """Per event topic, the watchers that take its learning feedback."""
        self._plan_topics: dict[str, list[Watcher]] = {topic: [] for topic in PLAN_TOPICS}
        """Per topic a planner shares (the arm's phase), the watchers that take it."""
        for name in settings.streams:
            self.register(name)

    # registration ------------------------------------------------------------------------------
    def register(self, name: str) -> Watcher:
        """Watch stream ``name`` (a catalogue name) with its watcher; returns the watcher."""
        try:
            s = catalogue_stream(name)
        except StreamError as exc:
            raise ServiceError(str(exc)) from None
        if name in self._slots:
            raise ServiceError(f"stream {name!r} is registered twice")
        kind = self.settings.watchers.get(name, s.watcher)
        try:
            factory = WATCHERS[WATCHERS.require(kind)]
        except ValueError as exc:
            raise ServiceError(f"{name}: {exc}") from None
        watcher = factory(s, self.settings)
        self._slots[name] = _Slot(name, watcher)
        for topic in watcher.feedback_topics:
            self._topics.setdefault(topic, []).append(watcher)
        for topic in watcher.plan_topics:
            self._plan_topics.setdefault(topic, []).append(watcher)
        # the declared links: this watcher to the streams it listens to, others' to this one
        for source in watcher.listens:
            if source in self._slots and source != name:
                self._connect(watcher, source)
        for other in self._slots.values():
            if other.name != name and name in other.watcher.listens:
                self._connect(other.watcher, name)
        return watcher

    def _connect(self, watcher: Watcher, source: str) -> None:
        listener = watcher.connect(source)
        if listener is not None:
            slot = self._slots[source]
            slot.listeners = (*slot.listeners, listener)

    @property
    def streams(self) -> tuple[str, ...]:
        """Registered streams."""
        return tuple(self._slots)

    def watcher(self, name: str) -> Watcher:
        """The watcher of a registered stream."""
        return self._slot(name).watcher

    def _slot(self, name: str) -> _Slot:
        slot = self._slots.get(name)
        if slot is None:
            if name not in CATALOGUE:
                raise ServiceError(f"unknown stream {name!r}; streams: {', '.join(CATALOGUE)}")
            raise ServiceError(f"stream {name!r} is not registered with this service (registered: {', '.join(self._slots)})")
        return slot

    # windows -----------------------------------------------------------------------------------
    def _windows(self, stream: str | None) -> Watcher:
        """The watcher that classifies windows: of ``stream``, or the one registered."""
        if stream is not None:
            return self._slot(stream).watcher
        found = [slot.watcher for slot in self._slots.values() if slot.watcher.classifies_windows]
        if len(found) != 1:
            which = ", ".join(w.stream.name for w in found) or "none"
            raise ServiceError(f"no single registered stream classifies windows (streams that do: {which}); name one")
        return found[0]

    @property
    def window_streams(self) -> tuple[str, ...]:
        """The registered streams whose watcher classifies windows."""
        return tuple(name for name, slot in self._slots.items() if slot.watcher.classifies_windows)

    def set_classifier(self, classifier: Any, stream: str | None = None, problem: int = 1) -> None:
        """Classify windows with ``classifier`` (a :class:`predictor.window.WindowClassifier`, or
        None), on ``stream``'s watcher or the one registered watcher that classifies windows:
        the windows of UCI problem ``problem`` (1, the approach to a grasp: every window opened
        without a phase shared; others where the watcher classifies per problem)."""
        watcher = self._windows(stream)
        if problem == 1:
            watcher.set_classifier(classifier)
        elif problem in watcher.problems:
            watcher.set_classifier(classifier, problem)
        else:
            raise ServiceError(f"{watcher.stream.name}: its watcher classifies no windows of problem {problem!r}")

    def _window_watcher(self) -> Watcher | None:
        """The one registered watcher that classifies windows; None without one (or with several)."""
        found = [slot.watcher for slot in self._slots.values() if slot.watcher.classifies_windows]
        return found[0] if len(found) == 1 else None

    @property
    def classifier(self) -> Any:
        """The window classifier of the one watcher that classifies windows; None if it has none
        or no registered watcher classifies windows."""
        watcher = self._window_watcher()
        return None if watcher is None else watcher.classifier

    @property
    def outcomes(self) -> list[tuple[Optional[str], str]]:
        """(predicted, staged) class of every window with feedback, in order (of the one watcher
        that classifies windows; empty without one)."""
        watcher = self._window_watcher()
        return [] if watcher is None else watcher.outcomes

    def trigger_window(self, t_ns: int, stream: str | None = None) -> None:
        """Start a window with the next value (an onset chosen outside), on ``stream`` or the one
        registered stream whose watcher classifies windows."""
        self._windows(stream).trigger(t_ns)

    # the hot path ------------------------------------------------------------------------------
    def observe(self, stream: str, t_ns: int, values) -> Verdict:
        """The verdict on one value of ``stream`` at simulated time ``t_ns`` (ns).

        ``values``: the stream's shape, in its unit; NaN, infinities and out-of-range elements
        are flagged and masked. A wrong shape, a non-numeric value or an unknown stream is a
        ServiceError naming the stream.
        """
        slot = self._slots.get(stream)
        if slot is None:
            slot = self._slot(stream)
        try:  # a float array as it comes (the common case, without a numpy call), else converted
            v = values if type(values) is np.ndarray and values.dtype is _FLOAT else np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise ServiceError(f"{stream}: a value must be {slot.shape} numbers, got {type(values).__name__}") from None
        if v.shape != slot.shape:
            raise ServiceError(f"{stream}: expected shape {slot.shape}, got {v.shape}")
        # the range check on Python floats (a few values: cheaper than numpy calls); NaN fails it
        for x, lo, hi in zip(v.tolist() if v.ndim == 1 else v.ravel().tolist(), slot.low_list, slot.high_list):
            if not lo <= x <= hi:
                invalid = ~((v >= slot.low) & (v <= slot.high))
                failed, expected, score = slot.watcher.observe(t_ns, v, invalid)
                # keep the promise: finite and in range, whatever a detector let through
                masked = np.where(failed, expected, v)
                masked = np.clip(np.where(np.isfinite(masked), masked, slot.mid), slot.low, slot.high)
                break
        else:  # every value valid
            failed, expected, score = slot.watcher.observe(t_ns, v, slot.all_valid)
            # nothing flagged (the watcher returned the shared empty mask): the value is its own mask
            masked = v if failed is slot.all_valid else np.where(failed, expected, v)
        slot.last_flags = failed
        for listener in slot.listeners:
            listener(t_ns, masked)
        return _verdict(Verdict, (stream, t_ns, failed, masked, expected, score))

    def plan(self, stream: str, t_ns: int, desired) -> None:
        """The planner's desired command for ``t_ns``, shared before the fault layer; or, on a
        topic of :data:`~predictor.service.protocol.PLAN_TOPICS` (the arm's skill phase), its
        data, handed to the watchers that take it (none: ignored)."""
        takers = self._plan_topics.get(stream)
        if takers is not None:
            for watcher in takers:
                watcher.share(stream, t_ns, desired)
            return
        self._slot(stream).watcher.plan(t_ns, desired)

    def expect(self, stream: str, t_ns: int, expected, std=0.0) -> None:
        """An expected value for the next observe at ``t_ns`` from outside the service (the IR
        reading predicted from a pose estimate and the map), with its error's deviation."""
        watcher = self._slot(stream).watcher
        size = watcher.stream.size
        try:
            e = np.asarray(expected, dtype=float).reshape(-1)
            s = np.asarray(std, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ServiceError(f"{stream}: expectation: not numbers ({exc})") from None
        if e.shape != (size,) or s.shape not in ((), (size,)):
            raise ServiceError(f"{stream}: expectation: expected {size} values and one std or {size}, "
                               f"got {e.shape[0]} and {s.shape or 'one'}")
        if not (np.isfinite(e).all() and np.isfinite(s).all() and (s >= 0).all()):
            raise ServiceError(f"{stream}: expectation: values must be finite and std non-negative")
        watcher.expect(t_ns, e, s)

    def reset_history(self) -> None:
        """Forget recent values of every stream (a new episode); keep what was learned."""
        for slot in self._slots.values():
            slot.watcher.reset_history()
            slot.last_flags = None

    # learning ----------------------------------------------------------------------------------
    def learn(self, stream: str, t_ns: int, failed, kind=None) -> None:
        """Feedback for the last value of ``stream``: which elements were failed (bool, its shape)
        and, optionally, the fault kind of each. Judged against the verdict first (prequential)."""
        slot = self._slot(stream)
        truth = np.asarray(failed, dtype=bool)
        if truth.shape != slot.shape:
            raise ServiceError(f"{stream}: feedback expected shape {slot.shape}, got {truth.shape}")
        if slot.last_flags is not None:
            slot.tally.add(t_ns, slot.last_flags, truth)
        slot.watcher.learn(t_ns, truth, np.zeros(slot.shape, dtype=int) if kind is None else np.asarray(kind))

    def feedback(self, topic: str, t_ns: int, truth: Mapping[str, Any]) -> None:
        """The Twin's learning feedback: a stream's ``{"failed", "kind"}``, or an event's data on
        a topic some watcher takes (the staged grasp outcomes), handed to those watchers."""
        takers = self._topics.get(topic)
        if takers is not None:
            for watcher in takers:
                watcher.feedback(topic, t_ns, truth)
            return
        if topic in self._slots:
            self.learn(topic, t_ns, truth["failed"], truth.get("kind"))

    def report(self) -> dict[str, Any]:
        """Prequential figures so far: per stream, the flags judged against the feedback."""
        out: dict[str, Any] = {name: slot.tally.as_dict() for name, slot in self._slots.items()}
        for slot in self._slots.values():
            out.update(slot.watcher.report())
        return out

    def curve(self, stream: str) -> list[tuple[int, float]]:
        """The prequential per-value accuracy curve of ``stream`` (t_ns, accuracy)."""
        return list(self._slot(stream).tally.curve)

    # the Twin's masker -------------------------------------------------------------------------
    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(masked, flags)`` of one value (the Twin's Masker); unregistered streams pass unflagged."""
        if stream not in self._slots:
            return value, np.zeros(np.shape(value), dtype=bool)
        v = self.observe(stream, t_ns, value)
        return v.masked, v.failed

    def take_events(self) -> Sequence[Event]:
        """Events the watchers decided since the last call (grasp verdicts, on ``predictor/events``)."""
        events: list[Event] = []
        for slot in self._slots.values():
            events.extend(slot.watcher.take_events())
        return events
