"""``celltwin dataset lp1`` (LP1 regenerated from the twin) and ``celltwin dataset compare`` (real
vs twin, side by side, and the sim-to-real score).

Statistics of a class (windows of raw counts, deviations from the real LP1 rest
:data:`REST`): per-channel baseline (median of the first sample), |F - rest| at the first
sample (where the failure-detection rule fired), peak |F - rest| and
|T - rest| over the window (median, p10..p90 over instances), |T|/|F| of those peaks, time to
the force peak (sample index), and the sign pattern (per channel, the sign of the median
deviation at the force peak). The sim-to-real score trains a window classifier on the twin
file alone (:func:`predictor.classifier_files.train_file`) and tests it on the real file
(:func:`predictor.classifier_files.predict_file`); the real file never enters training.
"""

from __future__ import annotations

import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from tqdm import tqdm

from common.errors import UserError
from missions.cli_dataset import dataset_app
from missions.datasets_lp1 import DEFAULT_MIX, generate, parse_mix, plan_tasks, replay, write_dataset
from missions.parallel import BACKENDS
from predictor.datasets import CHANNELS, LP1_CLASSES, LPDataset, read_lp, resolve_data_path

__all__ = ["REST", "ClassStats", "class_stats", "compare_lines", "plot_windows", "sim_to_real", "telling_apart"]

REST = np.array([-1.0, -1.0, 62.0, -3.0, -1.0, 0.0])
"""The real LP1 rest reading (counts), from which deviations are measured in both files."""

DEFAULT_MODEL = "features_extra_trees"


@dataclass(frozen=True)
class ClassStats:
    """Statistics of one class's windows (see the module docstring)."""

    n: int
    baseline: np.ndarray
    onset_f: np.ndarray
    peak_f: np.ndarray
    peak_t: np.ndarray
    ratio: np.ndarray
    t_peak: np.ndarray
    signs: str

    @staticmethod
    def summary(values: np.ndarray) -> tuple[float, float, float]:
        """(median, p10, p90)."""
        return float(np.median(values)), float(np.percentile(values, 10)), float(np.percentile(values, 90))


def class_stats(windows: np.ndarray) -> ClassStats:
    """Statistics of (n, 15, 6) windows of counts."""
    w = np.asarray(windows, dtype=float)
    dev = w - REST
    f = np.linalg.norm(dev[:, :, :3], axis=2)
    t = np.linalg.norm(dev[:, :, 3:], axis=2)
    peak_f, peak_t = f.max(axis=1), t.max(axis=1)
    at = f.argmax(axis=1)
    at_peak = dev[np.arange(len(w)), at]
    med = np.median(at_peak, axis=0)
    scale = np.maximum(np.median(np.abs(at_peak), axis=0), 1e-9)
    signs = " ".join(
        f"{name}{'+' if m > 0 else '-'}" if abs(m) > 0.25 * s and abs(m) >= 3 else f"{name}0"
        for name, m, s in zip(CHANNELS, med, scale)
    )
    return ClassStats(len(w), np.median(w[:, 0], axis=0), f[:, 0], peak_f, peak_t, peak_t / np.maximum(peak_f, 1.0),
                      at, signs)


def _fmt(values: np.ndarray, digits: int = 0) -> str:
    m, lo, hi = ClassStats.summary(values)
    return f"{m:.{digits}f} [{lo:.{digits}f}..{hi:.{digits}f}]"


def compare_lines(real: LPDataset, sim: LPDataset) -> list[str]:
    """Per class, real and twin statistics side by side (text lines), and whether the twin's
    median of each figure lies inside the real p10..p90."""
    out = []
    for c in LP1_CLASSES:
        r_w = real.of_class(c)
        s_w = sim.of_class(c)
        out.append(f"{c}: real {len(r_w)}, twin {len(s_w)}")
        if len(r_w) == 0 or len(s_w) == 0:
            out.append("  (no instances on one side)")
            continue
        r, s = class_stats(r_w), class_stats(s_w)
        out.append(f"  {'figure':<26} {'real median [p10..p90]':<28} {'twin median [p10..p90]':<28} twin in real range")
        base = lambda b: " ".join(f"{v:.0f}" for v in b)  # noqa: E731
        out.append(f"  {'baseline (sample 0)':<26} {base(r.baseline):<28} {base(s.baseline):<28}")
        for name, a, b, d in (("|F - rest| at sample 0", r.onset_f, s.onset_f, 0),
                              ("peak |F - rest|", r.peak_f, s.peak_f, 0), ("peak |T - rest|", r.peak_t, s.peak_t, 0),
                              ("|T|/|F|", r.ratio, s.ratio, 2), ("time to peak (sample)", r.t_peak, s.t_peak, 0)):
            _, lo, hi = ClassStats.summary(a)
            med = float(np.median(b))
            inside = "yes" if lo <= med <= hi else "NO"
            out.append(f"  {name:<26} {_fmt(a, d):<28} {_fmt(b, d):<28} {inside}")
        out.append(f"  {'sign pattern at peak':<26} {r.signs:<28} {s.signs:<28}")
    return out


