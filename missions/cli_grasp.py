"""``celltwin grasp-model``: build a default window classifier (:mod:`missions.grasp_model`)."""

from __future__ import annotations

from pathlib import Path

import typer
from tqdm import tqdm

from common.outputs import check_output
from missions.datasets_lp import check_problem
from missions.grasp_model import RECIPE, RECIPES, build_grasp_model
from predictor.bundled import DEFAULT_PROBLEM_MODELS
from predictor.modelio import read_metadata

__all__ = ["grasp_model"]


def grasp_model(
    out: Path = typer.Option(..., "--out", help="Model file to write (.npz, the format of `celltwin train`)."),
    workers: int = typer.Option(1, "--workers", min=1,
                                help="Worker processes generating the twin data (the model is the same for any number)."),
    problem: int = typer.Option(1, "--problem",
                                help="UCI problem (1-5) whose default classifier to build: 1 the approach to a grasp, "
                                     "2-5 from the transfer and place families."),
) -> None:
    """Build a default window classifier: regenerate the problem in the twin at its recipe's seeds
    and fit a window classifier on every instance (the model every mission with an arm loads for
    that problem unless it names another; the package ships them in predictor/bundled/:
    grasp_twin_forest.npz for problem 1, lpN_twin_forest.npz for the others)."""
    check_problem(problem)
    check_output(out, "--out")
    recipe = RECIPE if problem == 1 else RECIPES[problem]
    total = recipe.total_for(problem)
    with tqdm(total=total, unit="instance", desc=f"grasp-model: twin LP{problem}", leave=False, disable=None) as bar:
        def progress(n: int) -> None:
            bar.update(n)
            if bar.n >= total:
                bar.set_description_str(f"grasp-model: fitting {recipe.kind}")

        path = build_grasp_model(out, recipe, workers=workers, progress=progress, problem=problem)
    meta = read_metadata(path)
    counts = ", ".join(f"{k} {v}" for k, v in meta["extra"]["counts"].items())
    default = DEFAULT_PROBLEM_MODELS[problem]
    shipped = read_metadata(default)["digest"] if default.is_file() else None
    same = ("the shipped default's" if meta["digest"] == shipped else
            "not the shipped default's (another recipe or package version)")
    typer.echo(f"wrote {recipe.kind} fitted on {meta['extra']['n_instances']} twin LP{problem} instances ({counts}; "
               f"generation seeds {', '.join(map(str, recipe.seeds))}, fit seed {recipe.fit_seed}) to {path}\n"
               f"digest: {meta['digest']}, {same}")
