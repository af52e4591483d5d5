"""Any of the five UCI LP problems regenerated from the twin, from the families that serve it.

Problem 1 (the approach to a grasp) is :mod:`missions.datasets_lp1`'s, unchanged: this module
hands it over. Problems 2 to 5 come from the families of :data:`missions.lp_problems.FAMILIES`
(``transfer``: LP2, LP3 and part of LP5; ``place``: LP4 and the rest of LP5). A run of problem
N plans its instances from each serving family's ``mix[N]`` (:func:`plan_tasks`: the counts in
proportion, largest remainders, in a seeded random order). An instance is the ``k``-th of its
family's scenario in the plan; its generator is keyed by (family, seed, scenario, k) with SHA-256
(:func:`instance_seed`), so it is the same episode whatever ran before it, on whatever worker
(the file is the same bytes for 1 or 2 workers and on Ray), and the same episode, with the same
id (:func:`episode_id`), in every problem's file whose plan names that scenario as often (a
normal transfer of LP2 is the normal transfer of LP3 and LP5 at the same seed).

:func:`write_dataset` writes the UCI text (:func:`predictor.datasets.write_lp`) and ``FILE.npz``
beside it: ``ids``, ``families``, ``scenarios``, ``params`` (JSON), ``labels_lp1`` ..
``labels_lp5`` (each problem's label of the episode, an empty string where it does not serve
that problem), ``instance_seeds``, ``detected``, ``windows``, ``seed``, ``problem``, ``classes``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from common.errors import UserError
from missions import datasets_lp1
from missions.datasets_lp1 import Written
from missions.lp_problems import FAMILIES, FAMILY_PROBLEMS, PROBLEMS, Family, Staged
from missions.parallel import run_tasks
from predictor.datasets import WINDOW, write_lp

__all__ = ["REAL_COUNTS", "Task", "Written", "check_problem", "class_counts", "episode_id", "families_for", "generate",
           "instance_seed", "plan_tasks", "run_instance", "write_dataset"]

REAL_COUNTS = {1: 88, 2: 47, 3: 47, 4: 117, 5: 164}
"""Instances in the real lp1.data .. lp5.data."""


@dataclass(frozen=True)
class Task:
    """One instance to generate: its place in the file, the run's seed, its family and scenario,
    and which of that scenario's instances it is (``ordinal``)."""

    index: int
    seed: int
    family: str
    scenario: str
    ordinal: int


def _digest(family: str, seed: int, scenario: str, ordinal: int) -> bytes:
    return hashlib.sha256(f"celltwin/lp/{family}/{int(seed)}/{scenario}/{int(ordinal)}".encode()).digest()


def instance_seed(family: str, seed: int, scenario: str, ordinal: int) -> int:
    """The 64-bit seed of the ``ordinal``-th instance of ``family``'s ``scenario`` in a run
    seeded ``seed`` (SHA-256 of all four)."""
    return int.from_bytes(_digest(family, seed, scenario, ordinal)[:8], "little")


def episode_id(family: str, seed: int, scenario: str, ordinal: int) -> str:
    """The id of that episode: 16 hex digits of the same digest, the same in any problem's file."""
    return _digest(family, seed, scenario, ordinal)[8:16].hex()


def check_problem(problem: int) -> None:
    """UserError unless ``problem`` is one of the five."""
    if problem not in PROBLEMS:
        raise UserError(f"--problem: {problem} is not one of {', '.join(map(str, PROBLEMS))} (the UCI LP problems)")


def families_for(problem: int) -> dict[str, Family]:
    """The families that serve ``problem`` (2..5), by name; UserError naming a family whose
    module is not there, or a problem no family serves."""
    check_problem(problem)
    out: dict[str, Family] = {}
    for name in FAMILIES:
        if problem not in FAMILY_PROBLEMS.get(name, (problem,)):
            continue
        try:
            family = FAMILIES[name]
        except ModuleNotFoundError as e:
            raise UserError(f"--problem {problem}: the {name!r} family, which serves it, is not available "
                            f"(no module {e.name})") from None
        if problem in family.problems:
            out[name] = family
    if not out:
        raise UserError(f"--problem {problem}: no family of staged episodes serves it")
    return out


def _largest_remainders(instances: int, weights: list[tuple[str, str, int]]) -> list[int]:
    total = sum(w for _, _, w in weights)
    exact = [instances * w / total for _, _, w in weights]
    counts = [int(e) for e in exact]
    for k in sorted(range(len(weights)), key=lambda k: (counts[k] - exact[k], k))[: instances - sum(counts)]:
        counts[k] += 1
    return counts


