"""Output paths of the command line: one rule for every file or folder a command writes.

A missing folder on the way to an output is created, when the command writes there; before any
work starts the path is checked (:func:`check_output`), so a path that cannot be written (a folder
where a file is meant, a file on the way, a folder without permission) is an error naming the
option then, not after the work.
"""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from common.errors import UserError

__all__ = ["check_output", "make_output", "output_for"]


def check_output(path: str | os.PathLike, option: str, folder: bool = False) -> Path:
    """``path`` as a Path, once it is known to be writable when its missing folders are made: a
    UserError naming ``option`` otherwise. ``folder``: the output is a folder (``--out DIR``), not a
    file. Nothing is created."""
    path = Path(path)
    if folder and path.exists() and not path.is_dir():
        raise UserError(f"{option}: {path} is a file, not a folder")
    if not folder and path.is_dir():
        raise UserError(f"{option}: {path} is a folder; give the path of a file to write")
    nearest = path if folder else path.parent
    while not nearest.exists() and nearest != nearest.parent:
        nearest = nearest.parent
    if not nearest.is_dir():
        raise UserError(f"{option}: cannot write {path}: {nearest} is a file, not a folder")
    if not os.access(nearest, os.W_OK | os.X_OK):
        raise UserError(f"{option}: cannot write {path}: no permission to write in {nearest}")
    return path


def make_output(path: str | os.PathLike, option: str, folder: bool = False) -> Path:
    """``path`` checked (:func:`check_output`) with its missing folders made (``path`` itself too
    where it is a ``folder``), ready to be written."""
    path = check_output(path, option, folder)
    try:
        (path if folder else path.parent).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"{option}: cannot write {path}: {exc.strerror or exc}") from None
    return path


@contextmanager
def output_for(path: str | os.PathLike, option: str, folder: bool = False) -> Iterator[Path]:
    """:func:`make_output` for a command that may still fail after it (an export that finds
    nothing to write): the folders it made are removed again, if still empty, when the body raises."""
    path = check_output(path, option, folder)
    missing = []
    step = path if folder else path.parent
    while not step.exists():
        missing.append(step)
        step = step.parent
    made = make_output(path, option, folder)
    try:
        yield made
    except BaseException:
        for p in missing:  # innermost first
            try:
                p.rmdir()
            except OSError:
                break
        raise
