"""The post-mortem report of a log: the run's metrics and PNG plots, in ``report.md``.

The report is a list of sections; each names the topics it needs and appears only when the log
has them, so a log of an AGV-only run has no F/T section, and sections for topics that later
runs add (grasp verdicts, confusion matrices) slot in beside these with :func:`section`.
"""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common.streams import FAULT_EVENTS, GRASP_EVENTS, IR, PREDICTOR_EVENTS, WRENCH  # noqa: E402
from logs.export import GraspWindow, grasp_windows  # noqa: E402
from logs.reader import LogError, LogFile, describe_faults, describe_messages  # noqa: E402
from logs.report_detection import detection_figure, detection_lines, log_detection  # noqa: E402
from logs.topics import SCENE, TF  # noqa: E402

__all__ = ["Report", "SECTIONS", "log_detection", "section", "write_report"]


@dataclass
class Report:
    """What :func:`write_report` wrote: the folder, the sections present, metric lines, plots."""

    out: Path
    sections: list[str] = field(default_factory=list)
    metrics: list[str] = field(default_factory=list)
    plots: list[Path] = field(default_factory=list)

    def lines(self) -> list[str]:
        return [*self.metrics, f"sections     {', '.join(self.sections) or 'none'}",
                *(f"plot         {p}" for p in self.plots), f"report       {self.out / 'report.md'}"]


@dataclass(frozen=True)
class Section:
    title: str
    requires: tuple[str, ...]
    draw: Callable[[LogFile, Path, Report], list[str] | None]
    """Writes its plots into the folder, adds them to the report; returns its markdown lines, or
    None where the log has its topics but nothing of the section's own (no AGV in its frames)."""


SECTIONS: list[Section] = []
"""The report's sections, in order."""


def section(title: str, requires: tuple[str, ...]):
    """Decorator: add a report section that appears when the log has every topic in ``requires``."""

    def decorate(draw):
        SECTIONS.append(Section(title, requires, draw))
        return draw

    return decorate


def write_report(log: LogFile, out: str | Path, progress: Callable[[str], None] | None = None) -> Report:
    """Write ``report.md`` and the plots of every section the log has topics for into ``out``;
    ``progress(title)``, if given, is called as each section is done."""
    out = Path(out)
    info = log.info()
    if not info.messages:
        status = info.metadata.get("result", {}).get("status", "not closed")
        raise LogError(f"{log.path}: nothing to report: the log holds no messages (run status {status})")
    made = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{out}: cannot create the report folder: {exc.strerror or exc}") from None
    try:
        return _write(log, out, progress)
    except BaseException:
        if made:  # a report that failed leaves no folder it made behind
            shutil.rmtree(out, ignore_errors=True)
        raise


def _write(log: LogFile, out: Path, progress: Callable[[str], None] | None) -> Report:
    info = log.info()
    run, result = info.metadata.get("run", {}), info.metadata.get("result", {})
    report = Report(out)
    messages = describe_messages(info.messages, result.get("records"))
    report.metrics += [
        f"mission      {run.get('mission', '?')} (seed {run.get('seed', '?')}), {result.get('status', 'not closed')}",
        f"sim time     {(info.end_ns - info.start_ns) * 1e-9:.3f} s, {messages}",
    ]
    md = [f"# Run report: {run.get('mission', '?')} (seed {run.get('seed', '?')})", "",
          f"- log: `{log.path}`", f"- status: {result.get('status', 'not closed')}",
          f"- digest: `{result.get('digest', '-')}`",
          f"- simulated time: {info.start_ns * 1e-9:.3f} .. {info.end_ns * 1e-9:.3f} s; {messages}", ""]
    topics = log.topics
    for sec in SECTIONS:
        if all(t in topics for t in sec.requires) and (lines := sec.draw(log, out, report)) is not None:
            report.sections.append(sec.title)
            md += [f"## {sec.title}", "", *lines, ""]
        if progress is not None:
            progress(sec.title)
    if not report.sections:
        raise LogError(f"{log.path}: nothing to report: none of the streams, poses or events the report plots "
                       f"are in the log")
    (out / "report.md").write_text("\n".join(md), encoding="utf-8")
    return report


def _save(fig, out: Path, name: str, report: Report) -> str:
    path = out / name
    fig.savefig(path, dpi=90)
    plt.close(fig)
    report.plots.append(path)
    return f"![{name}]({name})"


def _faults_on(log: LogFile, stream: str) -> list[tuple[float, float, list[int]]]:
    """(start s, end s, indices) of every fault occurrence on ``stream`` (end = the log's end
    for one still open)."""
    return [(o.start_ns * 1e-9, o.end_ns * 1e-9, list(o.indices)) for o in log.fault_occurrences() if o.stream == stream]


