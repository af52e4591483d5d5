"""Generation of any UCI problem's twin file: instances per second on 1 and 2 workers, the
parallel efficiency, the same bytes from both, and the rate against bare pybullet stepping of as
many physics steps, in the same process.

Protocol (one invocation; problem N = ``--problem``, by default at the real file's size):

1. **1 and 2 workers**, ``--repeats`` pairs (2 by default): the instances (seed S) generated as
   ``celltwin dataset lp1`` / ``celltwin dataset lp --problem N`` do (LP1:
   :func:`missions.datasets_lp1.generate`; LP2..LP5: :func:`missions.datasets_lp.generate`),
   first on 1 worker (in this process), then on 2 worker processes, one right after the other
   so that both see the same load; wall time of each whole run, the pool's start-up included.
   Efficiency = rate(2) / (2 rate(1)) of each pair; the median pair is the headline. Also the
   steady-state rate of each 2-worker run, from its first finished chunk to its last.
2. **the same bytes**: every run is written with the generator's ``write_dataset`` to a
   temporary folder; the LP text files must be the same bytes (SHA-256) and the ``.npz`` beside
   them the same arrays (a zip's member times differ from run to run, its arrays may not).
3. **baseline, in this process**, after the pairs: for every instance of the first run, a world
   of the default cell at the generator's rate (:func:`missions.datasets_lp1.episode_world`, its
   world seed from the instance's index) with the arm (:data:`cell.campaign.LP1_ARM`) built,
   stepped by hand (``World.step``) as many physics steps as the instance's episode took, and
   closed: the physics floor with none of the twin's planning, sensing, faults, hooks, detection
   or staged bodies (and no redrawn episodes). Ratio = rate of the 1-worker runs (median pair) /
   bare rate. LP1's own bench (``bench/lp1_generation.py``) replays every episode's physics
   exactly instead; this floor is the one every problem has.

The figures depend on what else the machine runs (the 2-worker run most); the load average is
printed at the start and at the end. Headline figures each on a line of their own
(``parallel efficiency: 0.91``); ``--json FILE`` writes them all.

    python bench/lp_generation_all.py [--problem 1] [--instances N] [--seed 0] [--repeats 2] [--json FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from missions.lp_problems import PROBLEMS  # noqa: E402
from predictor.datasets import DatasetError, read_lp, resolve_data_path  # noqa: E402

TARGET_RATE = 10.0
"""Instances per second on 2 workers."""
TARGET_EFFICIENCY = 0.85


class BenchError(Exception):
    """Something the bench cannot do as asked; ``main`` prints it and exits 2."""


def generator(problem: int) -> tuple[Callable, Callable]:
    """``(generate(instances, seed, workers, progress), write(out, results, seed))`` of problem
    ``problem``'s generator; BenchError when its module is not in this checkout."""
    if problem not in PROBLEMS:
        raise BenchError(f"--problem: {problem} is not one of {', '.join(map(str, PROBLEMS))}")
    name = "missions.datasets_lp1" if problem == 1 else "missions.datasets_lp"
    try:
        gen = importlib.import_module(name)
    except ImportError as exc:
        if exc.name not in (name, None):
            raise
        raise BenchError(f"--problem {problem}: {name} (the twin's generator of LP{problem}) is not in this "
                         f"checkout; only --problem 1 can be measured here") from None
    if problem == 1:
        return (lambda n, seed, workers, progress: gen.generate(n, seed, workers=workers, progress=progress),
                lambda out, results, seed: gen.write_dataset(out, results, seed))
    return (lambda n, seed, workers, progress: gen.generate(problem, n, seed, workers=workers, progress=progress),
            lambda out, results, seed: gen.write_dataset(out, problem, results, seed))


def file_digest(data: Path) -> tuple[str, dict[str, np.ndarray]]:
    """SHA-256 of an LP text file, and the arrays of the ``.npz`` beside it (empty if none)."""
    arrays = data.with_name(data.name + ".npz")
    loaded = {}
    if arrays.is_file():
        with np.load(arrays) as z:
            loaded = {k: z[k] for k in z.files}
    return hashlib.sha256(data.read_bytes()).hexdigest(), loaded


