"""Service model files: what the service learned, in a model file (:mod:`predictor.modelfile`,
kind ``service``).

A service model file holds every detector's named arrays under its stream's prefix
(``agv/ir.net.w1``, ``agv/ir.ring_coef``, ``agv/ir.threshold``...) and the grasp classifier's
arrays, if any, under ``grasp/``; its metadata's ``content`` is::

    {"streams": [...], "settings": {...}, "grasp": null | {"meta": {...the classifier's metadata...}}}

beside the envelope every model file has (format, format_version, kind ``service``,
package_version, digest, extra). Files of the layout before that format
(``celltwin-service-model`` format_version 1) are read too. Anything wrong with a file raises a
:class:`ServiceModelError` (the :class:`~predictor.modelfile.ModelFileError` of every model file,
under its former name here) naming the file and the problem.
"""

from __future__ import annotations

import os
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from predictor import modelfile
from predictor.bundled import DEFAULT_PROBLEM_MODELS, DEFAULT_SERVICE_MODEL
from predictor.modelfile import ModelFileError
from common.streams import stream as catalogue_stream
from predictor.service.core import PredictorService, ServiceSettings
from predictor.service.grasp_problems import PROBLEM_CLASSES, Deferred

__all__ = ["DEFAULT", "FORMAT", "FORMAT_VERSION", "KIND", "ServiceModelError", "is_default", "is_warm_start", "load_problem_model",
           "load_service", "model_path", "problem_of", "read_service_file", "save_service", "with_grasp_classifier"]

FORMAT = modelfile.FORMAT
FORMAT_VERSION = modelfile.FORMAT_VERSION
KIND = modelfile.SERVICE
"""The ``kind`` of a service model file."""

ServiceModelError = ModelFileError
"""A service model file that cannot be used (the name this module has always raised)."""


def save_service(service: PredictorService, path: str | os.PathLike, extra: Mapping[str, Any] | None = None) -> Path:
    """Write ``service``'s learned state to ``path``, replacing any file there atomically; returns the path."""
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
    content = {"streams": list(service.streams), "settings": settings, "grasp": grasp}
    return modelfile.write(path, KIND, arrays, content, extra)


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
    """``(arrays, content)`` of a service model file, checked (ServiceModelError otherwise)."""
    file = modelfile.read(path, KIND)
    return file.arrays, file.content


DEFAULT = "default"
"""The name of the shipped default service model (:data:`predictor.bundled.DEFAULT_SERVICE_MODEL`)."""


def model_path(name: str | os.PathLike) -> Path:
    """The file a ``model`` setting names: ``default`` is the shipped default model."""
    return DEFAULT_SERVICE_MODEL if str(name) == DEFAULT else Path(name)


def is_default(name: str | os.PathLike) -> bool:
    """Whether ``name`` is the shipped default model (by its name or its file)."""
    return str(name) == DEFAULT or Path(name).resolve() == DEFAULT_SERVICE_MODEL.resolve()


def is_warm_start(extra: Mapping[str, Any]) -> bool:
    """Whether a service file's free metadata says ``celltwin service-model`` built it (it holds
    the recipe): learned arrays for the default rule, as the shipped default model, wherever the
    file lies."""
    return "recipe" in extra


def _watcher_kind(settings: ServiceSettings, stream: str) -> str:
    return settings.watchers.get(stream, catalogue_stream(stream).watcher)


