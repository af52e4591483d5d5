"""The reproduction report: analogues of the dissertation's Tables 7–11 beside its figures.

Writes, into one folder:

- ``report.md``: protocol, tables (mean ± std over the repeats), the comparison;
- ``runs.csv``: one row per trained network;
- ``summary.csv``: one row per (split, method, architecture) with means and standard deviations;
- ``rates.png``: prediction rate per architecture and algorithm, both splits, with the
  dissertation's per-algorithm averages as dashed lines.
"""

from __future__ import annotations

import csv
import math
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from predictor.study import dissertation as ref  # noqa: E402
from predictor.study.sweep import StudyResult, arch_name  # noqa: E402

__all__ = ["Cell", "ReportPaths", "headline", "summarise", "write_report"]

METRICS = ("test_mse", "test_mae", "rate", "rate_instance", "train_perf", "iterations", "seconds")
SPLIT_TITLES = {
    "sample": "the dissertation's split (random 70/30 over the samples)",
    "instance": "the instance-grouped split (70/30 over instances, stratified by class)",
}


@dataclass(frozen=True)
class Cell:
    """Mean, standard deviation (ddof=1; 0 for one repeat) and median of each metric over the repeats."""

    n: int
    mean: dict[str, float]
    std: dict[str, float]
    median: dict[str, float]


@dataclass(frozen=True)
class ReportPaths:
    markdown: Path
    runs_csv: Path
    summary_csv: Path
    plot: Path
    headline: tuple[str, ...] = ()
    """The headline figures, one line each: the best cell of every split beside the dissertation's."""


def _mean_std(values: list[float]) -> tuple[float, float]:
    a = np.asarray([v for v in values if not math.isnan(v)], dtype=np.float64)
    if len(a) == 0:
        return float("nan"), float("nan")
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else float("nan")  # one value: no spread


def _median(values: list[float]) -> float:
    a = [v for v in values if not math.isnan(v)]
    return float(np.median(a)) if a else float("nan")


def summarise(records: list[dict[str, object]]) -> dict[tuple[str, str, str], Cell]:
    """(split, method, arch) -> :class:`Cell` over the repeats."""
    groups: dict[tuple[str, str, str], list[dict[str, object]]] = defaultdict(list)
    for rec in records:
        groups[(str(rec["split"]), str(rec["method"]), str(rec["arch"]))].append(rec)
    out = {}
    for key, recs in groups.items():
        stats = {m: _mean_std([float(r[m]) for r in recs]) for m in METRICS}
        medians = {m: _median([float(r[m]) for r in recs]) for m in METRICS}
        out[key] = Cell(len(recs), {m: s[0] for m, s in stats.items()}, {m: s[1] for m, s in stats.items()}, medians)
    return out


def _method_average(records, split: str, method: str, metric: str = "rate") -> tuple[float, float, int]:
    """Per repeat, the metric averaged over the method's architectures; mean ± std over repeats."""
    per_repeat: dict[int, list[float]] = defaultdict(list)
    for rec in records:
        if rec["split"] == split and rec["method"] == method:
            per_repeat[int(rec["repeat"])].append(float(rec[metric]))
    values = [float(np.nanmean(v)) if not np.all(np.isnan(v)) else float("nan") for v in per_repeat.values()]
    mean, std = _mean_std(values)
    return mean, std, len(values)


def _fmt(mean: float, std: float, digits: int = 2) -> str:
    if math.isnan(mean):
        return "–"
    if math.isnan(std):  # one repeat: a figure without a spread
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _best(summary, split: str, methods: tuple[str, ...]) -> tuple[str, str, Cell] | None:
    cells = [(m, a, c) for (s, m, a), c in summary.items() if s == split and m in methods]
    if not cells:
        return None
    return max(cells, key=lambda t: t[2].mean["rate"])


def _spearman(a: list[float], b: list[float]) -> float:
    if len(a) < 3:
        return float("nan")
    ra, rb = np.argsort(np.argsort(a)), np.argsort(np.argsort(b))
    return float(np.corrcoef(ra, rb)[0, 1])