def same_arrays(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def scaling(generate: Callable, write: Callable, instances: int | None, seed: int, repeats: int, folder: Path) -> dict:
    """Steps 1 and 2: ``repeats`` pairs of a 1-worker and a 2-worker run (``instances`` None: the
    generator's default); the first run's results are returned under ``results`` for the baseline."""
    pairs, reference, first = [], None, None
    for r in range(repeats):
        pair = {}
        for workers in (1, 2):
            marks: list[tuple[float, int]] = []
            t = time.perf_counter()
            results = generate(instances, seed, workers, lambda n: marks.append((time.perf_counter(), n)))
            seconds = time.perf_counter() - t
            instances = len(results)  # (the generator's default when None was asked)
            path = folder / f"run{r}-w{workers}.data"
            write(path, results, seed)
            digest = file_digest(path)
            if reference is None:
                reference, first = digest, results
            elif digest[0] != reference[0] or not same_arrays(digest[1], reference[1]):
                raise BenchError(f"the {workers}-worker run of pair {r + 1} wrote other bytes than the first run")
            pair[f"seconds_{workers}"] = seconds
            if workers == 2:  # steady state: from the first finished chunk to the last
                pair["steady_2"] = ((instances - marks[0][1]) / (marks[-1][0] - marks[0][0])
                                    if len(marks) > 1 else float("nan"))
        pair["efficiency"] = pair["seconds_1"] / (2 * pair["seconds_2"])
        pair["load_average"] = os.getloadavg()[0]
        pairs.append(pair)
    middle = sorted(pairs, key=lambda p: p["efficiency"])[(len(pairs) - 1) // 2]
    return {
        "instances": instances, "pairs": pairs, "same_bytes": True, "lp_sha256": reference[0], "results": first,
        "rate_1_worker": instances / middle["seconds_1"], "rate_2_workers": instances / middle["seconds_2"],
        "efficiency": middle["efficiency"], "rate_2_workers_steady": middle["steady_2"],
        "efficiency_steady": middle["steady_2"] * middle["seconds_1"] / (2 * instances),
    }


def bare_stepping(ticks: list[int]) -> dict:
    """Step 3: one bare world per instance, stepped its episode's number of physics steps."""
    from cell.campaign import LP1_ARM  # deferred: the physics is not needed to report a missing generator
    from missions.datasets_lp1 import episode_world
    from robots.arm import Arm

    seconds = 0.0
    for i, n in enumerate(ticks):
        t = time.perf_counter()
        world = episode_world(i)
        try:
            Arm(world.client, LP1_ARM, dt_ns=world.dt_ns)
            for _ in range(n):
                world.step()
        finally:
            world.close()
        seconds += time.perf_counter() - t
    return {"bare_seconds": seconds, "bare_rate": len(ticks) / seconds, "bare_ticks": int(sum(ticks))}


def measure(problem: int, instances: int, seed: int, repeats: int) -> dict:
    generate, write = generator(problem)
    load_start = os.getloadavg()
    with tempfile.TemporaryDirectory() as folder:
        out = {"problem": problem, "seed": seed, "repeats": repeats,
               **scaling(generate, write, instances, seed, repeats, Path(folder))}
    results = out.pop("results")
    out.update(bare_stepping([int(r.ticks) for r in results]))
    out["ratio_to_bare"] = out["rate_1_worker"] / out["bare_rate"]
    out.update({"ticks": out["bare_ticks"], "cpus": os.cpu_count(), "load_average_start": load_start,
                "load_average": os.getloadavg(), "python": platform.python_version()})
    return out


def default_instances(problem: int) -> int | None:
    """The real file's instance count when ``$CELLTWIN_UCI_DATA`` holds it; else LP1's 88, and
    None (the generator's own default) for the other problems."""
    try:
        return len(read_lp(resolve_data_path(None, name=PROBLEMS[problem].file)))
    except DatasetError:
        return 88 if problem == 1 else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--problem", type=int, default=1)
    parser.add_argument("--instances", type=int, default=None, help="default: the real file's size (88 without it)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2, help="pairs of 1- and 2-worker runs (the median pair is the headline)")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this JSON file")
    args = parser.parse_args(argv)
    if (args.instances is not None and args.instances < 1) or args.repeats < 1:
        parser.error("--instances and --repeats must be at least 1")
    try:
        generator(args.problem)  # a missing generator is told before anything runs
        instances = default_instances(args.problem) if args.instances is None else args.instances
        t = measure(args.problem, instances, args.seed, args.repeats)
    except BenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"LP{t['problem']} generation, {t['instances']} instances (seed {t['seed']}, {t['ticks']} physics steps in "
          "the kept episodes)")
    for i, p in enumerate(t["pairs"]):
        print(f"  pair {i + 1}: 1 worker {t['instances'] / p['seconds_1']:.2f} instances/s ({p['seconds_1']:.1f} s), "
              f"2 workers {t['instances'] / p['seconds_2']:.2f} instances/s ({p['seconds_2']:.1f} s, pool start-up "
              f"included; steady state {p['steady_2']:.2f}), efficiency {p['efficiency']:.2f}, "
              f"load average {p['load_average']:.2f}")
    print(f"  the median pair's 2-worker steady state (first finished chunk to last): "
          f"{t['rate_2_workers_steady']:.2f} instances/s, efficiency {t['efficiency_steady']:.2f}")
    print(f"  bare stepping of as many physics steps, a world and the arm per instance, in this process: "
          f"{t['bare_rate']:.2f} instances/s ({t['bare_seconds']:.1f} s)")
    print(f"same bytes on 1 and 2 workers: {t['same_bytes']}   (LP file SHA-256 {t['lp_sha256'][:12]}, npz arrays equal)")
    print(f"rate 1 worker: {t['rate_1_worker']:.2f}   (instances/s)")
    print(f"rate 2 workers: {t['rate_2_workers']:.2f}   (instances/s, pool start-up included, target >= {TARGET_RATE:g})")
    print(f"parallel efficiency: {t['efficiency']:.2f}   (target >= {TARGET_EFFICIENCY})")
    print(f"ratio to bare stepping: {t['ratio_to_bare']:.2f}   (1-worker rate / bare stepping rate)")
    print(f"load average: {t['load_average_start'][0]:.2f} at the start, {t['load_average'][0]:.2f} at the end "
          f"({t['cpus']} CPUs)")
    if args.json is not None:
        args.json.write_text(json.dumps(t, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
