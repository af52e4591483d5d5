"""UCI "Robot Execution Failures" LP files: reading, writing, and the default data location.

An LP file is a sequence of instances. Each instance is a class-name line followed by
``WINDOW`` lines of six integers ``Fx Fy Fz Tx Ty Tz`` (raw force/torque sensor counts,
one sample every 21 ms), each line starting with a tab. Instances are separated by blank
lines; a file may end without a final newline.

The reader is strict: anything that does not fit this format is an error naming the file and
the line, never skipped or repaired.
"""

from __future__ import annotations

import os
import re
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from common.devices import LP_RULE
from common.errors import UserError

__all__ = [
    "CHANNELS",
    "DATA_ENV",
    "DatasetError",
    "LPDataset",
    "LP1_CLASSES",
    "LP_CLASSES",
    "lp_files_of",
    "problem_files",
    "MAX_COUNT",
    "UCI_CLASSES",
    "WINDOW",
    "default_data_dir",
    "parse_lp",
    "read_lp",
    "resolve_data_path",
    "write_lp",
]

WINDOW = LP_RULE.window
"""Samples per instance in the UCI LP files (15 samples, 21 ms apart: a 315 ms window): the
real robot's window, :data:`common.devices.LP_RULE`."""

CHANNELS = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
"""The six force/torque channels, in file order."""

LP1_CLASSES = ("normal", "collision", "fr_collision", "obstruction")
"""LP1 class names as spelled in the file, in the order the dissertation lists them."""

LP_CLASSES: dict[str, tuple[str, ...]] = {
    "lp1.data": LP1_CLASSES,
    "lp2.data": ("normal", "front_col", "back_col", "left_col", "right_col"),
    "lp3.data": ("ok", "slightly_moved", "moved", "lost"),
    "lp4.data": ("normal", "collision", "obstruction"),
    "lp5.data": ("normal", "bottom_collision", "bottom_obstruction", "collision_in_part", "collision_in_tool"),
}
"""The class names each UCI file uses, as its data description lists them."""

UCI_CLASSES: tuple[str, ...] = tuple(dict.fromkeys(c for names in LP_CLASSES.values() for c in names))
"""Every class name of the five UCI files: what :func:`read_lp` accepts by default."""


def lp_files_of(classes) -> list[str]:
    """The UCI files (``lp1.data`` ...) whose classes include every one of ``classes``."""
    wanted = set(classes)
    return [name for name, names in LP_CLASSES.items() if wanted <= set(names)]


def problem_files(classes, said: str | None = None) -> list[str]:
    """The UCI files (``lp1.data`` ...) of the problem ``classes`` belong to: the one ``said``
    names where they fit it (a file's own name, a model's record of its problem), else every file
    whose classes include them all (LP4's classes are also LP1's: both, where nothing says)."""
    fits = lp_files_of(classes)
    return [said] if said in fits else fits

MAX_COUNT = 10**6
"""Largest magnitude (counts) read as a sensor value. The UCI files peak at 3617; a value beyond
this bound is not a reading but a corrupted line."""

DATA_ENV = "CELLTWIN_UCI_DATA"
"""Environment variable naming the folder that holds lp1.data .. lp5.data."""


class DatasetError(UserError, ValueError):
    """A malformed or missing LP file; the message names the file and, where there is one, the line."""


@dataclass(frozen=True)
class LPDataset:
    """Instances of one LP file.

    Attributes:
        windows: (n, 15, 6) int64 raw sensor counts, channels Fx Fy Fz Tx Ty Tz.
        labels: (n,) class names, one per instance.
        source: where the data came from (a path, or a description).
    """

    windows: np.ndarray
    labels: tuple[str, ...]
    source: str = ""

    def __post_init__(self) -> None:
        if self.windows.ndim != 3 or self.windows.shape[2] != len(CHANNELS):
            raise DatasetError(f"{self.source}: windows must be (n, T, 6), got {self.windows.shape}")
        if len(self.labels) != len(self.windows):
            raise DatasetError(
                f"{self.source}: {len(self.labels)} labels for {len(self.windows)} windows"
            )

    @property
    def classes(self) -> tuple[str, ...]:
        """Class names in order of first appearance (LP1's canonical order when they match)."""
        seen = tuple(dict.fromkeys(self.labels))
        if set(seen) == set(LP1_CLASSES):
            return LP1_CLASSES
        return seen

    @property
    def y(self) -> np.ndarray:
        """(n,) int64 class indices into :attr:`classes`."""
        index = {c: i for i, c in enumerate(self.classes)}
        return np.array([index[c] for c in self.labels], dtype=np.int64)

    def __len__(self) -> int:
        return len(self.labels)

    def of_class(self, name: str) -> np.ndarray:
        """The windows labelled ``name`` ((k, T, 6); k may be 0)."""
        return self.windows[np.array(self.labels) == name]

    def counts(self) -> dict[str, int]:
        """Instances per class, in :attr:`classes` order."""
        return {c: self.labels.count(c) for c in self.classes}


