"""Reading celltwin logs: what a file holds, its streams as arrays, its events and frame poses.

:func:`open_log` checks the file first (there, an MCAP file, closed cleanly) and raises a
:class:`LogError` naming it otherwise; a truncated file (a killed run) is pointed at
``celltwin logs recover``. Messages are decoded with the schemas stored in the file itself
(protobuf descriptors, JSON), not with the writer's code.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Optional

import numpy as np
import yaml
from google.protobuf.message import DecodeError
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory
from zstandard import ZstdError

from common.errors import UserError
from common.events import Event
from common.streams import FAULT_EVENTS, MISSION_EVENTS
from logs.occurrences import FaultOccurrence, describe_faults, pair_faults
from logs.topics import ARRAY_SCHEMA, SCENE_KIND, TF

__all__ = ["READ_ERRORS", "FaultOccurrence", "LogError", "LogFile", "LogInfo", "TopicInfo", "check_mcap",
           "describe_faults", "describe_messages", "describe_records", "open_log", "pair_faults"]

MAGIC = b"\x89MCAP0\r\n"


class LogError(UserError):
    """A log that cannot be read: missing, not MCAP, truncated or corrupt, or without the topics asked for."""


class _JsonDecoderFactory(McapDecoderFactory):
    def decoder_for(self, message_encoding: str, schema: Optional[Schema]) -> Optional[Callable[[bytes], Any]]:
        return json.loads if message_encoding == "json" else None


def describe_records(records: int | str) -> str:
    """What a run's record count counts, in the words ``run``, ``logs info`` and ``logs report`` share."""
    return f"{records} values and events (what the run digest covers)"


def describe_messages(messages: int, records: int | str | None, noun: bool = True) -> str:
    """A log's message count, and how it relates to the run's records: the log also holds the
    frame poses and the scene, which the digest leaves out. ``noun``: say "messages"."""
    text = f"{messages} messages" if noun else f"{messages}"
    if records is None or not str(records).isdigit():
        return text
    extra = messages - int(records)
    return f"{text} (the {records} records and {extra} of frame poses and scene)" if extra > 0 else \
        f"{text} (the {records} records)"


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    schema: str
    encoding: str
    messages: int
    metadata: dict[str, str]


@dataclass(frozen=True)
class LogInfo:
    """What ``celltwin logs info`` prints.

    Attributes:
        path: the file.
        topics: every channel, in the order they were registered.
        start_ns, end_ns: first and last log time (simulated ns).
        messages, chunks: totals.
        metadata: metadata records by name (``run``, ``result``, ``recovered``).
        attachments: attachment names.
        fault_events: messages on ``faults/events``; fault_occurrences, faults_open,
            faults_end_lost: the occurrences they make, how many were open at the end and how
            many lost their end in a damaged chunk (a recovered copy); fault_specs: the entries
            of the mission's ``faults:`` (None without its ``mission.yaml``); faults_unread:
            why the fault events could not be read (a damaged chunk), or None.
    """

    path: Path
    topics: tuple[TopicInfo, ...]
    start_ns: int
    end_ns: int
    messages: int
    chunks: int
    metadata: dict[str, dict[str, str]]
    attachments: tuple[str, ...]
    fault_events: int = 0
    fault_occurrences: int = 0
    faults_open: int = 0
    faults_end_lost: int = 0
    fault_specs: Optional[int] = None
    faults_unread: Optional[str] = None

    def lines(self) -> list[str]:
        run = self.metadata.get("run", {})
        result = self.metadata.get("result", {})
        rec = self.metadata.get("recovered")
        status = result.get("status", "unknown (no result record: the run did not close its log)")
        digest = result.get("digest", "-")
        chunks = f"in {self.chunks} chunk{'s' * (self.chunks != 1)}"
        messages = f"{describe_messages(self.messages, result.get('records'), noun=False)} {chunks}"
        if status == "recovered":  # a copy of a damaged log that lost messages: not the whole run
            status = (f"recovered: a copy of a damaged log, not the whole run (the run's own status: "
                      f"{result.get('run_status', '?')})")
            digest += " (the whole run's; this copy lacks some of its records)"
            messages = (f"{self.messages} {chunks}, of the run's {result.get('run_messages', '?')} "
                        f"({(rec or {}).get('messages_lost', '?')} lost)")
        out = [
            f"file         {self.path}",
            f"mission      {run.get('mission', '?')} (seed {run.get('seed', '?')})",
            f"status       {status}",
            f"digest       {digest}",
            f"time         {self.start_ns * 1e-9:.3f} .. {self.end_ns * 1e-9:.3f} s simulated"
            f" ({(self.end_ns - self.start_ns) * 1e-9:.3f} s)",
            f"messages     {messages}",
        ]
        if "records" in result:
            out.append(f"records      {describe_records(result['records'])}")
        if self.fault_events and self.faults_unread:
            out.append(f"faults       {self.fault_events} fault events, not read: {self.faults_unread} "
                       f"(`celltwin logs recover {self.path} GOOD.mcap` keeps the chunks that read)")
        elif self.fault_events:
            counted = describe_faults(self.fault_occurrences, self.fault_specs, open_at_end=self.faults_open,
                                      end_lost=self.faults_end_lost)
            out.append(f"faults       {counted} ({self.fault_events} fault events)")
        if rec is not None:
            out.append(f"recovered    {_recovered_text(rec)}")
        versions = json.loads(run.get("versions") or "{}")
        if versions:
            out.append("versions     " + ", ".join(f"{k} {v}" for k, v in versions.items()))
        if self.attachments:
            out.append("attachments  " + ", ".join(self.attachments))
        width = max((len(t.topic) for t in self.topics), default=5)
        out.append("topics")
        for t in self.topics:
            out.append(f"  {t.topic:<{width}}  {t.messages:>7}  {t.schema}")
        return out


