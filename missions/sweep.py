"""Sweeps: a mission run once per seed, over a grid of missions and parameter overrides, and its
figures in one table.

:func:`plan` turns missions, seeds and ``--set`` overrides into tasks (every mission of the grid
validated before anything runs); :func:`run_task` runs one (in any process: a task is a plain
value) and returns its row, the figures of its :class:`missions.runner.RunSummary` (a run that
raises is a row with its error, located, and no traceback); :func:`aggregate` reduces the rows
per grid point, per stream and per fault kind; :func:`write_table` writes the rows and the
aggregate as JSON, CSV and markdown, and :func:`plot_spread` the per-seed spread.

Rows come back in task order (:func:`missions.parallel.run_tasks`) and every figure of the table
is computed from them in the calling process, so the table is the same bytes for any number of
workers and on Ray. Wall times are the one thing that differs between two sweeps of the same
grid: they are kept out of the table, in ``wall_times.csv`` beside it.

The aggregate, its text and its files: :mod:`missions.sweep_table`.
"""

from __future__ import annotations

import json
import math
import re
import traceback
from dataclasses import dataclass
from itertools import product
from pathlib import Path
from typing import Any, Iterable, Sequence

import yaml
from pydantic import ValidationError

from common.errors import UserError
from missions.files import DuplicateKeyError, load_yaml, with_suggestions
from missions.runner import build_twin, run_mission
from missions.schema import MAX_SEED, LogSection, Mission

__all__ = ["MAX_RUNS", "SweepTask", "check_setup", "label", "parse_seeds", "parse_sets", "plan", "run_task"]

MAX_RUNS = 100_000
"""The most runs one sweep plans (missions × grid points × seeds): more is an error before any
seed is expanded (100,000 runs of the bundled shift take days on one machine)."""


YAML11_WORDS = frozenset({"on", "off", "yes", "no", "y", "n"})
"""Words YAML 1.1 reads as booleans, kept as words in ``--set`` values (a boolean setting takes
them as such: ``predictor.learn=yes``)."""


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``A..B`` (both included), ``A,B,C`` or a mix (``1..5,9``), in the order given."""
    if not text.strip():
        raise UserError("--seeds: none given; give A..B (both included) or A,B,C")
    ranges: list[range] = []
    for part in text.split(","):
        part = part.strip()
        if ".." in part:
            lo_text, _, hi_text = part.partition("..")
            lo, hi = _seed(lo_text, part), _seed(hi_text, part)
            if hi < lo:
                raise UserError(f"--seeds: {part} runs backwards; give the lower seed first ({hi}..{lo})")
            ranges.append(range(lo, hi + 1))
        else:
            seed = _seed(part, part)
            ranges.append(range(seed, seed + 1))
    count = sum(len(r) for r in ranges)  # counted before a range is expanded
    if count > MAX_RUNS:
        raise UserError(f"--seeds: {text.strip()} is {count:,} seeds, more than a sweep runs (at most "
                        f"{MAX_RUNS:,} runs); split it into smaller sweeps")
    seeds = [s for r in ranges for s in r]
    seen: set[int] = set()
    for s in seeds:
        if s in seen:
            raise UserError(f"--seeds: seed {s} is given twice")
        seen.add(s)
    return seeds


def _seed(text: str, part: str) -> int:
    text = text.strip()
    if not re.fullmatch(r"[+-]?\d+", text):
        raise UserError(f"--seeds: {part or text!r} is not a seed, a range A..B or a list A,B,C of whole numbers")
    value = int(text)
    if not 0 <= value <= MAX_SEED:
        raise UserError(f"--seeds: {value} is outside 0..2**63-1")
    return value


def parse_sets(items: Sequence[str]) -> list[tuple[str, list[Any]]]:
    """``--set KEY=V1[,V2...]`` options as (dotted key, values); each value is read as YAML
    (``1`` a number, ``false`` a boolean, ``[1, 2]`` a list; commas inside brackets stay)."""
    out: list[tuple[str, list[Any]]] = []
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key or not text.strip():
            raise UserError(f"--set {item}: give KEY=VALUE or KEY=V1,V2 (a dotted key of the mission, "
                            "e.g. predictor.mode=flag,mask)")
        if key in ("seed", "log") or key.startswith("log."):
            raise UserError(f"--set {item}: {key} is the sweep's own (--seeds; --out or --no-log)")
        if any(key == k for k, _ in out):
            raise UserError(f"--set {item}: {key} is set twice; give its values in one --set, V1,V2")
        values = []
        for piece in _split(text):
            if piece.lower() in YAML11_WORDS:  # a word: predictor.mode=off is the mode off, not false
                values.append(piece)
                continue
            try:
                values.append(load_yaml(piece))
            except yaml.YAMLError as exc:
                problem = exc.problem if isinstance(exc, DuplicateKeyError) else None
                raise UserError(f"--set {item}: {piece!r} is not a value" + (f": {problem}" if problem else "")) from None
        out.append((key, values))
    return out


def _split(text: str) -> list[str]:
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


@dataclass(frozen=True)
class SweepTask:
    """One run of a sweep: the mission with its seed, overrides and log set, and its place."""

    index: int
    mission: Mission
    source: str
    """The mission file (for located errors)."""
    point: tuple[tuple[str, Any], ...]
    """The grid point's overrides, (dotted key, value) in ``--set`` order; empty without ``--set``."""
    log: str | None
    """The log, relative to the sweep's folder; None with ``--no-log``."""


