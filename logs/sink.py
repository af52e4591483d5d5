"""Sinks: where every stage of every stream, and every event, goes during a run.

A sink has a lifecycle: :meth:`Sink.open` with the run's metadata, :meth:`Sink.write` for
stream values and :meth:`Sink.event` for events, :meth:`Sink.close` once, with how the run
ended (``completed``, ``stopped`` at its time limit, ``error``, ``interrupted``). The runner
closes the sink in a ``finally``, so a log is closed on an error and on Ctrl-C too.

:class:`DigestSink` fingerprints every record (topic, time, dtype, shape, bytes; an event's
canonical JSON): two runs of one mission and seed give one digest, and any difference in any
stream gives another. The metadata is not digested (it carries package versions), nor are the
scene event and frame poses (:data:`logs.topics.POSES`), which only a logged run records: a run has one digest
whether it is logged or not.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Callable, Protocol

import numpy as np

from common.events import Event
from common.registry import Registry
from common.streams import FAULT_EVENTS, GRASP_EVENTS, MISSION_EVENTS, PREDICTOR_EVENTS
from logs.topics import POSES, SCENE_KIND

__all__ = ["END_STATES", "SINKS", "DigestSink", "NullSink", "RunInfo", "Sink", "StageSink", "TeeSink", "register_sink"]

END_STATES = ("completed", "stopped", "error", "interrupted")
"""How a run can end: every unit done; stopped at its time limit; an exception; Ctrl-C."""


@dataclass(frozen=True)
class RunInfo:
    """What a sink is told when a run opens.

    Attributes:
        mission: the mission's name.
        seed: the mission seed.
        dt_ns: the physics step (ns).
        mission_text: the mission as it was run (YAML, defaults filled in).
        versions: package name -> version of everything that shapes the run.
        extra: anything else worth keeping with the log (JSON-serialisable).
    """

    mission: str
    seed: int
    dt_ns: int
    mission_text: str = ""
    versions: dict[str, str] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)


class Sink(Protocol):
    """Receives every stage of every stream and every event of a run."""

    def open(self, run: RunInfo) -> None:
        """Called once, before the first tick."""
        ...

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        """One value of one stream stage (``agv/ir/observed``) at simulated time ``t_ns``."""
        ...

    def event(self, event: Event) -> None:
        """One event (fault start or end, grasp outcome, verdict, mission step)."""
        ...

    def close(self, status: str) -> None:
        """Called once, at the end, with one of :data:`END_STATES`."""
        ...


class NullSink:
    """Records nothing."""

    def open(self, run: RunInfo) -> None:
        pass

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        pass

    def event(self, event: Event) -> None:
        pass

    def close(self, status: str) -> None:
        pass


SINKS: Registry[Callable[[str | None], Sink]] = Registry("sink")
"""Sinks a mission's ``log:`` section can name: name -> factory taking the section's ``path``."""
SINKS.add("none", lambda path: NullSink())

register_sink = SINKS.register
"""Decorator: register a sink factory (taking the log path, or None) under a name."""


class DigestSink:
    """SHA-256 over every record of a run, in order: the run's fingerprint.

    A value record is its topic, time (8 bytes, little-endian), dtype, shape and bytes; an event
    record is its topic, time and canonical JSON. ``records`` counts both. Each record is one
    update of the hash (the same digest as one update per field: SHA-256 reads a stream).
    """

    def __init__(self) -> None:
        self._hash = hashlib.sha256()
        self._heads: dict[str, tuple] = {}
        """Topic -> (shape, dtype, the record's bytes before its time, after it): made once per topic."""
        self._last: tuple[Event | None, bytes] = (None, b"")
        self.records = 0
        self.events = 0
        self.status: str | None = None

    def open(self, run: RunInfo) -> None:
        pass

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        head = self._heads.get(topic)
        if head is None or head[0] != value.shape or head[1] is not value.dtype:
            if topic == POSES:  # a view of the world drawn only when a log is written
                return
            head = self._heads[topic] = (value.shape, value.dtype, topic.encode() + b"\0",
                                         value.dtype.str.encode() + bytes(value.shape))
        self._hash.update(b"".join((head[2], t_ns.to_bytes(8, "little", signed=True), head[3], value.tobytes())))
        self.records += 1

    def event(self, event: Event) -> None:
        if event.kind == SCENE_KIND and event.topic == MISSION_EVENTS:  # the log's view, see POSES
            return
        data = event.to_json()
        self._last = (event, data)
        self._hash.update(b"".join((event.topic.encode(), b"\1", int(event.t_ns).to_bytes(8, "little", signed=True), data)))
        self.records += 1
        self.events += 1

    def event_json(self, event: Event) -> bytes:
        """The canonical JSON of ``event`` (:meth:`common.events.Event.to_json`): the bytes just
        digested when it is the last event this sink took, so a sink beside it in a tee need
        not encode it again."""
        last, data = self._last
        return data if last is event else event.to_json()

    def close(self, status: str) -> None:
        self.status = status

    def hexdigest(self) -> str:
        """The digest of every record so far (hex)."""
        return self._hash.hexdigest()


class TeeSink:
    """Hands every call to several sinks, in order; every one is closed even if another fails.

    A sink with a ``share_digest(digest)`` method (the MCAP sink) is handed the tee's
    :class:`DigestSink`, whose final digest it records at close."""

    def __init__(self, *sinks: Sink) -> None:
        self.sinks = sinks
        self._writes = tuple(s.write for s in sinks)  # the hot path: bound once
        digest = next((s for s in sinks if isinstance(s, DigestSink)), None)
        if digest is not None:  # a sink that records the run digest need not compute its own
            for s in sinks:
                share = getattr(s, "share_digest", None)
                if share is not None:
                    share(digest)

    def open(self, run: RunInfo) -> None:
        for s in self.sinks:
            s.open(run)

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        for write in self._writes:
            write(topic, t_ns, value)

    def event(self, event: Event) -> None:
        for s in self.sinks:
            s.event(event)

    def close(self, status: str) -> None:
        errors = []
        for s in self.sinks:
            try:
                s.close(status)
            except Exception as exc:  # close the others, then raise the first
                errors.append(exc)
        if errors:
            raise errors[0]


class StageSink:
    """Keeps what a run's detection figures are computed from (:mod:`logs.detection`): the
    ``true``, ``observed`` and ``flags`` stages of some streams with their times, the fault events,
    the grasp outcomes and the predictor's events, as the log records them. It keeps copies and
    changes nothing (the run digest is the same with it or without it).

    Args:
        streams: the stream names whose stages to keep.
    """

    STAGES = ("true", "observed", "flags")

    def __init__(self, streams) -> None:
        self.streams = tuple(streams)
        self._rows: dict[str, list[np.ndarray]] = {f"{s}/{stage}": [] for s in self.streams for stage in self.STAGES}
        self._times: dict[str, list[int]] = {s: [] for s in self.streams}
        self._clock = {f"{s}/true": self._times[s] for s in self.streams}
        """Topic -> the times of its stream: a stream's times are those of its ``true`` stage."""
        self.events: dict[str, list[dict]] = {FAULT_EVENTS: [], GRASP_EVENTS: [], PREDICTOR_EVENTS: []}

    def open(self, run: RunInfo) -> None:
        pass

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        rows = self._rows.get(topic)
        if rows is None:
            return
        rows.append(value.copy() if type(value) is np.ndarray else np.array(value))  # a copy: the caller may reuse its array
        times = self._clock.get(topic)
        if times is not None:
            times.append(int(t_ns))

    def event(self, event: Event) -> None:
        kept = self.events.get(event.topic)
        if kept is not None:
            kept.append(event.as_dict())

    def close(self, status: str) -> None:
        pass

    def stages(self) -> dict[str, dict[str, np.ndarray]]:
        """Per stream with values: ``{"t_ns": (k,), "true", "observed": (k, n) float, "flags": (k, n) bool}``."""
        out = {}
        for s in self.streams:
            t = self._times[s]
            if not t:
                continue
            out[s] = {"t_ns": np.array(t, dtype=np.int64),
                      "true": np.array(self._rows[f"{s}/true"], dtype=float),
                      "observed": np.array(self._rows[f"{s}/observed"], dtype=float),
                      "flags": np.array(self._rows[f"{s}/flags"], dtype=bool)}
        return out
