"""The one model-file format: every model the project saves, as plain arrays plus JSON metadata.

A model file is a NumPy ``.npz`` archive (a zip of ``.npy`` arrays, deflate-compressed) written
and read with ``allow_pickle=False``, so reading never unpickles an object. It holds:

* the model's named arrays (a window classifier's ``input_center``, ``net0.layers.0.weight``,
  ``node_threshold``...; a service's ``agv/ir.net.w1``, ``grasp/node_value``...);
* ``__meta__``: the UTF-8 bytes (1-D uint8 array) of a JSON object, the same layout for every kind::

    {"format": "celltwin-model", "format_version": 1,
     "kind": "window_classifier" | "service",
     "package_version": "0.1.0",
     "digest": "<SHA-256, hex>",
     "content": {...what this kind of model is, besides its arrays...},
     "extra": {...free JSON metadata, e.g. the training data's source...}}

``digest`` is a SHA-256 over every array (sorted by name: its name, dtype, shape and bytes) and
then over the metadata itself, ``digest`` left out, as canonical JSON (sorted keys, no spaces):
a flipped byte in any weight, a changed setting or class name, a file of one kind relabelled as
another, are all reported rather than used. :func:`digest` gives it.

:func:`write` replaces the file atomically: the archive goes to a temporary file beside it,
which is synced and then renamed over the target (``os.replace``); a failure on the way leaves
the previous file as it was and no temporary file behind.

:func:`read` checks everything above and returns a :class:`ModelFile`. Files of the layouts
written before this format are read too, their content given in this layout's terms:
``celltwin-window-model`` format_version 1 and 2 (window classifiers; version 1's content is
mapped by :mod:`predictor.modelio_v1`) and ``celltwin-service-model`` format_version 1 (the
predictor service). Anything wrong with a file raises a :class:`ModelFileError` whose message
names the file and the problem, one subclass per problem: :class:`ModelFileMissing`,
:class:`NotAModelFile`, :class:`ModelFileCorrupted` (truncated or damaged, the checksum
included), :class:`WrongModelKind` (e.g. a service model given to ``celltwin predict``),
:class:`UnsupportedModelVersion`, and :class:`ModelContentError` (for the readers of each kind:
arrays or metadata that do not fit the model they describe). Where refitting is the remedy,
the message gives the command.

This module imports neither torch nor any model: the predictor service reads its files with it
without loading torch.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import secrets
import zipfile
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from common.errors import UserError

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "KINDS",
    "LEGACY_FORMATS",
    "SERVICE",
    "WINDOW_CLASSIFIER",
    "Kind",
    "ModelContentError",
    "ModelFile",
    "ModelFileCorrupted",
    "ModelFileError",
    "ModelFileMissing",
    "NotAModelFile",
    "UnsupportedModelVersion",
    "WrongModelKind",
    "digest",
    "package_version",
    "read",
    "write",
]

FORMAT = "celltwin-model"
"""The ``format`` value of every model file this code writes."""

FORMAT_VERSION = 1
"""Version of the layout described in this module's docstring (the one written and read)."""

META = "__meta__"
"""Name of the archive entry that holds the metadata (no array may take it)."""


@dataclass(frozen=True)
class Kind:
    """One kind of model file.

    Attributes:
        name: the ``kind`` value in the metadata.
        noun: what a message calls it ("window classifier").
        written_by: the command that writes such a file.
        refit: the command line that writes a new one, for messages that say how to refit.
    """

    name: str
    noun: str
    written_by: str
    refit: str


WINDOW_CLASSIFIER = "window_classifier"
"""Kind of a trained window classifier (:mod:`predictor.modelio`; ``celltwin train/predict``)."""

SERVICE = "service"
"""Kind of a predictor service's learned state (:mod:`predictor.service.store`)."""

KINDS: dict[str, Kind] = {
    WINDOW_CLASSIFIER: Kind(WINDOW_CLASSIFIER, "window classifier", "celltwin train",
                            "celltwin train --data LP_FILE --out FILE [--model KIND]"),
    SERVICE: Kind(SERVICE, "service model", "celltwin service fit",
                  "celltwin service fit [--ir IR.npz] [--wheel WHEEL.npz] [--lp1 LP_FILE] --out FILE"),
}
"""Every kind of model file, by its ``kind`` value."""


