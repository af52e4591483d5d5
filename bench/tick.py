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
time of the twin run. Each run is timed in wall time and in the process's CPU time over the same
span (for the job, the span its wall time covers: the run's metadata and :meth:`cell.twin.Twin.run_episode`): on
a shared machine, wall time moves with what else runs, CPU time much less, so the CPU-time ratios
(``*_cpu``) are the ones to compare runs made at different loads.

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
from contextlib import contextmanager
from pathlib import Path

from cell.twin import Twin
from cell.world import World
from experiments import RecordingClient, Replay
from logs.sink import DigestSink
from missions import runner
from missions.files import mission_path
from missions.runner import build_twin, load_mission, run_mission, with_changes


def twin_run(mission, ticks: int, sink=None) -> tuple[tuple[float, float], dict, str, float]:
    """((wall, CPU seconds), recorded motor calls, final state hash, simulated seconds) of ``ticks`` twin ticks."""
    world = World(mission.world, seed=mission.seed)
    recorder = world.client = RecordingClient(world.client, world)
    twin = build_twin(mission, world=world, sink=sink)
    start, cpu = time.perf_counter(), time.process_time()
    for _ in range(ticks):
        twin.tick()
    seconds = (time.perf_counter() - start, time.process_time() - cpu)
    result = (seconds, dict(recorder.calls), world.state_hash(), world.t_ns * 1e-9)
    world.close()
    return result


@contextmanager
def _episode_cpu(spans: list[float]):
    """Appends to ``spans`` the CPU seconds of each run inside the block over the span its wall
    time covers: from the run's metadata (``missions.runner.run_info``, the first thing the timed
    span does) to the end of :meth:`Twin.run_episode`."""
    original_info, original_episode = runner.run_info, Twin.run_episode
    starts: list[float] = []

    def info(*args, **kwargs):
        starts.append(time.process_time())
        return original_info(*args, **kwargs)

    def episode(self, *args, **kwargs):
        try:
            return original_episode(self, *args, **kwargs)
        finally:
            spans.append(time.process_time() - starts.pop())

    runner.run_info, Twin.run_episode = info, episode
    try:
        yield spans
    finally:
        runner.run_info, Twin.run_episode = original_info, original_episode


def job_run(mission, ticks: int, folder: str) -> float:
    """Seconds of ``ticks`` ticks of the whole ``celltwin run`` job, its MCAP log in ``folder``."""
    return job_times(mission, ticks, folder)[0]


def job_times(mission, ticks: int, folder: str) -> tuple[float, float]:
    """(wall, CPU seconds) of ``ticks`` ticks of the whole ``celltwin run`` job, its MCAP log in ``folder``."""
    dt_s = 1.0 / mission.world.physics.rate_hz
    job = with_changes(mission, **{"max_duration_s": ticks * dt_s, "log.sink": "mcap",
                                   "log.path": str(Path(folder) / "job.mcap")})
    with _episode_cpu([]) as cpu:
        summary = run_mission(job)
    if summary.ticks != ticks:
        raise RuntimeError(f"the job ran {summary.ticks} ticks, not {ticks}: the mission ended first (use fewer --ticks)")
    return summary.wall_time_s, cpu[0]


def bare_run(mission, ticks: int, calls: dict | None) -> tuple[tuple[float, float], str]:
    """((wall, CPU seconds), final state hash) of ``ticks`` bare steps, replaying ``calls`` if given."""
    twin = build_twin(mission)
    world = twin.world
    replay = Replay(world, calls or {})
    start, cpu = time.perf_counter(), time.process_time()
    replay.run(ticks)
    seconds = (time.perf_counter() - start, time.process_time() - cpu)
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
    mission = load_mission(mission_path(args.mission))
    runs: dict[str, list[tuple[float, float]]] = {k: [] for k in ("twin", "digest", "job", "bare", "idle")}
    same = True
    folder = tempfile.mkdtemp(prefix="celltwin-tick-")
    for _ in range(args.repeats):
        seconds, calls, twin_hash, sim_s = twin_run(mission, args.ticks)
        runs["twin"].append(seconds)
        runs["digest"].append(twin_run(mission, args.ticks, sink=DigestSink())[0])
        runs["job"].append(job_times(mission, args.ticks, folder))
        seconds, bare_hash = bare_run(mission, args.ticks, calls)
        runs["bare"].append(seconds)
        same &= bare_hash == twin_hash
        runs["idle"].append(bare_run(mission, args.ticks, None)[0])
    n = args.ticks
    wall = {k: n / statistics.median(s for s, _ in v) for k, v in runs.items()}
    cpu = {k: n / statistics.median(c for _, c in v) for k, v in runs.items()}
    twin_rate, digest_rate, job_rate, bare_rate, idle_rate = (wall[k] for k in ("twin", "digest", "job", "bare", "idle"))
    load = os.getloadavg()[0]
    print(f"mission {mission.name}, {n} ticks at {mission.world.physics.rate_hz} Hz, median of {args.repeats}, "
          f"load average {load:.2f} on {os.cpu_count()} cores; per wall second (per CPU second)")
    print(f"bare stepping, idle scene        {idle_rate:10.0f} steps/s ({cpu['idle']:.0f})")
    print(f"bare stepping, same motion       {bare_rate:10.0f} steps/s ({cpu['bare']:.0f})   "
          f"(state hash equal to the twin's: {same})")
    slots = (f"{len(mission.faults)} fault specs" if mission.faults else "no faults",
             "pass-through masker" if mission.predictor.mode == "off" else
             f"masker {mission.predictor.masker} ({mission.predictor.mode})",
             "the AGV localising" if mission.agv is not None and mission.agv.localise else "no localisation")
    print(f"full twin tick                   {twin_rate:10.0f} ticks/s ({cpu['twin']:.0f})   ({', '.join(slots)}, no sink)")
    print(f"full twin tick with run digest   {digest_rate:10.0f} ticks/s ({cpu['digest']:.0f})   "
          f"(what `celltwin run --no-log` records)")
    print(f"the full job with its MCAP log   {job_rate:10.0f} ticks/s ({cpu['job']:.0f})   (what `celltwin run` does)")
    figures = {
        "tick_ratio": twin_rate / bare_rate,
        "tick_ratio_with_digest": digest_rate / bare_rate,
        "tick_ratio_job": job_rate / bare_rate,
        "tick_ratio_idle": twin_rate / idle_rate,
        "tick_ratio_cpu": cpu["twin"] / cpu["bare"],
        "tick_ratio_with_digest_cpu": cpu["digest"] / cpu["bare"],
        "tick_ratio_job_cpu": cpu["job"] / cpu["bare"],
        "real_time_factor": sim_s / statistics.median(s for s, _ in runs["twin"]),
        "ticks_per_s": twin_rate,
        "bare_steps_per_s": bare_rate,
        "same_motion": same,
        "load_average": load,
    }
    print(f"tick ratio: {figures['tick_ratio']:.3f}   (twin / bare same motion, target >= 0.75)")
    print(f"tick ratio with digest: {figures['tick_ratio_with_digest']:.3f}")
    print(f"tick ratio of the full job: {figures['tick_ratio_job']:.3f}   (faults, service, log: the aim is 0.6)")
    print(f"tick ratio idle: {figures['tick_ratio_idle']:.3f}")
    print(f"tick ratio in CPU time: {figures['tick_ratio_cpu']:.3f}")
    print(f"tick ratio with digest in CPU time: {figures['tick_ratio_with_digest_cpu']:.3f}")
    print(f"tick ratio of the full job in CPU time: {figures['tick_ratio_job_cpu']:.3f}")
    print(f"real-time factor: {figures['real_time_factor']:.1f}   (target >= 30)")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
