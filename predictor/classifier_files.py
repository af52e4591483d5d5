"""Train a grasp classifier from an LP file and predict with a saved one (what ``celltwin train``
and ``celltwin predict`` call).

Works with any file in the UCI LP format: the real UCI files or twin-generated ones.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from predictor.datasets import DatasetError, LP_CLASSES, problem_files, read_lp, resolve_data_path
from predictor.modelio import data_sha256, load_model, read_metadata, save_model
from predictor.window import build_named, model_names

__all__ = ["MODEL_KINDS", "Prediction", "TrainSummary", "model_problem", "predict_file", "train_file"]

MODEL_KINDS: tuple[str, ...] = model_names()
"""Names accepted by :func:`train_file`: the window model kinds and the named ensembles
(:data:`predictor.window.ENSEMBLES`, e.g. ``rocket_extra_trees``, the most accurate on LP1)."""


@dataclass(frozen=True)
class TrainSummary:
    """What :func:`train_file` did.

    Attributes:
        kind: model kind trained.
        out: the saved model file.
        n_instances: training windows.
        classes: class names, in the model's output order.
        train_accuracy: accuracy on the training set itself (not an estimate of test accuracy).
    """

    kind: str
    out: Path
    n_instances: int
    classes: tuple[str, ...]
    train_accuracy: float


@dataclass(frozen=True)
class Prediction:
    """Per-instance predictions of a saved model on an LP file.

    Attributes:
        true: class name of each instance as written in the file.
        predicted: predicted class name of each instance.
        confidence: probability of the predicted class, per instance.
        known: whether each instance's true class is one the model knows.
    """

    true: tuple[str, ...]
    predicted: tuple[str, ...]
    confidence: np.ndarray
    known: np.ndarray

    @property
    def accuracy(self) -> float | None:
        """Fraction correct over instances whose class the model knows; None if there are none."""
        if not self.known.any():
            return None
        hits = [t == p for t, p, k in zip(self.true, self.predicted, self.known) if k]
        return float(np.mean(hits))

    def lines(self) -> list[str]:
        """One line per instance and a closing accuracy line, for printing."""
        out = [f"{'#':>4}  {'true':<20} {'predicted':<20} {'p':>5}"]
        for i, (t, p, c, k) in enumerate(zip(self.true, self.predicted, self.confidence, self.known)):
            mark = "" if not k else ("ok" if t == p else "WRONG")
            out.append(f"{i:>4}  {t:<20} {p:<20} {c:5.3f} {mark}")
        n_known = int(self.known.sum())
        if self.accuracy is None:
            out.append("accuracy: n/a (no instance has a class the model knows)")
        else:
            hits = round(self.accuracy * n_known)
            out.append(f"accuracy: {100 * self.accuracy:.2f}% ({hits}/{n_known})")
        if n_known < len(self.true):
            unknown = sorted(set(t for t, k in zip(self.true, self.known) if not k))
            out.append(f"excluded from accuracy: {len(self.true) - n_known} instances of classes unknown to the model: {', '.join(unknown)}")
        return out


def train_file(data: str | os.PathLike, out: str | os.PathLike, kind: str = "features_mlp", seed: int = 0) -> TrainSummary:
    """Train a ``kind`` classifier on every instance of the LP file ``data``; save it to ``out``.

    Raises DatasetError for a malformed file or one with a single class, ValueError for an
    unknown kind. Sets torch to one thread (training these small models gains nothing from more,
    and the machine may be shared).
    """
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; choose one of {', '.join(MODEL_KINDS)}")
    dataset = read_lp(data)
    if len(dataset.classes) < 2:
        raise DatasetError(f"{data}: needs at least two classes to train a classifier, found {list(dataset.classes)}")
    torch.set_num_threads(1)
    model = build_named(kind, seed=seed)
    model.fit(dataset.windows, dataset.y, dataset.classes)
    train_accuracy = float(np.mean(model.predict(dataset.windows) == dataset.y))
    path = save_model(
        out,
        model,
        data_hash=data_sha256(dataset.windows, dataset.labels),
        extra={"training_data": Path(data).name, "n_instances": len(dataset)},
    )
    return TrainSummary(kind, path, len(dataset), dataset.classes, train_accuracy)


TRAINED_ON = (re.compile(r"(lp[1-5]\.data)"), re.compile(r"twin LP([1-5]) only"))
"""A model's ``training_data`` that names its problem: a UCI file (``celltwin train``) or the twin's
data of one problem (``celltwin grasp-model``)."""


def model_problem(model_path: str | os.PathLike) -> str | None:
    """The UCI file of the problem a saved model says it is of (its metadata's ``problem``, or
    the UCI file or twin problem it was trained on), or None where it says nothing."""
    extra = read_metadata(model_path).get("extra")
    if not isinstance(extra, dict):
        return None
    if isinstance(extra.get("problem"), int) and f"lp{extra['problem']}.data" in LP_CLASSES:
        return f"lp{extra['problem']}.data"
    trained = str(extra.get("training_data", ""))
    if match := TRAINED_ON[0].fullmatch(trained):
        return match[1]
    if match := TRAINED_ON[1].fullmatch(trained):
        return f"lp{match[1]}.data"
    return None


def predict_file(model_path: str | os.PathLike, data: str | os.PathLike | None) -> Prediction:
    """Predict every instance of the LP file ``data`` with the saved model at ``model_path``.

    ``data`` a folder (or None: ``$CELLTWIN_UCI_DATA``): the UCI file of the model's problem, as
    its metadata says it (:func:`model_problem`) or else as its classes tell (``lp1.data`` where
    they fit several). Raises ModelFormatError for an unusable model file, DatasetError for a
    malformed data file or one of another problem than the model's (a file's problem: its name
    where it is a UCI file's and its classes fit it, else its classes; :func:`problem_files`).
    """
    model = load_model(model_path)
    problems = problem_files(model.classes, model_problem(model_path))
    data = resolve_data_path(data, problems[0] if problems else "lp1.data", option="--data")
    dataset = read_lp(data)
    theirs = problem_files(dataset.classes, Path(data).name)
    if problems and theirs and not set(problems) & set(theirs):
        raise DatasetError(
            f"{data}: its classes ({', '.join(dataset.classes)}) are those of {' or '.join(theirs)}, and the model "
            f"{model_path} is one of {' or '.join(problems)} ({', '.join(model.classes)}); classify it with a "
            f"model trained on the same problem (celltwin train --data {theirs[0]})")
    proba = model.predict_proba(dataset.windows)
    index = proba.argmax(axis=1)
    predicted = tuple(model.classes[i] for i in index)
    known = np.array([label in model.classes for label in dataset.labels])
    return Prediction(dataset.labels, predicted, proba[np.arange(len(index)), index], known)