def plot_windows(real: LPDataset, sim: LPDataset, out: Path) -> Path:
    """Per class (rows) and channel (columns): mean and ±1 std of the real and twin windows."""
    import matplotlib  # deferred: only this command plots

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(LP1_CLASSES), 6, figsize=(18, 10), sharex=True)
    x = np.arange(real.windows.shape[1])
    for i, c in enumerate(LP1_CLASSES):
        for data, colour, name in ((real, "tab:blue", "real"), (sim, "tab:orange", "twin")):
            w = data.of_class(c).astype(float)
            if not len(w):
                continue
            mean, std = w.mean(axis=0), w.std(axis=0)
            for j in range(6):
                ax = axes[i, j]
                ax.plot(x, mean[:, j], color=colour, label=f"{name} ({len(w)})")
                ax.fill_between(x, mean[:, j] - std[:, j], mean[:, j] + std[:, j], color=colour, alpha=0.2)
        for j in range(6):
            axes[i, j].set_title(f"{c} {CHANNELS[j]}", fontsize=8)
            axes[i, j].tick_params(labelsize=7)
        axes[i, 0].legend(fontsize=7)
    fig.suptitle("LP1 windows: real vs twin (mean ± std per sample, counts)")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def sim_to_real(real_path: Path, sim_path: Path, model: str = DEFAULT_MODEL, seed: int = 0) -> tuple[float, dict[str, float]]:
    """Accuracy on the real file of a ``model`` trained on the twin file alone, and per-class recall."""
    from predictor import classifier_files as grasp  # deferred: it imports torch

    if model not in grasp.MODEL_KINDS:
        raise UserError(f"--model: {model!r} is not one of {', '.join(grasp.MODEL_KINDS)}")
    with tempfile.TemporaryDirectory() as folder:
        trained = grasp.train_file(sim_path, Path(folder) / "twin.model", kind=model, seed=seed)
        prediction = grasp.predict_file(trained.out, real_path)
    true, pred = np.array(prediction.true), np.array(prediction.predicted)
    recall = {c: float(np.mean(pred[true == c] == c)) for c in LP1_CLASSES if np.any(true == c)}
    return float(np.mean(true == pred)), recall


def telling_apart(real: LPDataset, sim: LPDataset, seed: int = 0, folds: int = 5) -> dict[str, float | None]:
    """Per class, how well a classifier tells the twin's windows from the real ones: the
    cross-validated ROC AUC (``folds``-fold, stratified) of extra trees on the window features,
    real against twin. 0.5: the twin's windows cannot be told from the real ones; 1.0: every one
    can. None where a side has fewer than ``folds`` windows of the class."""
    from sklearn.ensemble import ExtraTreesClassifier
    from sklearn.metrics import roc_auc_score
    from sklearn.model_selection import StratifiedKFold, cross_val_predict

    from predictor.window.features import window_features

    out: dict[str, float | None] = {}
    for c in LP1_CLASSES:
        r_w = real.of_class(c)
        s_w = sim.of_class(c)
        if min(len(r_w), len(s_w)) < folds:
            out[c] = None
            continue
        x = window_features(np.concatenate([r_w, s_w]).astype(float))
        y = np.r_[np.zeros(len(r_w)), np.ones(len(s_w))]
        trees = ExtraTreesClassifier(n_estimators=200, random_state=seed, n_jobs=1)
        split = StratifiedKFold(folds, shuffle=True, random_state=seed)
        p = cross_val_predict(trees, x, y, cv=split, method="predict_proba")[:, 1]
        out[c] = float(roc_auc_score(y, p))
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
        None, "--mix", help="Class mix NAME=COUNT,... (default: the real file's "
        + ",".join(f"{k}={v}" for k, v in DEFAULT_MIX.items()) + ")."),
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
    if not out.parent.is_dir():
        raise UserError(f"--out: {out}: the folder {out.parent} does not exist")
    with tqdm(total=instances, unit="instance", desc="lp1", leave=False, disable=None) as bar:
        results = generate(instances, seed, parsed, workers=workers, backend=backend, progress=bar.update,
                           address=address)
    written = write_dataset(out, results, seed, parsed, errors)
    counts = ", ".join(f"{k} {v}" for k, v in written.counts.items())
    typer.echo(f"wrote {len(results)} instances ({counts}) to {written.data}\narrays: {written.arrays}")
    if written.corrupted:
        typer.echo(f"erroneous values: {written.corrupted} of {np.prod(np.shape(results[0].window)) * len(results)}")


@dataset_app.command("compare")
def compare(
    real: Optional[Path] = typer.Option(None, "--real", help="Real LP1 file; default lp1.data in $CELLTWIN_UCI_DATA."),
    sim: Path = typer.Option(..., "--sim", help="Twin-generated LP1 file."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="Write the per-class plot of real and twin windows here (PNG)."),
    model: str = typer.Option(DEFAULT_MODEL, "--model", help="Window model trained on the twin data for the sim-to-real score."),
    seed: int = typer.Option(0, "--seed", help="Seed of the model."),
) -> None:
    """Real vs twin LP1 statistics per class, a plot, and the sim-to-real accuracy."""
    real_path = resolve_data_path(real)
    real_data, sim_data = read_lp(real_path), read_lp(sim)
    typer.echo(f"real: {real_path} ({len(real_data)} instances); twin: {sim} ({len(sim_data)} instances)")
    typer.echo("\n".join(compare_lines(real_data, sim_data)))
    if plot is not None:
        typer.echo(f"plot: {plot_windows(real_data, sim_data, plot)}")
    apart = telling_apart(real_data, sim_data, seed)
    typer.echo("real vs twin, told apart (cross-validated AUC of extra trees on the window features; 0.5: "
               "indistinguishable): " + ", ".join(f"{c} {'n/a' if a is None else f'{a:.3f}'}" for c, a in apart.items()))
    accuracy, recall = sim_to_real(real_path, sim, model, seed)
    typer.echo(f"sim-to-real accuracy: {100 * accuracy:.2f}% ({model} trained on the twin file only, tested on the real file)")
    typer.echo("per-class recall: " + ", ".join(f"{c} {100 * r:.2f}%" for c, r in recall.items()))
    sys.stdout.flush()
