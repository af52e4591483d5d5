"""The dissertation's neural-network study, reproduced: data preparation, sweep, report.

:func:`reproduce` is what ``celltwin reproduce`` runs.
"""

from __future__ import annotations

import os
from pathlib import Path

from predictor.datasets import DatasetError, read_lp, resolve_data_path
from predictor.study.report import ReportPaths, write_report
from predictor.study.sweep import StudyConfig, StudyResult, run_study

__all__ = ["StudyConfig", "StudyResult", "parse_architecture", "reproduce", "run_study", "write_report"]


def parse_architecture(text: str) -> tuple[int, ...]:
    """``"10-8-5-4"`` (or ``"10 8 5 4"``) -> ``(10, 8, 5, 4)``; ValueError naming the text otherwise."""
    fields = text.replace("-", " ").replace(",", " ").split()
    try:
        hidden = tuple(int(f) for f in fields)
    except ValueError:
        hidden = ()
    if not hidden or any(h < 1 for h in hidden):
        raise ValueError(f"architecture {text!r}: expected positive layer sizes such as 10-8-5-4")
    return hidden


def reproduce(
    data: str | os.PathLike | None,
    out_dir: str | os.PathLike,
    config: StudyConfig = StudyConfig(),
    jobs: int = 1,
    progress: bool = True,
    command: str = "",
    resume: bool = False,
) -> tuple[StudyResult, ReportPaths]:
    """Run the study on an LP1 file (or ``lp1.data`` in ``$CELLTWIN_UCI_DATA``) and write the report.

    With ``resume``, finished runs are journalled to ``out_dir/runs.jsonl`` and those already
    there are reused, so an interrupted sweep continues where it stopped.
    Raises DatasetError when the file is missing or malformed.
    """
    path = resolve_data_path(data, "lp1.data")
    dataset = read_lp(path)
    if len(dataset.classes) < 2:
        raise DatasetError(f"{path}: the study needs at least two classes, found {list(dataset.classes)}")
    out = Path(out_dir)
    if resume:  # the journal is written as runs finish; otherwise the folder is made with the report
        out.mkdir(parents=True, exist_ok=True)
    journal = out / "runs.jsonl" if resume else None
    try:
        result = run_study(dataset, config, jobs=jobs, progress=progress, journal=journal)
    except ValueError as exc:  # an unreadable journal
        raise DatasetError(str(exc)) from None
    return result, write_report(result, out, command)