def _changed(mission: Mission, point: Iterable[tuple[str, Any]], where: str) -> Mission:
    data = mission.model_dump()
    for key, value in point:
        node = data
        *path, last = key.split(".")
        for i, p in enumerate(path):
            if not isinstance(node, dict) or not isinstance(node.get(p), dict):
                held = ".".join(path[: i + 1])
                raise UserError(f"--set {key}={value}: {where}: {held} is not a section of the mission"
                                + ("" if isinstance(node, dict) and p in node else " (no such key)"))
            node = node[p]
        node[last] = value
    try:
        return Mission.model_validate(data)
    except ValidationError as exc:
        shown = " ".join(f"{k}={v}" for k, v in point)
        raise UserError(with_suggestions(exc, Mission, f"--set {shown}: {where}", data=data)) from None


def label(point: Sequence[tuple[str, Any]]) -> str:
    """A grid point as text: ``predictor.mode=flag max_duration_s=1`` (empty without overrides)."""
    return " ".join(f"{k}={_text(v)}" for k, v in point)


def _text(value: Any) -> str:
    return json.dumps(value, separators=(",", ":")) if not isinstance(value, str) else value


def _file_part(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._=+-]+", "_", text.replace(" ", "+"))


def plan(missions: Sequence[tuple[Mission, str]], seeds: Sequence[int], sets: Sequence[tuple[str, list[Any]]],
         out: Path | None, no_log: bool) -> list[SweepTask]:
    """Every run of the grid missions × override values × seeds, in that order, each mission
    validated once per grid point here (a bad ``--set`` is a UserError before anything runs).
    ``out``: the sweep's folder; each run logs to ``out/logs/<mission>-<seed>[-<point>].mcap``
    unless ``no_log``."""
    runs = len(missions) * math.prod(len(v) for _, v in sets) * len(seeds)
    if runs > MAX_RUNS:
        n = len(missions)
        raise UserError(f"sweep: {n} mission{'s' * (n != 1)} × {runs // (n * len(seeds)):,} grid points × "
                        f"{len(seeds):,} seeds is {runs:,} runs, more than a sweep runs (at most {MAX_RUNS:,}); "
                        "split it into smaller sweeps")
    keys = [k for k, _ in sets]
    points = [tuple(zip(keys, values)) for values in product(*(v for _, v in sets))]
    tasks: list[SweepTask] = []
    names: set[str] = set()
    for mission, source in missions:
        for point in points:
            spec = _changed(mission, point, source)
            for seed in seeds:
                log = None
                if not no_log:
                    log = f"logs/{_file_part(spec.name)}-{seed}" + (f"-{_file_part(label(point))}" if point else "") + ".mcap"
                    if log in names:
                        raise UserError(f"sweep: two runs would write {log} (two missions named {spec.name!r}?)")
                    names.add(log)
                section = LogSection(sink="none") if log is None else LogSection(sink="mcap", path=str(out / log))
                tasks.append(SweepTask(len(tasks), spec.model_copy(update={"seed": seed, "log": section}), source,
                                       point, log))
    return tasks


