"""LP1 generation in the twin: instances per second at 1 and 2 workers, the parallel efficiency,
and the per-worker rate against bare pybullet stepping of the same episodes; optionally, the
"twin data for training" figure on the real LP1.

Protocol (one invocation):

1. **1 worker**: the N instances (seed S, the real file's class mix) one after the other in this
   process (:func:`missions.datasets_lp1.run_instance`), each followed by its bare run (step 3),
   so that both see the same load on a shared machine; the sum of the instances' wall times.
2. **2 workers**: the same N instances over 2 spawned worker processes (``run_tasks``), wall time
   including the pool's start-up; the two runs must give the same windows (checked).
   Efficiency = rate(2) / (2 rate(1)). Also the steady-state rate of the 2-worker run, from its
   first finished chunk to its last (the pool's start-up, about a second and a half of spawning
   and importing, left out).
3. **bare** (interleaved with step 1): for every instance, the same world, arm, start pose and
   staged bodies built afresh and stepped by hand (``World.step``) as many physics steps as its episode took, with no twin:
   no planning, commands, sensing, hooks or detection. Per-worker ratio = rate(1) / bare rate.
   The arm holds still in the bare run, so it meets no contact: the baseline is, if anything,
   cheaper than the episodes' physics, and the ratio a lower bound.

With ``--training-repeats R`` it also scores, on the real LP1 under ``RepeatedStratifiedKFold(
n_splits=5, n_repeats=R, random_state=0)`` (the protocol of ``bench/predictor_accuracy.py``),
the window model ``--model`` trained on the real training folds alone, and on the real training
folds plus ``--twin-instances`` twin instances (generated here, seed S + 1); both are tested on the
same real test folds. R defaults to 0 (skipped): it is slow.

    python bench/lp1_generation.py [--instances 88] [--seed 0] [--json FILE]
                                   [--training-repeats 3 --twin-instances 176 --model rocket_extra_trees]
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
from faults.grasp import Scene, scenario  # noqa: E402
from missions import datasets_lp1 as lp1  # noqa: E402
from predictor.datasets import resolve_data_path  # noqa: E402
from robots.arm import Arm  # noqa: E402


def bare_episode(name: str, params: dict[str, float], world_seed: int, ticks: int) -> None:
    """The instance's scene built as the generator builds it, stepped ``ticks`` times by hand."""
    staged = scenario(name)(params)
    with lp1.episode_world(world_seed) as world:
        client = world.client
        part, size, top = lp1.part_top(world)
        opening = opening_for(size)
        arm = Arm(client, LP1_ARM, dt_ns=world.dt_ns)
        arm.wrist_sensor(world.generator(WRENCH.name))
        place_for_approach(arm, staged, top, opening, params["speed"], params["lead_s"])
        staged.build(Scene(client, arm, part, top, size, opening, params["speed"], arm.config.max_accel, world.dt_s))
        for _ in range(ticks):
            world.step()


def _world_seeds(tasks) -> list[int]:
    """The world seed each instance's kept draw used (replaying its generator's draws)."""
    out = []
    for task, params in tasks:
        rng = np.random.default_rng(lp1.instance_seed(task.seed, task.index))
        kind = scenario(task.scenario)
        for _ in range(int(params["attempt"]) + 1):
            kind.draw(rng)
            seed = int(rng.integers(2**31))
        out.append(seed)
    return out


def throughput(instances: int, seed: int) -> dict:
    tasks = lp1.plan_tasks(instances, seed)
    one, twin_s, bare_s = [], 0.0, 0.0
    for task in tasks:  # interleaved, so that both see the same load on a shared machine
        t = time.perf_counter()
        result = lp1.run_instance(task)
        twin_s += time.perf_counter() - t
        one.append(result)
        world_seed = _world_seeds([(task, result.params)])[0]
        params = {k: v for k, v in result.params.items() if k != "attempt"}
        t = time.perf_counter()
        bare_episode(task.scenario, params, world_seed, result.ticks)
        bare_s += time.perf_counter() - t
    t1 = time.perf_counter()
    marks: list[tuple[float, int]] = []
    two = lp1.generate(instances, seed, workers=2, progress=lambda n: marks.append((time.perf_counter(), n)))
    t2 = time.perf_counter()
    # steady state: from the first finished chunk to the last (the pool's start-up left out)
    steady = (instances - marks[0][1]) / (marks[-1][0] - marks[0][0]) if len(marks) > 1 else float("nan")
    same = all(np.array_equal(a.window, b.window) for a, b in zip(one, two))
    rate1, rate2, bare = instances / twin_s, instances / (t2 - t1), instances / bare_s
    attempts = sum(int(r.params["attempt"]) for r in one)
    return {
        "instances": instances, "seed": seed,
        "seconds_1_worker": twin_s, "seconds_2_workers": t2 - t1, "seconds_bare": bare_s,
        "rate_1_worker": rate1, "rate_2_workers": rate2, "efficiency": rate2 / (2 * rate1),
        "rate_2_workers_steady": steady, "efficiency_steady": steady / (2 * rate1),
        "bare_rate": bare, "per_worker_ratio_to_bare": rate1 / bare,
        "ticks": int(sum(r.ticks for r in one)), "redrawn_attempts": attempts, "same_windows": same,
        "cpus": os.cpu_count(), "load_average": os.getloadavg(), "python": platform.python_version(),
    }