def _recovered_text(rec: dict[str, str]) -> str:
    """What a ``recovered`` record says: the source, what was kept, what was lost."""
    text = f"from {rec.get('source', '?')}: {rec.get('messages', '?')} messages up to {int(rec.get('last_ns', 0)) * 1e-9:.3f} s"
    if rec.get("complete") == "true":
        return text + "; nothing lost"
    lost = rec.get("messages_lost", "unknown")
    text += f"; lost: {'an unknown number of' if lost == 'unknown' else lost} messages"
    topics = json.loads(rec.get("lost_topics") or "{}")
    if topics:
        most = sorted(topics.items(), key=lambda kv: (-kv[1], kv[0]))
        more = f", {len(most) - 4} more topics" if len(most) > 4 else ""
        text += " (" + ", ".join(f"{t} {n}" for t, n in most[:4]) + more + ")"
    spans = json.loads(rec.get("lost_spans_ns") or "[]")
    if spans:
        text += "; in " + ", ".join(f"{a * 1e-9:.3f}..{b * 1e-9:.3f} s" for a, b in spans)
    if rec.get("bytes_unreadable"):
        text += f"; {rec['bytes_unreadable']} bytes unreadable"
    return text


def check_mcap(path: str | Path) -> Path:
    """``path`` as a Path, if it is a readable file that starts like an MCAP file; LogError otherwise."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a folder, not a log file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if head != MAGIC:
        raise LogError(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
    return path


def open_log(path: str | Path) -> "LogFile":
    """A cleanly closed celltwin log; LogError naming the file if it is missing, not MCAP or truncated."""
    return LogFile(check_mcap(path))


READ_ERRORS = (McapError, struct.error, EOFError, ValueError, KeyError, OSError, OverflowError, MemoryError,
                ZstdError, RuntimeError, DecodeError, TypeError)
"""What mcap, its decompressors and protobuf raise on a damaged file (lz4 raises RuntimeError;
protobuf a TypeError for a schema it cannot build)."""


class LogFile:
    """A celltwin MCAP log, read through its summary and indexes."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
        except READ_ERRORS:
            summary = None
        if summary is None or summary.statistics is None:
            raise LogError(
                f"{path}: truncated or not closed cleanly (no summary at its end); "
                f"`celltwin logs recover {path} GOOD.mcap` writes a readable copy of what it holds"
            )
        self._summary = summary
        self._topics = {c.topic: c for c in summary.channels.values()}

    # what the file holds ----------------------------------------------------------------------

    def info(self) -> LogInfo:
        s = self._summary
        stats = s.statistics
        topics = tuple(
            TopicInfo(c.topic, s.schemas[c.schema_id].name if c.schema_id in s.schemas else "", c.message_encoding,
                      stats.channel_message_counts.get(cid, 0), dict(c.metadata))
            for cid, c in s.channels.items()
        )
        faults: dict[str, int] = {}
        n_events = sum(t.messages for t in topics if t.topic == FAULT_EVENTS)
        if n_events:
            try:
                occurrences = self.fault_occurrences()
                faults = {"fault_occurrences": len(occurrences), "faults_open": sum(o.open for o in occurrences),
                          "faults_end_lost": sum(o.end_lost for o in occurrences)}
            except LogError as exc:  # a damaged chunk holds fault events: the rest of the summary stands
                faults = {"faults_unread": str(exc).removeprefix(f"{self.path}: ")}
        return LogInfo(self.path, topics, stats.message_start_time, stats.message_end_time, stats.message_count,
                       stats.chunk_count, self.metadata(), tuple(a.name for a in s.attachment_indexes),
                       fault_events=n_events, fault_specs=self.fault_specs(), **faults)

    @property
    def topics(self) -> set[str]:
        """Topics with at least one message."""
        counts = self._summary.statistics.channel_message_counts
        return {c.topic for cid, c in self._summary.channels.items() if counts.get(cid, 0)}

    def metadata(self) -> dict[str, dict[str, str]]:
        try:
            with self._reader() as reader:
                return {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        except READ_ERRORS as exc:
            raise LogError(f"{self.path}: corrupt metadata: {exc}") from None

    def attachment(self, name: str) -> bytes | None:
        try:
            with self._reader() as reader:
                for a in reader.iter_attachments():
                    if a.name == name:
                        return a.data
        except READ_ERRORS as exc:
            raise LogError(f"{self.path}: corrupt attachment: {exc}") from None
        return None

    def mission(self) -> dict[str, Any]:
        """The mission as it ran (the ``mission.yaml`` attachment), or {} if the log has none."""
        text = self.attachment("mission.yaml")
        if text is None:
            return {}
        try:
            mission = yaml.safe_load(text.decode("utf-8"))
        except (UnicodeDecodeError, yaml.YAMLError) as exc:
            raise LogError(f"{self.path}: mission.yaml: not readable YAML ({exc})") from None
        return mission if isinstance(mission, dict) else {}

    def fault_specs(self) -> Optional[int]:
        """How many fault specs (``faults:`` entries) the mission had; None without its ``mission.yaml``."""
        if "mission.yaml" not in {a.name for a in self._summary.attachment_indexes}:
            return None
        faults = self.mission().get("faults")
        return len(faults) if isinstance(faults, list) else 0

    def fault_occurrences(self) -> list[FaultOccurrence]:
        """Every fault occurrence of the log (:func:`pair_faults`), sorted by stream then time."""
        if FAULT_EVENTS not in self.topics:
            return []
        lost = json.loads(self.metadata().get("recovered", {}).get("lost_fault_events_ns") or "[]")
        return pair_faults(self.events(FAULT_EVENTS), self._summary.statistics.message_end_time, lost)

    def channel_metadata(self, topic: str) -> dict[str, str]:
        c = self._topics.get(topic)
        return dict(c.metadata) if c is not None else {}

    # messages ----------------------------------------------------------------------------------

    def decoded(self, topics: Iterable[str]) -> Iterator[tuple[str, int, Any]]:
        """``(topic, log time, decoded message)`` of ``topics``, in log-time order."""
        wanted = [t for t in topics if t in self._topics]
        if not wanted:
            return
        with self._reader() as reader:
            try:
                for _, channel, message, decoded in reader.iter_decoded_messages(topics=wanted, log_time_order=True):
                    yield channel.topic, message.log_time, decoded
            except READ_ERRORS as exc:
                raise LogError(f"{self.path}: corrupt data while reading {', '.join(wanted)}: {exc}") from None

    def stream(self, topic: str) -> tuple[np.ndarray, np.ndarray]:
        """``(t_ns (k,), values (k, n))`` of one stream stage, the fields in the order the
        channel's metadata lists them (the catalogue's channels); bool for flags."""
        meta = self.channel_metadata(topic)
        channels = json.loads(meta.get("fields") or meta.get("channels") or "[]")
        times, rows = [], []
        for _, t, msg in self.decoded([topic]):
            times.append(t)
            if msg.DESCRIPTOR.full_name == ARRAY_SCHEMA:
                rows.append(list(msg.values))
            else:
                rows.append([getattr(msg, n) for n in channels or [f.name for f in msg.DESCRIPTOR.fields]])
        dtype = bool if topic.endswith("/flags") else float
        n = len(rows[0]) if rows else len(channels)
        return np.array(times, dtype=np.int64), np.array(rows, dtype=dtype).reshape(len(rows), n)

    def events(self, topic: str) -> list[Event]:
        """The events of one event topic (mission events read back from their ``foxglove.Log``)."""
        out = []
        for _, t, msg in self.decoded([topic]):
            if topic == MISSION_EVENTS:
                kind, _, data = msg.message.partition(" ")
                out.append(Event(topic, t, kind, msg.name, json.loads(data) if data else {}))
            else:
                out.append(Event(topic, int(msg["t_ns"]), msg["kind"], msg["source"], msg.get("data", {})))
        return out

    def scene(self) -> dict | None:
        """The scene event's data (frames, bodies, the AGV's desired path), if the log has one."""
        for event in self.events(MISSION_EVENTS):
            if event.kind == SCENE_KIND:
                return dict(event.data)
        return None

    def poses(self) -> tuple[np.ndarray, list[str], np.ndarray]:
        """``(t_ns (k,), frames, poses (k, n, 7))`` from the frame transforms."""
        times, frames, rows = [], [], []
        for _, t, msg in self.decoded([TF]):
            if not frames:
                frames = [tr.child_frame_id for tr in msg.transforms]
            times.append(t)
            rows.append([(tr.translation.x, tr.translation.y, tr.translation.z,
                          tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w) for tr in msg.transforms])
        return np.array(times, dtype=np.int64), frames, np.array(rows, dtype=float).reshape(len(rows), len(frames), 7)

    def require(self, topics: Iterable[str], what: str) -> None:
        """LogError unless every topic in ``topics`` has messages in this log."""
        missing = [t for t in topics if t not in self.topics]
        if missing:
            raise LogError(f"{self.path}: no {', '.join(missing)} messages, needed for {what}")

    def _reader(self):
        return _Reader(self.path)


class _Reader:
    """A seeking mcap reader on a freshly opened file, closed on exit."""

    def __init__(self, path: Path) -> None:
        self._file = open(path, "rb")

    def __enter__(self):
        return make_reader(self._file, validate_crcs=True,
                           decoder_factories=[ProtobufDecoderFactory(), _JsonDecoderFactory()])

    def __exit__(self, *exc: object) -> None:
        self._file.close()