def default_data_dir() -> Path | None:
    """The folder named by ``$CELLTWIN_UCI_DATA``, if set; otherwise None."""
    value = os.environ.get(DATA_ENV)
    return Path(value) if value else None


UCI_SOURCE = ("the UCI \"Robot Execution Failures\" dataset (lp1.data .. lp5.data, "
              "https://archive.ics.uci.edu/dataset/138/robot+execution+failures)")
"""Where the real LP files come from, for messages."""

WITHOUT_UCI = ("without them, a twin-generated LP file serves as well (`celltwin dataset lp1 --out twin.data`, "
               "then name twin.data)")
"""What works without the real files, for messages (of LP1, or of no problem in particular)."""


def without_uci(name: str) -> str:
    """What works without the real file ``name``: the twin's generator of its problem
    (``dataset lp1`` for lp1.data, ``dataset lp --problem N`` for lpN.data)."""
    match = re.fullmatch(r"lp([2-5])\.data", name)
    if match is None:
        return WITHOUT_UCI
    return (f"without them, a twin-generated LP file serves as well (`celltwin dataset lp --problem {match[1]} "
            "--out twin.data`, then name twin.data)")


def resolve_data_path(path: str | os.PathLike | None, name: str = "lp1.data", option: str | None = None) -> Path:
    """A data file from an explicit path (a folder: ``name`` inside it), or ``name`` inside
    ``$CELLTWIN_UCI_DATA``: the one rule of every command that reads real LP data.

    Raises DatasetError saying what to pass (``option``, the command's flag; by default the
    flags the commands use), where the real files come from and what works without them, when
    neither is given or the file is missing.
    """
    flag = f"{option} FILE" if option else "--data FILE (--real FILE for `dataset compare`)"
    if path is None:
        folder = default_data_dir()
        if folder is None:
            raise DatasetError(f"no LP data file given: pass {flag}, or set ${DATA_ENV} to the folder holding {name} "
                               f"from {UCI_SOURCE}; {without_uci(name)}")
        candidate = folder / name
    else:
        candidate = Path(path)
        if candidate.is_dir():
            candidate = candidate / name
    if not candidate.is_file():
        where = f" (${DATA_ENV} names {candidate.parent})" if path is None else ""
        raise DatasetError(f"{candidate}: no such data file{where}; the real LP files are {UCI_SOURCE}; "
                           f"{without_uci(candidate.name if candidate.name in LP_CLASSES else name)}")
    return candidate


