"""The sweep's table: its rows (one per run, :func:`missions.sweep.run_task`) reduced per grid
point, per stream and per fault kind (:func:`aggregate`), in words (:func:`headline`), as JSON,
CSV and markdown (:func:`write_table`) and as a plot of the per-seed spread (:func:`plot_spread`).

Figures (per grid point):

- **pooled** from the summed counts of its runs: recall (flagged / detectable values), false
  alarms (false alarms / clean values), the occurrences' recall (1 - missed / occurrences),
  recall per fault kind, grasp accuracy (correct / judged verdicts);
- **per seed**, as mean, 95 % Student-t interval (mean ± t(0.975, n-1)·s/√n over the seeds that
  have the figure, cut to the figure's range: 0..1 for a rate, 0 and up for a time or a distance;
  over a few seeds the t interval is wide) and the worst seeds: recall, false alarms, recall per kind, the median time to
  detect (a median is not pooled from counts: the mean of the runs' medians), grasp accuracy,
  and the AGV's end-pose error from its model path (``position_error_m`` of the runner's AGV
  summary; ``path_rms_m``, the RMS distance along the path, where a summary has it).
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from scipy import stats

__all__ = ["INTERVAL", "TABLE_FILES", "aggregate", "headline", "per_seed", "plot_spread", "write_table"]

INTERVAL = "95% Student-t over seeds: mean ± t(0.975, n-1)·s/√n, within the figure's range (0..1 for a rate, ≥ 0 for a time or a distance)"
"""How every per-seed interval of the aggregate is computed."""
WORST = 3
"""Worst seeds named per figure."""
TABLE_FILES = ("sweep.json", "runs.csv", "aggregate.csv", "sweep.md")
"""The table's files: the same bytes for any number of workers and on Ray."""


# --- the aggregate -------------------------------------------------------------------------


def per_seed(values: Sequence[tuple[int, float | None]], worst: str = "low",
             high: float | None = None) -> dict[str, Any]:
    """Mean, 95 % t interval and the worst seeds of one figure over seeds: ``values`` (seed,
    figure) pairs, None where a run has no such figure; ``worst``: ``low`` or ``high``. The
    interval is cut to the figure's range, 0 to ``high`` (1 for a rate; None: no upper bound)."""
    have = [(s, float(v)) for s, v in values if v is not None and not math.isnan(v)]
    n = len(have)
    if not n:
        return {"n": 0, "mean": None, "ci": None, "worst": []}
    xs = [v for _, v in have]
    mean = math.fsum(xs) / n
    ci = None
    if n > 1:
        sd = math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / (n - 1))
        half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
        ci = [max(0.0, mean - half), mean + half if high is None else min(high, mean + half)]
    sign = 1.0 if worst == "low" else -1.0
    order = sorted(range(n), key=lambda i: (sign * have[i][1], i))
    return {"n": n, "mean": mean, "ci": ci, "worst": [list(have[i]) for i in order[:WORST]]}


def _ratio(num: int, den: int) -> float | None:
    return num / den if den else None


