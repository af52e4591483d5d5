"""CPU cost of the run's sinks alone: the run digest and the MCAP log, over a job's own records.

Protocol (one process):

1. **record**: the mission's job (``celltwin run``'s, cut to ``--ticks``) runs once with a
   recording sink beside its own, which keeps a copy of every call the sinks get (open, each
   value, each event, close), in order.
2. **replay**: the recorded calls go ``--repeats`` times through what ``celltwin run`` writes
   them to, a :class:`logs.sink.TeeSink` of a :class:`logs.sink.DigestSink` and a
   :class:`logs.mcap_sink.McapSink` (a file in a temporary folder, opened and closed in the
   span), and as often through the digest alone, alternating. The first replay fills the
   process's caches (the log's meshes) and is not counted.

Printed: the process's CPU time per tick of the job, the best (least disturbed) and the median
replay, for the two sinks and for the digest alone, and the replayed digest against the job's
(equal: the replay is the same records). No physics, no service: this is what the sinks cost
beside a tick, not in it (the tick's caches are not theirs).

    python bench/sink_cost.py [--mission shift] [--ticks 3000] [--repeats 15] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from logs.mcap_sink import McapSink
from logs.sink import DigestSink, TeeSink
from missions.files import mission_path
from missions.runner import load_mission, run_mission, with_changes


class Recorder:
    """A sink that keeps a copy of every call, in order."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def open(self, run) -> None:
        self.calls.append(("open", run))

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        self.calls.append(("write", topic, t_ns, np.array(value)))

    def event(self, event) -> None:
        self.calls.append(("event", event))

    def close(self, status: str) -> None:
        self.calls.append(("close", status))


def replay(calls: list[tuple], sink) -> float:
    """CPU seconds of ``calls`` through ``sink``."""
    start = time.process_time()
    for call in calls:
        kind = call[0]
        if kind == "write":
            sink.write(call[1], call[2], call[3])
        elif kind == "event":
            sink.event(call[1])
        elif kind == "open":
            sink.open(call[1])
        else:
            sink.close(call[1])
    return time.process_time() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="shift", help="bundled mission name or a mission file")
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats: at least 1")
    mission = load_mission(mission_path(args.mission))
    folder = Path(tempfile.mkdtemp(prefix="celltwin-sink-cost-"))
    n = args.ticks
    job = with_changes(mission, **{"max_duration_s": n / mission.world.physics.rate_hz, "log.sink": "mcap",
                                   "log.path": str(folder / "job.mcap")})
    recorder = Recorder()
    summary = run_mission(job, sink=recorder)
    calls = recorder.calls

    def both() -> TeeSink:
        return TeeSink(DigestSink(), McapSink(folder / "replay.mcap"))

    replay(calls, both())
    logged, digest_only = [], []
    for _ in range(args.repeats):
        tee = both()
        logged.append(replay(calls, tee))
        digest = DigestSink()
        digest_only.append(replay(calls, digest))
    same = digest.hexdigest() == tee.sinks[0].hexdigest() == summary.digest
    load = os.getloadavg()[0]
    us = {k: {"best": min(v) / n * 1e6, "median": statistics.median(v) / n * 1e6}
          for k, v in (("digest_and_log", logged), ("digest", digest_only))}
    print(f"mission {mission.name}, {summary.ticks} ticks, {len(calls)} sink calls, {args.repeats} replays, "
          f"load average {load:.2f} on {os.cpu_count()} cores; the replayed digest equal to the job's: {same}")
    print(f"run digest and MCAP log: {us['digest_and_log']['best']:.2f} us CPU per tick   "
          f"(best; median {us['digest_and_log']['median']:.2f})")
    print(f"run digest alone: {us['digest']['best']:.2f} us CPU per tick   (best; median {us['digest']['median']:.2f})")
    if args.json:
        args.json.write_text(json.dumps({"us_cpu_per_tick": us, "ticks": summary.ticks, "calls": len(calls),
                                         "repeats": args.repeats, "same_digest": same, "mission": mission.name,
                                         "load_average": load}, indent=2) + "\n")


if __name__ == "__main__":
    main()
