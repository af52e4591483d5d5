"""Cost of the MCAP log, as a ratio to the unlogged tick in the same process.

Protocol (one process):

1. **unlogged**: the mission as ``celltwin run --no-log`` runs it (the run digest, no log, no
   pose probe); the time is the episode's wall time (``RunSummary.wall_time_s``).
2. **logged**: the same mission and seed as ``celltwin run`` runs it, writing an MCAP file
   (every stream stage, events, frame poses at 20 Hz, zstd chunks flushed per simulated second);
   the time includes opening and closing the file.

The two alternate ``--repeats`` times and the medians are compared: ratio = logged / unlogged
(target <= 1.15). Both runs give the same digest (checked). The script also measures the two
message encodings the log could use for a stream value (an 8-channel IR reading): protobuf
from a pre-built template, as the sink writes it, and JSON with named channels, each written
through mcap's writer with zstd chunks: messages per second and compressed bytes per message.

    python bench/logging_cost.py [--mission default] [--repeats 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import io
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from common.streams import IR
from logs.mcap_sink import McapSink
from logs.topics import stream_schema
from logs.wire import FlatEncoder
from missions.files import bundled
from missions.runner import load_mission, run_mission
from missions.schema import LogSection


def episode(mission, log_path: Path | None) -> tuple[float, str, int]:
    """(wall seconds of the episode, digest, messages logged) of one run."""
    section = LogSection(sink="mcap", path=str(log_path)) if log_path else LogSection(sink="none")
    summary = run_mission(mission.model_copy(update={"log": section}))
    return summary.wall_time_s, summary.digest, summary.records


def encodings(n: int = 20000) -> dict[str, dict[str, float]]:
    """Messages/s and compressed bytes/message of an IR value through mcap's writer, per encoding."""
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mission", default="default", help="bundled mission name or a mission file")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    path = Path(args.mission) if Path(args.mission).is_file() else bundled(args.mission)
    mission = load_mission(path)
    plain, logged, size, messages = [], [], 0, 0
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "run.mcap"
        episode(mission, None)  # warm-up: imports, first pybullet client
        for _ in range(args.repeats):
            t0, d0, _ = episode(mission, None)
            t1, d1, _ = episode(mission, log)
            if d0 != d1:
                raise SystemExit(f"the logged run's digest {d1[:16]} differs from the unlogged one's {d0[:16]}")
            plain.append(t0)
            logged.append(t1)
        size = log.stat().st_size
        from logs.reader import open_log

        info = open_log(log).info()
        messages, sim_s, chunks = info.messages, (info.end_ns - info.start_ns) * 1e-9, info.chunks
    p, q = statistics.median(plain), statistics.median(logged)
    ratio = q / p
    enc = encodings()
    print(f"mission: {mission.name} (seed {mission.seed}), {sim_s:.2f} s simulated, {args.repeats} repeats, medians")
    print(f"unlogged episode: {p:.3f} s wall")
    print(f"logged episode: {q:.3f} s wall ({messages} messages, {chunks} chunks, {size / 1024:.1f} KiB, "
          f"{messages / sim_s:.0f} messages per simulated second)")
    print(f"logging cost per message: {1e6 * (q - p) / messages:.2f} us")
    print(f"logging overhead ratio: {ratio:.2f} (target <= 1.15{'' if ratio <= 1.15 else ': NOT MET'})")
    for label, e in enc.items():
        print(f"encoding {label}: {e['messages_per_s']:.0f} messages/s through mcap's writer, "
              f"{e['us_per_message']:.2f} us each, {e['bytes_per_message']:.1f} bytes/message compressed")
    if args.json:
        args.json.write_text(json.dumps({
            "mission": mission.name, "seed": mission.seed, "repeats": args.repeats, "sim_time_s": sim_s,
            "unlogged_s": plain, "logged_s": logged, "ratio": ratio, "messages": messages, "chunks": chunks,
            "file_bytes": size, "encodings": enc,
        }, indent=2) + "\n")


if __name__ == "__main__":
    main()
