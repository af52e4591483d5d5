"""LP1 generation in the twin: instances per second at 1 and 2 workers, the parallel efficiency,
and the per-worker rate against bare pybullet stepping of the same episodes.

Protocol (one invocation; at the real file's size, 88 instances, seed 0 by default):

1. **1 and 2 workers**, ``--repeats`` pairs (2 by default): the N instances (seed S, the real
   file's class mix) generated as ``celltwin dataset lp1`` does (``datasets_lp1.generate``, draws
   that miss their staged outcome drawn again), first on 1 worker (in this process), then on 2
   worker processes (forked where the platform can); wall time of each whole run, the pool's
   start-up included. Every run must give the same windows (checked). Efficiency = rate(2) /
   (2 rate(1)) of each pair, one pair right after the other so that both see the same load; the
   median pair is the headline. Also the steady-state rate of each 2-worker run, from its first
   finished chunk to its last (the pool's start-up left out).
2. **per-worker ratio to bare stepping**: the N instances once more, one after the other in this
   process (``datasets_lp1.run_instance``), each followed by its bare runs, so that the twin and
   the bare runs see the same load on a shared machine. Every episode the instance ran (the kept
   draw and any redrawn one) is run once more untimed with an ``experiments.RecordingClient`` on
   its world's client, recording by physics tick every motor call the arm's unit sends to
   pybullet and every body call the staged scenario makes while it runs (the collision's box
   launched and held afloat, the brittle plate removed); its window must equal the generator's
   (checked). Then the same world, arm, start pose and staged bodies are built afresh and
   stepped by hand (``World.step``) as many physics steps as the episode took, making only the
   recorded calls at their ticks (``experiments.Replay``): the episode's physics, contacts
   included, with none of the twin's planning, sensing, faults, hooks or detection. Timed: the
   build, the stepping and closing the world, as in the twin's time. Per-worker ratio = rate of
   the instances (the sum of their wall times) / bare rate, both in instances per second. The
   bare run's final state (``World.state_hash``: every body's pose and velocity, every joint's
   position and velocity) is compared with the recorded episode's: at seed 0 they are
   bit-identical in every episode, so the baseline stepped the same physics.

The figures depend on what else the machine runs (the 2-worker run most, as it needs both cores
of a 2-core machine); the load average is printed at the start and at the end. Each headline
figure is printed on a line of its own (``per-worker ratio: 0.90``); ``--json FILE`` writes them
all, with the bare runs' checks.

    python bench/lp1_generation.py [--instances 88] [--seed 0] [--repeats 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from cell.campaign import LP1_ARM, opening_for, place_for_approach  # noqa: E402
from common.streams import WRENCH  # noqa: E402
from experiments import BODY_CALLS, MOTOR_CALLS, RecordingClient, Replay  # noqa: E402
from faults.grasp_scenarios import Scene, scenario  # noqa: E402
from missions import datasets_lp1 as lp1  # noqa: E402
from robots.arm import Arm  # noqa: E402

RECORDED = MOTOR_CALLS + BODY_CALLS
"""The calls the bare run makes again: the arm's motor commands and the staged scenario's body changes."""


def _final_state(world, arm_body: int, part: int) -> np.ndarray:
    """The position of every joint of the arm (rad; m for the fingers), then the part's position
    (m) and orientation quaternion: (joints + 7,)."""
    c = world.client
    q = [s[0] for s in c.getJointStates(arm_body, range(c.getNumJoints(arm_body)))]
    pos, orn = c.getBasePositionAndOrientation(part)
    return np.array([*q, *pos, *orn])


def recorded_episode(name: str, params: dict[str, float], world_seed: int) -> dict:
    """:func:`missions.datasets_lp1.run_episode`'s episode, built and run the same way, with a
    :class:`experiments.RecordingClient` on the world's client from before the arm is built; the
    calls of the build are dropped (the bare run builds the scene itself), those of the run kept.
    It must stay the generator's episode: :func:`throughput` checks its window and ticks against
    the generator's for every instance.

    Returns ``window`` ((15, 6) counts or None), ``ticks``, ``calls`` (tick -> recorded calls),
    ``hash`` (``World.state_hash`` at the end) and ``state`` (:func:`_final_state`).
    """
    staged = scenario(name)(params)
    with lp1.episode_world(world_seed) as world:
        recorder = world.client = RecordingClient(world.client, world, RECORDED)
        episode = lp1.build_episode(world, staged, params)
        recorder.calls.clear()
        ticks = episode.twin.run(round(lp1.MAX_EPISODE_S / world.dt_s))
        return {"window": episode.approach.window(), "ticks": ticks, "calls": dict(recorder.calls),
                "hash": world.state_hash(), "state": _final_state(world, episode.unit.arm.body, episode.part)}


def bare_episode(name: str, params: dict[str, float], world_seed: int, ticks: int, calls: dict) -> dict:
    """The episode's scene built as the generator builds it, stepped ``ticks`` times by hand,
    making the recorded ``calls`` at their ticks. Returns ``seconds`` (build, stepping and
    closing the world; the state read at the end left out), ``hash`` and ``state`` as
    :func:`recorded_episode`."""
    start = time.perf_counter()
    staged = scenario(name)(params)
    world = lp1.episode_world(world_seed)
    try:
        client = world.client
        part, size, top = lp1.part_top(world)
        opening = opening_for(size)
        arm = Arm(client, LP1_ARM, dt_ns=world.dt_ns)
        arm.wrist_sensor(world.generator(WRENCH.name))
        place_for_approach(arm, staged, top, opening, params["speed"], params["lead_s"])
        staged.build(Scene(client, arm, part, top, size, opening, params["speed"], arm.config.max_accel, world.dt_s))
        Replay(world, calls).run(ticks)
        stepped = time.perf_counter()
        out = {"hash": world.state_hash(), "state": _final_state(world, arm.body, part)}
    finally:
        read = time.perf_counter()
        world.close()
    out["seconds"] = stepped - start + time.perf_counter() - read
    return out


def instance_draws(task: lp1.Task, attempts: int) -> list[tuple[dict[str, float], int]]:
    """(parameters, world seed) of the instance's first ``attempts`` draws (replaying its generator)."""
    rng = np.random.default_rng(lp1.instance_seed(task.seed, task.index))
    kind = scenario(task.scenario)
    out = []
    for _ in range(attempts):
        params = kind.draw(rng)
        out.append((params, int(rng.integers(2**31))))
    return out


