"""Recovering a damaged or truncated log: every readable record, written as a valid file.

A run killed mid-way (SIGKILL, power loss) leaves an MCAP file without its summary, and its
last chunk cut short or never written; a file damaged in the middle keeps its summary. mcap's
indexed reader refuses the first and stops at the damage of the second; its stream reader reads
records one after the other. :func:`recover` reads them so and keeps every sound one (schemas,
channels, every message of every readable chunk, metadata, attachments), writing them to a new
file, closed cleanly:

- a chunk whose record is whole but whose data is damaged (a CRC or decompression error) is
  left out, and the reading goes on after it; the message indexes that follow it in the file
  say which messages it held, so their count per topic and their times are known;
- where the source's summary is readable (a whole file), its schemas and channels are known
  from the start, so a chunk after a damaged one that registered them is recovered too, and a
  record whose header is damaged is stepped over to the next record the summary's indexes name
  (a chunk, a metadata record or an attachment);
- where the file ends early (a killed run), the reading stops there.

The copy says what was lost: its ``recovered`` metadata record gives the counts, the topics
and the times of the messages lost, and where the source's ``result`` record was read and
something was lost, the copy's ``result`` has status ``recovered`` (the run's own in
``run_status``) with the run's and the copy's message counts.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Optional

from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from common.streams import FAULT_EVENTS
from logs.reader import READ_ERRORS, LogError, check_mcap

__all__ = ["RECOVERED_STATUS", "Recovered", "recover"]

RECOVERED_STATUS = "recovered"
"""The status of a recovered copy's ``result`` record where messages of the run were lost."""


@dataclass(frozen=True)
class Recovered:
    """What :func:`recover` kept and lost.

    Attributes:
        messages: messages written to the new file.
        chunks: complete chunks read.
        last_ns: log time of the last message kept (simulated ns).
        complete: nothing was lost (the source was whole: its data end read, no chunk skipped).
        damage: what was lost and why (empty if nothing was).
        bytes_read, bytes_total: how far into the source the reading went, of its size.
        skipped: damaged chunks left out, the reading going on after them.
        unreadable: bytes of the source that could not be read (damaged chunks and records
            stepped over, and a truncated tail).
        lost: messages of the source not in the copy, or None where the source does not say
            how many it held (no summary).
    """

    messages: int
    chunks: int
    last_ns: int
    complete: bool
    damage: str
    bytes_read: int
    bytes_total: int
    skipped: int = 0
    unreadable: int = 0
    lost: Optional[int] = None

    def lines(self) -> list[str]:
        rest = self.bytes_total - self.bytes_read
        if self.complete:  # what follows the data end is the summary, which the copy rebuilds
            source = (f"source       whole file, nothing lost: every record read up to its data end; the "
                      f"{rest} bytes of summary after it rebuilt, not copied")
        else:
            source = (f"source       {self.bytes_total - self.unreadable} of {self.bytes_total} bytes readable "
                      f"({self.unreadable} unreadable); damage: {self.damage}")
        lost = "" if self.complete else (
            f"; {self.lost} messages lost" if self.lost is not None else
            "; how many were lost is unknown (the source has no summary)")
        return [
            f"recovered    {self.messages} messages in {self.chunks} chunk{'s' * (self.chunks != 1)}, "
            f"up to {self.last_ns * 1e-9:.3f} s simulated{lost}",
            source,
        ]


