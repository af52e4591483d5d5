"""LP1 from the twin against the real file: per-class statistics side by side, how well a
classifier tells the two apart, and the sim-to-real score.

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

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from predictor.datasets import CHANNELS, LP1_CLASSES, LPDataset

__all__ = ["DEFAULT_MODEL", "FIGURES", "REST", "ClassComparison", "ClassStats", "class_stats", "compare_classes",
           "SAMPLE_MS", "plot_windows", "sim_to_real", "telling_apart", "windows_figure"]

REST = np.array([-1.0, -1.0, 62.0, -3.0, -1.0, 0.0])
"""The real LP1 rest reading (counts), from which deviations are measured in both files."""

DEFAULT_MODEL = "features_extra_trees"
"""The window model of the sim-to-real score."""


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


FIGURES: tuple[tuple[str, str, int], ...] = (
    ("|F - rest| at sample 0", "onset_f", 0), ("peak |F - rest|", "peak_f", 0), ("peak |T - rest|", "peak_t", 0),
    ("|T|/|F|", "ratio", 2), ("time to peak (sample)", "t_peak", 0))
"""The per-instance figures compared: (name, :class:`ClassStats` attribute, digits to print)."""


@dataclass(frozen=True)
class ClassComparison:
    """One class of the real and the twin file: how many windows each has, their statistics
    (None when a side has none), and per :data:`FIGURES` attribute whether the twin's median lies
    inside the real p10..p90."""

    label: str
    n_real: int
    n_twin: int
    real: ClassStats | None
    twin: ClassStats | None
    inside: dict[str, bool]


def compare_classes(real: LPDataset, sim: LPDataset) -> list[ClassComparison]:
    """Per LP1 class, real and twin statistics side by side (:class:`ClassComparison`)."""
    out = []
    for c in LP1_CLASSES:
        r_w, s_w = real.of_class(c), sim.of_class(c)
        if len(r_w) == 0 or len(s_w) == 0:
            out.append(ClassComparison(c, len(r_w), len(s_w), None, None, {}))
            continue
        r, s = class_stats(r_w), class_stats(s_w)
        inside = {}
        for _, attr, _ in FIGURES:
            _, lo, hi = ClassStats.summary(getattr(r, attr))
            inside[attr] = bool(lo <= float(np.median(getattr(s, attr))) <= hi)
        out.append(ClassComparison(c, len(r_w), len(s_w), r, s, inside))
    return out


SAMPLE_MS = 21.0
"""Time between two samples of an LP window (ms; :mod:`predictor.datasets`): the plot's time axis."""


def windows_figure(real: LPDataset, sim: LPDataset):
    """The matplotlib figure of :func:`plot_windows`: per class (rows) and channel (columns),
    mean and ±1 std of the real and twin windows against the time after the window's first
    sample (ms), every axis labelled with its quantity and unit."""
    import matplotlib  # deferred: only this command plots

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(LP1_CLASSES), 6, figsize=(18, 11), sharex=True)
    x = np.arange(real.windows.shape[1]) * SAMPLE_MS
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
            ax = axes[i, j]
            ax.set_title(f"{c} {CHANNELS[j]}", fontsize=8)
            ax.set_ylabel(f"{'force' if j < 3 else 'torque'} {CHANNELS[j]} (counts)", fontsize=7)
            ax.set_xlabel("time after detection (ms)", fontsize=7)
            ax.xaxis.label.set_visible(i == len(LP1_CLASSES) - 1)  # one shared time axis per column
            ax.tick_params(labelsize=7)
        axes[i, 0].legend(fontsize=7)
    fig.suptitle("LP1 windows: real vs twin (mean ± std per sample; raw F/T sensor counts against time after the "
                 "failure detection)")
    fig.tight_layout()
    return fig


def plot_windows(real: LPDataset, sim: LPDataset, out: Path) -> Path:
    """Write :func:`windows_figure` to ``out`` (PNG)."""
    fig = windows_figure(real, sim)  # (selects the Agg backend before pyplot is imported here)
    import matplotlib.pyplot as plt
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