def scaling(instances: int, seed: int, repeats: int) -> dict:
    """Step 1: ``repeats`` pairs of a 1-worker and a 2-worker run of the whole generation."""
    pairs, reference = [], None
    for _ in range(repeats):
        pair = {}
        for workers in (1, 2):
            marks: list[tuple[float, int]] = []
            t = time.perf_counter()
            results = lp1.generate(instances, seed, workers=workers,
                                   progress=lambda n: marks.append((time.perf_counter(), n)))
            seconds = time.perf_counter() - t
            if reference is None:
                reference = results
            elif not all(np.array_equal(a.window, b.window) for a, b in zip(reference, results)):
                raise RuntimeError(f"the {workers}-worker run gave other windows than the first run")
            pair[f"seconds_{workers}"] = seconds
            if workers == 2:  # steady state: from the first finished chunk to the last
                pair["steady_2"] = ((instances - marks[0][1]) / (marks[-1][0] - marks[0][0])
                                    if len(marks) > 1 else float("nan"))
        pair["efficiency"] = pair["seconds_1"] / (2 * pair["seconds_2"])
        pair["load_average"] = os.getloadavg()[0]
        pairs.append(pair)
    middle = sorted(pairs, key=lambda p: p["efficiency"])[(len(pairs) - 1) // 2]
    return {
        "pairs": pairs, "same_windows": True,
        "rate_1_worker": instances / middle["seconds_1"], "rate_2_workers": instances / middle["seconds_2"],
        "efficiency": middle["efficiency"], "rate_2_workers_steady": middle["steady_2"],
        "efficiency_steady": middle["steady_2"] * middle["seconds_1"] / (2 * instances),
    }


def bare_ratio(instances: int, seed: int) -> dict:
    """Step 2: the instances one by one, each followed by its bare runs."""
    tasks = lp1.plan_tasks(instances, seed)
    twin_s, bare_s, bare_kept_s = 0.0, 0.0, 0.0
    episodes, same_hash, max_diff, bare_ticks, ticks, attempts = 0, 0, 0.0, 0, 0, 0
    for task in tasks:  # interleaved, so that the twin and the bare runs see the same load on a shared machine
        t = time.perf_counter()
        result = lp1.run_instance(task)
        twin_s += time.perf_counter() - t
        ticks += result.ticks
        attempts += int(result.params["attempt"])
        draws = instance_draws(task, int(result.params["attempt"]) + 1)
        for attempt, (params, world_seed) in enumerate(draws):
            rec = recorded_episode(task.scenario, params, world_seed)
            kept = attempt == len(draws) - 1
            if kept and (rec["ticks"] != result.ticks or not np.array_equal(rec["window"], result.window)):
                raise RuntimeError(f"instance {task.index}: the recorded episode differs from the generator's")
            bare = bare_episode(task.scenario, params, world_seed, rec["ticks"], rec["calls"])
            bare_s += bare["seconds"]
            bare_kept_s += bare["seconds"] if kept else 0.0
            episodes += 1
            bare_ticks += rec["ticks"]
            same_hash += bare["hash"] == rec["hash"]
            max_diff = max(max_diff, float(np.abs(bare["state"] - rec["state"]).max()))
    rate, bare, bare_kept = instances / twin_s, instances / bare_s, instances / bare_kept_s
    return {
        "seconds_instances": twin_s, "rate_instances": rate, "seconds_bare": bare_s,
        "bare_rate": bare, "per_worker_ratio_to_bare": rate / bare,
        "bare_rate_kept_draws_only": bare_kept, "per_worker_ratio_kept_draws_only": rate / bare_kept,
        "bare_episodes": episodes, "bare_ticks": bare_ticks, "bare_same_state_hash": same_hash,
        "bare_max_state_difference": max_diff, "ticks": ticks, "redrawn_attempts": attempts,
    }


def throughput(instances: int, seed: int, repeats: int = 2) -> dict:
    load_start = os.getloadavg()
    out = {"instances": instances, "seed": seed, "repeats": repeats, **scaling(instances, seed, repeats)}
    out.update(bare_ratio(instances, seed))
    out.update({"cpus": os.cpu_count(), "load_average_start": load_start, "load_average": os.getloadavg(),
                "python": platform.python_version()})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--instances", type=int, default=88)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2, help="pairs of 1- and 2-worker runs (the median pair is the headline)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    if args.instances < 1 or args.repeats < 1:
        parser.error("--instances and --repeats must be at least 1")
    out = {"throughput": throughput(args.instances, args.seed, args.repeats)}
    t = out["throughput"]
    print(f"LP1 generation, {t['instances']} instances (seed {t['seed']}, {t['ticks']} physics steps, "
          f"{t['redrawn_attempts']} draws redone)")
    for i, p in enumerate(t["pairs"]):
        print(f"  pair {i + 1}: 1 worker {t['instances'] / p['seconds_1']:.2f} instances/s ({p['seconds_1']:.1f} s), "
              f"2 workers {t['instances'] / p['seconds_2']:.2f} instances/s ({p['seconds_2']:.1f} s, pool start-up "
              f"included; steady state {p['steady_2']:.2f}), efficiency {p['efficiency']:.2f}, "
              f"load average {p['load_average']:.2f}")
    print(f"  every run gave the same windows: {t['same_windows']}")
    print(f"  the median pair's 2-worker steady state (first finished chunk to last, start-up left out): "
          f"{t['rate_2_workers_steady']:.2f} instances/s, efficiency {t['efficiency_steady']:.2f}")
    print(f"  the instances one by one, each followed by its bare runs: {t['rate_instances']:.2f} instances/s "
          f"({t['seconds_instances']:.1f} s)")
    print(f"  bare pybullet stepping of the same {t['bare_episodes']} episodes ({t['bare_ticks']} steps, the redone "
          f"draws included): {t['bare_rate']:.2f} instances/s ({t['seconds_bare']:.1f} s); kept draws only "
          f"{t['bare_rate_kept_draws_only']:.2f} instances/s (ratio {t['per_worker_ratio_kept_draws_only']:.2f})")
    print(f"  bare final state equal to the episode's: {t['bare_same_state_hash']} of {t['bare_episodes']} "
          f"(state hash); largest difference of the arm's joints and the part's pose {t['bare_max_state_difference']:.1e}")
    print(f"rate 1 worker: {t['rate_1_worker']:.2f}   (instances/s)")
    print(f"rate 2 workers: {t['rate_2_workers']:.2f}   (instances/s, pool start-up included, target >= 10)")
    print(f"parallel efficiency: {t['efficiency']:.2f}   (target >= 0.85)")
    print(f"per-worker ratio: {t['per_worker_ratio_to_bare']:.2f}   (the instances one by one / bare stepping of the same episodes, "
          f"target >= 0.75)")
    print(f"load average: {t['load_average_start'][0]:.2f} at the start, {t['load_average'][0]:.2f} at the end "
          f"({t['cpus']} CPUs)")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