class ModelFileError(UserError, ValueError):
    """A model file that cannot be used; the message names the file and the problem."""


class ModelFileMissing(ModelFileError):
    """No file at the path."""


class NotAModelFile(ModelFileError):
    """A file that is not a model archive: not a zip, a bare ``.npy``, an entry that is not a plain
    array, or an archive without model metadata."""


class ModelFileCorrupted(ModelFileError):
    """A model archive that is truncated or damaged: a broken zip, a bad CRC, unreadable metadata,
    or arrays and metadata that do not match their digest."""


class WrongModelKind(ModelFileError):
    """A file of another format, or a model file of another kind than the one asked for."""


class UnsupportedModelVersion(ModelFileError):
    """A format_version this code does not read."""


class ModelContentError(ModelFileError):
    """Arrays or metadata that do not fit the model they describe (raised by each kind's reader)."""


@dataclass(frozen=True)
class _Legacy:
    """A layout written before :data:`FORMAT`: its kind, the versions read, its arrays' checksum."""

    kind: str
    versions: tuple[int, ...]
    checksum: Callable[[Mapping[str, np.ndarray]], str]


def _window_model_checksum(arrays: Mapping[str, np.ndarray]) -> str:
    """``arrays_sha256`` of ``celltwin-window-model`` files: name|dtype.str|shape| then bytes, per array."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _service_model_checksum(arrays: Mapping[str, np.ndarray]) -> str:
    """``arrays_sha256`` of ``celltwin-service-model`` files: name, dtype name, shape, bytes, per array."""
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


LEGACY_FORMATS: dict[str, _Legacy] = {
    "celltwin-window-model": _Legacy(WINDOW_CLASSIFIER, (1, 2), _window_model_checksum),
    "celltwin-service-model": _Legacy(SERVICE, (1,), _service_model_checksum),
}
"""The layouts written before :data:`FORMAT`, still read. Their metadata was flat: the envelope
keys ``format``, ``format_version``, ``arrays_sha256`` (arrays only), ``package_version`` and
``extra`` beside the content's own keys."""

_LEGACY_ENVELOPE = ("format", "format_version", "arrays_sha256", "package_version", "extra")


@dataclass(frozen=True)
class ModelFile:
    """A model file, read and checked.

    Attributes:
        path: where it was read from.
        kind: its kind (a key of :data:`KINDS`).
        arrays: its named arrays (``__meta__`` not among them).
        content: the kind-specific metadata (for an older file, its flat metadata without the
            envelope keys).
        extra: the free metadata given when it was written.
        package_version: the celltwin version that wrote it.
        format: the ``format`` it was written in (:data:`FORMAT`, or a key of :data:`LEGACY_FORMATS`).
        format_version: the version of that format.
        meta: the metadata exactly as stored.
    """

    path: Path
    kind: str
    arrays: dict[str, np.ndarray]
    content: dict
    extra: dict
    package_version: str
    format: str
    format_version: int
    meta: dict = field(repr=False)


def package_version() -> str:
    """The installed celltwin version ("unknown" when it is not installed)."""
    try:
        return importlib_metadata.version("celltwin")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def _canonical(meta: Mapping) -> bytes:
    return json.dumps(meta, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False).encode()


def digest(arrays: Mapping[str, np.ndarray], meta: Mapping) -> str:
    """SHA-256 (hex) of a model file's arrays and metadata (its ``digest`` key left out).

    Per array, sorted by name: a length-prefixed JSON header ``[name, dtype.str, shape]`` and the
    length-prefixed C-order bytes; then the length-prefixed canonical JSON of the metadata.
    """
    h = hashlib.sha256()
    h.update(len(arrays).to_bytes(8, "little"))
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        head = json.dumps([name, a.dtype.str, list(a.shape)]).encode()
        h.update(len(head).to_bytes(8, "little"))
        h.update(head)
        h.update(a.nbytes.to_bytes(8, "little"))
        h.update(a.tobytes())
    body = _canonical({k: v for k, v in meta.items() if k != "digest"})
    h.update(len(body).to_bytes(8, "little"))
    h.update(body)
    return h.hexdigest()


