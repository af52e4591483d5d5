"""``celltwin dataset lp --problem N``: any UCI LP problem regenerated from the twin's families
of staged episodes (:mod:`missions.datasets_lp`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer
from tqdm import tqdm

from common.errors import UserError
from common.outputs import check_output, make_output
from missions.cli_dataset import dataset_app
from missions.datasets_lp import REAL_COUNTS, check_problem, generate, plan_tasks, write_dataset
from missions.parallel import BACKENDS

__all__ = ["lp"]


@dataset_app.command("lp")
def lp(
    problem: int = typer.Option(..., "--problem", help="The UCI problem, 1..5 (LP1 is `dataset lp1`'s generator)."),
    instances: Optional[int] = typer.Option(None, "--instances",
                                            help="Instances to generate (default: the real file's count)."),
    seed: int = typer.Option(0, "--seed",
                             help="Run seed; each instance's seed comes from (family, seed, scenario, its number)."),
    out: Path = typer.Option(..., "--out", help="LP file to write; FILE.npz is written beside it."),
    workers: int = typer.Option(1, "--workers", help="Worker processes (one pybullet client each)."),
    backend: str = typer.Option("local", "--backend", help=f"One of {', '.join(BACKENDS)}."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster to join (default: start a local one)."),
) -> None:
    """Generate UCI LP problem N in the twin: staged failures, windows from the wrist F/T sensor."""
    check_problem(problem)
    if instances is not None and instances < 1:
        raise UserError(f"--instances: must be at least 1, got {instances}")
    if workers < 1:
        raise UserError(f"--workers: must be at least 1, got {workers}")
    if backend not in BACKENDS:
        raise UserError(f"--backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    check_output(out, "--out")
    if problem == 1:
        total = REAL_COUNTS[1] if instances is None else instances
    else:
        total = len(plan_tasks(problem, instances, seed))  # checks the plan before any worker starts
    start = time.perf_counter()
    with tqdm(total=total, unit="instance", desc=f"lp{problem}", leave=False, disable=None) as bar:
        results = generate(problem, instances, seed, workers=workers, backend=backend, progress=bar.update,
                           address=address)
    elapsed = time.perf_counter() - start
    written = write_dataset(make_output(out, "--out"), problem, results, seed)
    counts = ", ".join(f"{k} {v}" for k, v in written.counts.items())
    typer.echo(f"wrote {len(results)} instances of lp{problem} ({counts}) to {written.data}\narrays: {written.arrays}")
    typer.echo(f"rate: {len(results) / elapsed:.1f} instances/s")
