"""Converted meshes kept on disk between processes, so that a run's log does not convert them again.

The Panda's visual meshes are 9 MB of OBJ text; turning them into GLB (:func:`logs.meshes.glb`)
takes a few tenths of a second, which every ``celltwin run`` paid in its first scene. An entry
here holds one conversion's bytes, named by a hash of everything the conversion reads: the
converter's own source, its arguments and the bytes of the files it opens. A changed mesh, a
changed material library or a changed converter therefore names another entry; nothing is ever
stale, and old entries are merely unused.

The folder is ``$CELLTWIN_CACHE_DIR`` when that is set (an empty value turns the cache off),
else ``$XDG_CACHE_HOME/celltwin``, else ``~/.cache/celltwin``; entries sit in its ``meshes/``.
An entry is written to a temporary file beside it and renamed into place, so a run reading it
while another writes it sees the whole entry or none. An entry that does not pass the caller's
check (a truncated file) is converted again and replaced. The cache never fails a run: a folder
that cannot be read or written only means converting in memory, as without it.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path
from typing import Callable, Iterable

__all__ = ["CACHE_ENV", "cache_folder", "entry_key", "fetch"]

CACHE_ENV = "CELLTWIN_CACHE_DIR"
"""The environment variable naming the cache's folder (empty: no cache)."""


def cache_folder() -> Path | None:
    """The folder of the converted meshes, or None when the cache is off."""
    named = os.environ.get(CACHE_ENV)
    if named is not None:
        return Path(named).expanduser() / "meshes" if named else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "celltwin" / "meshes"


def entry_key(parts: Iterable[bytes]) -> str:
    """The name of an entry: a hash of ``parts`` (each taken with its length, so that no two
    different sequences run together into the same bytes)."""
    h = hashlib.sha256()
    for part in parts:
        h.update(len(part).to_bytes(8, "little"))
        h.update(part)
    return h.hexdigest()


def fetch(key: str, make: Callable[[], bytes], whole: Callable[[bytes], bool], suffix: str = "") -> bytes:
    """The bytes of entry ``key``: read from the folder when there and ``whole(data)``, else
    ``make()`` (its exceptions propagate, and nothing is written), stored for the next process."""
    folder = cache_folder()
    if folder is None:
        return make()
    path = folder / f"{key}{suffix}"
    try:
        data = path.read_bytes()
    except OSError:
        data = None
    if data is not None and whole(data):
        return data
    data = make()
    _store(path, data)
    return data


def _store(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file renamed into place; any OSError only
    leaves the entry out."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
        tmp = None
    except OSError:
        pass
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