def check_setup(tasks: Sequence[SweepTask]) -> None:
    """Each grid point's mission built once, as ``celltwin run`` builds it (units, faults, masker,
    timeline, against the world), and closed: a value that fails every run's set-up (a part not
    in the layout) is a UserError naming the ``--set`` and the mission file before anything runs."""
    seen: set[tuple[str, str, str]] = set()
    for task in tasks:
        key = (task.source, task.mission.name, label(task.point))
        if key in seen:
            continue
        seen.add(key)
        spec = task.mission.model_copy(update={"log": LogSection(sink="none")})
        try:
            build_twin(spec, source=task.source).world.close()
        except UserError as exc:
            where = f"--set {label(task.point)}: " if task.point else ""
            raise UserError(f"{where}{exc}") from None


def run_task(task: SweepTask) -> dict[str, Any]:
    """One run of the sweep, its row: the figures of its run summary, or its error. The row's
    ``wall_time_s`` is the one figure that is not the same for two runs of the same task."""
    spec = task.mission
    row: dict[str, Any] = {"index": task.index, "mission": spec.name, "point": label(task.point), "seed": spec.seed,
                           "mode": spec.predictor.mode, "log": task.log, "status": "error", "error": None}
    try:
        summary = run_mission(spec, source=task.source)
    except Exception as exc:  # a failed run is a row; the sweep goes on
        row["error"] = _located(exc, task)
        row["wall_time_s"] = None
        return row
    agv = summary.units.get("agv") or {}
    row.update({
        "status": summary.status,
        "ticks": summary.ticks,
        "sim_time_s": summary.sim_time_s,
        "records": summary.records,
        "digest": summary.digest,
        "faults": dict(summary.faults),
        "detection": {s: dict(d) for s, d in summary.detection.items()},
        "grasps": dict(summary.grasps),
        "end_error_mm": 1e3 * agv["position_error_m"] if "position_error_m" in agv else None,
        "path_rms_mm": 1e3 * agv["path_rms_m"] if agv.get("path_rms_m") is not None else None,
        "wall_time_s": summary.wall_time_s,
    })
    return _plain(row)


def _plain(value: Any) -> Any:
    """``value`` with numpy scalars and arrays as Python numbers and lists, tuples as lists (what
    JSON and CSV write the same way everywhere)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        return _plain(value.tolist())
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return int(value)
    if isinstance(value, float):
        return float(value)
    return value


def _located(exc: Exception, task: SweepTask) -> str:
    """``MISSION seed N [point]: what went wrong``, with where in the code for an error that is
    not the user's (the innermost frame, not the whole traceback)."""
    where = f"{task.mission.name} seed {task.mission.seed}" + (f" [{label(task.point)}]" if task.point else "")
    if isinstance(exc, UserError):
        return f"{where}: {exc}"
    frames = traceback.extract_tb(exc.__traceback__)
    at = ""
    if frames:
        f = frames[-1]
        path = Path(f.filename)
        parts = path.parts
        for root in ("cell", "robots", "faults", "predictor", "missions", "logs", "common"):
            if root in parts:
                path = Path(*parts[parts.index(root):])
                break
        at = f" (at {path}:{f.lineno} in {f.name})"
    return f"{where}: {type(exc).__name__}: {exc}{at}"
