"""Grasp windows out of a log: for the report's F/T plots and as a UCI LP file.

A grasp window is an event on :data:`common.streams.GRASP_EVENTS` whose data has a class
``label`` and either the window itself, ``window`` ((T, 6) F/T counts, Fx Fy Fz Tx Ty Tz), or
its time span ``start_ns`` .. ``end_ns`` (half-open), which is then cut from the log's
observed wrench (``arm/wrench/observed``).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.errors import UserError
from common.streams import GRASP_EVENTS, WRENCH
from logs.reader import LogError, LogFile
from predictor.datasets import write_lp

__all__ = ["GraspWindow", "export_lp", "grasp_windows"]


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


def export_lp(log: LogFile, out: str | Path) -> tuple[int, dict[str, int]]:
    """Write the log's grasp windows to ``out`` in the UCI LP format; (windows, count per label)."""
    windows = grasp_windows(log)
    if not windows:
        n = len(log.events(GRASP_EVENTS)) if GRASP_EVENTS in log.topics else 0
        raise LogError(f"{log.path}: no grasp windows to export (the log has {n} {GRASP_EVENTS} events, "
                       f"none with a label and a window)")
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