def _missing(values: np.ndarray) -> int:
    """Values that are missing (NaN: a dropout's, or a sensor's that gave none)."""
    return int(np.count_nonzero(np.isnan(values)))


def _missing_text(n: int) -> str:
    return f"{n} values missing (NaN, left out of the figures)" if n else "no values missing"


@section("IR ring: true, observed and masked counts, flagged values", (IR.topic("true"), IR.topic("observed")))
def _ir(log: LogFile, out: Path, report: Report) -> list[str]:
    t, true = log.stream(IR.topic("true"))
    _, observed = log.stream(IR.topic("observed"))
    masked = log.stream(IR.topic("masked"))[1] if IR.topic("masked") in log.topics else None
    flags = log.stream(IR.topic("flags"))[1] if IR.topic("flags") in log.topics else np.zeros_like(true, dtype=bool)
    s = t * 1e-9
    faults = _faults_on(log, IR.name)
    fig, axes = plt.subplots(4, 2, figsize=(12, 9), sharex=True)
    for i, ax in enumerate(axes.T.flat):
        ax.plot(s, true[:, i], color="0.6", lw=1.0, label="true")
        ax.plot(s, observed[:, i], color="tab:blue", lw=0.8, label="observed")
        if masked is not None:
            ax.plot(s, masked[:, i], color="tab:green", lw=0.8, ls="--", label="masked")
        f = flags[:, i]
        if f.any():
            ax.plot(s[f], observed[f, i], "x", color="tab:red", ms=4, label="flagged")
        for start, end, idx in faults:
            if i in idx:
                ax.axvspan(start, end, color="tab:red", alpha=0.1)
        ax.set_title(IR.channels[i], fontsize=9)
        ax.set_ylim(-20, 1043)
    axes[0, 0].legend(fontsize=7, loc="upper right")
    for ax in axes[-1]:
        ax.set_xlabel("simulated time (s)")
    fig.suptitle(f"agv/ir ({IR.unit}); shaded: faults on the sensor")
    fig.tight_layout()
    n_flag = int(flags.sum())
    missing = _missing(observed)
    differ = int(np.count_nonzero((true != observed) & ~np.isnan(observed)))
    report.metrics.append(f"ir           {len(t)} samples; observed: {differ} values differ from true, "
                          f"{_missing_text(missing)}; {n_flag} values flagged")
    return [f"{len(t)} samples; {differ} observed values differ from the true ones; {_missing_text(missing)}; "
            f"{n_flag} values flagged by the masker; {describe_faults(len(faults), None)} of faults on the ring.",
            "", _save(fig, out, "ir.png", report)]


NO_ONSET = "normal (no onset)"


def _agrees(verdict: str, label: str) -> bool:
    return verdict == label or (verdict == NO_ONSET and label == "normal")


def _verdicts(log: LogFile, windows: list[GraspWindow]) -> list[str] | None:
    """The predictor service's verdict on each grasp window, paired as the service pairs them:
    each window, oldest first, takes the first verdict whose own window started inside its
    span; ``unclassified`` for a verdict without a class (a service without a grasp
    classifier), ``normal (no onset)`` where none started in the span (the service saw no
    onset, which it reads as normal). None if the log has no verdicts at all."""
    if PREDICTOR_EVENTS not in log.topics:
        return None
    verdicts = sorted((e for e in log.events(PREDICTOR_EVENTS) if e.kind == "grasp_verdict"),
                      key=lambda e: int(e.data.get("window_start_ns", e.t_ns)))
    if not verdicts:
        return None
    out, i = [], 0
    for w in windows:
        start, end = w.span_ns
        while i < len(verdicts) and int(verdicts[i].data.get("window_start_ns", verdicts[i].t_ns)) < start:
            i += 1
        if i < len(verdicts) and int(verdicts[i].data.get("window_start_ns", verdicts[i].t_ns)) <= end:
            label = verdicts[i].data.get("class")
            out.append("unclassified" if label is None else str(label))
            i += 1
        else:
            out.append(NO_ONSET)
    return out


