"""Trained window classifiers in model files (:mod:`predictor.modelfile`, kind ``window_classifier``).

A window classifier's file holds what its :meth:`~predictor.window.WindowClassifier.state`
gives, whatever its kind: its named arrays (e.g. ``input_center``, ``net0.layers.0.weight``,
``node_threshold``, ``ridge_coef``; an ensemble's member i under ``m<i>/``), and as the
metadata's ``content``::

    {"kind": "features_mlp", "classes": [...], "settings": {...}, "seed": 0, "n_in": 56,
     "window": 15, "channels": [...], "features": {...}, "members": [...],   # ensembles only
     "data_sha256": "..."}

beside the envelope every model file has (format, format_version, kind ``window_classifier``,
package_version, digest, extra). Files of the layout before that format
(``celltwin-window-model`` format_version 2, and version 1 through :mod:`predictor.modelio_v1`)
are read too. Anything wrong with a file raises a :class:`ModelFormatError` (the
:class:`~predictor.modelfile.ModelFileError` of every model file, under its former name here)
naming the file and the problem; arrays that do not fit the architecture, a model kind this
version does not know or malformed settings raise its :class:`~predictor.modelfile.ModelContentError`.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from predictor import modelfile, modelio_v1
from predictor.modelfile import ModelContentError, ModelFileError
from predictor.window import StateError, WindowClassifier, from_state

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "KIND",
    "ModelFormatError",
    "data_sha256",
    "load_model",
    "read_metadata",
    "save_model",
]

FORMAT = modelfile.FORMAT
"""The ``format`` value every model file's metadata carries."""

FORMAT_VERSION = modelfile.FORMAT_VERSION
"""Version of the model-file layout written."""

KIND = modelfile.WINDOW_CLASSIFIER
"""The ``kind`` of a window classifier's file."""

ModelFormatError = ModelFileError
"""A model file that cannot be used (the name this module has always raised)."""

_V1 = ("celltwin-window-model", 1)


def data_sha256(windows: np.ndarray, labels: Sequence[str]) -> str:
    """SHA-256 of a training set: the int64 windows' bytes and shape, then the labels, newline-joined."""
    digest = hashlib.sha256()
    arr = np.ascontiguousarray(np.asarray(windows, dtype=np.int64))
    digest.update(repr(arr.shape).encode())
    digest.update(arr.tobytes())
    digest.update("\n".join(labels).encode("utf-8"))
    return digest.hexdigest()


def save_model(
    path: str | os.PathLike, model: WindowClassifier, data_hash: str | None = None, extra: Mapping | None = None
) -> Path:
    """Write a trained ``model`` of any kind to ``path`` (exactly that name; no suffix is added),
    replacing any file there atomically.

    Args:
        path: output file.
        model: a trained :class:`~predictor.window.WindowClassifier`.
        data_hash: :func:`data_sha256` of the training set, recorded in the metadata.
        extra: more JSON-able metadata (e.g. the training data's source), stored under ``extra``.
    """
    if not model.classes:
        raise ValueError(f"cannot save an untrained {model.kind} model")
    arrays, content = model.state()
    return modelfile.write(path, KIND, arrays, {**content, "data_sha256": data_hash}, extra)


def load_model(path: str | os.PathLike) -> WindowClassifier:
    """Read a window classifier written by :func:`save_model` (any kind, any layout read);
    raises :class:`ModelFormatError` on any problem."""
    file = modelfile.read(path, KIND)
    arrays, content = file.arrays, file.content
    for key in ("kind", "classes"):
        if key not in content:
            raise ModelContentError(f"{file.path}: metadata lacks the key {key!r}")
    if (file.format, file.format_version) == _V1:
        try:
            arrays, content = modelio_v1.upgrade(arrays, content)
        except modelio_v1.UpgradeError as exc:
            raise ModelContentError(f"{file.path}: {exc}") from None
    try:
        model = from_state(arrays, content)
    except StateError as exc:
        raise ModelContentError(f"{file.path}: {exc}") from None
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:  # a value no check above foresaw
        raise ModelContentError(f"{file.path}: metadata or arrays do not fit a {content['kind']} model: {exc!r}") from None
    if list(model.classes) != list(content["classes"]):
        raise ModelContentError(f"{file.path}: classes {list(model.classes)} differ from the metadata's {content['classes']}")
    return model


def read_metadata(path: str | os.PathLike) -> dict:
    """The metadata of a window classifier's file as stored (checked as :func:`load_model` does,
    weights not built); its kind-specific part is ``["content"]`` (for an older file, the flat
    metadata itself)."""
    return modelfile.read(path, KIND).meta
