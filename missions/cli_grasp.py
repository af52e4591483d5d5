"""``celltwin grasp-model``: build the default grasp classifier (:mod:`missions.grasp_model`)."""

from __future__ import annotations

from pathlib import Path

import typer
from tqdm import tqdm

from common.errors import UserError
from missions.grasp_model import RECIPE, build_grasp_model
from predictor.bundled import DEFAULT_GRASP_MODEL
from predictor.modelio import read_metadata

__all__ = ["grasp_model"]


def grasp_model(
    out: Path = typer.Option(..., "--out", help="Model file to write (.npz, the format of `celltwin train`)."),
    workers: int = typer.Option(1, "--workers", min=1,
                                help="Worker processes generating the twin data (the model is the same for any number)."),
) -> None:
    """Build the default grasp classifier: regenerate LP1 in the twin at the recipe's seeds and
    fit a window classifier on every instance (the model every mission with an arm loads unless it
    names another; the package ships it as predictor/bundled/grasp_twin_forest.npz)."""
    if not out.parent.is_dir():
        raise UserError(f"--out: {out}: the folder {out.parent} does not exist")
    recipe = RECIPE
    with tqdm(total=recipe.total, unit="instance", desc="grasp-model: twin LP1", leave=False, disable=None) as bar:
        def progress(n: int) -> None:
            bar.update(n)
            if bar.n >= recipe.total:
                bar.set_description_str(f"grasp-model: fitting {recipe.kind}")

        path = build_grasp_model(out, recipe, workers=workers, progress=progress)
    meta = read_metadata(path)
    counts = ", ".join(f"{k} {v}" for k, v in meta["extra"]["counts"].items())
    shipped = read_metadata(DEFAULT_GRASP_MODEL)["digest"] if DEFAULT_GRASP_MODEL.is_file() else None
    same = ("the shipped default's" if meta["digest"] == shipped else
            "not the shipped default's (another recipe or package version)")
    typer.echo(f"wrote {recipe.kind} fitted on {meta['extra']['n_instances']} twin LP1 instances ({counts}; "
               f"generation seeds {', '.join(map(str, recipe.seeds))}, fit seed {recipe.fit_seed}) to {path}\n"
               f"digest: {meta['digest']}, {same}")
