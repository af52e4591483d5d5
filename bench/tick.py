"""Speed of the full twin tick against bare pybullet stepping of the same scene.

Protocol (one process, one core):

1. **twin**: build the mission's twin and run it for N ticks; every motor command the units
   send to pybullet is recorded with its tick (``experiments.RecordingClient``).
2. **bare, same motion**: build the same scene afresh and step it N times, replaying only the
   recorded motor calls at their ticks (``experiments.Replay``): the same physics, with none
   of the twin's planning, sensing, masking or logging. Its final state hash must equal the twin's (printed), which
   proves the baseline simulated the same thing.
3. **bare, idle**: the same scene stepped N times with no command at all (the robots hold their
   start posture), for reference.
4. **twin with the run digest**: step 1 again with a :class:`logs.sink.DigestSink` as the sink,
   the fingerprint every ``celltwin run`` computes over every record.
5. **the full job**: what ``celltwin run`` does for the same N ticks (:func:`missions.runner.run_mission`
   with the mission's ``max_duration_s`` cut to N ticks): the digest, the detection figures' stage
   recorder where the service watches, the 3D view's pose probe and the MCAP log (written to a
   temporary file), timed around the episode as the run summary's wall time is.

The bare baselines step ``World.step`` by hand on purpose: they measure pybullet alone.

Each is repeated ``--repeats`` times, interleaved, and the median is reported. The ratio is
twin ticks/s over bare same-motion steps/s; the real-time factor is simulated time over wall
time of the twin run.

    python bench/tick.py [--mission default] [--ticks 3000] [--repeats 3] [--json FILE]

``--mission shift`` is the job ``celltwin run`` runs with no argument (faults, the service, the
AGV localising, the log).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from cell.world import World
from experiments import RecordingClient, Replay
from logs.sink import DigestSink
from missions.files import bundled
from missions.runner import build_twin, load_mission, run_mission, with_changes


def twin_run(mission, ticks: int, sink=None) -> tuple[float, dict, str, float]:
    """(seconds, recorded motor calls, final state hash, simulated seconds) of ``ticks`` twin ticks."""
    world = World(mission.world, seed=mission.seed)
    recorder = world.client = RecordingClient(world.client, world)
    twin = build_twin(mission, world=world, sink=sink)
    start = time.perf_counter()
    for _ in range(ticks):
        twin.tick()
    seconds = time.perf_counter() - start
    result = (seconds, dict(recorder.calls), world.state_hash(), world.t_ns * 1e-9)
    world.close()
    return result


def job_run(mission, ticks: int, folder: str) -> float:
    """Seconds of ``ticks`` ticks of the whole ``celltwin run`` job, its MCAP log in ``folder``."""
    dt_s = 1.0 / mission.world.physics.rate_hz
    job = with_changes(mission, **{"max_duration_s": ticks * dt_s, "log.sink": "mcap",
                                   "log.path": str(Path(folder) / "job.mcap")})
    summary = run_mission(job)
    if summary.ticks != ticks:
        raise RuntimeError(f"the job ran {summary.ticks} ticks, not {ticks}: the mission ended first (use fewer --ticks)")
    return summary.wall_time_s


def bare_run(mission, ticks: int, calls: dict | None) -> tuple[float, str]:
    """(seconds, final state hash) of ``ticks`` bare steps, replaying ``calls`` if given."""
    twin = build_twin(mission)
    world = twin.world
    replay = Replay(world, calls or {})
    start = time.perf_counter()
    replay.run(ticks)
    seconds = time.perf_counter() - start
    digest = world.state_hash()
    world.close()
    return seconds, digest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="default", help="bundled mission name or a mission file")
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    path = Path(args.mission) if args.mission.endswith((".yaml", ".yml")) else bundled(args.mission)
    mission = load_mission(path)
    twin_s, digest_s, job_s, bare_s, idle_s = [], [], [], [], []
    same = True
    folder = tempfile.mkdtemp(prefix="celltwin-tick-")
    for _ in range(args.repeats):
        seconds, calls, twin_hash, sim_s = twin_run(mission, args.ticks)
        twin_s.append(seconds)
        digest_s.append(twin_run(mission, args.ticks, sink=DigestSink())[0])
        job_s.append(job_run(mission, args.ticks, folder))
        seconds, bare_hash = bare_run(mission, args.ticks, calls)
        bare_s.append(seconds)
        same &= bare_hash == twin_hash
        idle_s.append(bare_run(mission, args.ticks, None)[0])
    n = args.ticks
    twin_rate, digest_rate, job_rate, bare_rate, idle_rate = (n / statistics.median(s)
                                                              for s in (twin_s, digest_s, job_s, bare_s, idle_s))
    load = os.getloadavg()[0]
    print(f"mission {mission.name}, {n} ticks at {mission.world.physics.rate_hz} Hz, median of {args.repeats}, "
          f"load average {load:.2f} on {os.cpu_count()} cores")
    print(f"bare stepping, idle scene        {idle_rate:10.0f} steps/s")
    print(f"bare stepping, same motion       {bare_rate:10.0f} steps/s   (state hash equal to the twin's: {same})")
    slots = (f"{len(mission.faults)} fault specs" if mission.faults else "no faults",
             "pass-through masker" if mission.predictor.mode == "off" else
             f"masker {mission.predictor.masker} ({mission.predictor.mode})",
             "the AGV localising" if mission.agv is not None and mission.agv.localise else "no localisation")
    print(f"full twin tick                   {twin_rate:10.0f} ticks/s   ({', '.join(slots)}, no sink)")
    print(f"full twin tick with run digest   {digest_rate:10.0f} ticks/s   (what `celltwin run --no-log` records)")
    print(f"the full job with its MCAP log   {job_rate:10.0f} ticks/s   (what `celltwin run` does)")
    figures = {
        "tick_ratio": twin_rate / bare_rate,
        "tick_ratio_with_digest": digest_rate / bare_rate,
        "tick_ratio_job": job_rate / bare_rate,
        "tick_ratio_idle": twin_rate / idle_rate,
        "real_time_factor": sim_s / statistics.median(twin_s),
        "ticks_per_s": twin_rate,
        "bare_steps_per_s": bare_rate,
        "same_motion": same,
        "load_average": load,
    }
    print(f"tick ratio: {figures['tick_ratio']:.3f}   (twin / bare same motion, target >= 0.75)")
    print(f"tick ratio with digest: {figures['tick_ratio_with_digest']:.3f}")
    print(f"tick ratio of the full job: {figures['tick_ratio_job']:.3f}   (faults, service, log: the aim is 0.6)")
    print(f"tick ratio idle: {figures['tick_ratio_idle']:.3f}")
    print(f"real-time factor: {figures['real_time_factor']:.1f}   (target >= 30)")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