@dataclass
class _Copy:
    """The state of one recovery: what the source declares, what was written, what was lost."""

    writer: Writer
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    written_schemas: dict[int, int] = field(default_factory=dict)
    written_channels: dict[int, int] = field(default_factory=dict)
    per_channel: dict[int, int] = field(default_factory=dict)
    lost_per_channel: dict[int, int] = field(default_factory=dict)
    lost_spans: list[list[int]] = field(default_factory=list)
    fault_spans: list[list[int]] = field(default_factory=list)
    messages: int = 0
    orphans: int = 0
    last_ns: int = 0
    result: Optional[dict[str, str]] = None

    def channel(self, cid: int) -> Optional[int]:
        """The copy's id of the source's channel ``cid``, registered at its first message; None
        where the source's record of it was lost."""
        if cid in self.written_channels:
            return self.written_channels[cid]
        c = self.channels.get(cid)
        if c is None:
            return None
        sid = 0
        if c.schema_id in self.schemas:
            if c.schema_id not in self.written_schemas:
                s = self.schemas[c.schema_id]
                self.written_schemas[c.schema_id] = self.writer.register_schema(s.name, s.encoding, s.data)
            sid = self.written_schemas[c.schema_id]
        out = self.written_channels[cid] = self.writer.register_channel(c.topic, c.message_encoding, sid,
                                                                        dict(c.metadata))
        return out

    def take(self, r) -> None:
        """Write one record read from the source (a chunk's records one by one)."""
        if isinstance(r, Schema):
            self.schemas.setdefault(r.id, r)
        elif isinstance(r, Channel):
            self.channels.setdefault(r.id, r)
        elif isinstance(r, Message):
            cid = self.channel(r.channel_id)
            if cid is None:
                self.orphans += 1
                return
            self.writer.add_message(cid, r.log_time, r.data, r.publish_time, r.sequence)
            self.messages += 1
            self.per_channel[r.channel_id] = self.per_channel.get(r.channel_id, 0) + 1
            self.last_ns = max(self.last_ns, r.log_time)
        elif isinstance(r, Metadata):
            if r.name == "result":
                self.result = dict(r.metadata)  # written last, with what was lost
            else:
                self.writer.add_metadata(r.name, dict(r.metadata))
        elif isinstance(r, Attachment):
            self.writer.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)

    def lost_index(self, index: MessageIndex) -> None:
        """A message index of a chunk that was left out: its messages, by channel and time."""
        if not index.records:
            return
        self.lost_per_channel[index.channel_id] = self.lost_per_channel.get(index.channel_id, 0) + len(index.records)
        c = self.channels.get(index.channel_id)
        if c is not None and c.topic == FAULT_EVENTS:
            self.fault_spans += [[t, t] for t, _ in index.records]


def _summary(src: BinaryIO):
    """The source's summary (schemas, channels, statistics, indexes), or None where it has none
    or it cannot be read."""
    try:
        summary = make_reader(src).get_summary()
    except READ_ERRORS:
        summary = None
    src.seek(0)
    return summary


def _resume_points(summary) -> list[int]:
    """Offsets of the records the summary indexes: where a reading stopped by a damaged record
    header can go on."""
    if summary is None:
        return []
    points = [c.chunk_start_offset for c in summary.chunk_indexes]
    points += [m.offset for m in summary.metadata_indexes] + [a.offset for a in summary.attachment_indexes]
    return sorted(set(points))


def recover(bad: str | Path, good: str | Path) -> Recovered:
    """Copy every readable record of ``bad`` into a new, cleanly closed MCAP file ``good``."""
    bad, good = check_mcap(bad), Path(good)
    if good.resolve() == bad.resolve():
        raise LogError(f"{good}: the recovered file must not overwrite the damaged one")
    total = bad.stat().st_size
    try:
        out = open(good, "wb")
    except OSError as exc:
        raise LogError(f"{good}: cannot write: {exc.strerror or exc}") from None
    with open(bad, "rb") as src, out:
        summary = _summary(src)
        copy = _Copy(Writer(out, compression=CompressionType.ZSTD))
        if summary is not None:
            copy.schemas.update(summary.schemas)
            copy.channels.update(summary.channels)
        resume = _resume_points(summary)
        chunks = skipped = unreadable = stepped = 0
        notes: list[str] = []
        complete = header_seen = False
        at = 0  # where the next record starts
        reader = StreamReader(src, emit_chunks=True, validate_crcs=True)
        in_lost_chunk = False
        while True:
            try:
                for record in reader.records:
                    start, at = at, src.tell()
                    if not header_seen:
                        copy.writer.start(profile=getattr(record, "profile", ""), library=getattr(record, "library", ""))
                        header_seen = True
                        continue
                    if isinstance(record, MessageIndex):
                        if in_lost_chunk:
                            copy.lost_index(record)
                        continue
                    in_lost_chunk = False
                    if isinstance(record, Chunk):
                        try:
                            inner = breakup_chunk(record, validate_crc=True)
                        except READ_ERRORS as exc:  # a damaged chunk whose record is whole: skip it, go on
                            skipped += 1
                            unreadable += at - start
                            in_lost_chunk = True
                            copy.lost_spans.append([record.message_start_time, record.message_end_time])
                            notes.append(f"damaged chunk skipped at byte {start} ({at - start} bytes, "
                                         f"{record.message_start_time * 1e-9:.3f}..{record.message_end_time * 1e-9:.3f}"
                                         f" s): {type(exc).__name__}: {exc}")
                            continue
                        chunks += 1
                        for r in inner:
                            copy.take(r)
                    elif isinstance(record, DataEnd):
                        complete = True
                        break  # the summary section repeats what was read
                    elif not isinstance(record, Footer):
                        copy.take(record)
                break
            except READ_ERRORS as exc:
                where = at
                ahead = [p for p in resume if p > where]
                if not ahead:
                    unreadable += total - where
                    notes.append(f"reading stopped at byte {where}: "
                                 + (f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__))
                    break
                stepped += 1
                unreadable += ahead[0] - where
                _lost_between(copy, summary, where, ahead[0])
                notes.append(f"bytes {where}..{ahead[0]} stepped over: {type(exc).__name__}: {exc}")
                src.seek(ahead[0])
                at = ahead[0]
                reader = StreamReader(src, skip_magic=True, emit_chunks=True, validate_crcs=True)
                header_seen = header_seen or _start(copy)
        if not header_seen:
            _start(copy)
        lost = _lost(copy, summary)
        whole = complete and not skipped and not stepped
        damage = "; ".join(notes)
        _close(copy, bad, chunks, skipped, whole, damage, lost, unreadable)
    return Recovered(copy.messages, chunks, copy.last_ns, whole, damage, min(at, total), total, skipped,
                     unreadable, lost)


