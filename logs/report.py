"""The post-mortem report of a log: the run's metrics and PNG plots, in ``report.md``.

The report is a list of sections; each names the topics it needs and appears only when the log
has them, so a log of an AGV-only run has no F/T section, and sections for topics that later
runs add (grasp verdicts, confusion matrices) slot in beside these with :func:`section`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from common.streams import FAULT_EVENTS, GRASP_EVENTS, IR, WRENCH  # noqa: E402
from logs.export import grasp_windows  # noqa: E402
from logs.reader import LogError, LogFile  # noqa: E402
from logs.topics import SCENE, TF  # noqa: E402

__all__ = ["Report", "SECTIONS", "section", "write_report"]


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
    draw: Callable[[LogFile, Path, Report], list[str]]
    """Writes its plots into the folder, adds them to the report; returns its markdown lines."""


SECTIONS: list[Section] = []
"""The report's sections, in order."""


def section(title: str, requires: tuple[str, ...]):
    """Decorator: add a report section that appears when the log has every topic in ``requires``."""

    def decorate(draw):
        SECTIONS.append(Section(title, requires, draw))
        return draw

    return decorate


def write_report(log: LogFile, out: str | Path) -> Report:
    """Write ``report.md`` and the plots of every section the log has topics for into ``out``."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LogError(f"{out}: cannot create the report folder: {exc.strerror or exc}") from None
    info = log.info()
    run, result = info.metadata.get("run", {}), info.metadata.get("result", {})
    report = Report(out)
    report.metrics += [
        f"mission      {run.get('mission', '?')} (seed {run.get('seed', '?')}), {result.get('status', 'not closed')}",
        f"sim time     {(info.end_ns - info.start_ns) * 1e-9:.3f} s, {info.messages} messages",
    ]
    md = [f"# Run report: {run.get('mission', '?')} (seed {run.get('seed', '?')})", "",
          f"- log: `{log.path}`", f"- status: {result.get('status', 'not closed')}",
          f"- digest: `{result.get('digest', '-')}`",
          f"- simulated time: {info.start_ns * 1e-9:.3f} .. {info.end_ns * 1e-9:.3f} s; {info.messages} messages", ""]
    topics = log.topics
    for sec in SECTIONS:
        if all(t in topics for t in sec.requires):
            report.sections.append(sec.title)
            md += [f"## {sec.title}", "", *sec.draw(log, out, report), ""]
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
    """(start s, end s, indices) of the faults on ``stream`` (end = the log's end if it never ended)."""
    if FAULT_EVENTS not in log.topics:
        return []
    end_s = log.info().end_ns * 1e-9
    spans, open_ = [], {}
    for e in log.events(FAULT_EVENTS):
        if e.data.get("stream") != stream:
            continue
        if e.kind == "fault_start":
            open_[e.source] = (e.t_ns * 1e-9, list(e.data.get("indices", [])))
        elif e.kind == "fault_end" and e.source in open_:
            start, idx = open_.pop(e.source)
            spans.append((start, e.t_ns * 1e-9, idx))
    spans += [(start, end_s, idx) for start, idx in open_.values()]
    return spans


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
    differ = int(np.count_nonzero(true != observed))
    report.metrics.append(f"ir           {len(t)} samples, {differ} observed values differ from true, {n_flag} flagged")
    return [f"{len(t)} samples; {differ} observed values differ from the true ones; {n_flag} flagged by the masker; "
            f"{len(faults)} faults on the ring.", "", _save(fig, out, "ir.png", report)]


@section("Wrist force/torque", (WRENCH.topic("observed"),))
def _wrench(log: LogFile, out: Path, report: Report) -> list[str]:
    windows = grasp_windows(log)
    lines = []
    if windows:
        n = len(windows)
        cols = min(n, 4)
        rows = math.ceil(n / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False)
        for ax, w in zip(axes.flat, windows):
            for j, ch in enumerate(WRENCH.channels):
                ax.plot(w.values[:, j], lw=1, label=ch)
            ax.set_title(f"{w.t_ns * 1e-9:.2f} s: {w.label}", fontsize=9)
        for ax in list(axes.flat)[n:]:
            ax.axis("off")
        axes.flat[0].legend(fontsize=6)
        fig.suptitle("F/T window per grasp (counts)")
        fig.tight_layout()
        labels = sorted({w.label for w in windows})
        report.metrics.append(f"grasps       {n} windows ({', '.join(labels)})")
        lines += [f"{n} grasp windows, classes: {', '.join(labels)}.", "", _save(fig, out, "grasp_windows.png", report), ""]
    t, v = log.stream(WRENCH.topic("observed"))
    s = t * 1e-9
    fig, (axf, axt) = plt.subplots(2, 1, figsize=(12, 5), sharex=True)
    for j, ch in enumerate(WRENCH.channels):
        (axf if j < 3 else axt).plot(s, v[:, j], lw=0.8, label=ch)
    if GRASP_EVENTS in log.topics:
        for e in log.events(GRASP_EVENTS):
            for ax in (axf, axt):
                ax.axvline(e.t_ns * 1e-9, color="0.5", lw=0.6, ls=":")
    axf.set_ylabel("force (counts)")
    axt.set_ylabel("torque (counts)")
    axt.set_xlabel("simulated time (s)")
    axf.legend(fontsize=7, ncol=3)
    axt.legend(fontsize=7, ncol=3)
    fig.suptitle("arm/wrench observed; dotted: grasp events")
    fig.tight_layout()
    peak = float(np.abs(v[:, :3]).max()) if len(v) else 0.0
    report.metrics.append(f"wrench       {len(t)} samples, peak |F| component {peak:.0f} counts")
    return [*lines, f"{len(t)} samples; largest force component {peak:.0f} counts.", "",
            _save(fig, out, "wrench.png", report)]


@section("AGV path: desired against actual", (TF, SCENE))
def _agv_path(log: LogFile, out: Path, report: Report) -> list[str]:
    scene = log.scene() or {}
    desired = np.asarray(scene.get("agv_desired_path") or [], dtype=float).reshape(-1, 2)
    t, frames, poses = log.poses()
    if "agv" not in frames:
        return ["The log has no AGV frame."]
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
        report.metrics.append(f"agv path     end {end_err * 1e3:.1f} mm from the desired end, "
                              f"largest deviation {dev * 1e3:.1f} mm")
        lines = [f"{len(t)} pose samples; the AGV ends {end_err * 1e3:.1f} mm from the desired end; its largest "
                 f"distance from the desired path is {dev * 1e3:.1f} mm."]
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
    events = log.events(FAULT_EVENTS)
    end_s = log.info().end_ns * 1e-9
    rows: dict[str, list] = {}
    for e in events:
        row = rows.setdefault(e.source, [None, None, e.data.get("fault", "?"), e.data.get("stream", "?")])
        if e.kind == "fault_start":
            row[0] = e.t_ns * 1e-9
        elif e.kind == "fault_end":
            row[1] = e.t_ns * 1e-9
    fig, ax = plt.subplots(figsize=(10, 1 + 0.4 * len(rows)))
    table = ["| fault | kind | stream | start (s) | end (s) |", "|---|---|---|---|---|"]
    for i, (name, (start, end, kind, stream)) in enumerate(rows.items()):
        if start is None:
            continue
        stop = end if end is not None else end_s
        ax.barh(i, stop - start, left=start, height=0.6, color="tab:red", alpha=0.7)
        ax.text(start, i, f" {kind} on {stream}", va="center", fontsize=8)
        table.append(f"| {name} | {kind} | {stream} | {start:.3f} | {'-' if end is None else f'{end:.3f}'} |")
    ax.set_yticks(range(len(rows)), list(rows))
    ax.set_xlim(0, max(end_s, 1e-3))
    ax.set_xlabel("simulated time (s)")
    fig.tight_layout()
    report.metrics.append(f"faults       {len(rows)} ({len(events)} events)")
    return [*table, "", _save(fig, out, "faults.png", report)]
