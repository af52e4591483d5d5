"""A twin LP file against the real file of the same UCI problem (LP1 .. LP5): per-class
statistics side by side, how well a classifier tells the two apart, and the sim-to-real score.

Statistics of a class (windows of raw counts, deviations from the problem's rest reading
:data:`RESTS`): per-channel baseline (median of the first sample), |F - rest| at the first
sample (where the failure-detection rule fired), peak |F - rest| and
|T - rest| over the window (median, p10..p90 over instances), |T|/|F| of those peaks, time to
the force peak (sample index), and the sign pattern (per channel, the sign of the median
deviation at the force peak). The sim-to-real score trains a window classifier on the twin
file alone (:func:`predictor.classifier_files.train_file`) and tests it on the real file
(:func:`predictor.classifier_files.predict_file`); the real file never enters training.

Every function takes the problem's number (default 1, LP1); the classes are the problem's
(:data:`missions.lp_problems.PROBLEMS`), and :func:`read_problem_file` refuses a file with a
class of another problem.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from missions.lp_problems import PROBLEMS
from predictor.datasets import CHANNELS, DatasetError, LPDataset, read_lp

__all__ = ["DEFAULT_MODEL", "FIGURES", "FOLDS", "REST", "RESTS", "SAMPLE_MS", "ClassComparison", "ClassStats",
           "class_stats", "classes_of", "compare_classes", "plot_windows", "read_problem_file", "sim_to_real",
           "telling_apart", "windows_figure"]

REST = np.array([-1.0, -1.0, 62.0, -3.0, -1.0, 0.0])
"""The real LP1 rest reading (counts), from which deviations are measured in both files."""

RESTS: dict[int, np.ndarray] = {
    1: REST,
    2: np.array([-2.0, -1.0, 79.5, -11.0, -18.5, -5.5]),
    3: np.array([-2.0, -1.0, 79.5, -11.0, -18.5, -5.5]),
    4: np.array([-2.0, 1.0, 18.0, 4.0, -6.0, 0.0]),
    5: np.array([-2.0, 1.0, 20.5, 3.0, -6.0, -0.5]),
}
"""Each problem's rest reading (counts): LP1's :data:`REST`; for LP2..LP5 the per-channel median
of the first sample of the real file's ``normal`` (LP3: ``ok``) windows. LP2 and LP3 are the same
47 transfers, so they share one rest; the held part's weight is in Fz."""

FOLDS: dict[int, int] = {1: 5, 2: 3, 3: 3, 4: 5, 5: 5}
"""Stratified folds per problem, for telling real from twin and for the training bench: 5, except
3 for LP2 and LP3, whose smallest real classes have 5 (``right_col``) and 3 (``lost``) instances,
so that every class is in every fold."""

DEFAULT_MODEL = "features_extra_trees"
"""The window model of the sim-to-real score."""


def classes_of(problem: int) -> tuple[str, ...]:
    """The class names of problem ``problem`` (1..5); UserError naming ``--problem`` otherwise."""
    if problem not in PROBLEMS:
        raise UserError(f"--problem: {problem} is not one of {', '.join(map(str, PROBLEMS))}")
    return PROBLEMS[problem].classes


def read_problem_file(path: str | Path, problem: int) -> LPDataset:
    """An LP file whose every class belongs to problem ``problem``.

    Raises DatasetError naming the file, the line of the first instance of a class that is not
    the problem's, the class, the problem's classes and the problems that do have every class of
    the file (malformed files fail as :func:`predictor.datasets.read_lp` says).
    """
    classes = classes_of(problem)
    data = read_lp(path)
    foreign = [c for c in dict.fromkeys(data.labels) if c not in classes]
    if not foreign:
        return data
    text = Path(path).read_text(encoding="utf-8-sig")
    line = next(i for i, raw in enumerate(text.splitlines(), start=1) if raw.strip() == foreign[0])
    fits = [f"LP{n}" for n, p in PROBLEMS.items() if set(data.labels) <= set(p.classes)]
    hint = f"its classes are those of {', '.join(fits)}" if fits else "no one problem has all its classes"
    raise DatasetError(f"{path}:{line}: class {foreign[0]!r} is not a class of LP{problem} "
                       f"({PROBLEMS[problem].title}: {', '.join(classes)}); {hint}; --problem names the file's problem")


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


