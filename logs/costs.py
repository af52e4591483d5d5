"""Measured costs of the log's encodings, for ``bench/logging_cost.py`` (here because only
``logs`` imports mcap)."""

from __future__ import annotations

import io
import json
import math
import time

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from mcap.writer import CompressionType, Writer

from common.streams import IR
from logs.topics import stream_schema
from logs.wire import FlatEncoder, TransformsEncoder

__all__ = ["encodings", "transforms"]


def encodings(n: int = 20000, rounds: int = 5) -> dict[str, dict[str, float]]:
    """Messages/s and compressed bytes/message of an IR value through mcap's writer, per
    encoding; the best of ``rounds`` alternating rounds (the least disturbed by other work)."""
    best: dict[str, dict[str, float]] = {}
    for _ in range(rounds):
        for label, figures in _encodings_once(n).items():
            if label not in best or figures["messages_per_s"] > best[label]["messages_per_s"]:
                best[label] = figures
    return best


def _encodings_once(n: int) -> dict[str, dict[str, float]]:
    rng = np.random.default_rng(0)
    values = np.rint(rng.uniform(40, 900, size=(n, IR.size)))
    flat = FlatEncoder(IR.size, "double").encode
    names = IR.channels
    out = {}
    for label, encoding, schema, encode in (
        ("protobuf", "protobuf", stream_schema(IR, False), lambda v: flat(v)),
        ("json", "json", ("agv/ir", b"{}"), lambda v: json.dumps(dict(zip(names, v.tolist()))).encode()),
    ):
        buf = io.BytesIO()
        writer = Writer(buf, compression=CompressionType.ZSTD)
        writer.start()
        sid = writer.register_schema(schema[0], "protobuf" if encoding == "protobuf" else "jsonschema", schema[1])
        cid = writer.register_channel("agv/ir/true", encoding, sid)
        start = time.perf_counter()
        for i in range(n):
            t = i * 50_000_000
            writer.add_message(cid, t, encode(values[i]), t)
        writer.finish()
        seconds = time.perf_counter() - start
        out[label] = {"messages_per_s": n / seconds, "bytes_per_message": len(buf.getvalue()) / n,
                      "us_per_message": 1e6 * seconds / n}
    return out


def transforms(n_frames: int = 16, n: int = 2000, rounds: int = 5) -> dict[str, float]:
    """µs per ``foxglove.FrameTransforms`` of ``n_frames`` frames: the template encoder against
    building the message objects (best of ``rounds``)."""
    frames = [f"arm/link{i}" for i in range(n_frames)]
    poses = np.random.default_rng(0).normal(size=(n_frames, 7))
    encoder = TransformsEncoder(frames)

    def objects(t_ns: int) -> bytes:
        msg = FrameTransforms()
        for name, row in zip(frames, poses.tolist()):
            tr = msg.transforms.add(parent_frame_id="world", child_frame_id=name)
            tr.timestamp.FromNanoseconds(t_ns)
            tr.translation.x, tr.translation.y, tr.translation.z = row[:3]
            tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w = row[3:]
        return msg.SerializeToString()

    out = {}
    for label, encode in (("template", lambda t: encoder.encode(t, poses)), ("objects", objects)):
        best = math.inf
        for _ in range(rounds):
            start = time.perf_counter()
            for i in range(n):
                encode(i * 50_000_000)
            best = min(best, time.perf_counter() - start)
        out[label] = 1e6 * best / n
    return out
