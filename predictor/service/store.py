"""Service model files: what the service learned, as plain arrays plus JSON metadata.

A service model file is a NumPy ``.npz`` archive written and read with ``allow_pickle=False``
(loading never unpickles an object), the layout of :mod:`predictor.modelio`:

* every detector's named arrays under its stream's prefix (``agv/ir.net.w1``,
  ``agv/ir.ring_coef``, ``agv/ir.threshold``...), and the grasp classifier's arrays, if any,
  under ``grasp/``;
* ``__meta__``: the UTF-8 bytes (uint8 array) of a JSON object::

    {"format": "celltwin-service-model", "format_version": 1, "streams": [...],
     "settings": {...}, "grasp": null | {"meta": {...the classifier's metadata...}},
     "arrays_sha256": "...", "package_version": "...", "extra": {...}}

``arrays_sha256`` covers every array's name, dtype, shape and bytes. Anything wrong with a file
(missing, not an archive, truncated, corrupted, missing or malformed metadata, another format
or a version this code does not read, arrays that do not fit) raises :class:`ServiceModelError`
naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from collections.abc import Mapping
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np

from predictor.service.core import PredictorService, ServiceSettings
from predictor.service.verdict import ServiceError

__all__ = ["FORMAT", "FORMAT_VERSION", "ServiceModelError", "load_service", "save_service"]

FORMAT = "celltwin-service-model"
FORMAT_VERSION = 1


class ServiceModelError(ServiceError):
    """A service model file that cannot be used; the message names the file and the problem."""


def _digest(arrays: Mapping[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(name.encode())
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _version() -> str:
    try:
        return importlib_metadata.version("celltwin")
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def save_service(service: PredictorService, path: str | os.PathLike, extra: Mapping[str, Any] | None = None) -> Path:
    """Write ``service``'s learned state to ``path``; returns the path."""
    arrays: dict[str, np.ndarray] = {}
    for name in service.streams:
        arrays.update(service.watcher(name).state(f"{name}."))
    grasp = None
    if service.classifier is not None:
        c_arrays, c_meta = service.classifier.state()
        arrays.update({f"grasp/{k}": np.asarray(v) for k, v in c_arrays.items()})
        grasp = {"meta": c_meta}
    settings = service.settings.model_dump(mode="json")
    settings.pop("model", None)
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "streams": list(service.streams),
            "settings": settings, "grasp": grasp, "arrays_sha256": _digest(arrays),
            "package_version": _version(), "extra": dict(extra or {})}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    buf = io.BytesIO()
    np.savez_compressed(buf, __meta__=np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8), **arrays)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(buf.getvalue())
    os.replace(tmp, path)
    return path


def load_npz(path: str | os.PathLike, error: type[Exception], what: str) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive at ``path`` (no pickles), or ``error`` naming the file:
    missing, or not a readable ``what``."""
    where = str(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise error(f"{where}: no such file") from None
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise error(f"{where}: not a readable {what} ({type(exc).__name__}: {exc})") from None


def read_service_file(path: str | os.PathLike) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)`` of a service model file, checked (ServiceModelError otherwise)."""
    where = str(path)
    arrays = load_npz(path, ServiceModelError, "service model archive")
    raw = arrays.pop("__meta__", None)
    if raw is None:
        raise ServiceModelError(f"{where}: no __meta__ entry (not a service model file)")
    try:
        meta = json.loads(np.asarray(raw, dtype=np.uint8).tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
        raise ServiceModelError(f"{where}: __meta__: not valid JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        got = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ServiceModelError(f"{where}: __meta__.format: expected {FORMAT!r}, got {got!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ServiceModelError(f"{where}: __meta__.format_version: {meta.get('format_version')!r} is not read by "
                                f"this version (reads {FORMAT_VERSION})")
    if _digest(arrays) != meta.get("arrays_sha256"):
        raise ServiceModelError(f"{where}: arrays_sha256: the arrays do not match their checksum (the file is corrupted)")
    return arrays, meta


def load_service(path: str | os.PathLike, settings: ServiceSettings | Mapping[str, Any] | None = None) -> PredictorService:
    """A service with the state of the file at ``path``. ``settings`` (a mission's params) win
    over the file's, except the streams, which come from the file."""
    arrays, meta = read_service_file(path)
    where = str(path)
    try:
        base = ServiceSettings.model_validate(meta.get("settings", {}))
        if settings is not None:
            given = settings if isinstance(settings, ServiceSettings) else ServiceSettings.model_validate(dict(settings))
            base = base.model_copy(update={k: getattr(given, k) for k in given.model_fields_set if k != "streams"})
        base = base.model_copy(update={"streams": tuple(meta["streams"]), "model": str(path)})
    except (ValueError, KeyError, TypeError) as exc:
        raise ServiceModelError(f"{where}: __meta__.settings: {exc}") from None
    service = PredictorService(base)
    for name in service.streams:
        try:
            service.watcher(name).load(arrays, f"{name}.")
        except KeyError as exc:
            raise ServiceModelError(f"{where}: missing array {exc.args[0]!r}") from None
        except ValueError as exc:
            raise ServiceModelError(f"{where}: {exc}") from None
    grasp = meta.get("grasp")
    if grasp is not None:
        # deferred: the window classifiers import torch, which a service without one does not need
        from predictor.window import StateError, from_state

        c_arrays = {k[len("grasp/"):]: v for k, v in arrays.items() if k.startswith("grasp/")}
        try:
            service.set_classifier(from_state(c_arrays, grasp["meta"]))
        except (StateError, KeyError, TypeError, ValueError) as exc:
            raise ServiceModelError(f"{where}: grasp classifier: {exc}") from None
    return service