def read_lp(path: str | os.PathLike, window: int = WINDOW, classes: Collection[str] = UCI_CLASSES) -> LPDataset:
    """Parse an LP file into an :class:`LPDataset`; nothing in it is skipped or repaired.

    Args:
        path: the LP file (UTF-8; a leading byte-order mark is allowed).
        window: samples per instance.
        classes: the class names accepted; by default those of the five UCI files
            (:data:`UCI_CLASSES`). A twin-generated file with other names passes its own.

    Raises DatasetError naming the file and the line for: a file that cannot be read or is
    not UTF-8, an empty file, a sample line before any class-name line, a line without exactly
    six values, a value that is not a decimal integer, a value whose magnitude exceeds
    :data:`MAX_COUNT`, a class-name line that is not one word, an unknown class name, and an
    instance with fewer or more than ``window`` samples.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise DatasetError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DatasetError(f"{path}:{line}: not UTF-8 text (byte 0x{raw[exc.start]:02x}): expected a UCI LP text "
                           f"file (the format of lp1.data .. lp5.data, or of `celltwin dataset lp1`)") from None
    return parse_lp(text, source=str(path), window=window, classes=classes)


def parse_lp(
    text: str, source: str = "<string>", window: int = WINDOW, classes: Collection[str] = UCI_CLASSES
) -> LPDataset:
    """Parse LP-format text; see :func:`read_lp`. ``source`` names the text in messages."""
    accepted = frozenset(classes)
    labels: list[str] = []
    windows: list[list[list[int]]] = []
    starts: list[int] = []

    def close(lineno: int, why: str) -> None:
        if windows and len(windows[-1]) < window:
            raise DatasetError(
                f"{source}:{starts[-1]}: instance '{labels[-1]}' has {len(windows[-1])} samples, "
                f"expected {window} ({why} at line {lineno})"
            )

    lines = text.splitlines()
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if raw[0].isspace() or line[0] in _SAMPLE_START:
            if not windows:
                raise DatasetError(f"{source}:{lineno}: sample line before any class-name line: {line!r}")
            if len(windows[-1]) == window:
                raise DatasetError(
                    f"{source}:{lineno}: instance '{labels[-1]}' (line {starts[-1]}) has more than {window} samples"
                )
            windows[-1].append(_sample(line, source, lineno))
        else:
            close(lineno, "next class line")
            if len(line.split()) != 1:
                raise DatasetError(f"{source}:{lineno}: expected a class name (one word), got {line!r}")
            if line not in accepted:
                raise DatasetError(
                    f"{source}:{lineno}: unknown class name {line!r}; accepted: {', '.join(sorted(accepted))}"
                )
            labels.append(line)
            windows.append([])
            starts.append(lineno)
    if not labels:
        raise DatasetError(f"{source}:1: empty file: no instances")
    close(len(lines) + 1, "end of file")
    return LPDataset(np.array(windows, dtype=np.int64), tuple(labels), source)


_SAMPLE_START = frozenset("+-.0123456789")
"""First characters of a line that is a sample even without the leading tab."""

_INTEGER = re.compile(r"[+-]?[0-9]+")
"""A decimal integer in ASCII digits (``int()`` alone would also take ``1_000`` or non-ASCII digits)."""


def _sample(line: str, source: str, lineno: int) -> list[int]:
    """The six counts of one sample line; DatasetError naming the line otherwise."""
    fields = line.split()
    if len(fields) != len(CHANNELS):
        raise DatasetError(
            f"{source}:{lineno}: expected 6 values (Fx Fy Fz Tx Ty Tz), got {len(fields)}: {line!r}"
        )
    values = []
    for name, field in zip(CHANNELS, fields):
        if not _INTEGER.fullmatch(field):
            raise DatasetError(f"{source}:{lineno}: {name} value {field!r} is not an integer: {line!r}")
        digits = field.lstrip("+-").lstrip("0")
        if len(digits) > len(str(MAX_COUNT)) or abs(int(field)) > MAX_COUNT:
            shown = field if len(field) <= 20 else f"{field[:12]}... ({len(digits)} digits)"
            raise DatasetError(
                f"{source}:{lineno}: {name} value {shown} is out of range (magnitude above {MAX_COUNT} counts)"
            )
        values.append(int(field))
    return values


def write_lp(path: str | os.PathLike, windows: np.ndarray, labels: Sequence[str]) -> Path:
    """Write instances in the UCI LP format (tab-led integer lines, two blank lines between).

    ``windows`` is (n, T, 6), n >= 1; values are rounded to integer counts and must lie within
    ±:data:`MAX_COUNT`. Each label must be one word that cannot be taken for a sample line. What
    this writes, :func:`read_lp` reads back unchanged (given the labels among its ``classes``).
    """
    windows = np.asarray(windows)
    if windows.ndim != 3 or windows.shape[2] != len(CHANNELS) or len(windows) == 0:
        raise DatasetError(f"{path}: windows must be (n>=1, T, 6), got {windows.shape}")
    if len(labels) != len(windows):
        raise DatasetError(f"{path}: {len(labels)} labels for {len(windows)} windows")
    if not np.all(np.isfinite(windows)):
        bad = np.argwhere(~np.isfinite(windows))[0]
        raise DatasetError(f"{path}: non-finite value in instance {bad[0]}, sample {bad[1]}, {CHANNELS[bad[2]]}")
    if np.any(np.abs(windows) > MAX_COUNT):
        bad = np.argwhere(np.abs(windows) > MAX_COUNT)[0]
        raise DatasetError(
            f"{path}: value {windows[tuple(bad)]} in instance {bad[0]}, sample {bad[1]}, {CHANNELS[bad[2]]} "
            f"is out of range (magnitude above {MAX_COUNT} counts)"
        )
    for i, label in enumerate(labels):
        if not isinstance(label, str) or len(label.split()) != 1 or label != label.strip() or label[0] in _SAMPLE_START:
            raise DatasetError(f"{path}: label {label!r} of instance {i} is not one word that reads as a class name")
    counts = np.rint(windows).astype(np.int64)
    blocks = []
    for label, win in zip(labels, counts):
        rows = "\n".join("\t" + "\t".join(str(v) for v in row) for row in win)
        blocks.append(f"{label}\n{rows}\n")
    path = Path(path)
    path.write_text("\n\n".join(blocks), encoding="utf-8")
    return path
