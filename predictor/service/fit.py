"""Warm starts: the service's detectors fitted from datasets before the cell runs.

* IR (:func:`fit_ir`): readings of the ring with the per-value ground truth, in episodes, are
  replayed through the service exactly as the cell would give them (observe, then learn: the
  features are the ones the hot path computes, including the detector's own recent flags), for
  ``passes`` passes, then the classifier takes a long training step.
* Wheel commands (:func:`fit_wheel`): observed and desired commands with the ground truth set
  the fallback's Kalman gate for ``false_alarm`` per clean value when no desired command is
  shared.
* Grasps (:func:`fit_grasp`): a window classifier (any :mod:`predictor.window` kind, the
  ``rocket_extra_trees`` ensemble by default) on LP windows.

A dataset file is an ``.npz`` archive (read with ``allow_pickle=False``): for IR, ``observed``
(n, 8) counts, ``failed`` (n, 8) bool, optional ``episode`` (n,) int; for wheel commands,
``observed`` (n, 2), ``desired`` (n, 2), ``failed`` (n, 2), optional ``episode``; for grasps,
an LP file in the UCI format.
"""

from __future__ import annotations

import os

import numpy as np

from common.streams import IR, WHEEL_CMD
from predictor.service.core import PredictorService
from predictor.service.store import load_npz
from predictor.service.verdict import ServiceError

__all__ = ["fit_grasp", "fit_ir", "fit_wheel", "read_dataset"]


def read_dataset(path: str | os.PathLike, keys: tuple[str, ...], width: int) -> dict[str, np.ndarray]:
    """The named arrays of a dataset archive, checked (ServiceError naming file and key otherwise)."""
    where = str(path)
    data = load_npz(path, ServiceError, ".npz dataset")
    n = None
    for key in keys:
        if key not in data:
            raise ServiceError(f"{where}: missing array {key!r} (has: {', '.join(sorted(data)) or 'none'})")
        a = data[key]
        if a.ndim != 2 or a.shape[1] != width:
            raise ServiceError(f"{where}: {key}: expected shape (n, {width}), got {a.shape}")
        if n is not None and len(a) != n:
            raise ServiceError(f"{where}: {key}: {len(a)} rows, but {keys[0]} has {n}")
        n = len(a)
    if "episode" in data and data["episode"].shape != (n,):
        raise ServiceError(f"{where}: episode: expected shape ({n},), got {data['episode'].shape}")
    return data


def _episodes(n: int, episode: np.ndarray | None) -> list[np.ndarray]:
    if episode is None:
        return [np.arange(n)]
    cuts = np.flatnonzero(np.diff(episode) != 0) + 1
    return np.split(np.arange(n), cuts)


