"""A safe file format for trained window classifiers: plain arrays plus JSON metadata.

A model file is a NumPy ``.npz`` archive (a zip of ``.npy`` arrays) written and read with
``allow_pickle=False``, so loading never unpickles an object. It holds:

* one array per tensor (network weights, scaling statistics), named ``<member>/<tensor>``;
* ``__meta__``: the UTF-8 bytes (uint8 array) of a JSON object::

    {"format": "celltwin-window-model", "format_version": 1, "kind": "features_mlp",
     "classes": [...], "settings": {...}, "seed": 0, "n_in": 56, "window": 15,
     "channels": [...], "features": {...}, "members": [...]   # ensembles only
     "data_sha256": "...", "arrays_sha256": "...", "package_version": "0.1.0"}

``arrays_sha256`` is a SHA-256 over every array's name, dtype, shape and bytes: a flipped byte
anywhere in the weights is reported, not silently used. Anything wrong with a file (missing,
truncated, not an archive, corrupted, missing or malformed metadata, another kind of file, a
model kind this version does not know, arrays that do not fit the architecture) raises
:class:`ModelFormatError` naming the file and the problem.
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
from predictor.window import WINDOW_MODELS, EnsembleClassifier, WindowClassifier

__all__ = ["FORMAT", "FORMAT_VERSION", "ModelFormatError", "data_sha256", "load_model", "save_model"]

FORMAT = "celltwin-window-model"
"""The ``format`` value every model file's metadata carries."""

FORMAT_VERSION = 1
"""Version of the layout described in this module's docstring."""

_META = "__meta__"

Model = WindowClassifier | EnsembleClassifier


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


def _flatten(model: Model) -> tuple[dict[str, np.ndarray], dict]:
    """Arrays named ``m<i>/<tensor>`` and metadata; an ensemble lists its members' metadata."""
    members = model.members if isinstance(model, EnsembleClassifier) else [model]
    arrays: dict[str, np.ndarray] = {}
    member_meta = []
    for i, member in enumerate(members):
        if not member.classes:
            raise ValueError(f"cannot save an untrained {member.kind} model")
        member_arrays, meta = member.state()
        member_meta.append(meta)
        for name, value in member_arrays.items():
            arrays[f"m{i}/{name}"] = np.asarray(value)
    if isinstance(model, EnsembleClassifier):
        meta = {"kind": EnsembleClassifier.kind, "classes": list(model.classes), "members": member_meta}
    else:
        meta = dict(member_meta[0])
    return arrays, meta


def save_model(path: str | os.PathLike, model: Model, data_hash: str | None = None, extra: Mapping | None = None) -> Path:
    """Write a trained ``model`` to ``path`` (exactly that name; no suffix is added).

    Args:
        path: output file.
        model: a trained :class:`WindowClassifier` or :class:`EnsembleClassifier`.
        data_hash: :func:`data_sha256` of the training set, recorded in the metadata.
        extra: more JSON-able metadata (e.g. the training data's source), stored under ``extra``.
    """
    arrays, meta = _flatten(model)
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
    if meta.get("format_version") != FORMAT_VERSION:
        raise ModelFormatError(
            f"{path}: format_version {meta.get('format_version')!r} is not supported (this version reads {FORMAT_VERSION})"
        )
    for key in ("kind", "classes", "arrays_sha256"):
        if key not in meta:
            raise ModelFormatError(f"{path}: metadata lacks the key {key!r}")
    if _arrays_sha256(arrays) != meta["arrays_sha256"]:
        raise ModelFormatError(f"{path}: array checksum mismatch: the weights were modified or corrupted")
    return meta


def _member(path: Path, arrays: dict[str, np.ndarray], meta: dict, index: int, in_ensemble: bool) -> WindowClassifier:
    kind = meta.get("kind")
    where = f"{path}: member {index}" if in_ensemble else f"{path}"
    if kind not in WINDOW_MODELS:
        raise ModelFormatError(f"{where}: unknown model kind {kind!r}; this version knows {', '.join(sorted(WINDOW_MODELS))}")
    prefix = f"m{index}/"
    own = {name[len(prefix) :]: value for name, value in arrays.items() if name.startswith(prefix)}
    try:
        return WINDOW_MODELS[kind].from_state(own, meta)
    except KeyError as exc:
        raise ModelFormatError(f"{where}: missing entry {exc.args[0]!r} for a {kind} model") from None
    except TypeError as exc:
        raise ModelFormatError(f"{where}: malformed settings in the metadata of a {kind} model: {exc}") from None
    except (ValueError, RuntimeError) as exc:
        raise ModelFormatError(f"{where}: arrays do not fit a {kind} model: {exc}") from None


def load_model(path: str | os.PathLike) -> Model:
    """Read a model written by :func:`save_model`; raises :class:`ModelFormatError` on any problem."""
    path = Path(path)
    arrays = _read_archive(path)
    meta = _parse_meta(path, arrays)
    if meta["kind"] == EnsembleClassifier.kind:
        members_meta = meta.get("members")
        if not isinstance(members_meta, list) or not members_meta:
            raise ModelFormatError(f"{path}: an ensemble's metadata must list its members")
        for i, member_meta in enumerate(members_meta):
            if not isinstance(member_meta, dict):
                raise ModelFormatError(f"{path}: member {i} metadata must be a JSON object")
        model: Model = EnsembleClassifier([_member(path, arrays, m, i, True) for i, m in enumerate(members_meta)])
    else:
        model = _member(path, arrays, meta, 0, False)
    members = model.members if isinstance(model, EnsembleClassifier) else [model]
    for i, member in enumerate(members):
        if list(member.classes) != list(meta["classes"]):
            raise ModelFormatError(f"{path}: classes of member {i} {list(member.classes)} differ from {meta['classes']}")
    return model


def read_metadata(path: str | os.PathLike) -> dict:
    """The JSON metadata of a model file (checked as :func:`load_model` does, weights not built)."""
    path = Path(path)
    return _parse_meta(path, _read_archive(path))