def write_report(result: StudyResult, out_dir: str | Path, command: str = "") -> ReportPaths:
    """Write report.md, runs.csv, summary.csv and rates.png into ``out_dir`` (created)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    records = result.records
    summary = summarise(records)
    paths = ReportPaths(out / "report.md", out / "runs.csv", out / "summary.csv", out / "rates.png",
                        headline(result, summary))
    _write_runs(records, paths.runs_csv)
    _write_summary(summary, paths.summary_csv)
    _plot(result, summary, paths.plot)
    paths.markdown.write_text(_markdown(result, summary, command, paths), encoding="utf-8")
    return paths


def headline(result: StudyResult, summary=None) -> tuple[str, ...]:
    """``best cell, random split: BR [8 4] 77.47 ± 2.55 % (dissertation: BR [10 8 5 4] 95.45 %)``, per split."""
    summary = summarise(result.records) if summary is None else summary
    L = ref.ALGORITHM_LABELS
    bm, barch, brate = ref.BEST_RATE
    out = []
    for s in result.config.splits:
        best = _best(summary, s, tuple(result.config.algorithms))
        if best is not None:
            m, a, c = best
            out.append(f"best cell, {s} split: {L.get(m, m)} [{a.replace('-', ' ')}] "
                       f"{_fmt(c.mean['rate'], c.std['rate'])} % (dissertation: {L[bm]} "
                       f"[{' '.join(map(str, barch))}] {brate} %)")
    return tuple(out)


def _write_runs(records, path: Path) -> None:
    fields = list(records[0].keys()) if records else ["split"]
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        for rec in records:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in rec.items()})


def _write_summary(summary, path: Path) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        stats = ("mean", "std", "median")
        writer.writerow(["split", "method", "arch", "repeats"] + [f"{m}_{s}" for m in METRICS for s in stats])
        for (split, method, arch), cell in summary.items():
            writer.writerow([split, method, arch, cell.n]
                            + [f"{getattr(cell, s)[m]:.6g}" for m in METRICS for s in stats])


def _plot(result: StudyResult, summary, path: Path) -> None:
    cfg = result.config
    archs = [arch_name(h) for h in cfg.architectures]
    methods = list(cfg.algorithms) + (["bpnet"] if cfg.bpnet else [])
    fig, axes = plt.subplots(1, len(cfg.splits), figsize=(7 * len(cfg.splits), 4.8), sharey=True, squeeze=False)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    x = np.arange(len(archs))
    for ax, split in zip(axes[0], cfg.splits):
        for i, method in enumerate(methods):
            colour = colours[i % len(colours)]
            mean = [summary[(split, method, a)].mean["rate"] if (split, method, a) in summary else np.nan for a in archs]
            std = [summary[(split, method, a)].std["rate"] if (split, method, a) in summary else np.nan for a in archs]
            ax.errorbar(x, mean, yerr=std, color=colour, marker="o", ms=3, lw=1, capsize=2,
                        label=ref.ALGORITHM_LABELS.get(method, method))
            if method in ref.MEAN_RATE:
                ax.axhline(ref.MEAN_RATE[method], color=colour, ls="--", lw=0.8)
        best_method, best_arch, best_rate = ref.BEST_RATE
        if arch_name(best_arch) in archs:
            ax.plot([archs.index(arch_name(best_arch))], [best_rate], marker="*", ms=12, color="k", ls="none",
                    label=f"dissertation best ({best_rate}%)")
        ax.set_xticks(x, archs, rotation=70, fontsize=7)
        ax.set_title(f"{split} split", fontsize=10)
        ax.set_xlabel("hidden layers")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("test prediction rate per sample (%), mean ± std")
    axes[0][-1].legend(fontsize=7, loc="lower right")
    fig.suptitle("Prediction rate by architecture; dashed: the dissertation's per-algorithm averages", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _markdown(result: StudyResult, summary, command: str, paths: ReportPaths) -> str:
    cfg = result.config
    records = result.records
    archs = [arch_name(h) for h in cfg.architectures]
    algos = list(cfg.algorithms)
    L = ref.ALGORITHM_LABELS
    parts: list[str] = []
    parts.append(f"# Reproduction of the dissertation's neural-network study\n\nData: `{Path(result.source).name}`, "
                 f"{len({r['arch'] for r in records})} architectures, {len(records)} trained networks.\n")
    reps = ", ".join(f"{L.get(m, m)} R={cfg.repeats_of(m)}" for m, _ in cfg.methods())
    parts.append("## Protocol\n")
    parts.append(
        f"- Repeats: {reps}; study seed {cfg.seed}. Every figure is mean ± std over the repeats "
        "(a per-algorithm average is first averaged over the architectures within each repeat)"
        + ("; a method of one repeat has no spread, and its figures are that repeat's, without a ±"
           if any(cfg.repeats_of(m) == 1 for m, _ in cfg.methods()) else "") + ".\n"
        "- Samples: each of an instance's 15 time steps is one example: 6 inputs (Fx..Tz), "
        "4 one-hot outputs, prediction = the largest output.\n"
        f"- Corruption: per repeat a rate drawn uniformly from [0, 3%]; that many input values, chosen at random, "
        "are replaced by integers drawn uniformly from their channel's observed [min, max] (the same corruption "
        "for both splits of a repeat; train and test rows alike).\n"
        f"- Scaling: min/max of the training rows to [-1, 1] (`mapminmax`).\n"
        f"- Splits: {'; '.join(SPLIT_TITLES[s] for s in cfg.splits)}; test fraction {cfg.test_fraction}.\n"
        "- Networks: logistic-sigmoid hidden layers, linear output, MSE; Nguyen–Widrow initialisation, the same "
        "initial weights for every algorithm of a (split, repeat, architecture).\n"
        f"- Stopping: training MSE goal {cfg.goal} or {cfg.max_iter} iterations, or the MATLAB default "
        "`min_grad` of the method, or (LM, BR) mu above 1e10; no validation stop.\n"
        f"- BPnet: {cfg.bpnet_samples} samples ({int(round((1 - cfg.test_fraction) * cfg.bpnet_samples))} train from the "
        "training side, the rest from the test side), sigmoid outputs, per-sample backpropagation with learning rate "
        f"0.2 and momentum 0.5, random presentation order, training-MAE goal {cfg.bpnet_goal} or {cfg.max_iter} passes.\n"
        "- Elman: one sigmoid hidden layer with a context layer, trained with `traingdx` (MATLAB `newelm`'s default) "
        "on the exact backprop-through-time gradient; each instance is a sequence of its 15 samples, the loss "
        "covers the training positions and the score the test positions.\n"
        f"- Wall time of the sweep: {result.wall_seconds / 60:.1f} min with {result.jobs} job(s)"
        + (f" ({result.resumed} runs taken from the journal, their own times included).\n" if result.resumed else ".\n")
    )
    if command:
        parts.append(f"Command: `{command}`\n")

    parts.append("## Headline: prediction rate (%) per algorithm\n")
    header = ["algorithm", "dissertation (Table 10 avg.)"] + [f"{s} split, per sample" for s in cfg.splits]
    if "instance" in cfg.splits:
        header.append("instance split, per instance (vote)")
    rows = []
    for m in algos + (["bpnet"] if cfg.bpnet else []) + (["elman"] if cfg.elman_architectures else []):
        paper = f"{ref.MEAN_RATE[m]:.2f}" if m in ref.MEAN_RATE else (f"{ref.BPNET_OVERALL_RATE:.2f} (overall)" if m == "bpnet" else "not given")
        row = [L.get(m, m), paper]
        for s in cfg.splits:
            mean, std, _ = _method_average(records, s, m)
            row.append(_fmt(mean, std))
        if "instance" in cfg.splits:
            mean, std, _ = _method_average(records, "instance", m, "rate_instance")
            row.append(_fmt(mean, std))
        rows.append(row)
    parts.append(_table(header, rows) + "\n")
    best_lines = []
    bm, barch, brate = ref.BEST_RATE
    for s in cfg.splits:
        best = _best(summary, s, tuple(algos))
        if best is None:
            continue
        m, a, c = best
        same = summary.get((s, bm, arch_name(barch)))
        same_txt = f"; {L[bm]} {arch_name(barch)}: {_fmt(same.mean['rate'], same.std['rate'])}%" if same else ""
        best_lines.append(f"- {s} split: best cell {L.get(m, m)} {a}: {_fmt(c.mean['rate'], c.std['rate'])}% "
                          f"(best single run {max(float(r['rate']) for r in records if r['split'] == s and r['method'] == m and r['arch'] == a):.2f}%){same_txt}.")
    parts.append(f"Best cell (dissertation: {L[bm]} {arch_name(barch)}, {brate}%):\n\n" + "\n".join(best_lines) + "\n")

    for s in cfg.splits:
        parts.append(f"## Table 10 analogue: prediction rate (%), {SPLIT_TITLES[s]}\n")
        parts.append("celltwin holds none of the dissertation's per-cell rates, only its best cell "
                     f"({L[bm]} {arch_name(barch)}: {brate}%) and its per-algorithm averages (last row).\n")
        rows = [[a] + [_cell(summary, s, m, a, "rate") for m in algos] for a in archs]
        rows.append(["**mean over architectures**"] + [_fmt(*_method_average(records, s, m)[:2]) for m in algos])
        rows.append(["dissertation mean"] + [f"{ref.MEAN_RATE.get(m, float('nan')):.2f}" for m in algos])
        parts.append(_table(["hidden"] + [L.get(m, m) for m in algos], rows) + "\n")
        if s == "instance":
            parts.append("Per instance, by majority vote of its test samples:\n")
            rows = [[a] + [_cell(summary, s, m, a, "rate_instance") for m in algos] for a in archs]
            rows.append(["**mean over architectures**"] + [_fmt(*_method_average(records, s, m, "rate_instance")[:2]) for m in algos])
            parts.append(_table(["hidden"] + [L.get(m, m) for m in algos], rows) + "\n")

    for s in cfg.splits:
        parts.append(f"## Tables 7–9 analogue: test MSE, {SPLIT_TITLES[s]}\n")
        parts.append("celltwin holds none of the dissertation's per-cell test MSEs, so none are shown beside these. "
                     "Each cell: mean ± std (the mean alone for one repeat), and the median in brackets. The test MSE is heavy-tailed: a network with "
                     "large weights can map a test input outside the training range (a corrupted value, or an extreme "
                     "of an unseen grasp) to outputs far from any target, and one such run can dominate the mean.\n")
        rows = [[a] + [_cell(summary, s, m, a, "test_mse", 4, median=True) for m in algos] for a in archs]
        parts.append(_table(["hidden"] + [L.get(m, m) for m in algos], rows) + "\n")

    if cfg.bpnet:
        parts.append(f"## Table 11 analogue: BPnet (dissertation overall: {ref.BPNET_OVERALL_RATE}%)\n")
        parts.append("celltwin holds only the dissertation's overall rate, not its per-architecture MAEs.\n")
        header = ["hidden"] + [f"{s}: test MAE" for s in cfg.splits] + [f"{s}: rate (%)" for s in cfg.splits] + [f"{s}: passes" for s in cfg.splits]
        rows = [[a] + [_cell(summary, s, "bpnet", a, "test_mae", 4) for s in cfg.splits]
                + [_cell(summary, s, "bpnet", a, "rate") for s in cfg.splits]
                + [_cell(summary, s, "bpnet", a, "iterations", 0) for s in cfg.splits] for a in archs]
        rows.append(["**overall**"] + [_fmt(*_method_average(records, s, "bpnet", "test_mae")[:2], 4) for s in cfg.splits]
                    + [_fmt(*_method_average(records, s, "bpnet")[:2]) for s in cfg.splits] + ["" for _ in cfg.splits])
        parts.append(_table(header, rows) + "\n")

    elman_archs = [arch_name(h) for h in cfg.elman_architectures]
    if elman_archs:
        ea, emse = ref.ELMAN_BEST_MSE
        parts.append(f"## Elman network (dissertation: best test MSE {emse} for [{arch_name(ea)}])\n")
        header = ["hidden"] + [f"{s}: test MSE" for s in cfg.splits] + [f"{s}: rate (%)" for s in cfg.splits]
        rows = [[a] + [_cell(summary, s, "elman", a, "test_mse", 4, median=True) for s in cfg.splits]
                + [_cell(summary, s, "elman", a, "rate") for s in cfg.splits] for a in elman_archs]
        parts.append(_table(header, rows) + "\n")

    parts.append("## How the runs stopped\n")
    stops: dict[str, Counter] = defaultdict(Counter)
    secs: dict[str, list[float]] = defaultdict(list)
    for r in records:
        stops[str(r["method"])][str(r["stop"])] += 1
        secs[str(r["method"])].append(float(r["seconds"]))
    rows = [[L.get(m, m), ", ".join(f"{k} {v}" for k, v in sorted(c.items())), f"{np.nanmean(secs[m]):.2f}", f"{np.nansum(secs[m]) / 60:.1f}"]
            for m, c in stops.items()]
    parts.append(_table(["method", "stop reasons (runs)", "s per run", "total min"], rows) + "\n")

    parts.append("## Comparison with the dissertation\n")
    parts.append(_comparison(result, summary) + "\n")
    return "\n".join(parts)


def _cell(summary, split, method, arch, metric, digits: int = 2, median: bool = False) -> str:
    c = summary.get((split, method, arch))
    if not c:
        return "–"
    text = _fmt(c.mean[metric], c.std[metric], digits)
    return f"{text} ({c.median[metric]:.{digits}f})" if median else text


def _comparison(result: StudyResult, summary) -> str:
    cfg = result.config
    records = result.records
    L = ref.ALGORITHM_LABELS
    algos = [m for m in cfg.algorithms if m in ref.MEAN_RATE]
    lines = []
    if "sample" in cfg.splits and algos:
        ours = {m: _method_average(records, "sample", m)[0] for m in algos}
        diffs = ", ".join(f"{L[m]} {ours[m] - ref.MEAN_RATE[m]:+.1f}" for m in algos)
        rho = _spearman([ours[m] for m in algos], [ref.MEAN_RATE[m] for m in algos])
        lines.append(f"- **Per-algorithm averages, dissertation's split** (ours minus the dissertation's, points): {diffs}. "
                     f"Spearman rank correlation of the six averages: {rho:.2f} "
                     f"(our order: {' > '.join(L[m] for m in sorted(algos, key=lambda m: -ours[m]))}; "
                     f"the dissertation's: {' > '.join(L[m] for m in sorted(algos, key=lambda m: -ref.MEAN_RATE[m]))}).")
        best = _best(summary, "sample", tuple(cfg.algorithms))
        if best:
            m, a, c = best
            top_run = max(float(r["rate"]) for r in records if r["split"] == "sample" and r["method"] in cfg.algorithms)
            lines.append(f"- **Best cell**: ours {L[m]} {a} at {c.mean['rate']:.2f}% on average; the best single network of "
                         f"the {sum(1 for r in records if r['split'] == 'sample' and r['method'] in cfg.algorithms)} "
                         f"{'/'.join(L[m] for m in cfg.algorithms)} networks on this split "
                         f"reached {top_run:.2f}%, against the dissertation's {ref.BEST_RATE[2]}% for BR 10-8-5-4.")
    if "sample" in cfg.splits and "instance" in cfg.splits and algos:
        drop = np.mean([_method_average(records, "sample", m)[0] - _method_average(records, "instance", m)[0] for m in algos])
        vote = np.mean([_method_average(records, "instance", m, "rate_instance")[0] for m in algos])
        lines.append(f"- **Leakage**: averaged over the six algorithms, the per-sample rate on the instance-grouped split is "
                     f"{-drop:+.1f} points from the dissertation's split (no instance on both sides); voting over an "
                     f"instance's test samples gives {vote:.1f}% per instance.")
    for split in cfg.splits:
        extras = []
        if cfg.bpnet:
            mean, std, _ = _method_average(records, split, "bpnet")
            extras.append(f"BPnet overall {_fmt(mean, std)}% (dissertation {ref.BPNET_OVERALL_RATE}%)")
        elman = [(a, c) for (s_, m, a), c in summary.items() if s_ == split and m == "elman"]
        if elman:
            a, c = min(elman, key=lambda t: t[1].median["test_mse"])
            extras.append(f"Elman best test MSE {c.median['test_mse']:.4f} (median; mean {_fmt(c.mean['test_mse'], c.std['test_mse'], 4)}) "
                          f"for [{a}] (dissertation {ref.ELMAN_BEST_MSE[1]} for [{arch_name(ref.ELMAN_BEST_MSE[0])}])")
        if extras:
            lines.append(f"- **{split} split**: " + "; ".join(extras) + ".")
    lines.append(
        "- **Why they differ**: the dissertation fixes the architectures, algorithms, scaling, split and iteration limit, but "
        "not the MSE goal, the corruption's form, the initialisation, whether MATLAB's default validation stop "
        "(`max_fail` 6) or `tansig` hidden units were used, nor how many trials Table 10's cells are the best or the "
        "mean of. The dissertation's split puts samples of the same instance on both sides; within an instance "
        "consecutive samples are close, so a test sample's neighbours are in the training set and the per-sample rate "
        "measures interpolation more than recognising a new grasp. A single-split figure such as 95.45% is one draw "
        "from a distribution whose spread the std columns here show; a maximum over "
        f"{len(cfg.algorithms) * len(cfg.architectures)} cells is biased upwards."
    )
    return "\n".join(lines)
