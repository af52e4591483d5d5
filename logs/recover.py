"""Recovering a truncated log: everything up to the first unreadable record, written as a valid file.

A run killed mid-way (SIGKILL, power loss) leaves an MCAP file without its summary, and its
last chunk cut short or never written. A chunk whose record is whole but whose data is damaged
(a CRC or decompression error) is left out and the reading goes on after it. mcap's indexed reader refuses such a file; its stream
reader reads records one after the other until the damage. :func:`recover` keeps every record
read before it (schemas, channels, every message of every completed chunk, metadata,
attachments) and writes them to a new file, closed cleanly, with a ``recovered`` metadata
record saying what was kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from logs.reader import READ_ERRORS, LogError, check_mcap

__all__ = ["Recovered", "recover"]


@dataclass(frozen=True)
class Recovered:
    """What :func:`recover` kept.

    Attributes:
        messages: messages written to the new file.
        chunks: complete chunks read.
        last_ns: log time of the last message kept (simulated ns).
        complete: the source was a whole file (its footer was read).
        damage: what stopped the reading (empty if the file was whole).
        bytes_read, bytes_total: how far into the source the readable records went, of its size.
        skipped: damaged chunks left out (their record whole, their data not), the reading going on after them.
    """

    messages: int
    chunks: int
    last_ns: int
    complete: bool
    damage: str
    bytes_read: int
    bytes_total: int
    skipped: int = 0

    def lines(self) -> list[str]:
        rest = self.bytes_total - self.bytes_read
        if self.complete:  # what follows the data end is the summary, which the copy rebuilds
            source = (f"source       whole file, nothing lost: every record read up to its data end; the "
                      f"{rest} bytes of summary after it rebuilt, not copied")
        else:
            source = (f"source       {self.bytes_read} of {self.bytes_total} bytes readable ({rest} unreadable); "
                      f"damage: {self.damage}")
        return [
            f"recovered    {self.messages} messages in {self.chunks} chunk{'s' * (self.chunks != 1)}, up to {self.last_ns * 1e-9:.3f} s simulated",
            source,
        ]


def recover(bad: str | Path, good: str | Path) -> Recovered:
    """Copy every readable record of ``bad`` into a new, cleanly closed MCAP file ``good``."""
    bad, good = check_mcap(bad), Path(good)
    if good.resolve() == bad.resolve():
        raise LogError(f"{good}: the recovered file must not overwrite the damaged one")
    total = bad.stat().st_size
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    messages = chunks = last_ns = skipped = 0
    skip_note = ""
    complete, damage = False, ""
    try:
        out = open(good, "wb")
    except OSError as exc:
        raise LogError(f"{good}: cannot write: {exc.strerror or exc}") from None
    with open(bad, "rb") as src, out:
        writer = Writer(out, compression=CompressionType.ZSTD)
        header_seen = False
        reader = StreamReader(src, emit_chunks=True, validate_crcs=True)
        read_to = 0
        try:
            for record in reader.records:
                if not header_seen:
                    writer.start(profile=getattr(record, "profile", ""), library=getattr(record, "library", ""))
                    header_seen = True
                    read_to = src.tell()
                    continue
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except READ_ERRORS as exc:  # a damaged chunk whose record is whole: skip it, go on
                        skipped += 1
                        skip_note = f"{type(exc).__name__}: {exc}"
                        continue
                    chunks += 1
                else:
                    inner = [record]
                for r in inner:
                    if isinstance(r, Schema):
                        if r.id not in schemas:
                            schemas[r.id] = writer.register_schema(r.name, r.encoding, r.data)
                    elif isinstance(r, Channel):
                        if r.id not in channels:
                            channels[r.id] = writer.register_channel(r.topic, r.message_encoding,
                                                                     schemas.get(r.schema_id, 0), dict(r.metadata))
                    elif isinstance(r, Message):
                        if r.channel_id in channels:
                            writer.add_message(channels[r.channel_id], r.log_time, r.data, r.publish_time, r.sequence)
                            messages += 1
                            last_ns = max(last_ns, r.log_time)
                    elif isinstance(r, Metadata):
                        writer.add_metadata(r.name, dict(r.metadata))
                    elif isinstance(r, Attachment):
                        writer.add_attachment(r.create_time, r.log_time, r.name, r.media_type, r.data)
                    elif isinstance(r, (DataEnd, Footer)):
                        complete = isinstance(r, Footer) or complete
                read_to = src.tell()
                if isinstance(record, DataEnd):
                    complete = True
                    break  # the summary section repeats what was read
        except READ_ERRORS as exc:
            damage = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        if not header_seen:
            writer.start()
        if skipped and not damage:
            damage = f"{skipped} damaged chunks skipped ({skip_note})"
        elif skipped:
            damage += f"; {skipped} damaged chunks skipped before it ({skip_note})"
        writer.add_metadata("recovered", {
            "source": bad.name, "messages": str(messages), "chunks": str(chunks), "last_ns": str(last_ns),
            "complete": str(complete and not skipped).lower(), "skipped_chunks": str(skipped), "damage": damage,
        })
        writer.finish()
    return Recovered(messages, chunks, last_ns, complete and not skipped, damage, min(read_to, total), total, skipped)
