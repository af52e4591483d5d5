"""The MCAP sink: one file per run, every record of the tick on its topic (see :mod:`logs.topics`).

Log time = publish time = simulated time (ns). Chunks are zstd-compressed and cut at every
second of simulated time (or at ``chunk_bytes``, whichever comes first), and each finished
chunk is flushed to the operating system: a run killed with SIGKILL leaves a file whose every
chunk but the open one is readable (``celltwin logs recover``). The sink is opened with the
run's metadata (a ``run`` metadata record and the mission as an attachment ``mission.yaml``, its
log path left out: :func:`placeless_mission`) and
closed with how the run ended (a ``result`` metadata record with the status and the run digest).

The hot path is cheap by design: channels are registered once per topic, every stream's
encoder is built before the first tick (:mod:`logs.wire`), events are their canonical JSON.
"""

from __future__ import annotations

import json
import re
import struct
from itertools import chain
from pathlib import Path
from typing import BinaryIO

import numpy as np
import yaml
from foxglove_schemas_protobuf.Log_pb2 import Log
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from common.errors import UserError
from common.events import Event
from common.streams import CATALOGUE, FAULT_EVENTS, IR, MISSION_EVENTS
from logs.sink import DigestSink, RunInfo, register_sink
from logs.scene import IrRays, scene_update
from logs.topics import (EVENT_SCHEMA, IR_RAYS, POSES, SCENE, SCENE_KIND, TF, TopicSpec, array_topic, event_topics,
                         stream_topics)
from logs.wire import FlatEncoder, TransformsEncoder, encode_array

__all__ = ["DEFAULT_DIR", "LogWriteError", "McapSink", "default_path", "placeless_mission", "PROFILE"]

DEFAULT_DIR = Path("runs")
"""Folder of the logs whose path is not given: ``runs/<mission>-<seed>.mcap``."""
PROFILE = "celltwin"
"""The MCAP profile named in the header."""
CHUNK_NS = 1_000_000_000
"""Simulated time covered by one chunk at most (ns)."""
CHUNK_BYTES = 4 * 1024 * 1024
"""Uncompressed size at which a chunk is cut before its second is over."""


class LogWriteError(UserError):
    """The log file cannot be created or written."""


