"""Detection figures from plain arrays: what the bench and the in-loop report print.

What counts as a failed value to find: a failed value whose error exceeds 3× the device's noise
at the true value, or 2% of the stream's range (whichever is smaller); the other failed values
(a replacement near the truth, a value stuck while the scene is still) cannot be seen and do no
harm, and are reported apart. False alarms count flags on values no fault touched.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from common.devices import IR_NOISE_REL, IR_NOISE_STD_COUNTS

__all__ = ["against_world", "confusion", "detectable", "detection", "ir_noise", "obstacle_side", "path_rms",
           "side_accuracy"]


def ir_noise(true: np.ndarray, std: float = IR_NOISE_STD_COUNTS, rel: float = IR_NOISE_REL) -> np.ndarray:
    """The IR ring's healthy noise deviation at ``true`` counts (the device's,
    :func:`common.devices.ir_noise_std`, by default)."""
    return std + rel * np.asarray(true, dtype=float)


def detectable(true: np.ndarray, observed: np.ndarray, failed: np.ndarray, noise: np.ndarray | float,
               span: float) -> np.ndarray:
    """Failed values whose error exceeds ``min(3 * noise, 0.02 * span)`` (a NaN error always does)."""
    err = np.abs(np.asarray(observed, dtype=float) - true)
    limit = np.minimum(3 * np.asarray(noise, dtype=float), 0.02 * span)
    with np.errstate(invalid="ignore"):
        big = (err > limit) | ~np.isfinite(err)
    return np.asarray(failed, dtype=bool) & big


def detection(flags: np.ndarray, failed: np.ndarray, found: np.ndarray, kind: np.ndarray | None = None,
              kinds: Sequence[str] = ()) -> dict:
    """Recall on ``found`` (the detectable failed values), precision, false alarms per clean value
    and per reading (a reading: one row), the undetectable failed values apart, and per kind."""
    flags, failed, found = (np.asarray(a, dtype=bool) for a in (flags, failed, found))
    clean = ~failed
    hidden = failed & ~found
    n_found, n_clean = int(found.sum()), int(clean.sum())
    false = flags & clean
    rows_false = false.reshape(len(false), -1).any(axis=1) if false.ndim > 1 else false
    out = {
        "values": int(flags.size),
        "failed": int(failed.sum()),
        "detectable": n_found,
        "recall": float((flags & found).sum() / n_found) if n_found else None,
        "precision": float((flags & failed).sum() / flags.sum()) if flags.sum() else None,
        "false_alarm": float(false.sum() / n_clean) if n_clean else None,
        "false_alarm_per_reading": float(rows_false.mean()) if len(rows_false) else None,
        "undetectable": int(hidden.sum()),
        "undetectable_flagged": int((flags & hidden).sum()),
    }
    if kind is not None and len(kinds):
        per = {}
        kind = np.asarray(kind)
        for code in np.unique(kind[failed]):
            sel = kind == code
            n = int((found & sel).sum())
            per[kinds[int(code)]] = {
                "failed": int((failed & sel).sum()), "detectable": n,
                "recall": float((flags & found & sel).sum() / n) if n else None,
                "undetectable_flagged": int((flags & hidden & sel).sum()), "undetectable": int((hidden & sel).sum()),
            }
        out["per_fault"] = per
    return out


def against_world(flags: np.ndarray, found: np.ndarray, failed: np.ndarray, observed: np.ndarray, true: np.ndarray,
                  world: np.ndarray, noise=ir_noise, budget: float = 0.005) -> dict:
    """The detectable failed values (``found``, counted against the noisy healthy reading ``true``)
    split by the noise-free reading ``world`` (what the scene gives without sensor noise):

    - ``near_world``: those that read within 3 noise deviations of ``world``, as close to the
      scene as a healthy reading is (their error against ``true`` is mostly the healthy
      reading's own noise), and how many were flagged; ``recall_far``: recall on the others;
    - ``noise_free_detectable``, ``noise_free_recall``: every failed value more than 3 noise
      deviations from ``world``, and the recall on them (detectability judged against the scene);
    - ``oracle_recall``: recall on ``found`` of a per-reading test that knows ``world`` exactly,
      flagging ``|observed - world| > gate * noise(world)``, with ``gate`` set so that it flags
      ``budget`` of the clean values: what a test on each reading alone can reach at that
      false-alarm rate, however good its expected reading."""
    flags, found, failed = (np.asarray(a, dtype=bool) for a in (flags, found, failed))
    observed, true, world = (np.asarray(a, dtype=float) for a in (observed, true, world))
    sigma = noise(world)
    with np.errstate(invalid="ignore"):
        z_obs = np.abs(observed - world) / sigma
    z_obs = np.where(np.isfinite(z_obs), z_obs, np.inf)
    off_world = z_obs > 3.0
    near = found & ~off_world
    far = found & off_world
    noise_free = failed & off_world
    clean = ~failed
    gate = float(np.quantile(np.abs(true[clean] - world[clean]) / sigma[clean], 1.0 - budget)) if clean.any() else np.inf
    oracle = z_obs > gate
    n_found = int(found.sum())
    return {"near_world": int(near.sum()), "near_world_flagged": int((near & flags).sum()),
            "far_detectable": int(far.sum()), "far_hits": int((far & flags).sum()),
            "recall_far": float((far & flags).sum() / far.sum()) if far.any() else None,
            "noise_free_detectable": int(noise_free.sum()),
            "noise_free_recall": float((flags & noise_free).sum() / noise_free.sum()) if noise_free.any() else None,
            "oracle_gate": gate, "oracle_hits": int((oracle & found).sum()),
            "oracle_recall": float((oracle & found).sum() / n_found) if n_found else None}


def confusion(true: Sequence[str], pred: Sequence[str], classes: Sequence[str]) -> list[list[int]]:
    """Counts per (true, predicted) class pair, rows true and columns predicted, in ``classes``'
    order (every label of ``true`` and ``pred`` must be one of them)."""
    index = {c: i for i, c in enumerate(classes)}
    m = np.zeros((len(classes), len(classes)), dtype=int)
    for t, p in zip(true, pred):
        m[index[t], index[p]] += 1
    return m.tolist()


def obstacle_side(ir: np.ndarray) -> np.ndarray:
    """+1 where the obstacle is on the left (sensors 0-2 read more than 3-5), -1 on the right."""
    ir = np.asarray(ir, dtype=float)
    return np.where(ir[..., 0:3].sum(axis=-1) >= ir[..., 3:6].sum(axis=-1), 1, -1)


def side_accuracy(true: np.ndarray, seen: np.ndarray, failed: np.ndarray, near: float = 150.0) -> dict:
    """Obstacle side from ``seen`` against the true side, on readings with an obstacle near
    (a front sensor truly above ``near`` counts): on every such reading and on the faulted ones
    (a front sensor failed)."""
    true, seen = np.nan_to_num(np.asarray(true, dtype=float)), np.nan_to_num(np.asarray(seen, dtype=float))
    obstacle = true[:, :6].max(axis=1) > near
    faulted = obstacle & np.asarray(failed, dtype=bool)[:, :6].any(axis=1)
    ok = obstacle_side(true) == obstacle_side(seen)
    return {"readings": int(obstacle.sum()), "accuracy": float(ok[obstacle].mean()) if obstacle.any() else None,
            "faulted_readings": int(faulted.sum()), "faulted_accuracy": float(ok[faulted].mean()) if faulted.any() else None}


def path_rms(positions: np.ndarray, path: np.ndarray) -> float:
    """RMS distance (m) of ``positions`` ((n, 2) m) from the polyline ``path`` ((m, 2) m)."""
    p = np.asarray(positions, dtype=float)[:, None, :]
    a, b = path[:-1][None], path[1:][None]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18), 0, 1)
    d = np.linalg.norm(p - (a + t[..., None] * ab), axis=-1).min(axis=1)
    return float(np.sqrt(np.mean(d * d)))