def load_service(path: str | os.PathLike, settings: ServiceSettings | Mapping[str, Any] | None = None) -> PredictorService:
    """A service with the state of the model ``path`` names (a file, or ``default``).

    A file fitted for a cell (``celltwin service fit``): ``settings`` (a mission's params) win over
    the file's, except the streams, which come from the file. The shipped default model
    (``default``, :func:`is_default`), or a file built by its recipe (``celltwin service-model``,
    :func:`is_warm_start`): the file gives learned arrays only; the streams and every setting are
    ``settings``' (the code's defaults where not given), and each watched stream the file holds,
    with the same watcher, starts from the file's arrays (the others start cold)."""
    file = model_path(path)
    read = modelfile.read(file, KIND)
    arrays, meta = read.arrays, read.content
    default = is_default(path) or is_warm_start(read.extra)
    where = str(file)
    try:
        stored = ServiceSettings.model_validate(meta.get("settings", {}))
        given = None
        if settings is not None:
            given = settings if isinstance(settings, ServiceSettings) else ServiceSettings.model_validate(dict(settings))
        if default:
            base = (given or ServiceSettings()).model_copy(update={"model": DEFAULT if is_default(path) else str(path)})
        else:
            base = stored
            if given is not None:
                base = base.model_copy(update={k: getattr(given, k) for k in given.model_fields_set if k != "streams"})
            base = base.model_copy(update={"streams": tuple(meta["streams"]), "model": str(path)})
        held = set(meta["streams"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ServiceModelError(f"{where}: __meta__.settings: {exc}") from None
    service = PredictorService(base)
    for name in service.streams:
        if default and (name not in held or _watcher_kind(base, name) != _watcher_kind(stored, name)):
            continue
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


def problem_of(meta: Mapping[str, Any]) -> int | None:
    """The UCI problem a window classifier's file was fitted for, from its metadata: its
    ``extra.problem`` (the files of ``celltwin grasp-model --problem N``), else the training
    data it names (``lp4.data``, ``twin LP1 only``); None when it says neither."""
    extra = meta.get("extra") or {}
    if isinstance(extra.get("problem"), int):
        return extra["problem"]
    found = re.fullmatch(r"(?:twin )?lp([1-5])(?:\.data| only)", str(extra.get("training_data", "")), re.IGNORECASE)
    return int(found.group(1)) if found else None


def load_problem_model(path: str | os.PathLike, problem: int, setting: str):
    """The window classifier of the file at ``path`` for problem ``problem``; a
    :class:`ServiceModelError` starting with ``setting`` and naming the file when it cannot be
    read or is another problem's: its metadata names another problem, or it knows a class the
    problem has not."""
    # deferred: the window classifiers' file reader, which a service without one does not need
    from predictor.modelio import load_model, read_metadata

    try:
        meta = read_metadata(path)
        fitted = problem_of(meta)
        classes = list(meta.get("content", {}).get("classes", meta.get("classes", [])))
        foreign = [c for c in classes if c not in PROBLEM_CLASSES[problem]]
        if (fitted is not None and fitted != problem) or foreign:
            which = f"problem {fitted}'s" if fitted is not None else "another problem's"
            raise ServiceModelError(f"{path}: {which} window classifier (classes {', '.join(classes)}), not problem "
                                    f"{problem}'s (classes {', '.join(PROBLEM_CLASSES[problem])})")
        return load_model(path)
    except ModelFileError as exc:
        raise ServiceModelError(f"{setting}: {exc}") from None


def with_grasp_classifier(service: PredictorService) -> PredictorService:
    """``service`` with the window classifiers its settings name, where it watches one stream
    that classifies windows; returns it. Problem 1's (``grasp_model``), unless its model file
    held one, is read now; each other problem the watcher classifies (``problem_models``,
    ``default`` where not named) is read when a phase first names it, and a file the mission
    names is checked now (:func:`load_problem_model`). ``default`` is the twin-trained forest
    shipped for the problem (:data:`predictor.bundled.DEFAULT_PROBLEM_MODELS`)."""
    if len(service.window_streams) != 1:
        return service
    settings = service.settings
    name = settings.grasp_model
    if name is not None and service.classifier is None:
        path = DEFAULT_PROBLEM_MODELS[1] if name == DEFAULT else Path(name)
        service.set_classifier(load_problem_model(path, 1, "predictor.params.grasp_model"))
    for problem in service.watcher(service.window_streams[0]).problems:
        name = settings.problem_models.get(problem, DEFAULT)
        if problem == 1 or name is None:
            continue
        path = DEFAULT_PROBLEM_MODELS[problem] if name == DEFAULT else Path(name)
        setting = f"predictor.params.problem_models.{problem}"
        if name != DEFAULT:
            load_problem_model(path, problem, setting)  # refused now rather than mid-run
        service.set_classifier(Deferred(lambda p=path, n=problem, s=setting: load_problem_model(p, n, s), str(path)),
                               problem=problem)
    return service