def fit_ir(service: PredictorService, observed: np.ndarray, failed: np.ndarray, episode: np.ndarray | None = None,
           passes: int = 2, final_steps: int = 1500, batch: int = 16384) -> dict:
    """Replay IR readings with their ground truth through ``service`` (observe, then learn), then
    train the classifier on every sensor value of the last pass (not only the learning buffer's
    most recent ones): ``final_steps`` Adam steps in rounds of 25, each on a new random batch of
    ``batch`` rows.

    Returns what was fitted: ``readings``, ``episodes``, ``passes``, ``values`` (sensor values of
    the last pass with features, the training rows) and ``failed`` among them, ``threshold``; and
    the classifier's ``recall`` and ``false_alarm`` (per clean value) on those rows at that
    threshold, or ``fitted`` (``"no: ..."``, why) when there were too few to train on."""
    watcher = service.watcher(IR.name)
    observed, failed = np.asarray(observed, dtype=float), np.asarray(failed, dtype=bool)
    period = round(IR.period_ms * 1e6)
    for last in [False] * (passes - 1) + [True]:
        rows_x, rows_y = [], []
        for rows in _episodes(len(observed), episode):
            watcher.reset_history()
            for k, i in enumerate(rows):
                service.observe(IR.name, k * period, observed[i])
                if last and watcher.last_x is not None:
                    rows_x.append(watcher.last_x)
                    rows_y.append(failed[i])
                service.learn(IR.name, k * period, failed[i])
        if not last:
            watcher.step(steps=max(final_steps // 2, 1))
    learner = watcher.learner
    learner.fit_ring()
    x = np.concatenate(rows_x) if rows_x else np.zeros((0, 0))
    y = np.concatenate(rows_y).astype(float) if rows_y else np.zeros(0)
    if rows_x:
        learner.train_on(x, y, steps=25, rounds=max(final_steps // 25, 1), batch=batch)
    out = {"readings": len(observed), "episodes": len(_episodes(len(observed), episode)), "passes": passes,
           "values": len(y), "failed": int(y.sum()), "threshold": learner.threshold}
    if not learner.net.trained:
        out["fitted"] = (f"no: {len(y)} sensor values with features, {int(y.sum())} of them failed; the classifier "
                         "needs at least 400, with at least 20 failed and one clean")
        return out
    flagged = learner.net.proba(x) >= learner.threshold
    failed = y > 0.5
    out["recall"] = float(flagged[failed].mean())
    out["false_alarm"] = float(flagged[~failed].mean())
    return out


def fit_wheel(service: PredictorService, observed: np.ndarray, failed: np.ndarray, episode: np.ndarray | None = None,
              false_alarm: float = 0.001) -> dict:
    """Set the wheel fallback's gate (no desired command shared) for ``false_alarm`` per clean value.

    Only for a fallback on the command alone: when the service watches the encoders too, the
    fallback gates the command plus the controller's counts term, which a dataset of commands
    alone cannot show; its gate stays the settings' ``wheel_gate``.

    Returns ``commands`` and ``gate``; with ``values`` (the clean values the gate was set on) and
    ``false_alarm`` when fitted, else ``fitted`` (``"no: ..."``, why)."""
    watcher = service.watcher(WHEEL_CMD.name)
    if watcher.feedback_gain > 0:
        return {"commands": len(observed), "gate": watcher.gate,
                "fitted": "no: the service watches the encoders too, so the fallback gates the command plus the "
                          "counts term, which this dataset does not hold"}
    observed, failed = np.asarray(observed, dtype=float), np.asarray(failed, dtype=bool)
    ratios = []
    for rows in _episodes(len(observed), episode):
        watcher.kf.reset()
        for k, i in enumerate(rows):
            x, s = watcher.kf.predict()
            dev = np.abs(observed[i] - x) - watcher.floor
            ok = ~failed[i] & watcher.kf.started
            ratios.extend((dev[ok] / np.sqrt(s[ok])).tolist())
            watcher.kf.update(observed[i], ~failed[i])
    watcher.kf.reset()
    if not ratios:
        return {"commands": len(observed), "gate": watcher.gate,
                "fitted": "no: the dataset holds no clean value the filter could predict"}
    watcher.gate = watcher.fitted_gate = float(max(np.quantile(ratios, 1 - false_alarm), 1.0))
    return {"commands": len(observed), "values": len(ratios), "false_alarm": false_alarm, "gate": watcher.gate}


def fit_grasp(service: PredictorService, windows: np.ndarray, y: np.ndarray, classes, kind: str = "rocket_extra_trees",
              seed: int = 0) -> dict:
    """Train the grasp classifier ((n, 15, 6) raw-count windows, labels indexing ``classes``).

    Returns ``windows``, ``kind``, ``classes`` and ``train_accuracy`` (on those windows)."""
    # deferred: the window classifiers import torch, which the rest of the service does not need
    from predictor.window import build_named

    model = build_named(kind, seed=seed)
    model.fit(np.asarray(windows, dtype=float), np.asarray(y), list(classes))
    service.set_classifier(model)
    accuracy = float(np.mean(np.asarray(model.predict(np.asarray(windows, dtype=float))) == np.asarray(y)))
    return {"windows": len(windows), "kind": kind, "classes": list(model.classes), "train_accuracy": accuracy}
