"""A safe file format for trained window classifiers: plain arrays plus JSON metadata.

A model file is a NumPy ``.npz`` archive (a zip of ``.npy`` arrays) written and read with
``allow_pickle=False``, so loading never unpickles an object. It holds what the classifier's
:meth:`~predictor.window.WindowClassifier.state` gives, whatever its kind:

* its named arrays (e.g. ``input_center``, ``net0.layers.0.weight``, ``node_threshold``,
  ``ridge_coef``; an ensemble's member i under ``m<i>/``);
* ``__meta__``: the UTF-8 bytes (uint8 array) of a JSON object, its metadata and the file's::

    {"format": "celltwin-window-model", "format_version": 2, "kind": "features_mlp",
     "classes": [...], "settings": {...}, "seed": 0, "n_in": 56, "window": 15,
     "channels": [...], "features": {...}, "members": [...]   # ensembles only
     "data_sha256": "...", "arrays_sha256": "...", "package_version": "0.1.0", "extra": {...}}

``arrays_sha256`` is a SHA-256 over every array's name, dtype, shape and bytes: a flipped byte
anywhere in the weights is reported, not silently used. Files of format_version 1 (the layout
before each kind had its own settings and array names) are read too, through
:mod:`predictor.modelio_v1`. Anything wrong with a file (missing, truncated, not an archive,
corrupted, missing or malformed metadata, another kind of file, a model kind this version does
not know, arrays that do not fit the architecture) raises :class:`ModelFormatError` naming the
file and the problem.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from collections.abc import Mapping, Sequence
from importlib import metadata as importlib_metadata
from pathlib import Path

import numpy as np

from common.errors import UserError
from predictor import modelio_v1
from predictor.window import StateError, WindowClassifier, from_state

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "READ_VERSIONS",
    "ModelFormatError",
    "data_sha256",
    "load_model",
    "read_metadata",
    "save_model",
]

FORMAT = "celltwin-window-model"
"""The ``format`` value every model file's metadata carries."""

FORMAT_VERSION = 2
"""Version of the layout described in this module's docstring (the one written)."""

READ_VERSIONS = (1, 2)
"""Versions read."""

_META = "__meta__"


class ModelFormatError(UserError, ValueError):
    """A model file that cannot be used; the message names the file and what is wrong."""


def data_sha256(windows: np.ndarray, labels: Sequence[str]) -> str:
    """SHA-256 of a training set: the int64 windows' bytes and shape, then the labels, newline-joined."""
    digest = hashlib.sha256()
    arr = np.ascontiguousarray(np.asarray(windows, dtype=np.int64))
    digest.update(repr(arr.shape).encode())
    digest.update(arr.tobytes())
    digest.update("\n".join(labels).encode("utf-8"))
    return digest.hexdigest()


def _arrays_sha256(arrays: Mapping[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        digest.update(a.tobytes())
    return digest.hexdigest()


def _package_version() -> str:
    try:
        return importlib_metadata.version("celltwin")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def save_model(
    path: str | os.PathLike, model: WindowClassifier, data_hash: str | None = None, extra: Mapping | None = None
) -> Path:
    """Write a trained ``model`` of any kind to ``path`` (exactly that name; no suffix is added).

    Args:
        path: output file.
        model: a trained :class:`~predictor.window.WindowClassifier`.
        data_hash: :func:`data_sha256` of the training set, recorded in the metadata.
        extra: more JSON-able metadata (e.g. the training data's source), stored under ``extra``.
    """
    if not model.classes:
        raise ValueError(f"cannot save an untrained {model.kind} model")
    state_arrays, meta = model.state()
    arrays = {name: np.asarray(value) for name, value in state_arrays.items()}
    if _META in arrays:
        raise ValueError(f"array name {_META!r} is reserved")
    meta.update(
        format=FORMAT,
        format_version=FORMAT_VERSION,
        data_sha256=data_hash,
        arrays_sha256=_arrays_sha256(arrays),
        package_version=_package_version(),
        extra=dict(extra or {}),
    )
    blob = np.frombuffer(json.dumps(meta, indent=1, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    path = Path(path)
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **{_META: blob}, **arrays)
    path.write_bytes(buffer.getvalue())
    return path


def _read_archive(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise ModelFormatError(f"{path}: no such model file")
    try:
        archive = np.load(path, allow_pickle=False)
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise ModelFormatError(f"{path}: not a model archive (a bare .npy array, expected a .npz archive)")
        with archive:
            return {name: archive[name] for name in archive.files}
    except ModelFormatError:
        raise
    except zipfile.BadZipFile as exc:
        raise ModelFormatError(f"{path}: corrupted or truncated model archive ({exc})") from None
    except (ValueError, OSError, EOFError, KeyError, zipfile.LargeZipFile) as exc:
        raise ModelFormatError(f"{path}: not a readable model archive (truncated, corrupted, or not a .npz file: {exc})") from None


def _parse_meta(path: Path, arrays: dict[str, np.ndarray]) -> dict:
    if _META not in arrays:
        raise ModelFormatError(f"{path}: missing metadata (no {_META!r} entry); not a {FORMAT} file")
    raw = arrays.pop(_META)
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise ModelFormatError(f"{path}: metadata must be a 1-D uint8 array of JSON bytes, got {raw.dtype} {raw.shape}")
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFormatError(f"{path}: metadata is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise ModelFormatError(f"{path}: metadata must be a JSON object, got {type(meta).__name__}")
    if meta.get("format") != FORMAT:
        raise ModelFormatError(f"{path}: wrong kind of file: format is {meta.get('format')!r}, expected {FORMAT!r}")
    if meta.get("format_version") not in READ_VERSIONS:
        raise ModelFormatError(
            f"{path}: format_version {meta.get('format_version')!r} is not supported "
            f"(this version reads {', '.join(map(str, READ_VERSIONS))})"
        )
    for key in ("kind", "classes", "arrays_sha256"):
        if key not in meta:
            raise ModelFormatError(f"{path}: metadata lacks the key {key!r}")
    if _arrays_sha256(arrays) != meta["arrays_sha256"]:
        raise ModelFormatError(f"{path}: array checksum mismatch: the weights were modified or corrupted")
    return meta


def load_model(path: str | os.PathLike) -> WindowClassifier:
    """Read a model written by :func:`save_model` (any kind); raises :class:`ModelFormatError` on any problem."""
    path = Path(path)
    arrays = _read_archive(path)
    meta = _parse_meta(path, arrays)
    if meta["format_version"] == 1:
        try:
            arrays, meta = modelio_v1.upgrade(arrays, meta)
        except modelio_v1.UpgradeError as exc:
            raise ModelFormatError(f"{path}: {exc}") from None
    try:
        model = from_state(arrays, meta)
    except StateError as exc:
        raise ModelFormatError(f"{path}: {exc}") from None
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:  # a value no check above foresaw
        raise ModelFormatError(f"{path}: metadata or arrays do not fit a {meta['kind']} model: {exc!r}") from None
    if list(model.classes) != list(meta["classes"]):
        raise ModelFormatError(f"{path}: classes {list(model.classes)} differ from the metadata's {meta['classes']}")
    return model


def read_metadata(path: str | os.PathLike) -> dict:
    """The JSON metadata of a model file (checked as :func:`load_model` does, weights not built)."""
    path = Path(path)
    return _parse_meta(path, _read_archive(path))
