"""Fault occurrences from a log's fault events: each ``fault_start`` paired with its own ``fault_end``.

An occurrence without its end is *open* when the run ended while it was under way, or *end
lost* in a recovered copy whose damaged chunks held fault events after its start (the end may
be among them): the two are told apart by the spans of the fault events lost, which
``logs recover`` records.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Optional, Sequence

from common.events import Event

__all__ = ["FaultOccurrence", "describe_faults", "pair_faults"]


def describe_faults(occurrences: int, specs: int | None, by_kind: dict[str, int] | None = None,
                    open_at_end: int = 0, end_lost: int = 0) -> str:
    """Fault counts in one vocabulary: *occurrences* (a start and its end; a recurring fault
    has several) of *fault specs* (the mission's ``faults:`` entries), optionally by kind; how
    many were open at the end of the run, and how many lost their end in a damaged chunk."""
    text = f"{occurrences} occurrence{'s' * (occurrences != 1)}"
    if specs is not None:
        text += f" of {specs} fault spec{'s' * (specs != 1)}"
    if open_at_end:
        text += f", {open_at_end} open at the end"
    if end_lost:
        text += f", {end_lost} whose end was lost in a damaged chunk"
    if by_kind:
        text += " (by kind: " + ", ".join(f"{k} {n}" for k, n in sorted(by_kind.items())) + ")"
    return text


@dataclass(frozen=True)
class FaultOccurrence:
    """One occurrence of a fault, from its ``fault_start`` event to its own ``fault_end``.

    Attributes:
        name: the fault spec's name (the events' source, ``<fault>:<stream>:<position>`` by default).
        kind: the fault model's registry name.
        stream: the stream it acted on.
        occurrence: its number among the spec's occurrences (1, 2, ...).
        start_ns, end_ns: its first sample and its end (simulated ns); ``end_ns`` is the log's
            last time for an occurrence still open when the run ended, and the start of the
            first lost span after its start for one whose end was lost.
        open: True if it had not ended when the log closed.
        indices: the elements it failed.
        failed_values: values it failed, from its end event (None without it).
        end_lost: True if its end is not in the log and fault events after its start were lost
            (a recovered copy of a damaged file): it may have ended in the lost span.
    """

    name: str
    kind: str
    stream: str
    occurrence: int
    start_ns: int
    end_ns: int
    open: bool
    indices: tuple[int, ...]
    failed_values: Optional[int] = None
    end_lost: bool = False


def pair_faults(events: Iterable[Event], end_ns: int,
                lost: Sequence[Sequence[int]] = ()) -> list[FaultOccurrence]:
    """Pair every ``fault_start`` with its own ``fault_end`` (same source and occurrence number;
    in events without occurrence numbers, the next end of the same source); one without its end
    is open until ``end_ns``, unless a span of ``lost`` fault events (``[t0, t1]`` ns) ends at or
    after its start: then its end was lost there. Sorted by stream, then start time, then name."""
    open_: dict[str, dict[Any, Event]] = {}
    starts: dict[str, int] = {}
    out: list[FaultOccurrence] = []

    def occurrence(start: Event, end: Optional[Event]) -> FaultOccurrence:
        d = start.data
        after = [int(t0) for t0, t1 in lost if int(t1) >= start.t_ns]
        end_lost = end is None and bool(after)
        stop = end.t_ns if end is not None else min(after) if end_lost else end_ns
        return FaultOccurrence(start.source, str(d.get("fault", "?")), str(d.get("stream", "?")),
                               int(d.get("occurrence", 0) or 0), start.t_ns, max(stop, start.t_ns),
                               end is None and not end_lost, tuple(int(i) for i in d.get("indices", ())),
                               None if end is None else end.data.get("failed_values"), end_lost)

    for e in sorted(events, key=lambda e: e.t_ns):
        if e.kind == "fault_start":
            starts[e.source] = starts.get(e.source, 0) + 1
            open_.setdefault(e.source, {})[e.data.get("occurrence", ("start", starts[e.source]))] = e
        elif e.kind == "fault_end":
            pending = open_.get(e.source)
            if not pending:
                continue  # an end without its start (a recovered log that lost it)
            key = e.data.get("occurrence")
            start = pending.pop(key if key in pending else next(iter(pending)))
            out.append(occurrence(start, e))
    out += [occurrence(start, None) for pending in open_.values() for start in pending.values()]
    return sorted(out, key=lambda o: (o.stream, o.start_ns, o.name))