def class_stats(windows: np.ndarray, rest: np.ndarray = REST) -> ClassStats:
    """Statistics of (n, 15, 6) windows of counts, deviations from ``rest`` ((6,) counts)."""
    w = np.asarray(windows, dtype=float)
    dev = w - rest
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


def compare_classes(real: LPDataset, sim: LPDataset, problem: int = 1) -> list[ClassComparison]:
    """Per class of the problem, real and twin statistics side by side (:class:`ClassComparison`)."""
    rest = RESTS[problem]
    out = []
    for c in classes_of(problem):
        r_w, s_w = real.of_class(c), sim.of_class(c)
        if len(r_w) == 0 or len(s_w) == 0:
            out.append(ClassComparison(c, len(r_w), len(s_w), None, None, {}))
            continue
        r, s = class_stats(r_w, rest), class_stats(s_w, rest)
        inside = {}
        for _, attr, _ in FIGURES:
            _, lo, hi = ClassStats.summary(getattr(r, attr))
            inside[attr] = bool(lo <= float(np.median(getattr(s, attr))) <= hi)
        out.append(ClassComparison(c, len(r_w), len(s_w), r, s, inside))
    return out


SAMPLE_MS = 21.0
"""Time between two samples of an LP window (ms; :mod:`predictor.datasets`): the plot's time axis."""


def windows_figure(real: LPDataset, sim: LPDataset, problem: int = 1):
    """The matplotlib figure of :func:`plot_windows`: per class of the problem (rows) and channel
    (columns), mean and ±1 std of the real and twin windows against the time after the window's
    first sample (ms), every axis labelled with its quantity and unit."""
    import matplotlib  # deferred: only this command plots

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    classes = classes_of(problem)
    fig, axes = plt.subplots(len(classes), 6, figsize=(18, 11 * len(classes) / 4), sharex=True, squeeze=False)
    x = np.arange(real.windows.shape[1]) * SAMPLE_MS
    for i, c in enumerate(classes):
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
            ax.xaxis.label.set_visible(i == len(classes) - 1)  # one shared time axis per column
            ax.tick_params(labelsize=7)
        axes[i, 0].legend(fontsize=7)
    fig.suptitle(f"LP{problem} windows: real vs twin (mean ± std per sample; raw F/T sensor counts against time "
                 "after the failure detection)")
    fig.tight_layout()
    return fig


def plot_windows(real: LPDataset, sim: LPDataset, out: Path, problem: int = 1) -> Path:
    """Write :func:`windows_figure` to ``out`` (PNG)."""
    fig = windows_figure(real, sim, problem)  # (selects the Agg backend before pyplot is imported here)
    import matplotlib.pyplot as plt
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out


def sim_to_real(real_path: Path, sim_path: Path, model: str = DEFAULT_MODEL, seed: int = 0,
                problem: int = 1) -> tuple[float, dict[str, float]]:
    """Accuracy on the real file of a ``model`` trained on the twin file alone, and recall per
    class of the problem that the real file has."""
    from predictor import classifier_files as grasp  # deferred: it imports torch

    if model not in grasp.MODEL_KINDS:
        raise UserError(f"--model: {model!r} is not one of {', '.join(grasp.MODEL_KINDS)}")
    with tempfile.TemporaryDirectory() as folder:
        trained = grasp.train_file(sim_path, Path(folder) / "twin.model", kind=model, seed=seed)
        prediction = grasp.predict_file(trained.out, real_path)
    true, pred = np.array(prediction.true), np.array(prediction.predicted)
    recall = {c: float(np.mean(pred[true == c] == c)) for c in classes_of(problem) if np.any(true == c)}
    return float(np.mean(true == pred)), recall


def telling_apart(real: LPDataset, sim: LPDataset, seed: int = 0, folds: int | None = None,
                  problem: int = 1) -> dict[str, float | None]:
    """Per class, how well a classifier tells the twin's windows from the real ones: the
    cross-validated ROC AUC (``folds``-fold, stratified; default the problem's :data:`FOLDS`) of
    extra trees on the window features, real against twin. 0.5: the twin's windows cannot be
    told from the real ones; 1.0: every one can. None where a side has fewer than ``folds``
    windows of the class."""
    from sklearn.ensemble import ExtraTreesClassifier
    from sklearn.metrics import roc_auc_score
    from sklearn.model_selection import StratifiedKFold, cross_val_predict

    from predictor.window.features import window_features

    folds = FOLDS[problem] if folds is None else folds
    out: dict[str, float | None] = {}
    for c in classes_of(problem):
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
