"""Cost of the MCAP log, as a ratio to the unlogged tick in the same process.

Protocol (one process):

1. **unlogged**: the mission's twin as ``celltwin run --no-log`` composes it (the run digest,
   no log, no pose probe), one episode (``Twin.run_episode``).
2. **logged**: the same mission and seed as ``celltwin run`` composes it, writing an MCAP file
   (every stream stage, events, frame poses at 20 Hz, zstd chunks flushed per simulated second);
   the episode includes opening and closing the file.

The two alternate ``--repeats`` times and the medians of the process's CPU time over the
episode are compared: ratio = logged / unlogged (target <= 1.15); the wall-time ratio is
printed beside it (on a shared machine it is the noisier one). Both give the same digest
(checked). The script also measures the two
message encodings the log could use for a stream value (an 8-channel IR reading): protobuf
from a pre-built template, as the sink writes it, and JSON with named channels, each written
through mcap's writer with zstd chunks: messages per second and compressed bytes per message;
and a 16-frame ``foxglove.FrameTransforms`` from its template against message objects.

    python bench/logging_cost.py [--mission default] [--repeats 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
import time
from pathlib import Path

from cell.poses import PoseProbe
from logs.costs import encodings, transforms
from logs.mcap_sink import McapSink
from logs.reader import open_log
from logs.sink import DigestSink, TeeSink
from missions.files import bundled
from missions.runner import build_twin, load_mission, run_info


def episode(mission, log_path: Path | None) -> tuple[float, float, str]:
    """(CPU seconds, wall seconds, digest) of one episode, composed as ``run_mission`` composes
    it: the run digest, plus the MCAP sink and the pose probe when logging."""
    digest = DigestSink()
    sinks = [digest] + ([McapSink(log_path)] if log_path else [])
    twin = build_twin(mission, sink=TeeSink(*sinks))
    world = twin.world
    if log_path:
        twin.hooks = (*twin.hooks, PoseProbe.at_rate(world.dt_ns))
    try:
        info = run_info(mission, world.dt_ns)
        max_ticks = math.ceil(mission.max_duration_s / world.dt_s)
        c0, w0 = time.process_time(), time.perf_counter()
        twin.run_episode(info, max_ticks)
        return time.process_time() - c0, time.perf_counter() - w0, digest.hexdigest()
    finally:
        world.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mission", default="default", help="bundled mission name or a mission file")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    path = Path(args.mission) if Path(args.mission).is_file() else bundled(args.mission)
    mission = load_mission(path)
    plain, logged, plain_wall, logged_wall = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "run.mcap"
        episode(mission, None)  # warm-up: imports, first pybullet client
        for _ in range(args.repeats):
            c0, w0, d0 = episode(mission, None)
            c1, w1, d1 = episode(mission, log)
            if d0 != d1:
                raise SystemExit(f"the logged run's digest {d1[:16]} differs from the unlogged one's {d0[:16]}")
            plain.append(c0)
            logged.append(c1)
            plain_wall.append(w0)
            logged_wall.append(w1)
        size = log.stat().st_size
        info = open_log(log).info()
        messages, sim_s, chunks = info.messages, (info.end_ns - info.start_ns) * 1e-9, info.chunks
    p, q = statistics.median(plain), statistics.median(logged)
    ratio = q / p
    wall_ratio = statistics.median(logged_wall) / statistics.median(plain_wall)
    enc = encodings()
    print(f"mission: {mission.name} (seed {mission.seed}), {sim_s:.2f} s simulated, {args.repeats} repeats, medians")
    print(f"unlogged episode: {p:.3f} s CPU ({statistics.median(plain_wall):.3f} s wall)")
    print(f"logged episode: {q:.3f} s CPU ({statistics.median(logged_wall):.3f} s wall; {messages} messages, "
          f"{chunks} chunks, {size / 1024:.1f} KiB, {messages / sim_s:.0f} messages per simulated second)")
    print(f"logging cost per message: {1e6 * (q - p) / messages:.2f} us CPU")
    print(f"wall-time ratio: {wall_ratio:.2f} (shared machines make it noisier than CPU time)")
    print(f"logging overhead ratio: {ratio:.2f} (CPU time; target <= 1.15{'' if ratio <= 1.15 else ': NOT MET'})")
    for label, e in enc.items():
        print(f"encoding {label}: {e['messages_per_s']:.0f} messages/s through mcap's writer, "
              f"{e['us_per_message']:.2f} us each (best of 5 rounds), {e['bytes_per_message']:.1f} bytes/message compressed")
    tf = transforms()
    print(f"frame transforms (16 frames): {tf['template']:.1f} us from the template, "
          f"{tf['objects']:.1f} us through message objects")
    if args.json:
        args.json.write_text(json.dumps({
            "mission": mission.name, "seed": mission.seed, "repeats": args.repeats, "sim_time_s": sim_s,
            "unlogged_cpu_s": plain, "logged_cpu_s": logged, "unlogged_wall_s": plain_wall,
            "logged_wall_s": logged_wall, "ratio": ratio, "wall_ratio": wall_ratio, "messages": messages, "chunks": chunks,
            "file_bytes": size, "encodings": enc, "frame_transforms_us": tf,
        }, indent=2) + "\n")


if __name__ == "__main__":
    main()
