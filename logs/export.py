"""Grasp windows out of a log: for the report's F/T plots and as a UCI LP file.

A grasp window is an event on :data:`common.streams.GRASP_EVENTS` whose data has a class
``label`` and either the window itself, ``window`` ((T, 6) F/T counts, Fx Fy Fz Tx Ty Tz), or
its time span ``start_ns`` .. ``end_ns`` (half-open), which is then cut from the log's
observed wrench (``arm/wrench/observed``).

A staged window of a campaign also carries ``labels``, its class in every UCI problem it serves
(problem number as a string -> class: ``{"2": "left_col", "3": "moved", "5":
"collision_in_part"}``); :func:`problem_windows` picks those of one problem, and
:func:`export_lp` writes the windows of problem 1 (the grasp windows) or of any other.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from common.streams import GRASP_EVENTS, GRASP_OUTCOME, WRENCH
from logs.reader import LogError, LogFile
from predictor.datasets import write_lp

__all__ = ["GraspWindow", "export_lp", "grasp_windows", "problem_windows", "problems_in"]

PROBLEMS = range(1, 6)
"""The UCI problems, LP1 .. LP5."""


@dataclass(frozen=True)
class GraspWindow:
    """One grasp window: its event's time (ns), its class and its (T, 6) counts.

    ``span_ns`` is the approach or window it stands for, ``(start, end)`` in simulated ns: from
    the event's ``start_ns`` (or the previous grasp event) to its ``end_ns`` (or its own time),
    where a predictor verdict whose window started belongs to it."""

    t_ns: int
    label: str
    values: np.ndarray
    span_ns: tuple[int, int] = (0, 0)


def grasp_windows(log: LogFile) -> list[GraspWindow]:
    """Every grasp window of the log, in time order (empty if it has none)."""
    if GRASP_EVENTS not in log.topics:
        return []
    events = log.events(GRASP_EVENTS)
    wrench = None
    out = []
    previous_ns = 0
    for e in events:
        if e.kind == GRASP_OUTCOME:  # the robot's own outcome of an approach: no class, no window
            continue
        data = e.data
        span = (int(data.get("start_ns", previous_ns)), max(e.t_ns, int(data.get("end_ns", e.t_ns))))
        previous_ns = e.t_ns
        label = data.get("label", data.get("class"))
        if label is None:
            continue
        if "window" in data:
            values = np.asarray(data["window"], dtype=float)
        elif "start_ns" in data and "end_ns" in data:
            if wrench is None:
                wrench = log.stream(WRENCH.topic("observed"))
            t, v = wrench
            values = v[(t >= int(data["start_ns"])) & (t < int(data["end_ns"]))]
        else:
            continue
        if values.ndim != 2 or values.shape[1] != WRENCH.size or len(values) == 0:
            raise LogError(f"{log.path}: grasp window at {e.t_ns * 1e-9:.3f} s has shape {values.shape}, "
                           f"expected (T, {WRENCH.size})")
        out.append(GraspWindow(e.t_ns, str(label), values, span))
    return out


def problem_windows(log: LogFile, problem: int) -> list[GraspWindow]:
    """The log's windows labelled for UCI problem ``problem`` (events whose ``labels`` has it and
    whose ``window`` came out), in time order; for problem 1, the grasp windows
    (:func:`grasp_windows`), which the LP1 campaigns' events are, with or without ``labels``."""
    if problem == 1:
        return grasp_windows(log)
    if GRASP_EVENTS not in log.topics:
        return []
    out = []
    for e in log.events(GRASP_EVENTS):
        label = (e.data.get("labels") or {}).get(str(problem))
        window = e.data.get("window")
        if label is None or window is None:
            continue
        values = np.asarray(window, dtype=float)
        if values.ndim != 2 or values.shape[1] != WRENCH.size or len(values) == 0:
            raise LogError(f"{log.path}: window at {e.t_ns * 1e-9:.3f} s has shape {values.shape}, "
                           f"expected (T, {WRENCH.size})")
        out.append(GraspWindow(e.t_ns, str(label), values, (int(e.data.get("start_ns", e.t_ns)), e.t_ns)))
    return out


def problems_in(log: LogFile) -> list[int]:
    """The UCI problems the log has windows of."""
    return [n for n in PROBLEMS if problem_windows(log, n)]


def export_lp(log: LogFile, out: str | Path, problem: int = 1) -> tuple[int, dict[str, int]]:
    """Write the log's windows of UCI problem ``problem`` (1: the grasp windows) to ``out`` in the
    UCI LP format; (windows, count per label)."""
    if problem not in PROBLEMS:
        raise LogError(f"problem {problem}: the UCI problems are 1 to 5")
    windows = problem_windows(log, problem)
    if not windows:
        events = log.events(GRASP_EVENTS) if GRASP_EVENTS in log.topics else []
        own = sum(e.kind == GRASP_OUTCOME for e in events)
        n = len(events) - own
        others = problems_in(log)
        has = f"; it has windows of problem{'s' if len(others) > 1 else ''} {', '.join(map(str, others))}"
        if problem == 1:
            said = f"{n} {GRASP_EVENTS} events, none with a label and a window"
            if own:
                said = (f"{own} {GRASP_EVENTS} events, the robot's own outcomes, which carry no class" if not n
                        else f"{said}, and {own} of the robot's own outcomes, which carry no class")
            raise LogError(f"{log.path}: no grasp windows to export (the log has {said}){has if others else ''}")
        raise LogError(f"{log.path}: no windows of problem {problem} to export"
                       + (has if others else f"; it has no labelled windows ({n} {GRASP_EVENTS} events)"))
    lengths = Counter(len(w.values) for w in windows)
    if len(lengths) > 1:
        raise LogError(f"{log.path}: grasp windows of different lengths ({dict(lengths)} samples); "
                       f"an LP file needs one length")
    try:
        write_lp(out, np.stack([w.values for w in windows]), [w.label for w in windows])
    except UserError:
        raise
    except OSError as exc:
        raise LogError(f"{out}: cannot write: {exc.strerror or exc}") from None
    return len(windows), dict(Counter(w.label for w in windows))
