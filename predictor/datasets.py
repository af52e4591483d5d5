"""UCI "Robot Execution Failures" LP files: reading, writing, and the default data location.

An LP file is a sequence of instances. Each instance is a class-name line followed by
``WINDOW`` lines of six integers ``Fx Fy Fz Tx Ty Tz`` (raw force/torque sensor counts,
one sample every 21 ms), each line starting with a tab. Instances are separated by blank
lines; a file may end without a final newline.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "CHANNELS",
    "DATA_ENV",
    "DatasetError",
    "LPDataset",
    "LP1_CLASSES",
    "WINDOW",
    "default_data_dir",
    "read_lp",
    "write_lp",
]

WINDOW = 15
"""Samples per instance in the UCI LP files (15 samples, 21 ms apart: a 315 ms window)."""

CHANNELS = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
"""The six force/torque channels, in file order."""

LP1_CLASSES = ("normal", "collision", "fr_collision", "obstruction")
"""LP1 class names as spelled in the file, in the order the dissertation lists them."""

DATA_ENV = "CELLTWIN_UCI_DATA"
"""Environment variable naming the folder that holds lp1.data .. lp5.data."""


class DatasetError(ValueError):
    """A malformed LP file; the message names the file and line."""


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

    def counts(self) -> dict[str, int]:
        """Instances per class, in :attr:`classes` order."""
        return {c: self.labels.count(c) for c in self.classes}


def default_data_dir() -> Path | None:
    """The folder named by ``$CELLTWIN_UCI_DATA``, if set; otherwise None."""
    value = os.environ.get(DATA_ENV)
    return Path(value) if value else None


def resolve_data_path(path: str | os.PathLike | None, name: str = "lp1.data") -> Path:
    """A data file from an explicit path, or ``name`` inside ``$CELLTWIN_UCI_DATA``.

    Raises DatasetError saying what to pass when neither is given or the file is missing.
    """
    if path is None:
        folder = default_data_dir()
        if folder is None:
            raise DatasetError(f"no data file given: pass --data FILE or set ${DATA_ENV} to the folder holding {name}")
        candidate = folder / name
    else:
        candidate = Path(path)
        if candidate.is_dir():
            candidate = candidate / name
    if not candidate.is_file():
        raise DatasetError(f"{candidate}: no such data file")
    return candidate


def read_lp(path: str | os.PathLike, window: int = WINDOW) -> LPDataset:
    """Parse an LP file into an :class:`LPDataset`.

    Raises DatasetError naming the file and line for: a sample line outside an instance,
    a line without exactly six integers, an instance with the wrong number of samples, or
    a file with no instance at all.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read: {exc}") from exc
    return parse_lp(text, source=str(path), window=window)


def parse_lp(text: str, source: str = "<string>", window: int = WINDOW) -> LPDataset:
    """Parse LP-format text; see :func:`read_lp`."""
    labels: list[str] = []
    windows: list[list[list[int]]] = []
    starts: list[int] = []

    def close(lineno: int) -> None:
        if windows and len(windows[-1]) != window:
            raise DatasetError(
                f"{source}:{starts[-1]}: instance '{labels[-1]}' has {len(windows[-1])} samples, "
                f"expected {window} (ends before line {lineno})"
            )

    lines = text.splitlines()
    for lineno, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if raw[0] in " \t" or _looks_numeric(line):
            if not windows:
                raise DatasetError(f"{source}:{lineno}: sample line before any class-name line")
            fields = line.split()
            if len(fields) != len(CHANNELS):
                raise DatasetError(
                    f"{source}:{lineno}: expected 6 values (Fx Fy Fz Tx Ty Tz), got {len(fields)}: {line!r}"
                )
            try:
                values = [int(f) for f in fields]
            except ValueError:
                raise DatasetError(f"{source}:{lineno}: values must be integers: {line!r}") from None
            if len(windows[-1]) >= window:
                raise DatasetError(
                    f"{source}:{lineno}: instance '{labels[-1]}' (line {starts[-1]}) has more than {window} samples"
                )
            windows[-1].append(values)
        else:
            close(lineno)
            if len(line.split()) != 1:
                raise DatasetError(f"{source}:{lineno}: expected a class name, got {line!r}")
            labels.append(line)
            windows.append([])
            starts.append(lineno)
    close(len(lines) + 1)
    if not labels:
        raise DatasetError(f"{source}: no instances found")
    return LPDataset(np.array(windows, dtype=np.int64), tuple(labels), source)


def _looks_numeric(line: str) -> bool:
    first = line.split()[0]
    return first.lstrip("+-").isdigit()


def write_lp(path: str | os.PathLike, windows: np.ndarray, labels: list[str] | tuple[str, ...]) -> Path:
    """Write instances in the UCI LP format (tab-led integer lines, two blank lines between).

    ``windows`` is (n, T, 6); values are rounded to integer counts.
    """
    windows = np.asarray(windows)
    if windows.ndim != 3 or windows.shape[2] != len(CHANNELS):
        raise DatasetError(f"{path}: windows must be (n, T, 6), got {windows.shape}")
    if len(labels) != len(windows):
        raise DatasetError(f"{path}: {len(labels)} labels for {len(windows)} windows")
    if not np.all(np.isfinite(windows)):
        bad = np.argwhere(~np.isfinite(windows))[0]
        raise DatasetError(f"{path}: non-finite value in instance {bad[0]}, sample {bad[1]}, {CHANNELS[bad[2]]}")
    counts = np.rint(windows).astype(np.int64)
    blocks = []
    for label, win in zip(labels, counts):
        rows = "\n".join("\t" + "\t".join(str(v) for v in row) for row in win)
        blocks.append(f"{label}\n{rows}\n")
    path = Path(path)
    path.write_text("\n\n".join(blocks), encoding="utf-8")
    return path
