"""Replaying a log through a masker: where a predictor's verdicts differ from the recorded ones.

:func:`replay` reads every catalogue stream's ``/observed`` values from a log and hands them to
a masker (any object with the Twin's ``mask``, ``plan``, ``expect`` and ``take_events``; see
``cell.twin.Masker``) in the order the Twin did: by log time, and at one time the sensor
readings (taken after the physics step that ends there) before the commands (sent before the
next one). With ``share_desired`` (the Twin's ``predictor.share_desired``), each command's
``/true`` value, the planner's desired command, goes to ``plan`` just before its observed value
goes to ``mask``, and each change of the arm's skill phase (:data:`~common.streams.PHASE_EVENTS`)
goes to ``plan`` after the sensor readings and before the commands of its time, as the Twin
shares it; a sensor reading whose expected value the run recorded (``/expected`` and
``/expected_std``, a localised AGV's IR ring) has it handed to ``expect`` first. The replayed flags are compared element by element with the recorded
``/flags``, and the events the masker gives with those on :data:`common.streams.PREDICTOR_EVENTS`.

The replay gives the masker no learning feedback (``feedback``): a run that had
``predictor.learn`` on learned from the fault layer's ground truth, which the log does not
hold value by value, so its flags can differ after the masker's first learning step;
:func:`recorded_predictor` reads what the run's masker was from the log's ``mission.yaml``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence

import numpy as np

from common.events import Event
from common.streams import CATALOGUE, PHASE_EVENTS, PREDICTOR_EVENTS, Stream
from logs.reader import LogError, LogFile

__all__ = ["Difference", "EventDifference", "Replay", "ReplayMasker", "StreamTally", "recorded_predictor", "replay"]


class ReplayMasker(Protocol):
    """What :func:`replay` needs of a masker (the Twin's Masker, without the feedback)."""

    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def plan(self, stream: str, t_ns: int, desired: np.ndarray) -> None: ...

    def expect(self, stream: str, t_ns: int, expected: np.ndarray, std: np.ndarray) -> None: ...

    def take_events(self) -> Sequence[Event]: ...


@dataclass(frozen=True)
class Difference:
    """One element whose replayed flag differs from the recorded one."""

    stream: str
    t_ns: int
    element: str
    """The element's channel name (``ir3``)."""
    recorded: bool
    replayed: bool


@dataclass(frozen=True)
class EventDifference:
    """A predictor event recorded or replayed without an equal one on the other side.

    ``recorded``/``replayed``: the event's verdict (its data's ``class`` where it has one,
    otherwise its data as JSON), or None where that side has no event of this time, kind and
    source."""

    t_ns: int
    kind: str
    source: str
    recorded: str | None
    replayed: str | None


@dataclass
class StreamTally:
    """One stream's comparison.

    Attributes:
        stream: the stream.
        values: values replayed that have recorded flags (compared).
        size: elements per value.
        recorded, replayed: flagged elements, recorded and replayed, over the compared values.
        differing_values: values with at least one element flagged differently.
        differing_elements: elements flagged differently.
        planned: desired commands handed to ``plan``.
    """

    stream: str
    values: int = 0
    size: int = 0
    recorded: int = 0
    replayed: int = 0
    differing_values: int = 0
    differing_elements: int = 0
    planned: int = 0

    @property
    def share(self) -> float:
        """Share of compared values that differ (0 if none was compared)."""
        return self.differing_values / self.values if self.values else 0.0


@dataclass
class Replay:
    """What :func:`replay` found."""

    path: Path
    streams: dict[str, StreamTally] = field(default_factory=dict)
    differences: list[Difference] = field(default_factory=list)
    """Every element flagged differently, in replay order."""
    events_recorded: int = 0
    events_replayed: int = 0
    event_differences: list[EventDifference] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    phases: int = 0
    """The arm's skill phase changes handed to the masker's ``plan`` (on :data:`~common.streams.PHASE_EVENTS`)."""

    @property
    def values(self) -> int:
        return sum(s.values for s in self.streams.values())

    @property
    def differing_values(self) -> int:
        return sum(s.differing_values for s in self.streams.values())

    @property
    def agreement(self) -> float:
        """Share of compared values whose every flag agrees (1 if none was compared)."""
        return 1.0 - self.differing_values / self.values if self.values else 1.0

    @property
    def events_agreeing(self) -> int:
        """Recorded predictor events with an equal replayed one."""
        return self.events_recorded - sum(d.recorded is not None for d in self.event_differences)

    def lines(self, first: int = 5) -> list[str]:
        """The summary ``celltwin logs replay`` prints, with the ``first`` differences of each kind."""
        out = [f"flag agreement: {100 * self.agreement:.2f}% ({self.values - self.differing_values} of {self.values} "
               f"values of {len(self.streams)} streams flagged alike)"]
        if self.events_recorded or self.events_replayed:
            share = self.events_agreeing / self.events_recorded if self.events_recorded else 0.0
            out.append(f"event agreement: {100 * share:.2f}% ({self.events_agreeing} of {self.events_recorded} "
                       f"recorded on {PREDICTOR_EVENTS} replayed alike; {self.events_replayed} replayed)")
        else:
            out.append(f"event agreement: no events on {PREDICTOR_EVENTS}, recorded or replayed")
        if self.phases:
            out.append(f"phases       {self.phases} skill phase changes of the arm handed to the masker")
        out += [f"note         {n}" for n in self.notes]
        width = max([len(s) for s in self.streams] + [6])
        out.append(f"{'stream':<{width}}  {'values':>7}  {'flags recorded':>14}  {'flags replayed':>14}  "
                   f"{'values differing':>16}  {'desired planned':>15}")
        for s in self.streams.values():
            out.append(f"{s.stream:<{width}}  {s.values:>7}  {s.recorded:>14}  {s.replayed:>14}  "
                       f"{f'{s.differing_values} ({100 * s.share:.2f}%)':>16}  {s.planned:>15}")
        if self.differences:
            out.append(f"first differences ({len(self.differences)} elements in all): "
                       f"stream, t, element, recorded, replayed")
            out += [f"  {d.stream}  {d.t_ns * 1e-9:.3f} s  {d.element}  {_flag(d.recorded)}  {_flag(d.replayed)}"
                    for d in self.differences[:first]]
        if self.event_differences:
            out.append(f"first differing events ({len(self.event_differences)} in all): "
                       f"t, kind, source, recorded, replayed")
            out += [f"  {d.t_ns * 1e-9:.3f} s  {d.kind}  {d.source}  {d.recorded or '-'}  {d.replayed or '-'}"
                    for d in self.event_differences[:first]]
        return out

    def write_csv(self, path: str | Path) -> Path:
        """Every difference, one row each: ``stream, t_ns, t_s, element, recorded, replayed``;
        a flag's recorded and replayed are 1 or 0; a predictor event's row has the event topic
        as stream, its kind as element and the two verdicts (empty where that side has none)."""
        path = Path(path)
        try:
            with open(path, "w", newline="", encoding="utf-8") as f:
                w = csv.writer(f)
                w.writerow(["stream", "t_ns", "t_s", "element", "recorded", "replayed"])
                for d in self.differences:
                    w.writerow([d.stream, d.t_ns, f"{d.t_ns * 1e-9:.9f}", d.element, int(d.recorded), int(d.replayed)])
                for e in self.event_differences:
                    w.writerow([PREDICTOR_EVENTS, e.t_ns, f"{e.t_ns * 1e-9:.9f}", e.kind, e.recorded or "",
                                e.replayed or ""])
        except OSError as exc:
            raise LogError(f"{path}: cannot write: {exc.strerror or exc}") from None
        return path


def _flag(flagged: bool) -> str:
    return "flagged" if flagged else "not flagged"


def recorded_predictor(log: LogFile) -> dict[str, Any]:
    """The ``predictor`` section of the mission the log recorded (its ``mission.yaml``), or {}
    if the log has none."""
    mission = log.mission()
    section = mission.get("predictor") if isinstance(mission, dict) else None
    return dict(section) if isinstance(section, dict) else {}


def replay(log: LogFile, masker: ReplayMasker, share_desired: bool = True) -> Replay:
    """Replay every stream's observed values of ``log`` through ``masker``; compare its flags
    and predictor events with the recorded ones.

    LogError if no stream of the log has both ``/observed`` and ``/flags`` messages.
    """
    topics = log.topics
    present = [s for s in CATALOGUE.values() if s.topic("observed") in topics]
    if not any(s.topic("flags") in topics for s in present):
        needed = ", ".join(f"{s.name}/{{observed,flags}}" for s in CATALOGUE.values())
        raise LogError(f"{log.path}: no stream with both observed values and recorded flags, needed for replay "
                       f"(one of {needed})")
    result = Replay(log.path)
    queue: list[tuple[int, int, int, Stream, int]] = []  # (t_ns, 0 sensor / 1 command, rank, stream, row)
    data: dict[str, tuple[np.ndarray, dict[int, np.ndarray], dict[int, np.ndarray]]] = {}
    rank = {name: i for i, name in enumerate(CATALOGUE)}
    for s in present:
        t, observed = _stage(log, s, "observed")
        flags: dict[int, np.ndarray] = {}
        if s.topic("flags") in topics:
            flags = dict(zip(*_stage(log, s, "flags")))
        desired: dict[int, np.ndarray] = {}
        if s.kind == "command" and share_desired:
            if s.topic("true") in topics:
                desired = dict(zip(*_stage(log, s, "true")))
            else:
                result.notes.append(f"{s.topic('true')} is not in the log: {s.name}'s desired commands are not planned")
        expected: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        if s.kind == "sensor" and "expected" in s.stages and s.topic("expected") in topics:
            t_e, values = _stage(log, s, "expected")
            spread = dict(zip(*_stage(log, s, "expected_std"))) if s.topic("expected_std") in topics else {}
            expected = {t: (v, spread.get(t, np.zeros_like(v))) for t, v in zip(t_e, values)}
        data[s.name] = (observed, flags, desired, expected)
        if flags:
            result.streams[s.name] = StreamTally(s.name, size=s.size)
        order = 1 if s.kind == "command" else 0
        queue += [(tt, order, rank[s.name], s, i) for i, tt in enumerate(t)]
    if not share_desired and any(s.kind == "command" for s in present):
        result.notes.append("desired commands are not handed to the masker's plan (share_desired off)")
    phases = log.events(PHASE_EVENTS) if share_desired and PHASE_EVENTS in topics else []
    # a phase change at t: after the sensor readings at t, before the commands sent at t (rank -1)
    queue += [(int(e.t_ns), 1, -1, None, i) for i, e in enumerate(phases)]
    result.phases = len(phases)
    queue.sort(key=lambda q: q[:3])
    replayed_events: list[Event] = []
    for t_ns, _, _, s, i in queue:
        if s is None:
            masker.plan(PHASE_EVENTS, t_ns, dict(phases[i].data))
            continue
        observed, flags, desired, expected = data[s.name]
        tally = result.streams.get(s.name)
        want = desired.get(t_ns)
        if want is not None:
            masker.plan(s.name, t_ns, np.array(want, dtype=float).reshape(s.shape))
            if tally is not None:
                tally.planned += 1
        seen = expected.get(t_ns)
        if seen is not None:
            masker.expect(s.name, t_ns, np.array(seen[0], dtype=float).reshape(s.shape), np.array(seen[1], dtype=float))
        _, got = masker.mask(s.name, t_ns, np.array(observed[i], dtype=float).reshape(s.shape))
        replayed_events += masker.take_events()
        recorded = flags.get(t_ns)
        if recorded is None or tally is None:
            continue
        got = np.asarray(got, dtype=bool).reshape(-1)
        tally.values += 1
        tally.recorded += int(recorded.sum())
        tally.replayed += int(got.sum())
        differ = np.flatnonzero(got != recorded)
        if len(differ):
            tally.differing_values += 1
            tally.differing_elements += len(differ)
            result.differences += [Difference(s.name, t_ns, s.channels[j], bool(recorded[j]), bool(got[j]))
                                   for j in differ.tolist()]
    recorded_events = log.events(PREDICTOR_EVENTS) if PREDICTOR_EVENTS in topics else []
    result.events_recorded, result.events_replayed = len(recorded_events), len(replayed_events)
    result.event_differences = _compare_events(recorded_events, replayed_events)
    return result


def _stage(log: LogFile, s: Stream, stage: str) -> tuple[list[int], np.ndarray]:
    """``(t_ns, values (k, size))`` of one stage, or LogError if its values do not have the
    catalogue's number of elements (a log written with another catalogue)."""
    t, values = log.stream(s.topic(stage))
    if values.shape[1] != s.size:
        raise LogError(f"{log.path}: {s.topic(stage)}: values of {values.shape[1]} elements, but {s.name} has "
                       f"{s.size} ({', '.join(s.channels)})")
    return t.tolist(), values


def _verdict(data: Mapping[str, Any]) -> str:
    if "class" in data:
        return "no class" if data["class"] is None else str(data["class"])
    return json.dumps(Event("", 0, "", "", data).as_dict()["data"], sort_keys=True)


def _compare_events(recorded: Sequence[Event], replayed: Sequence[Event]) -> list[EventDifference]:
    """Events of either side without an equal one (same time, kind, source and data) on the
    other, paired by time, kind and source where both have one; in time order."""
    def key(e: Event) -> tuple[int, str, str]:
        return int(e.t_ns), e.kind, e.source

    pending: dict[tuple[int, str, str], list[Event]] = {}
    for e in replayed:
        pending.setdefault(key(e), []).append(e)
    out = []
    for e in recorded:
        same = pending.get(key(e), [])
        mine = e.as_dict()["data"]
        match = next((i for i, r in enumerate(same) if r.as_dict()["data"] == mine), None)
        if match is not None:
            same.pop(match)
            continue
        other = same.pop(0) if same else None
        out.append(EventDifference(*key(e), _verdict(e.data), None if other is None else _verdict(other.data)))
    for k, rest in pending.items():
        out += [EventDifference(*k, None, _verdict(r.data)) for r in rest]
    return sorted(out, key=lambda d: (d.t_ns, d.kind, d.source))