def default_path(mission: str, seed: int) -> Path:
    """``runs/<mission>-<seed>.mcap``, the mission name reduced to safe file-name characters."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", mission).strip("._") or "mission"
    return DEFAULT_DIR / f"{safe}-{seed}.mcap"


def placeless_mission(text: str) -> str:
    """The mission text a log records: the mission as it ran, its ``log:`` section's ``path``
    written as null, so that the same mission and seed give the same file wherever it is
    written (the log's place is no part of the run, and a mission run again from the text logs
    to its default path instead of over the file it came from). A text without a block-style
    top-level ``log:`` section that names a path is returned as it is."""
    lines = text.splitlines(keepends=True)
    try:
        at = lines.index("log:\n")
    except ValueError:
        return text
    end = at + 1
    while end < len(lines) and lines[end].startswith((" ", "-")):  # the section's own lines
        end += 1
    block = yaml.safe_load("".join(lines[at:end]))
    section = block.get("log") if isinstance(block, dict) else None
    if not isinstance(section, dict) or section.get("path") is None:
        return text
    lines[at:end] = [yaml.safe_dump({"log": {**section, "path": None}}, sort_keys=False)]
    return "".join(lines)


class McapSink:
    """Writes a run to one MCAP file.

    Args:
        path: the file; ``runs/<mission>-<seed>.mcap`` when None (decided at :meth:`open`).
        chunk_ns: simulated time covered by one chunk at most (ns).
        chunk_bytes: uncompressed chunk size at which a chunk is cut early.
        fast: add messages through the lean path (:class:`_FastMessages`) where mcap allows it.

    Attributes:
        path: the file written (known once opened).
        messages: messages written so far.
        digest: the run digest over every record (:class:`logs.sink.DigestSink`): its own, or
            the run's when a :class:`logs.sink.TeeSink` shares it (:meth:`share_digest`).
    """

    def __init__(self, path: str | Path | None = None, chunk_ns: int = CHUNK_NS, chunk_bytes: int = CHUNK_BYTES,
                 fast: bool = True) -> None:
        self.path = Path(path) if path is not None else None
        self.fast = fast
        self._fast: _FastMessages | None = None
        self.chunk_ns = int(chunk_ns)
        self.chunk_bytes = int(chunk_bytes)
        self.messages = 0
        self.digest = DigestSink()
        self._own_digest = True
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        self._specs: dict[str, TopicSpec] = {**stream_topics(), **event_topics()}
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[str, int] = {}
        self._stages: dict[str, _Stage] = {
            s.topic(stage): _Stage(FlatEncoder(s.size, "bool" if stage == "flags" else "double"))
            for s in CATALOGUE.values() for stage in s.stages
        }
        self._transforms: TransformsEncoder | None = None
        self._rays: IrRays | None = None
        self._flush_at = self.chunk_ns
        self._run: RunInfo | None = None

    # lifecycle -------------------------------------------------------------------------------

    def open(self, run: RunInfo) -> None:
        self._run = run
        if self.path is None:
            self.path = default_path(run.mission, run.seed)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise LogWriteError(f"{self.path}: cannot write the log: {exc.strerror or exc}") from exc
        self._writer = Writer(self._file, chunk_size=self.chunk_bytes, compression=CompressionType.ZSTD)
        self._fast = _FastMessages(self._writer) if self.fast and _FastMessages.available(self._writer) else None
        self._writer.start(profile=PROFILE, library="celltwin " + run.versions.get("celltwin", ""))
        self._writer.add_metadata("run", {
            "mission": run.mission,
            "seed": str(run.seed),
            "dt_ns": str(run.dt_ns),
            "versions": json.dumps(run.versions, sort_keys=True),
            **({"extra": json.dumps(run.extra, sort_keys=True)} if run.extra else {}),
        })
        if run.mission_text:
            self._writer.add_attachment(0, 0, "mission.yaml", "application/yaml",
                                        placeless_mission(run.mission_text).encode())
        self._writer.flush()

    def close(self, status: str) -> None:
        writer, self._writer = self._writer, None
        if writer is None:
            return
        if self._own_digest:
            self.digest.close(status)
        try:
            writer.add_metadata("result", {
                "status": status,
                "digest": self.digest.hexdigest(),
                "records": str(self.digest.records),
                "messages": str(self.messages),
            })
            if self._fast is not None:
                self._fast.sync()
            writer.finish()
        finally:
            self._file.close()
            self._file = None

    # records ---------------------------------------------------------------------------------

    def share_digest(self, digest: DigestSink) -> None:
        """Record ``digest`` (the run's, fed the same records by a :class:`logs.sink.TeeSink`)
        instead of computing a second one."""
        self.digest, self._own_digest = digest, False

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        if self._own_digest:
            self.digest.write(topic, t_ns, value)
        stage = self._stages.get(topic)
        if stage is None:
            self._write_other(topic, t_ns, value)
            return
        if stage.cid is None:
            stage.cid = self._channel(topic)
            if self._fast is not None:
                stage.lay_out()
        record = stage.record
        if record is not None:  # the lean path: the record laid out once, its numbers filled in
            stage.numbers[:] = value.reshape(-1)
            _TIMES.pack_into(record, _TIMES_AT, t_ns, t_ns)
            if t_ns >= self._flush_at:
                self._cut(t_ns)
            if self._fast.add_record(stage.cid, t_ns, record) > self.chunk_bytes:
                self._flush()
            self.messages += 1
        else:
            self._add(stage.cid, t_ns, stage.encoder.encode(value))
        if stage.then is not None:
            stage.then(t_ns, value)

    def _write_other(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        """A value on a topic that is not a catalogue stream's stage: the frames' poses, or a
        topic the catalogue does not declare."""
        if topic == POSES:
            if self._transforms is None:
                raise ValueError(f"{POSES}: poses written before the scene event that names their frames")
            self._add(self._channel(TF), t_ns, self._transforms.encode(t_ns, value))
        else:  # a topic the catalogue does not declare: kept, as a plain array
            if topic not in self._specs:
                self._specs[topic] = array_topic(topic, tuple(np.shape(value)))
            self._add(self._channel(topic), t_ns, encode_array(value))

    def event(self, event: Event) -> None:
        if self._own_digest:
            self.digest.event(event)
        topic = event.topic
        if topic == MISSION_EVENTS:
            if event.kind == SCENE_KIND:
                self._scene(event)
            data = _log_message(event)
        else:  # the declared event topics, and any other topic an event names, as JSON
            if topic == FAULT_EVENTS and self._rays is not None:
                self._rays.fault(event)
            if topic not in self._specs:
                self._specs[topic] = TopicSpec(topic, EVENT_SCHEMA["title"], "jsonschema",
                                               json.dumps(EVENT_SCHEMA, sort_keys=True).encode(), "json",
                                               {"content": "events on a topic the catalogue does not declare"})
            data = self.digest.event_json(event)
        self._add(self._channel(topic), event.t_ns, data)

    def _cut(self, t_ns: int) -> None:
        """The chunk of the last simulated second, out to the OS, before the first record at or
        after its end (``t_ns``)."""
        self._flush()
        self._flush_at = (t_ns // self.chunk_ns + 1) * self.chunk_ns

    def _add(self, cid: int, t_ns: int, data: bytes) -> None:
        if t_ns >= self._flush_at:
            self._cut(t_ns)
        fast = self._fast
        if fast is not None:
            if fast.add(cid, t_ns, data) > self.chunk_bytes:
                self._flush()
        else:
            self._writer.add_message(cid, t_ns, data, t_ns)
        self.messages += 1

    def _flush(self) -> None:
        if self._fast is not None:
            self._fast.sync()
        self._writer.flush()

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            spec = self._specs[topic]
            key = (spec.schema_name, spec.schema_encoding)
            sid = self._schemas.get(key)
            if sid is None:
                sid = self._schemas[key] = self._writer.register_schema(spec.schema_name, spec.schema_encoding,
                                                                        spec.schema_data)
            cid = self._channels[topic] = self._writer.register_channel(topic, spec.message_encoding, sid, spec.metadata)
        return cid

    def _scene(self, event: Event) -> None:
        """The scene event: the frames' encoder, the bodies as one SceneUpdate, and the IR rays
        drawn from each IR reading from now on (when the scene has an IR ring)."""
        data = event.data
        self._transforms = TransformsEncoder(data["frames"], data.get("parent", "world"))
        self._add(self._channel(SCENE), event.t_ns, scene_update(event.t_ns, data).SerializeToString())
        if data.get("ir_ring"):
            self._rays = rays = IrRays(data["ir_ring"])
            self._stages[IR.topic("observed")].then = rays.observed
            self._stages[IR.topic("flags")].then = self._write_rays

    def _write_rays(self, t_ns: int, flags: np.ndarray) -> None:
        self._add(self._channel(IR_RAYS), t_ns, self._rays.encode(t_ns, flags))


_MESSAGE = int(Opcode.MESSAGE)
_RECORD_HEAD = struct.Struct("<BQHIQQ").size
"""Bytes of a message record before its data: opcode, record length, channel, sequence, log and publish time."""
_TIMES = struct.Struct("<QQ")
_TIMES_AT = 15
"""Offset of the log and publish times in a message record."""


class _Stage:
    """A stream stage's topic in the log: its encoder, its channel (registered at its first
    value), and, on the lean path, its message record laid out once (:meth:`lay_out`), of which
    each value fills in only the times and the numbers."""

    __slots__ = ("encoder", "cid", "record", "numbers", "then")

    def __init__(self, encoder: FlatEncoder) -> None:
        self.encoder = encoder
        self.cid: int | None = None
        self.record: bytearray | None = None
        self.numbers: np.ndarray | None = None
        self.then = None
        """What else the stage's values draw (``then(t_ns, value)``: the IR rays), or None."""

    def lay_out(self) -> None:
        """The message record of the stage's channel: the header with sequence 0 and the times
        to fill, then the message's fixed bytes and its numbers to fill (none beyond 15 fields:
        such a stage is encoded message by message)."""
        size = self.encoder.size
        if size is None:
            return
        record = bytearray(_RECORD_HEAD + size)
        struct.pack_into("<BQHI", record, 0, _MESSAGE, _RECORD_HEAD - 9 + size, self.cid, 0)
        self.numbers = self.encoder.lay_out(record, _RECORD_HEAD)
        self.record = record