def training(model: str, repeats: int, twin_instances: int, seed: int, data: Path | None) -> dict:
    """Real folds alone vs real folds + twin data, same real test folds."""
    import torch
    from sklearn.model_selection import RepeatedStratifiedKFold

    from predictor.datasets import read_lp
    from predictor.window import build_named

    torch.set_num_threads(1)
    real = read_lp(resolve_data_path(data))
    twin = lp1.generate(twin_instances, seed + 1, workers=2)
    classes = real.classes
    index = {c: i for i, c in enumerate(classes)}
    tw_x = np.stack([r.window for r in twin])
    tw_y = np.array([index[r.label] for r in twin])
    x, y = real.windows, real.y

    def make(fold):
        return build_named(model, seed=fold)

    correct = {"real": np.zeros(repeats, int), "real+twin": np.zeros(repeats, int)}
    splitter = RepeatedStratifiedKFold(n_splits=5, n_repeats=repeats, random_state=0)
    for fold, (train, test) in enumerate(splitter.split(x, y)):
        r = fold // 5
        alone = make(fold).fit(x[train], y[train], classes)
        correct["real"][r] += int(np.sum(alone.predict(x[test]) == y[test]))
        both = make(fold).fit(np.concatenate([x[train], tw_x]), np.concatenate([y[train], tw_y]), classes)
        correct["real+twin"][r] += int(np.sum(both.predict(x[test]) == y[test]))
        print(f"fold {fold + 1}/{5 * repeats}: real {correct['real'][r]} real+twin {correct['real+twin'][r]}", flush=True)
    acc = {k: 100 * v / len(y) for k, v in correct.items()}
    return {"model": model, "repeats": repeats, "twin_instances": twin_instances,
            **{f"{k}_mean": float(v.mean()) for k, v in acc.items()},
            **{f"{k}_std": float(v.std(ddof=1)) if repeats > 1 else 0.0 for k, v in acc.items()}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--instances", type=int, default=88)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--training-repeats", type=int, default=0)
    parser.add_argument("--twin-instances", type=int, default=176)
    parser.add_argument("--model", default="rocket_extra_trees")
    parser.add_argument("--data", type=Path, default=None, help="real lp1.data (default: $CELLTWIN_UCI_DATA)")
    args = parser.parse_args(argv)
    out = {"throughput": throughput(args.instances, args.seed)}
    t = out["throughput"]
    print(f"LP1 generation, {t['instances']} instances (seed {t['seed']}, {t['ticks']} physics steps, "
          f"{t['redrawn_attempts']} draws redone)")
    print(f"  1 worker : {t['rate_1_worker']:.2f} instances/s ({t['seconds_1_worker']:.1f} s)")
    print(f"  2 workers: {t['rate_2_workers']:.2f} instances/s ({t['seconds_2_workers']:.1f} s, pool start-up included); "
          f"same windows: {t['same_windows']}")
    print(f"  parallel efficiency: {t['efficiency']:.2f}")
    print(f"  2 workers, steady state (first finished chunk to last, start-up left out): "
          f"{t['rate_2_workers_steady']:.2f} instances/s, efficiency {t['efficiency_steady']:.2f}")
    print(f"  bare stepping of the same episodes: {t['bare_rate']:.2f} episodes/s; per-worker ratio to bare "
          f"{t['per_worker_ratio_to_bare']:.2f}")
    print(f"  load average {t['load_average'][0]:.2f} on {t['cpus']} CPUs")
    if args.training_repeats > 0:
        out["training"] = tr = training(args.model, args.training_repeats, args.twin_instances, args.seed, args.data)
        print(f"real LP1, 5-fold CV x {tr['repeats']}, {tr['model']}: real folds alone {tr['real_mean']:.2f} ± "
              f"{tr['real_std']:.2f}%, real folds + {tr['twin_instances']} twin instances "
              f"{tr['real+twin_mean']:.2f} ± {tr['real+twin_std']:.2f}%")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