def write(path: str | os.PathLike, kind: str, arrays: Mapping[str, np.ndarray], content: Mapping[str, Any],
          extra: Mapping[str, Any] | None = None) -> Path:
    """Write a model file of ``kind`` at ``path`` (exactly that name; folders made as needed),
    replacing any file there atomically; returns the path.

    Args:
        path: output file.
        kind: a key of :data:`KINDS`.
        arrays: the model's named arrays (plain numeric arrays; no name ``__meta__``).
        content: the kind-specific JSON-able metadata.
        extra: more JSON-able metadata (e.g. the training data's source).

    Raises ValueError for an unknown kind, a reserved array name, an object array or metadata
    that is not strict JSON (TypeError for a value JSON cannot hold); OSError when the file
    cannot be written. On any of them the previous file at ``path`` stays as it was.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown model file kind {kind!r}; kinds: {', '.join(KINDS)}")
    arrays = {name: np.asarray(value) for name, value in arrays.items()}
    if META in arrays:
        raise ValueError(f"array name {META!r} is reserved")
    meta: dict[str, Any] = {"format": FORMAT, "format_version": FORMAT_VERSION, "kind": kind,
                            "package_version": package_version(), "content": dict(content),
                            "extra": dict(extra or {})}
    meta = json.loads(_canonical(meta))  # as a reader will see it: tuples as lists, keys as strings
    meta["digest"] = digest(arrays, meta)
    blob = np.frombuffer(json.dumps(meta, indent=1, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, allow_pickle=False, **{META: blob}, **arrays)
    return _replace(Path(path), buffer.getvalue())


def _replace(path: Path, data: bytes) -> Path:
    """Put ``data`` at ``path`` through a synced temporary file beside it and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def _expected(kind: str | None) -> str:
    return KINDS[kind].noun if kind in KINDS else "model"


def _refit(kind: str | None) -> str:
    if kind in KINDS:
        return f"; refit it: {KINDS[kind].refit}"
    return "; refit it: " + " or ".join(k.refit for k in KINDS.values())


def _read_arrays(path: Path, kind: str | None) -> dict[str, np.ndarray]:
    """Every array of the archive at ``path``, each entry read in full (so every CRC is checked)."""
    unreadable = f"{path}: not a readable {_expected(kind)} archive"
    if not path.exists():
        raise ModelFileMissing(f"{path}: no such model file")
    if path.is_dir():
        raise NotAModelFile(f"{path}: a folder, not a model file")
    try:
        with open(path, "rb") as f:
            head = f.read(6)
    except OSError as exc:
        raise ModelFileError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if not head:
        raise ModelFileCorrupted(f"{unreadable}: an empty file (truncated){_refit(kind)}")
    if head.startswith(b"\x93NUMPY"):
        raise NotAModelFile(f"{path}: not a model archive (a bare .npy array, expected a .npz archive)")
    if not head.startswith(b"PK"):
        raise NotAModelFile(f"{path}: not a model archive (not a zip file; a model file is a .npz archive)")
    arrays: dict[str, np.ndarray] = {}
    entry = None
    try:
        with zipfile.ZipFile(path) as archive:
            for info in archive.infolist():
                entry = info.filename
                if not entry.endswith(".npy"):
                    raise NotAModelFile(f"{path}: not a model archive (entry {entry!r} is not a .npy array)")
                with archive.open(info) as member:
                    value = np.lib.format.read_array(member, allow_pickle=False)
                    if member.read(1):
                        raise ValueError("bytes after the array")
                arrays[entry[: -len(".npy")]] = value
    except ModelFileError:
        raise
    except zipfile.BadZipFile as exc:
        problem = (f"corrupted (entry {entry!r}: {exc})" if entry is not None else
                   f"truncated or corrupted (its zip directory is missing or damaged: {exc})")
        raise ModelFileCorrupted(f"{unreadable}: {problem}{_refit(kind)}") from None
    except (zlib.error, EOFError, OSError, zipfile.LargeZipFile) as exc:
        raise ModelFileCorrupted(f"{unreadable}: corrupted (entry {entry!r}: {exc}){_refit(kind)}") from None
    except ValueError as exc:  # an object (pickled) array, or a malformed .npy header
        raise NotAModelFile(f"{unreadable}: entry {entry!r} is not a plain array ({exc})") from None
    return arrays