class _PackedIndex(MessageIndex):
    """A chunk's message index for one channel, written with one ``struct`` call for all its
    entries instead of two per entry (the same bytes as :class:`mcap.records.MessageIndex`)."""

    def write(self, stream) -> None:
        n = len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(n * 16)
        stream.write(struct.pack(f"<{2 * n}Q", *chain.from_iterable(self.records)))
        stream.finish_record()


class _FastMessages:
    """``Writer.add_message`` for the hot path: the same message record and chunk index entry,
    without a ``Message`` object and five ``struct`` calls per message, with the writer's
    statistics and chunk bounds brought up to date in one go (:meth:`sync`) before the writer
    cuts a chunk or finishes. It works on the writer's chunk builder and statistics, which mcap
    keeps private, so it checks for them and the sink falls back to ``add_message`` if a version
    of mcap lays them out otherwise; a test checks that both give the same bytes."""

    def __init__(self, writer: Writer) -> None:
        self._stats = writer._Writer__statistics
        self._chunk = writer._Writer__chunk_builder
        self._indices = self._chunk.message_indices
        self._head = struct.Struct("<BQHIQQ").pack

    @staticmethod
    def available(writer: Writer) -> bool:
        chunk = getattr(writer, "_Writer__chunk_builder", None)
        stats = getattr(writer, "_Writer__statistics", None)
        return (chunk is not None and stats is not None and isinstance(getattr(chunk, "message_indices", None), dict)
                and hasattr(getattr(chunk, "record_writer", None), "_buffer") and hasattr(chunk, "num_messages")
                and hasattr(stats, "channel_message_counts") and hasattr(stats, "message_count"))

    def add(self, cid: int, t_ns: int, data: bytes) -> int:
        """Add one message to the open chunk; returns the chunk's size before it (bytes)."""
        return self.add_record(cid, t_ns, self._head(_MESSAGE, _RECORD_HEAD - 9 + len(data), cid, 0, t_ns, t_ns)
                               + data)

    def add_record(self, cid: int, t_ns: int, record: bytes | bytearray) -> int:
        """Add one message record, whole (header and data), of channel ``cid`` at ``t_ns`` to the
        open chunk; returns the chunk's size before it (bytes)."""
        buf = self._chunk.record_writer._buffer
        offset = buf.tell()
        index = self._indices.get(cid)
        if index is None:
            index = self._indices[cid] = _PackedIndex(channel_id=cid, records=[])
        index.records.append((t_ns, offset))
        buf.write(record)
        return offset

    def sync(self) -> None:
        """Bring the chunk builder's and the writer's counts and time bounds up to date from the
        open chunk's message index; call it right before the writer cuts the chunk or finishes."""
        chunk, stats = self._chunk, self._stats
        if chunk.num_messages:
            return  # counted already (messages added through the writer count themselves)
        counts = stats.channel_message_counts
        n, t0, t1 = 0, None, None
        for cid, index in self._indices.items():
            records = index.records
            if not records:
                continue
            counts[cid] += len(records)
            n += len(records)
            lo, hi = min(records)[0], max(records)[0]
            t0 = lo if t0 is None else min(t0, lo)
            t1 = hi if t1 is None else max(t1, hi)
        if not n:
            return
        chunk.message_start_time, chunk.message_end_time = t0, t1
        chunk.num_messages = n
        if stats.message_count == 0:
            stats.message_start_time = t0
        else:
            stats.message_start_time = min(stats.message_start_time, t0)
        stats.message_end_time = max(stats.message_end_time, t1)
        stats.message_count += n


def _log_message(event: Event) -> bytes:
    """A mission event as a ``foxglove.Log``: name = source, message = ``kind {data as JSON}``."""
    failed = event.kind == "end" and event.data.get("status") in ("error", "interrupted")
    log = Log(level=Log.WARNING if failed else Log.INFO, name=event.source,
              message=f"{event.kind} {json.dumps(event.as_dict()['data'], sort_keys=True, separators=(',', ':'))}")
    log.timestamp.FromNanoseconds(int(event.t_ns))
    return log.SerializeToString()


@register_sink("mcap")
def _mcap(path: str | None) -> McapSink:
    return McapSink(path)
