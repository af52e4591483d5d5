"""The detection section of a log's report (:mod:`logs.report`): the figures ``celltwin run``
prints, computed from the log alone (:func:`log_detection`), in the report's words, tables and
plot."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common.streams import CATALOGUE, FAULT_EVENTS, GRASP_EVENTS, PREDICTOR_EVENTS, WRENCH  # noqa: E402
from logs.detection import (NO_PREDICTOR, NOT_WATCHED, describe_detection, describe_grasps, detection, grasp_figures,  # noqa: E402
                            grasp_problems, watched_streams)
from logs.reader import LogFile  # noqa: E402

__all__ = ["detection_figure", "detection_lines", "log_detection"]


def log_detection(log: LogFile) -> dict:
    """The detection figures of a log, computed as the run summary computes them
    (:func:`logs.detection.detection` and :func:`logs.detection.grasp_figures`) from the log's
    ``true``, ``observed`` and ``flags`` stages and its events: ``{"watch": "" or why there are no
    figures, "detection": {stream: figures}, "grasps": {...} or {}}``, the run summary's fields of
    the same names. The watched streams come from the log's ``mission.yaml`` (every stream with
    flags in a log without one)."""
    present = [s for s in CATALOGUE if all(CATALOGUE[s].topic(st) in log.topics for st in ("true", "observed", "flags"))]
    mission = log.mission()
    watched = watched_streams(mission, present) if mission else present
    predictor = (mission or {}).get("predictor") or {}
    if mission and predictor.get("mode", "off") == "off":
        return {"watch": NOT_WATCHED, "detection": {}, "grasps": {}}
    if present and mission and predictor.get("masker", "passthrough") == "passthrough":  # as the run summary: faults or not
        return {"watch": NO_PREDICTOR, "detection": {}, "grasps": {}}
    out: dict = {"watch": "", "detection": {}, "grasps": {}}
    faults = [e.as_dict() for e in log.events(FAULT_EVENTS)] if FAULT_EVENTS in log.topics else []
    stages = {}
    for s in watched:
        t, true = log.stream(CATALOGUE[s].topic("true"))
        stages[s] = {"t_ns": t, "true": true, "observed": log.stream(CATALOGUE[s].topic("observed"))[1],
                     "flags": log.stream(CATALOGUE[s].topic("flags"))[1]}
    out["detection"] = detection(stages, faults, watched)  # without faults: every value clean
    verdicts = [e.as_dict() for e in log.events(PREDICTOR_EVENTS) if e.kind == "grasp_verdict"] \
        if PREDICTOR_EVENTS in log.topics else []
    staged = [e.as_dict() for e in log.events(GRASP_EVENTS)] if GRASP_EVENTS in log.topics else []
    if verdicts or staged or WRENCH.name in watched:
        out["grasps"] = grasp_figures(verdicts, staged)
        out["grasps_by_problem"] = grasp_problems(verdicts, staged)
    return out


def _pct(v, digits: int = 1) -> str:
    return "n/a" if v is None else f"{100 * v:.{digits}f}%"


def _confusion_table(confusion: dict[str, dict[str, int]], rows: str) -> list[str]:
    """A confusion ``{row: {verdict: n}}`` as a markdown table, rows ``rows`` (staged classes, or
    the robot's own outcomes), a column per verdict class."""
    said = sorted({c for row in confusion.values() for c in row})
    return ["", f"| {rows} \\ verdict | {' | '.join(said)} |", "|---" * (len(said) + 1) + "|",
            *(f"| {r} | {' | '.join(str(row.get(c, 0)) for c in said)} |" for r, row in confusion.items())]


def _problem_verdicts(figures: dict, metrics: list[str]) -> list[str]:
    """The service's verdicts for each UCI problem but LP1 that the staged outcomes name (a
    transfer campaign's), in the run summary's words and after its LP1 verdicts line, as the run
    summary prints them (:func:`logs.detection.grasp_problems`)."""
    lines = []
    for n, g in (figures.get("grasps_by_problem") or {}).items():
        metrics.append(f"verdicts LP{n} {describe_grasps(g)}")
        lines += ["", f"LP{n}: {describe_grasps(g)}.", *_confusion_table(g["confusion"], "staged")]
    return lines


def detection_lines(figures: dict, metrics: list[str]) -> list[str]:
    """The section's markdown lines for a log's figures (:func:`log_detection`, with faults or
    grasp verdicts to say), appending the lines ``celltwin run`` prints to ``metrics``."""
    if figures["watch"] == NOT_WATCHED:
        metrics.append(f"detection    {NOT_WATCHED} (predictor mode off)")
        return ["The run's masker was off (`predictor.mode: off`): nothing was watched, no flags to score."]
    if figures["watch"] == NO_PREDICTOR:
        metrics.append(f"detection    {NO_PREDICTOR} (predictor: passthrough)")
        return ["The run's masker was `passthrough` (no predictor): it flags nothing, so there are no flags to score."]
    lines = ["A value is *failed* while a fault occurrence targets its element (from its start to its end "
             "event), *detectable* when also its error |observed - true| exceeds min(3 noise, 2% of the span) "
             "or it is missing, *clean* when no occurrence targets it. Time to detect: from an occurrence's "
             "start to the first flag on one of its targets during it, over the occurrences with a detectable "
             "value. The same figures as `celltwin run` prints; `detection.json` has them all.", "",
             "| stream | detectable | flagged | recall | clean | false alarms | median time to detect (ms) "
             "| occurrences never flagged |", "|---|---|---|---|---|---|---|---|"]
    det = figures["detection"]
    for stream, d in det.items():
        metrics.append(f"detection {stream:<14}{describe_detection(d)}")
        ms = "-" if d["median_ms_to_detect"] is None else f"{d['median_ms_to_detect']:.0f}"
        lines.append(f"| {stream} | {d['detectable']} | {d['flagged']} | {_pct(d['recall'])} | {d['clean']} | "
                     f"{d['false_alarms']} ({_pct(d['false_alarm'], 2)}) | {ms} | {d['missed_occurrences']} of "
                     f"{d['occurrences']} |")
    kinds = [(stream, kind, k) for stream, d in det.items() for kind, k in d["per_kind"].items()]
    if kinds:
        lines += ["", "Occurrences never flagged: of those with a detectable value. Per fault kind (recall of the "
                  "detectable values each kind failed):", "",
                  "| stream | kind | detectable | flagged | recall |", "|---|---|---|---|---|"]
        lines += [f"| {stream} | {kind} | {k['detectable']} | {k['flagged']} | {_pct(k['recall'])} |"
                  for stream, kind, k in kinds]
    else:
        lines += ["", "No fault occurrence on a watched stream: every value is clean, every flag a false alarm."]
    g = figures["grasps"]
    if g:
        metrics.append(f"verdicts     {describe_grasps(g)}")
        lines += ["", f"Grasp verdicts: {describe_grasps(g)}."]
        own = (g.get("own") or {}).get("confusion")
        if g["judged"]:
            lines += _confusion_table(g["confusion"], "staged")
        elif own:
            lines += _confusion_table(own, "the robot's own outcome")
        lines += _problem_verdicts(figures, metrics)
    return lines


def detection_figure(det: dict):
    """Recall per fault kind of each watched stream with fault occurrences (a bar each), or None
    where no occurrence fell on a watched stream."""
    shown = [(s, d) for s, d in det.items() if d["per_kind"]]
    if not shown:
        return None
    fig, axes = plt.subplots(len(shown), 1, figsize=(9, 0.9 + 0.32 * sum(len(d["per_kind"]) + 1 for _, d in shown)),
                             squeeze=False, gridspec_kw={"height_ratios": [len(d["per_kind"]) + 1.5 for _, d in shown]})
    for ax, (stream, d) in zip(axes[:, 0], shown):
        kinds = list(d["per_kind"])
        recall = [100 * (d["per_kind"][k]["recall"] or 0) for k in kinds]
        y = np.arange(len(kinds))
        ax.barh(y, recall, color=["tab:blue" if d["per_kind"][k]["detectable"] else "0.8" for k in kinds])
        for yi, k in zip(y, kinds):
            pk = d["per_kind"][k]
            ax.text(101, yi, f"{pk['flagged']} of {pk['detectable']}", va="center", fontsize=7)
        ax.set_yticks(y, kinds, fontsize=7)
        ax.invert_yaxis()
        ax.set_xlim(0, 115)
        ax.set_title(f"{stream}: recall {_pct(d['recall'])} of {d['detectable']} detectable, false alarms "
                     f"{_pct(d['false_alarm'])} of {d['clean']} clean", fontsize=8)
    axes[-1, 0].set_xlabel("recall of the detectable failed values (%)")
    fig.tight_layout()
    return fig