def _start(copy: _Copy) -> bool:
    copy.writer.start()
    return True


def _lost_between(copy: _Copy, summary, start: int, end: int) -> None:
    """The chunks of the source between bytes ``start`` and ``end``, stepped over: their spans,
    and theirs among the fault events' spans where they hold fault events."""
    faults = {cid for cid, c in copy.channels.items() if c.topic == FAULT_EVENTS}
    for c in summary.chunk_indexes:
        if start <= c.chunk_start_offset < end:
            span = [c.message_start_time, c.message_end_time]
            copy.lost_spans.append(span)
            if faults & set(c.message_index_offsets):
                copy.fault_spans.append(span)


def _lost(copy: _Copy, summary) -> Optional[int]:
    """Messages of the source not in the copy, per its summary's statistics (None without)."""
    stats = None if summary is None else summary.statistics
    if stats is None:
        return None
    for cid, n in stats.channel_message_counts.items():
        missing = n - copy.per_channel.get(cid, 0)
        if missing > copy.lost_per_channel.get(cid, 0):
            copy.lost_per_channel[cid] = missing
    return max(stats.message_count - copy.messages, 0)


def _close(copy: _Copy, bad: Path, chunks: int, skipped: int, whole: bool, damage: str, lost: Optional[int],
           unreadable: int) -> None:
    """The copy's ``result`` (the source's, marked recovered where messages were lost) and its
    ``recovered`` record, then its summary."""
    lost_topics: dict[str, int] = {}
    for cid, n in sorted(copy.lost_per_channel.items()):
        if n:
            topic = copy.channels[cid].topic if cid in copy.channels else f"channel {cid}"
            lost_topics[topic] = lost_topics.get(topic, 0) + n
    if copy.result is not None:
        result = dict(copy.result)
        if not whole:
            result.update({"status": RECOVERED_STATUS, "run_status": copy.result.get("status", "unknown"),
                           "run_messages": copy.result.get("messages", "?"), "messages": str(copy.messages)})
        copy.writer.add_metadata("result", result)
    copy.writer.add_metadata("recovered", {
        "source": bad.name, "messages": str(copy.messages), "chunks": str(chunks), "last_ns": str(copy.last_ns),
        "complete": str(whole).lower(), "skipped_chunks": str(skipped), "damage": damage,
        "messages_lost": "unknown" if lost is None else str(lost), "bytes_unreadable": str(unreadable),
        "lost_topics": json.dumps(lost_topics, sort_keys=True), "lost_spans_ns": json.dumps(copy.lost_spans),
        "lost_fault_events_ns": json.dumps(copy.fault_spans),
        **({"messages_without_channel": str(copy.orphans)} if copy.orphans else {}),
    })
    copy.writer.finish()