@section("Wrist force/torque", (WRENCH.topic("observed"),))
def _wrench(log: LogFile, out: Path, report: Report) -> list[str]:
    windows = grasp_windows(log)
    lines = []
    if windows:
        verdicts = _verdicts(log, windows)
        n = len(windows)
        cols = min(n, 4)
        rows = math.ceil(n / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows + 0.4), squeeze=False)
        for k, (ax, w) in enumerate(zip(axes.flat, windows)):
            for j, ch in enumerate(WRENCH.channels):
                ax.plot(w.values[:, j], lw=1, label=ch)
            title = f"{w.t_ns * 1e-9:.2f} s: staged {w.label}"
            if verdicts is not None:
                agree = _agrees(verdicts[k], w.label)
                title += f"\nservice: {verdicts[k]}"
                ax.set_title(title, fontsize=9, color="black" if agree else "tab:red")
            else:
                ax.set_title(title, fontsize=9)
            ax.set_xlabel("sample", fontsize=7)
        for ax in list(axes.flat)[n:]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=6)
        fig.suptitle("F/T window per grasp (counts): the staged label" +
                     ("; the service's verdict beside it (red where they differ)" if verdicts is not None else
                      "; the log has no service verdicts"))
        fig.tight_layout()
        labels = sorted({w.label for w in windows})
        missing = sum(_missing(w.values) for w in windows)
        judged = ""
        if verdicts is not None:
            agree = sum(_agrees(v, w.label) for v, w in zip(verdicts, windows))
            judged = f"; the service's verdict agrees with the staged label on {agree} of {n} windows"
        report.metrics.append(f"grasps       {n} LP1 windows ({', '.join(labels)}){judged}")
        lines += [f"{n} LP1 grasp windows, classes: {', '.join(labels)}{judged}; {_missing_text(missing)}.", ""]
        if verdicts is not None:
            lines += ["| window | time (s) | staged label | service verdict |", "|---|---|---|---|",
                      *(f"| {k + 1} | {w.t_ns * 1e-9:.3f} | {w.label} | {v} |"
                        for k, (w, v) in enumerate(zip(windows, verdicts))), ""]
        lines += [_save(fig, out, "grasp_windows.png", report), ""]
    t, v = log.stream(WRENCH.topic("observed"))
    s = t * 1e-9
    fig, (axf, axt) = plt.subplots(2, 1, figsize=(12, 5), sharex=True)
    for j, ch in enumerate(WRENCH.channels):
        (axf if j < 3 else axt).plot(s, v[:, j], lw=0.8, label=ch)
    grasp_events = log.events(GRASP_EVENTS) if GRASP_EVENTS in log.topics else []
    for e in grasp_events:
        for ax in (axf, axt):
            ax.axvline(e.t_ns * 1e-9, color="0.5", lw=0.6, ls=":")
    axf.set_ylabel("force (counts)")
    axt.set_ylabel("torque (counts)")
    axt.set_xlabel("simulated time (s)")
    axf.legend(fontsize=7, ncol=3)
    axt.legend(fontsize=7, ncol=3)
    missing = _missing(v)
    fig.suptitle("arm/wrench observed" + ("; dotted: grasp events" if grasp_events else "") +
                 (f"; {missing} missing values (NaN) left out" if missing else ""))
    fig.tight_layout()
    force = v[:, :3]
    present = force[~np.isnan(force)]
    peak = f"{float(np.abs(present).max()):.0f} counts" if present.size else "none (every value missing)"
    report.metrics.append(f"wrench       {len(t)} samples, {_missing_text(missing)}, peak |F| component {peak}")
    return [*lines, f"{len(t)} samples; {_missing_text(missing)}; largest force component {peak}.", "",
            _save(fig, out, "wrench.png", report)]


