"""``celltwin dataset ir`` and ``celltwin dataset wheel``: the AGV datasets, generated in the twin
(see :mod:`missions.datasets_agv`)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable, Optional

import numpy as np
import typer
from tqdm import tqdm

from common.outputs import check_output, make_output
from missions.cli_dataset import dataset_app
from missions.datasets_agv import generate_ir, generate_wheel, write_npz

__all__ = ["ir", "wheel"]

EPISODES = typer.Option(100, "--episodes", help="Episodes to generate.")
SEED = typer.Option(0, "--seed", help="Run seed; every episode's seed derives from it and the episode's index.")
WORKERS = typer.Option(1, "--workers", help="Worker processes (or concurrent Ray tasks); the file is the same for any number.")
BACKEND = typer.Option("local", "--backend", help="local (processes on this machine) or ray.")
ADDRESS = typer.Option(None, "--address", help="Ray cluster to join (ray.init address); default: start a local one.")


def _run(name: str, generate: Callable, episodes: int, seed: int, out: Path, workers: int, backend: str,
         address: Optional[str]) -> dict[str, np.ndarray]:
    check_output(out, "--out")  # before the work, not after it
    with tqdm(total=episodes, unit="episode", desc=f"dataset {name}", leave=False, disable=None) as bar:
        arrays = generate(episodes, seed, workers=workers, backend=backend, progress=bar.update, address=address)
    write_npz(make_output(out, "--out"), arrays)
    return arrays


@dataset_app.command("ir")
def ir(
    episodes: int = EPISODES,
    seed: int = SEED,
    out: Path = typer.Option(..., "--out", help="The .npz file to write."),
    workers: int = WORKERS,
    backend: str = BACKEND,
    address: Optional[str] = ADDRESS,
) -> None:
    """Obstacle detection with failed IR values: an obstacle left, right or none, near or far."""
    a = _run("ir", generate_ir, episodes, seed, out, workers, backend, address)
    sides = {name: int(np.count_nonzero(a["side"] == i)) for i, name in enumerate(a["side_names"].tolist())}
    typer.echo(f"wrote {out}: {len(a['t_ns'])} IR readings of {episodes} episodes "
               f"({', '.join(f'{k} {v}' for k, v in sides.items())}); "
               f"{int(a['failed'].sum())} of {a['failed'].size} values failed")


@dataset_app.command("wheel")
def wheel(
    episodes: int = EPISODES,
    seed: int = SEED,
    out: Path = typer.Option(..., "--out", help="The .npz file to write."),
    workers: int = WORKERS,
    backend: str = BACKEND,
    address: Optional[str] = ADDRESS,
) -> None:
    """Trajectory tracking with failed wheel commands: M-shaped, labyrinth and waypoint paths."""
    a = _run("wheel", generate_wheel, episodes, seed, out, workers, backend, address)
    paths = {name: int(np.count_nonzero(np.diff(np.r_[-1, a["episode"]]).astype(bool) & (a["path"] == i)))
             for i, name in enumerate(a["path_names"].tolist())}
    typer.echo(f"wrote {out}: {len(a['t_ns'])} wheel commands of {episodes} episodes "
               f"({', '.join(f'{k} {v}' for k, v in paths.items())}); "
               f"{int(a['failed'].sum())} of {a['failed'].size} values failed")