def _streams(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    out = {}
    for name in _row_streams(rows):
        got = [(r["seed"], r["detection"][name]) for r in rows if name in r.get("detection", {})]
        tot = {k: sum(int(d.get(k) or 0) for _, d in got)
               for k in ("detectable", "flagged", "clean", "false_alarms", "occurrences", "missed_occurrences")}
        kinds: list[str] = []
        for _, d in got:
            kinds += [k for k in d.get("per_kind", {}) if k not in kinds]
        per_kind = {}
        for kind in kinds:
            each = [(s, d["per_kind"][kind]) for s, d in got if kind in d.get("per_kind", {})]
            det = sum(int(k["detectable"]) for _, k in each)
            flagged = sum(int(k["flagged"]) for _, k in each)
            per_kind[kind] = {"detectable": det, "flagged": flagged, "recall": _ratio(flagged, det),
                              "recall_per_seed": per_seed([(s, k.get("recall")) for s, k in each], high=1.0)}
        out[name] = {
            "runs": len(got), **tot,
            "recall": _ratio(tot["flagged"], tot["detectable"]),
            "false_alarm": _ratio(tot["false_alarms"], tot["clean"]),
            "occurrence_recall": (1 - tot["missed_occurrences"] / tot["occurrences"]) if tot["occurrences"] else None,
            "recall_per_seed": per_seed([(s, d.get("recall")) for s, d in got], high=1.0),
            "false_alarm_per_seed": per_seed([(s, d.get("false_alarm")) for s, d in got], worst="high", high=1.0),
            "ms_to_detect_per_seed": per_seed([(s, d.get("median_ms_to_detect")) for s, d in got], worst="high"),
            "per_kind": per_kind,
        }
    return out


def _grasps(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    got = [(r["seed"], r["grasps"]) for r in rows if r.get("grasps")]
    judged = sum(int(g.get("judged") or 0) for _, g in got)
    correct = sum(round((g.get("accuracy") or 0.0) * int(g.get("judged") or 0)) for _, g in got)
    return {"runs": len(got), "verdicts": sum(int(g.get("verdicts") or 0) for _, g in got), "judged": judged,
            "correct": correct, "accuracy": _ratio(correct, judged),
            "accuracy_per_seed": per_seed([(s, g.get("accuracy")) for s, g in got], high=1.0)}


def aggregate(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The figures of a sweep's rows per grid point (mission and overrides, in the rows' order):
    pooled counts and per-seed spreads (see the module docstring). Rows with an error count as
    failed and add no figure."""
    groups: dict[tuple[str, str], list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault((r["mission"], r["point"]), []).append(r)
    out = []
    for (mission, point), members in groups.items():
        ok = [r for r in members if r["error"] is None]
        out.append({
            "mission": mission, "point": point, "mode": members[0]["mode"],
            "runs": len(members), "completed": sum(r["status"] == "completed" for r in ok),
            "stopped": sum(r["status"] == "stopped" for r in ok), "failed": len(members) - len(ok),
            "failed_seeds": [r["seed"] for r in members if r["error"] is not None],
            "streams": _streams(ok),
            "grasps": _grasps(ok),
            "end_error_mm": per_seed([(r["seed"], r.get("end_error_mm")) for r in ok], worst="high"),
            "path_rms_mm": per_seed([(r["seed"], r.get("path_rms_mm")) for r in ok], worst="high"),
        })
    return {"interval": INTERVAL, "groups": out}


# --- text -------------------------------------------------------------------------------------


def _f(value: float | None, digits: int = 3) -> str:
    return "n/a" if value is None else f"{value:.{digits}f}"


def _spread(stat: Mapping[str, Any], digits: int = 3) -> str:
    if not stat["n"]:
        return "n/a"
    ci = stat["ci"]
    interval = f" [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]" if ci else " (one seed)"
    return f"{stat['mean']:.{digits}f}{interval}"


def _worst(stat: Mapping[str, Any], digits: int = 3) -> str:
    return ", ".join(f"{s}: {v:.{digits}f}" for s, v in stat["worst"]) or "n/a"


def group_name(group: Mapping[str, Any]) -> str:
    return group["mission"] + (f" [{group['point']}]" if group["point"] else "")


def headline(agg: Mapping[str, Any]) -> list[str]:
    """The aggregate's headline figures, one a line (what ``celltwin sweep`` prints)."""
    out = []
    for g in agg["groups"]:
        name = group_name(g)
        out.append(f"{name}: {g['runs']} runs, {g['completed']} completed, {g['stopped']} stopped at "
                   f"max_duration_s, {g['failed']} failed" + (f" (seeds {', '.join(map(str, g['failed_seeds']))})"
                                                              if g["failed"] else ""))
        for stream, d in g["streams"].items():
            out.append(f"{name} {stream} recall: {_f(d['recall'])} pooled ({d['flagged']} of {d['detectable']} "
                       f"detectable values); per seed {_spread(d['recall_per_seed'])}; worst seeds "
                       f"{_worst(d['recall_per_seed'])}")
            out.append(f"{name} {stream} false alarms: {_f(d['false_alarm'], 4)} of clean values pooled "
                       f"({d['false_alarms']} of {d['clean']}); per seed {_spread(d['false_alarm_per_seed'], 4)}; "
                       f"worst seeds {_worst(d['false_alarm_per_seed'], 4)}")
            out.append(f"{name} {stream} time to detect: {_spread(d['ms_to_detect_per_seed'], 1)} ms (mean of the "
                       f"runs' medians); worst seeds {_worst(d['ms_to_detect_per_seed'], 1)}")
        gr = g["grasps"]
        if gr["judged"]:
            out.append(f"{name} grasp accuracy: {_f(gr['accuracy'])} pooled ({gr['correct']} of {gr['judged']} "
                       f"judged); per seed {_spread(gr['accuracy_per_seed'])}")
        for key, what in (("end_error_mm", "AGV end-pose error from its model path"),
                          ("path_rms_mm", "AGV RMS distance from its model path")):
            if g[key]["n"]:
                out.append(f"{name} {what} ({g['mode']}): {_spread(g[key], 2)} mm; worst seeds {_worst(g[key], 2)}")
    out.append(f"intervals: {INTERVAL}")
    return out


RUN_COLUMNS = ("index", "mission", "point", "seed", "mode", "status", "error", "log", "ticks", "sim_time_s",
               "records", "digest", "end_error_mm", "path_rms_mm", "grasp_verdicts", "grasp_judged",
               "grasp_accuracy")
STREAM_COLUMNS = ("detectable", "flagged", "recall", "clean", "false_alarms", "false_alarm", "median_ms_to_detect",
                  "occurrences", "missed_occurrences")


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(float(value))
    if isinstance(value, (dict, list)):
        return json.dumps(value, sort_keys=True)
    return value


def runs_csv(rows: Sequence[Mapping[str, Any]]) -> str:
    """One line per run: its own figures, then per stream and per fault kind."""
    streams: list[str] = []
    kinds: dict[str, list[str]] = {}
    for r in rows:
        for s, d in r.get("detection", {}).items():
            if s not in streams:
                streams.append(s)
            kinds.setdefault(s, [])
            kinds[s] += [k for k in d.get("per_kind", {}) if k not in kinds[s]]
    header = [*RUN_COLUMNS, *(f"{s}.{c}" for s in streams for c in STREAM_COLUMNS),
              *(f"{s}.{k}.{c}" for s in streams for k in kinds[s] for c in ("detectable", "flagged", "recall")),
              "faults"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        g = r.get("grasps") or {}
        own = {**r, "grasp_verdicts": g.get("verdicts"), "grasp_judged": g.get("judged"),
               "grasp_accuracy": g.get("accuracy")}
        line = [_cell(own.get(c)) for c in RUN_COLUMNS]
        det = r.get("detection", {})
        line += [_cell(det.get(s, {}).get(c)) for s in streams for c in STREAM_COLUMNS]
        line += [_cell(det.get(s, {}).get("per_kind", {}).get(k, {}).get(c))
                 for s in streams for k in kinds[s] for c in ("detectable", "flagged", "recall")]
        line.append(_cell(r.get("faults")))
        w.writerow(line)
    return buf.getvalue()


AGGREGATE_COLUMNS = ("mission", "point", "mode", "stream", "kind", "figure", "pooled", "numerator", "denominator",
                     "seeds", "mean", "ci_low", "ci_high", "worst_seeds")


def _agg_lines(agg: Mapping[str, Any]) -> list[list[Any]]:
    lines = []
    for g in agg["groups"]:
        head = [g["mission"], g["point"], g["mode"]]

        def add(stream, kind, figure, pooled, num, den, stat):
            ci = (stat or {}).get("ci") or [None, None]
            lines.append([*head, stream, kind, figure, pooled, num, den, (stat or {}).get("n"),
                          (stat or {}).get("mean"), ci[0], ci[1],
                          ";".join(f"{s}:{v!r}" for s, v in (stat or {}).get("worst", []))])

        for s, d in g["streams"].items():
            add(s, "all", "recall", d["recall"], d["flagged"], d["detectable"], d["recall_per_seed"])
            add(s, "all", "false_alarm", d["false_alarm"], d["false_alarms"], d["clean"], d["false_alarm_per_seed"])
            add(s, "all", "occurrence_recall", d["occurrence_recall"], d["occurrences"] - d["missed_occurrences"],
                d["occurrences"], None)
            add(s, "all", "median_ms_to_detect", None, None, None, d["ms_to_detect_per_seed"])
            for k, kd in d["per_kind"].items():
                add(s, k, "recall", kd["recall"], kd["flagged"], kd["detectable"], kd["recall_per_seed"])
        gr = g["grasps"]
        if gr["runs"]:
            add("grasps", "all", "accuracy", gr["accuracy"], gr["correct"], gr["judged"], gr["accuracy_per_seed"])
        for key in ("end_error_mm", "path_rms_mm"):
            if g[key]["n"]:
                add("agv", "all", key, None, None, None, g[key])
    return lines


def aggregate_csv(agg: Mapping[str, Any]) -> str:
    """The aggregate in long form: one line per (grid point, stream, fault kind, figure)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(AGGREGATE_COLUMNS)
    for line in _agg_lines(agg):
        w.writerow([_cell(v) for v in line])
    return buf.getvalue()


def markdown(sweep: Mapping[str, Any], rows: Sequence[Mapping[str, Any]], agg: Mapping[str, Any]) -> str:
    """The sweep as a markdown report: what ran, the aggregate per grid point, a row per run."""
    out = [f"# Sweep: {', '.join(sweep['missions'])}", "",
           f"- seeds: {sweep['seeds_text']} ({len(sweep['seeds'])} seeds)",
           f"- overrides: {'; '.join(sweep['set']) or 'none'}",
           f"- runs: {len(rows)} of {sweep['planned']}" + (" (interrupted)" if sweep["interrupted"] else ""),
           f"- pooled: from the summed counts of the runs; per seed: mean and {INTERVAL}; worst: the three worst seeds",
           ""]
    for g in agg["groups"]:
        out += [f"## {group_name(g)}", "",
                f"{g['runs']} runs: {g['completed']} completed, {g['stopped']} stopped, {g['failed']} failed"
                + (f" (seeds {', '.join(map(str, g['failed_seeds']))})" if g["failed"] else ""), ""]
        if g["streams"]:
            out += ["| stream | kind | recall pooled | recall per seed | worst seeds | false alarms pooled | "
                    "false alarms per seed | worst seeds | ms to detect (mean of medians) | worst seeds |",
                    "|---|---|---|---|---|---|---|---|---|---|"]
            for s, d in g["streams"].items():
                out.append(f"| {s} | all | {_f(d['recall'])} ({d['flagged']}/{d['detectable']}) | "
                           f"{_spread(d['recall_per_seed'])} | {_worst(d['recall_per_seed'])} | "
                           f"{_f(d['false_alarm'], 4)} ({d['false_alarms']}/{d['clean']}) | "
                           f"{_spread(d['false_alarm_per_seed'], 4)} | {_worst(d['false_alarm_per_seed'], 4)} | "
                           f"{_spread(d['ms_to_detect_per_seed'], 1)} | {_worst(d['ms_to_detect_per_seed'], 1)} |")
                for k, kd in d["per_kind"].items():
                    out.append(f"| {s} | {k} | {_f(kd['recall'])} ({kd['flagged']}/{kd['detectable']}) | "
                               f"{_spread(kd['recall_per_seed'])} | {_worst(kd['recall_per_seed'])} | | | | | |")
            out.append("")
        gr = g["grasps"]
        if gr["runs"]:
            out.append(f"- grasp accuracy: {_f(gr['accuracy'])} pooled ({gr['correct']} of {gr['judged']} judged, "
                       f"{gr['verdicts']} verdicts); per seed {_spread(gr['accuracy_per_seed'])}; worst seeds "
                       f"{_worst(gr['accuracy_per_seed'])}")
        if g["end_error_mm"]["n"]:
            out.append(f"- AGV end-pose error from its model path ({g['mode']}): {_spread(g['end_error_mm'], 2)} mm; "
                       f"worst seeds {_worst(g['end_error_mm'], 2)}")
        if g["path_rms_mm"]["n"]:
            out.append(f"- AGV RMS distance from its model path ({g['mode']}): {_spread(g['path_rms_mm'], 2)} mm; "
                       f"worst seeds {_worst(g['path_rms_mm'], 2)}")
        out.append("")
    streams = _row_streams(rows)
    head = ["#", "mission", "point", "seed", "status", *(f"{s} {f}" for s in streams for f in ("recall", "false alarm")),
            "grasp accuracy", "end error mm", "digest"]
    out += ["## Runs", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [str(r["index"]), r["mission"], r["point"], str(r["seed"])]
        if r["error"] is not None:
            cells += ["error: " + r["error"].replace("|", "/").replace("\n", " "), *[""] * (len(head) - 5)]
        else:
            det = r.get("detection", {})
            cells += [r["status"], *(v for s in streams for v in (_f(det.get(s, {}).get("recall")),
                                                                  _f(det.get(s, {}).get("false_alarm"), 4))),
                      _f((r.get("grasps") or {}).get("accuracy")), _f(r.get("end_error_mm"), 2), r["digest"][:16]]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _row_streams(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    names: list[str] = []
    for r in rows:
        names += [s for s in r.get("detection", {}) if s not in names]
    return names


def write_table(out: Path, sweep: Mapping[str, Any], rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Write ``sweep.json`` (what ran, the rows, the aggregate), ``runs.csv``, ``aggregate.csv``
    and ``sweep.md`` under ``out`` (:data:`TABLE_FILES`, free of wall times), and the runs' wall
    times in ``wall_times.csv``; rows are written in task order. Returns the aggregate."""
    rows = sorted(rows, key=lambda r: r["index"])
    table = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]
    agg = aggregate(table)
    doc = {"sweep": dict(sweep), "interval": INTERVAL, "runs": table, "aggregate": agg}
    files = {
        "sweep.json": json.dumps(doc, indent=1) + "\n",
        "runs.csv": runs_csv(table),
        "aggregate.csv": aggregate_csv(agg),
        "sweep.md": markdown(sweep, table, agg),
    }
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["index", "mission", "point", "seed", "wall_time_s"])
    for r in rows:
        w.writerow([r["index"], r["mission"], r["point"], r["seed"], _cell(r.get("wall_time_s"))])
    files["wall_times.csv"] = buf.getvalue()
    for name, text in files.items():
        (out / name).write_text(text, encoding="utf-8")
    return agg


def plot_spread(path: Path, rows: Sequence[Mapping[str, Any]]) -> Path | None:
    """Per stream, recall and false alarms per seed as box plots with every seed's point beside
    (one box per grid point); the AGV's end-pose error likewise. None when no run has a figure."""
    import matplotlib  # deferred: a plot is the one thing of a sweep that needs it

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = sorted((r for r in rows if r["error"] is None), key=lambda r: r["index"])
    groups: list[str] = []
    for r in ok:
        name = group_name(r)
        if name not in groups:
            groups.append(name)
    panels: list[tuple[str, str, list[list[float]]]] = []

    def values(get) -> list[list[float]]:
        out = []
        for name in groups:
            vs = [get(r) for r in ok if group_name(r) == name]
            out.append([float(v) for v in vs if v is not None])
        return out

    for s in _row_streams(ok):
        panels.append((f"{s} recall", "recall per seed", values(lambda r: r.get("detection", {}).get(s, {}).get("recall"))))
        panels.append((f"{s} false alarms", "false alarms per clean value",
                       values(lambda r: r.get("detection", {}).get(s, {}).get("false_alarm"))))
    panels.append(("AGV end-pose error", "mm", values(lambda r: r.get("end_error_mm"))))
    panels = [p for p in panels if any(p[2])]
    if not panels:
        return None
    cols = min(2, len(panels))
    nrows = math.ceil(len(panels) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(5.5 * cols, 3.2 * nrows), squeeze=False)
    for ax, (title, unit, data) in zip(axes.flat, panels):
        ax.boxplot([d if d else [math.nan] for d in data], showfliers=False)
        for i, d in enumerate(data, start=1):
            jitter = [i + 0.15 * ((k * 0.618) % 1 - 0.5) for k in range(len(d))]
            ax.plot(jitter, d, "o", ms=3, alpha=0.6, color="tab:blue")
        ax.set_xticks(range(1, len(groups) + 1), groups, rotation=15, fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
