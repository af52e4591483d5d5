"""``celltwin sweep``: a mission once per seed, over a grid of missions and ``--set`` overrides,
on local workers or Ray, and its table (see :mod:`missions.sweep` and :mod:`missions.sweep_table`)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Optional

import typer
from tqdm import tqdm

from common.errors import UserError
from common.outputs import check_output, make_output
from missions.files import mission_path
from missions.parallel import BACKENDS, run_tasks
from missions.runner import load_mission
from missions.sweep import check_setup, parse_seeds, parse_sets, plan, run_task
from missions.sweep_table import TABLE_FILES, headline, plot_spread, write_table

__all__ = ["FAILED_RUNS", "register", "sweep"]

FAILED_RUNS = 1
"""The exit status of a sweep in which a run failed (its row holds the error; the table is written)."""


def sweep(
    missions: list[str] = typer.Argument(..., help="Mission files or bundled missions' names (several: a grid)."),
    seeds: str = typer.Option(..., "--seeds", help="Seeds: A..B (both included), A,B,C, or a mix (1..5,9)."),
    out: Path = typer.Option(..., "--out", help="Folder for the table, the plot and logs/ (created if missing)."),
    sets: list[str] = typer.Option([], "--set", help="KEY=VALUE of the mission (dotted, e.g. predictor.mode=flag); "
                                   "KEY=V1,V2 or several --set make a grid (repeatable)."),
    workers: int = typer.Option(1, "--workers", min=1, help="Worker processes (or concurrent Ray tasks); the table "
                                "is the same for any number."),
    backend: str = typer.Option("local", "--backend", help=f"One of {', '.join(BACKENDS)}."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster to join (default: start a local one)."),
    no_log: bool = typer.Option(False, "--no-log", help="Write no MCAP log (default: OUT/logs/<mission>-<seed>[-<point>].mcap)."),
) -> None:
    """Run missions once per seed (a grid with --set) and write one table of every run and its aggregate;
    exit status 1 when a run failed."""
    if backend not in BACKENDS:
        raise UserError(f"--backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    seed_list = parse_seeds(seeds)
    overrides = parse_sets(sets)
    specs = []
    for given in missions:
        path = mission_path(given)
        specs.append((load_mission(path), str(path)))
    check_output(out, "--out", folder=True)
    tasks = plan(specs, seed_list, overrides, out, no_log)
    check_setup(tasks)
    make_output(out / "logs" if not no_log else out, "--out", folder=True)
    info: dict[str, Any] = {"missions": [s.name for s, _ in specs], "sources": list(missions),
                            "seeds_text": seeds, "seeds": seed_list, "set": list(sets), "planned": len(tasks),
                            "log": not no_log, "interrupted": False}
    rows: dict[int, dict] = {}
    start = time.perf_counter()
    interrupted = False
    try:
        with tqdm(total=len(tasks), unit="run", desc="sweep", leave=False, disable=None) as bar:
            run_tasks(run_task, tasks, workers=workers, backend=backend, progress=bar.update, chunk=1,
                      address=address, done=lambda i, row: rows.__setitem__(i, row))
    except KeyboardInterrupt:
        interrupted = True
    finally:  # whatever finished is written, also on Ctrl-C
        info["interrupted"] = interrupted or len(rows) < len(tasks)
        agg = write_table(out, info, list(rows.values()))
    wall = time.perf_counter() - start
    failed = sum(r["error"] is not None for r in rows.values())
    plot = plot_spread(out / "spread.png", list(rows.values()))
    where = ", ".join(str(out / f) for f in TABLE_FILES)
    if interrupted:
        typer.echo(f"interrupted (Ctrl-C): {len(rows)} of {len(tasks)} runs finished in {wall:.1f} s; their rows "
                   f"are written: {where}", err=True)
        raise typer.Exit(130)
    typer.echo(f"sweep: {len(tasks)} runs ({len(specs)} mission{'s' * (len(specs) > 1)}, {len(seed_list)} seeds"
               f"{_points(len(tasks) // (len(specs) * len(seed_list))) if overrides else ''}) in "
               f"{wall:.1f} s on {workers} {backend} worker{'s' * (workers > 1)}: {len(tasks) - failed} ran without an "
               f"error, {failed} failed")
    for r in sorted(rows.values(), key=lambda r: r["index"]):
        if r["error"] is not None:
            typer.echo(f"failed: {r['error']}")
    typer.echo("\n".join(headline(agg)))
    typer.echo(f"table: {where}" + (f"\nplot: {plot}" if plot else "") + f"\nwall times: {out / 'wall_times.csv'}")
    if failed:
        raise typer.Exit(FAILED_RUNS)


def _points(n: int) -> str:
    return f", {n} grid point{'s' * (n > 1)}"


def register(app: typer.Typer) -> None:
    """Add ``celltwin sweep`` to the command line."""
    app.command("sweep")(sweep)