@section("AGV path: desired against actual", (TF, SCENE))
def _agv_path(log: LogFile, out: Path, report: Report) -> list[str] | None:
    scene = log.scene() or {}
    desired = np.asarray(scene.get("agv_desired_path") or [], dtype=float).reshape(-1, 2)
    t, frames, poses = log.poses()
    if "agv" not in frames:
        return None  # an arm-only cell: its frames and scene, no AGV
    actual = poses[:, frames.index("agv"), :2]
    fig, ax = plt.subplots(figsize=(6, 6))
    if len(desired):
        ax.plot(desired[:, 0], desired[:, 1], color="tab:orange", lw=1.5, label="desired (kinematic model / waypoints)")
    ax.plot(actual[:, 0], actual[:, 1], color="tab:blue", lw=1.0, label="actual (simulated body)")
    ax.plot(*actual[0], "o", color="tab:blue", ms=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(fontsize=8)
    ax.set_title("AGV path, world frame")
    fig.tight_layout()
    lines = [f"{len(t)} pose samples."]
    if len(desired) >= 2 and len(actual):
        end_err = float(np.hypot(*(actual[-1] - desired[-1])))
        dev = float(_distance_to_polyline(actual, desired).max())
        status = log.info().metadata.get("result", {}).get("status", "not closed")
        ended = {"stopped": "stopped at its time limit", "interrupted": "was interrupted", "error": "ended in an error",
                 "recovered": "was recovered from a damaged log"}.get(status, "was not closed")
        short = "" if status == "completed" else f" (the run {ended}: the AGV may not have finished its path)"
        report.metrics.append(f"agv path     end {end_err * 1e3:.2f} mm from the desired end at {t[-1] * 1e-9:.3f} s, "
                              f"largest deviation {dev * 1e3:.1f} mm{short}")
        lines = [f"{len(t)} pose samples; the AGV ends {end_err * 1e3:.2f} mm from the desired end (its last pose, "
                 f"at {t[-1] * 1e-9:.3f} s{short}); its largest distance from the desired path is {dev * 1e3:.1f} mm."]
    return [*lines, "", _save(fig, out, "agv_path.png", report)]


def _distance_to_polyline(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point (k, 2) to the polyline (m, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    denom = np.maximum((ab**2).sum(axis=1), 1e-18)
    ap = points[:, None, :] - a[None, :, :]
    u = np.clip((ap * ab[None]).sum(axis=2) / denom[None], 0.0, 1.0)
    nearest = a[None] + u[..., None] * ab[None]
    return np.sqrt(((points[:, None, :] - nearest) ** 2).sum(axis=2)).min(axis=1)


@section("Fault timeline (ground truth)", (FAULT_EVENTS,))
def _faults(log: LogFile, out: Path, report: Report) -> list[str]:
    """One table row and one bar per fault occurrence (a start paired with its own end), sorted
    by stream then time; the bars of one fault spec share a lane."""
    info = log.info()  # its fault counts: events, occurrences, open at the end, specs
    occurrences = log.fault_occurrences()
    end_s = info.end_ns * 1e-9
    lanes: dict[str, int] = {}
    for o in occurrences:  # sorted by stream then time: a spec's lane where its first occurrence comes
        lanes.setdefault(o.name, len(lanes))
    fig, ax = plt.subplots(figsize=(10, 1.2 + 0.3 * max(len(lanes), 1)))
    table = ["| fault spec | occurrence | kind | stream | elements | start (s) | end (s) |",
             "|---|---|---|---|---|---|---|"]
    for o in occurrences:
        lane = lanes[o.name]
        start, stop = o.start_ns * 1e-9, o.end_ns * 1e-9
        width = max(stop - start, end_s * 2e-4)  # a one-sample occurrence stays visible
        ax.barh(lane, width, left=start, height=0.6, color="tab:red", alpha=0.4 if o.open else 0.7,
                hatch="//" if o.open else None, edgecolor="tab:red")
        if o.open or o.end_lost:
            ax.text(stop, lane, " open" if o.open else " end lost", va="center", fontsize=7)
        elements = ",".join(map(str, o.indices)) or "all"
        end_text = (f"{stop:.3f} (open at the end of the run)" if o.open else
                    f"after {stop:.3f} (its end lost in a damaged chunk)" if o.end_lost else f"{stop:.3f}")
        table.append(f"| {o.name} | {o.occurrence or '-'} | {o.kind} | {o.stream} | {elements} | {start:.3f} | "
                     f"{end_text} |")
    ax.set_yticks(range(len(lanes)), list(lanes), fontsize=7)
    ax.invert_yaxis()
    ax.set_xlim(0, max(end_s, 1e-3))
    ax.set_xlabel("simulated time (s)")
    ax.set_title("fault occurrences, one bar each (hatched: still open at the end of the run)", fontsize=9)
    fig.tight_layout()
    counted = describe_faults(info.fault_occurrences, info.fault_specs, open_at_end=info.faults_open,
                              end_lost=info.faults_end_lost)
    report.metrics.append(f"faults       {counted} ({info.fault_events} fault events)")
    return [f"{counted}, from {info.fault_events} fault events (a start and an end per occurrence). One row per "
            f"occurrence, sorted by stream then time.", "", *table, "", _save(fig, out, "faults.png", report)]


@section("Detection: flags against the fault events", ())
def _detection(log: LogFile, out: Path, report: Report) -> list[str] | None:
    """Per watched stream, recall of the detectable failed values, false alarms per clean value
    and the time from each fault occurrence's start to its first flag, overall and per fault kind,
    then the grasp verdicts (the lines ``celltwin run`` prints, from the log alone, where it
    prints them: a run without faults has its verdicts line only); ``detection.json`` holds them.
    None for a log with neither."""
    if not log.mission() and FAULT_EVENTS not in log.topics:  # a log of another origin without faults
        return None
    figures = log_detection(log)
    if not figures["watch"] and not figures["detection"] and not figures["grasps"]:
        return None  # faults, but none of the watched streams' stages in the log: no figure to give
    (out / "detection.json").write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    lines = detection_lines(figures, report.metrics)
    if figures["watch"]:
        return lines
    fig = detection_figure(figures["detection"])
    return lines if fig is None else [*lines, "", _save(fig, out, "detection.png", report)]
