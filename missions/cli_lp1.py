"""``celltwin dataset lp1`` (LP1 regenerated from the twin) and ``celltwin dataset compare`` (real
vs twin of one UCI problem, LP1 by default, side by side, and the sim-to-real score): their
options and their text. The statistics and the scores are :mod:`missions.evaluation.lp`'s.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer
from tqdm import tqdm

from common.errors import UserError
from common.outputs import check_output, make_output
from missions.cli_dataset import dataset_app
from missions.datasets_lp1 import DEFAULT_MIX, generate, parse_mix, plan_tasks, replay, write_dataset
from missions.evaluation.lp import (DEFAULT_MODEL, FIGURES, ClassStats, classes_of, compare_classes, plot_windows,
                                    read_problem_file, sim_to_real, telling_apart)
from missions.lp_problems import PROBLEMS
from missions.parallel import BACKENDS
from predictor.datasets import LPDataset, resolve_data_path

__all__ = ["compare", "compare_lines", "lp1"]


def _fmt(values: np.ndarray, digits: int = 0) -> str:
    m, lo, hi = ClassStats.summary(values)
    return f"{m:.{digits}f} [{lo:.{digits}f}..{hi:.{digits}f}]"


def compare_lines(real: LPDataset, sim: LPDataset, problem: int = 1) -> list[str]:
    """Per class of the problem, real and twin statistics side by side (text lines of
    :func:`missions.evaluation.lp.compare_classes`), and whether the twin's median of each
    figure lies inside the real p10..p90."""
    out = []
    for c in compare_classes(real, sim, problem):
        out.append(f"{c.label}: real {c.n_real}, twin {c.n_twin}")
        if c.real is None or c.twin is None:
            out.append("  (no instances on one side)")
            continue
        r, s = c.real, c.twin
        out.append(f"  {'figure':<26} {'real median [p10..p90]':<28} {'twin median [p10..p90]':<28} twin in real range")
        base = lambda b: " ".join(str(int(round(v))) for v in b)  # noqa: E731  (counts; never a "-0")
        out.append(f"  {'baseline: sample 0, counts':<26} {base(r.baseline):<28} {base(s.baseline):<28}")
        for name, attr, d in FIGURES:
            inside = "yes" if c.inside[attr] else "NO"
            out.append(f"  {name:<26} {_fmt(getattr(r, attr), d):<28} {_fmt(getattr(s, attr), d):<28} {inside}")
        out.append(f"  {'sign pattern at peak':<26} {r.signs:<28} {s.signs:<28}")
    return out


@dataset_app.command("lp1")
def lp1(
    instances: int = typer.Option(88, "--instances", min=1, help="Instances to generate."),
    seed: int = typer.Option(0, "--seed", help="Run seed; each instance's seed comes from (seed, index)."),
    out: Path = typer.Option(..., "--out", help="LP file to write; FILE.npz is written beside it."),
    workers: int = typer.Option(1, "--workers", min=1, help="Worker processes (one pybullet client each)."),
    backend: str = typer.Option("local", "--backend", help=f"One of {', '.join(BACKENDS)}."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster to join (default: start a local one)."),
    mix: Optional[str] = typer.Option(
        None, "--mix", help="Class proportions NAME=WEIGHT,..., scaled to --instances; NAME a staged "
        "scenario or its LP1 label (fr_collision for front_collision). Default: the real file's "
        + ",".join(f"{k}={v}" for k, v in DEFAULT_MIX.items()) + "."),
    errors: float = typer.Option(0.0, "--errors", help="Fraction of values made erroneous (0..0.03)."),
    only: Optional[int] = typer.Option(None, "--only", help="Regenerate this one instance alone and print it."),
) -> None:
    """Generate LP1 in the twin: staged grasp failures, windows from the wrist F/T sensor."""
    parsed = parse_mix(mix)
    if backend not in BACKENDS:
        raise UserError(f"--backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    if not 0.0 <= errors <= 0.03:
        raise UserError(f"--errors: {errors} is outside 0..0.03 (the dissertation's 0-3% of values)")
    if only is not None:
        instance = replay(seed, only, instances, parsed)
        typer.echo(f"instance {only}: {instance.label} ({instance.scenario}), params {instance.params}")
        typer.echo("\n".join("\t" + "\t".join(str(v) for v in row) for row in instance.window))
        return
    plan_tasks(instances, seed, parsed)  # checks before any worker starts
    check_output(out, "--out")
    with tqdm(total=instances, unit="instance", desc="lp1", leave=False, disable=None) as bar:
        results = generate(instances, seed, parsed, workers=workers, backend=backend, progress=bar.update,
                           address=address)
    written = write_dataset(make_output(out, "--out"), results, seed, parsed, errors)
    counts = ", ".join(f"{k} {v}" for k, v in written.counts.items())
    typer.echo(f"wrote {len(results)} instances ({counts}) to {written.data}\narrays: {written.arrays}")
    if written.corrupted:
        typer.echo(f"erroneous values: {written.corrupted} of {np.prod(np.shape(results[0].window)) * len(results)}")


COMPARE_MODEL_HELP = (
    "Window model trained on the twin file alone for the sim-to-real score. Default features_extra_trees: the "
    "model of the sim-to-real figures in docs/grasp_failures.md, chosen before the twin's data was tuned and kept so "
    "they reproduce. The grasp classifier a mission loads when it names none is a features_forest trained on twin "
    "data (`celltwin grasp-model`), the kind that later scored best this way; --model features_forest scores it.")


@dataset_app.command("compare")
def compare(
    real: Optional[Path] = typer.Option(None, "--real", help="Real LP file of the problem; default lpN.data in "
                                        "$CELLTWIN_UCI_DATA."),
    sim: Path = typer.Option(..., "--sim", help="Twin-generated LP file of the problem."),
    problem: int = typer.Option(1, "--problem", help="UCI problem, 1..5: "
                                + "; ".join(f"{n} {p.title}" for n, p in PROBLEMS.items()) + "."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Write the per-class plot of real and twin windows here (PNG)."),
    model: str = typer.Option(DEFAULT_MODEL, "--model", help=COMPARE_MODEL_HELP),
    seed: int = typer.Option(0, "--seed", help="Seed of the model."),
) -> None:
    """Real vs twin statistics per class of one UCI problem (LP1 by default), a plot, and the sim-to-real accuracy."""
    classes_of(problem)  # checks --problem before any file is read
    real_path = resolve_data_path(real, name=PROBLEMS[problem].file, option="--real")
    real_data, sim_data = read_problem_file(real_path, problem), read_problem_file(sim, problem)
    lines = [f"real: {real_path} ({len(real_data)} instances); twin: {sim} ({len(sim_data)} instances)"]
    steps = ["statistics", *(["plot"] if plot is not None else []), "told apart", "sim-to-real"]
    with tqdm(total=len(steps), unit="step", desc="dataset compare", leave=False, disable=None,
              bar_format="{desc}: {n_fmt}/{total_fmt} steps, {elapsed}") as bar:
        def step(name: str) -> None:
            bar.set_description_str(f"dataset compare: {name}")

        step("statistics")
        lines += compare_lines(real_data, sim_data, problem)
        bar.update()
        if plot is not None:
            step("plot")
            lines.append(f"plot: {plot_windows(real_data, sim_data, plot, problem)}")
            bar.update()
        step("told apart")
        apart = telling_apart(real_data, sim_data, seed, problem=problem)
        bar.update()
        step(f"sim-to-real ({model})")
        accuracy, recall = sim_to_real(real_path, sim, model, seed, problem)
        bar.update()
    lines.append("real vs twin, told apart (cross-validated AUC of extra trees on the window features; 0.5: "
                 "indistinguishable): " + ", ".join(f"{c} {'n/a' if a is None else f'{a:.3f}'}" for c, a in apart.items()))
    lines.append(f"sim-to-real accuracy: {100 * accuracy:.2f}% ({model} trained on the twin file only, tested on the "
                 "real file)")
    lines.append("per-class recall: " + ", ".join(f"{c} {100 * r:.2f}%" for c, r in recall.items()))
    typer.echo("\n".join(lines))