def _metadata(path: Path, arrays: dict[str, np.ndarray], kind: str | None) -> dict:
    raw = arrays.pop(META, None)
    if raw is None:
        raise NotAModelFile(f"{path}: missing metadata (no {META!r} entry); not a {FORMAT} file")
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise NotAModelFile(f"{path}: metadata must be a 1-D uint8 array of JSON bytes, got {raw.dtype} {raw.shape}")
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileCorrupted(f"{path}: metadata is not valid JSON ({exc}){_refit(kind)}") from None
    if not isinstance(meta, dict):
        raise NotAModelFile(f"{path}: metadata must be a JSON object, got {type(meta).__name__}")
    return meta


def _reads() -> str:
    older = ", ".join(f"{name} {', '.join(map(str, legacy.versions))}" for name, legacy in LEGACY_FORMATS.items())
    return f"this version reads {FORMAT} {FORMAT_VERSION}, and the older {older}"


def _check_kind(path: Path, got: str, kind: str | None) -> None:
    if kind is None or got == kind:
        return
    have, want = KINDS[got], KINDS[kind]
    raise WrongModelKind(f"{path}: wrong kind of model file: a {have.noun} (written by `{have.written_by}`), "
                         f"expected a {want.noun} (written by `{want.written_by}`)")


def read(path: str | os.PathLike, kind: str | None = None) -> ModelFile:
    """The model file at ``path``, checked; ``kind`` (a key of :data:`KINDS`) is the kind expected,
    None for any. Raises a :class:`ModelFileError` subclass naming the file and the problem."""
    if kind is not None and kind not in KINDS:
        raise ValueError(f"unknown model file kind {kind!r}; kinds: {', '.join(KINDS)}")
    path = Path(path)
    arrays = _read_arrays(path, kind)
    meta = _metadata(path, arrays, kind)
    fmt, version = meta.get("format"), meta.get("format_version")
    if fmt in LEGACY_FORMATS:
        return _read_legacy(path, arrays, meta, kind)
    if fmt != FORMAT:
        raise WrongModelKind(f"{path}: wrong kind of file: format is {fmt!r}, expected {FORMAT!r}")
    got = meta.get("kind")
    if version != FORMAT_VERSION:
        refit = _refit(got if got in KINDS else kind)
        raise UnsupportedModelVersion(f"{path}: {FORMAT} format_version {version!r} is not supported ({_reads()}){refit}")
    for key, types in (("kind", str), ("digest", str), ("package_version", str), ("content", dict), ("extra", dict)):
        if not isinstance(meta.get(key), types):
            raise NotAModelFile(f"{path}: metadata lacks the key {key!r} (or it is not a {types.__name__})")
    if got not in KINDS:
        raise WrongModelKind(f"{path}: unknown kind of model file {got!r} (kinds: {', '.join(KINDS)})")
    _check_kind(path, got, kind)
    try:
        expected = digest(arrays, meta)
    except ValueError as exc:  # metadata that canonical JSON refuses (NaN, infinity)
        raise ModelFileCorrupted(f"{path}: metadata is not strict JSON ({exc}){_refit(got)}") from None
    if expected != meta["digest"]:
        raise ModelFileCorrupted(f"{path}: checksum mismatch: the arrays or the metadata were modified or "
                                 f"corrupted{_refit(got)}")
    return ModelFile(path, got, arrays, meta["content"], meta["extra"], meta["package_version"], fmt, version, meta)


def _read_legacy(path: Path, arrays: dict[str, np.ndarray], meta: dict, kind: str | None) -> ModelFile:
    fmt, version = meta["format"], meta.get("format_version")
    legacy = LEGACY_FORMATS[fmt]
    _check_kind(path, legacy.kind, kind)
    if version not in legacy.versions:
        raise UnsupportedModelVersion(f"{path}: {fmt} format_version {version!r} is not supported "
                                      f"({_reads()}){_refit(legacy.kind)}")
    if not isinstance(meta.get("arrays_sha256"), str):
        raise NotAModelFile(f"{path}: metadata lacks the key 'arrays_sha256'")
    if legacy.checksum(arrays) != meta["arrays_sha256"]:
        raise ModelFileCorrupted(f"{path}: checksum mismatch: the arrays were modified or corrupted{_refit(legacy.kind)}")
    content = {k: v for k, v in meta.items() if k not in _LEGACY_ENVELOPE}
    extra = meta.get("extra")
    return ModelFile(path, legacy.kind, arrays, content, dict(extra) if isinstance(extra, dict) else {},
                     str(meta.get("package_version", "unknown")), fmt, version, meta)