def plan_tasks(problem: int, instances: int | None, seed: int) -> list[Task]:
    """The tasks of problem ``problem`` (2..5): ``instances`` (None: the serving families' mixes
    summed, the real file's count) in the families' ``mix[problem]`` proportions, each scenario's
    instances numbered 0, 1, ..., in a seeded random order."""
    families = families_for(problem)
    weights = [(f, s, n) for f, fam in sorted(families.items()) for s, n in fam.mix[problem].items() if n > 0]
    if instances is None:
        instances = sum(n for _, _, n in weights)
    if instances < 1:
        raise UserError(f"--instances: must be at least 1, got {instances}")
    counts = _largest_remainders(instances, weights)
    planned = [(f, s, k) for (f, s, _), c in zip(weights, counts) for k in range(c)]
    order = np.random.default_rng(instance_seed(f"lp{problem}", seed, "order", -1)).permutation(len(planned))
    return [Task(i, int(seed), *planned[j]) for i, j in enumerate(order)]


def run_instance(task: Task) -> Staged:
    """One instance: its family's ``run`` with the instance's generator (a module-level function
    of one task, as :func:`missions.parallel.run_tasks` needs)."""
    rng = np.random.default_rng(instance_seed(task.family, task.seed, task.scenario, task.ordinal))
    return FAMILIES[task.family].run(task.scenario, rng)


def _from_lp1(instance: datasets_lp1.Instance) -> Staged:
    return Staged(instance.window, {1: instance.label}, instance.scenario, instance.params, instance.detected,
                  instance.ticks)


def generate(problem: int, instances: int | None, seed: int, workers: int = 1, backend: str = "local",
             progress: Callable[[int], None] | None = None, address: str | None = None) -> list[Staged]:
    """Every instance of problem ``problem``'s run, in file order, over ``workers`` processes or
    a Ray cluster (``instances`` None: the real file's count)."""
    check_problem(problem)
    if problem == 1:
        results = datasets_lp1.generate(REAL_COUNTS[1] if instances is None else instances, seed, workers=workers,
                                        backend=backend, progress=progress, address=address)
        return [_from_lp1(r) for r in results]
    tasks = plan_tasks(problem, instances, seed)
    return run_tasks(run_instance, tasks, workers=workers, backend=backend, progress=progress, address=address)


def write_dataset(out: str | Path, problem: int, results: list[Staged], seed: int) -> Written:
    """Write the LP file ``out`` of problem ``problem`` and ``out.npz`` (see the module
    docstring) for ``results``, the run of :func:`generate` at ``seed``."""
    check_problem(problem)
    if problem == 1:
        instances = [datasets_lp1.Instance(r.window, r.labels[1], r.scenario, dict(r.params), r.detected, r.ticks)
                     for r in results]
        return datasets_lp1.write_dataset(out, instances, seed)
    tasks = plan_tasks(problem, len(results), seed)
    out = Path(out)
    windows = np.stack([r.window for r in results]).astype(np.int64)
    labels = [r.labels[problem] for r in results]
    write_lp(out, windows, labels)
    arrays = out.with_name(out.name + ".npz")
    served = {f"labels_lp{n}": np.array([r.labels.get(n, "") for r in results]) for n in PROBLEMS}
    with open(arrays, "wb") as f:
        np.savez(
            f,
            ids=np.array([episode_id(t.family, t.seed, t.scenario, t.ordinal) for t in tasks]),
            families=np.array([t.family for t in tasks]),
            scenarios=np.array([r.scenario for r in results]),
            params=np.array([json.dumps(r.params, sort_keys=True) for r in results]),
            instance_seeds=np.array([instance_seed(t.family, t.seed, t.scenario, t.ordinal) for t in tasks],
                                    dtype=np.uint64),
            detected=np.array([r.detected for r in results]),
            windows=windows,
            seed=np.int64(seed),
            problem=np.int64(problem),
            classes=np.array(PROBLEMS[problem].classes),
            window=np.int64(WINDOW),
            **served,
        )
    counts = {c: labels.count(c) for c in PROBLEMS[problem].classes}
    return Written(out, arrays, counts, 0)


def class_counts(problem: int, results: list[Staged]) -> Mapping[str, int]:
    """Instances per class of ``problem`` among ``results``."""
    labels = [r.labels[problem] for r in results]
    return {c: labels.count(c) for c in PROBLEMS[problem].classes}
