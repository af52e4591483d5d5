"""The service's figures on the AGV's streams: an IR dataset replayed through ``observe``, the
IR ring and the wheel commands in the loop of missions pooled over seeds, slow faults (bias,
drift) and the prequential recall of the drift mission."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from common.streams import IR
from faults.registry import fault_kinds
from missions.evaluation.loop import evaluate, pool, with_changes
from missions.schema import Mission
from predictor.service import PredictorService, load_service, save_service
from predictor.service.fit import fit_ir
from predictor.service.scoring import detectable, detection, ir_noise, side_accuracy

__all__ = ["SLOW_FAULTS", "drift_curves", "ir_loop", "plot_drift", "replay_ir", "slow_faults", "wheel_runs"]


def replay_ir(service: PredictorService, d: Mapping[str, np.ndarray], learn: bool = True
              ) -> tuple[dict[str, Any], np.ndarray, list[int]]:
    """Every reading of an IR dataset (``celltwin dataset ir``'s ``true``, ``observed``,
    ``failed``, ``fault``, ``episode``) through ``service.observe``, episode by episode (the IR
    watcher's history reset at each), with prequential feedback when ``learn``: the detection
    figures (with the recall on errors above both 3 noise deviations and 2% of the range, and
    the obstacle side from the masked and the observed readings), the flags, and each observe's
    time (ns)."""
    period = round(IR.period_ms * 1e6)
    flags, masked, times = [], [], []
    cuts = np.flatnonzero(np.diff(d["episode"]) != 0) + 1
    clock = time.perf_counter_ns
    for rows in np.split(np.arange(len(d["observed"])), cuts):
        service.watcher(IR.name).reset_history()  # the IR readings' history alone, as the figures were taken
        for k, i in enumerate(rows):
            t0 = clock()
            v = service.observe(IR.name, k * period, d["observed"][i])
            times.append(clock() - t0)
            flags.append(v.failed)
            masked.append(v.masked)
            if learn:
                service.learn(IR.name, k * period, d["failed"][i])
    flags, masked = np.array(flags), np.array(masked)
    found = detectable(d["true"], d["observed"], d["failed"], ir_noise(d["true"]), 1023.0)
    strict = d["failed"] & (np.abs(d["observed"] - d["true"]) > np.maximum(3 * ir_noise(d["true"]), 20.46))
    out = detection(flags, d["failed"], found, d["fault"], fault_kinds())
    out["recall_error_above_both"] = float((flags & strict).sum() / strict.sum()) if strict.any() else None
    out["side"] = side_accuracy(d["true"], masked, d["failed"])
    out["side_unmasked"] = side_accuracy(d["true"], d["observed"], d["failed"])
    return out, flags, times


def ir_loop(model: Path, plan: Sequence[tuple[Mission, Sequence[int]]], changes: Mapping[str, Any], use_map: bool,
            times: dict[str, list[int]] | None = None) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Each mission of ``plan`` at each of its seeds, with ``changes`` (dotted keys), in mode
    mask with the service warm-started from ``model`` (the map's expected reading at the
    simulator's pose when ``use_map``): the IR figures pooled over the runs (:func:`pool`, with
    the obstacle side on faulted readings and each run's localisation error), and the runs'
    own figures. ``times``: as in :func:`evaluate`."""
    runs = []
    for mission, seeds in plan:
        for seed in seeds:
            runs.append(evaluate(with_changes(mission, seed, **changes), mode="mask", map_expectation=use_map,
                                 service=load_service(model), times=times))
    pooled = pool(runs, "ir")
    side = [r["side_masked"] for r in runs]
    n_side = sum(s["faulted_readings"] for s in side)
    ok_side = sum(round((s["faulted_accuracy"] or 0) * s["faulted_readings"]) for s in side)
    pooled["side_faulted_accuracy"] = ok_side / n_side if n_side else None
    pooled["side_faulted_readings"] = n_side
    pooled["localisation_error_mm"] = [r["localisation_error_mm"] for r in runs if "localisation_error_mm" in r]
    pooled["dead_reckoning_error_mm"] = [r["dead_reckoning_error_mm"] for r in runs if "dead_reckoning_error_mm" in r]
    return pooled, runs


def wheel_runs(mission: Mission, times: dict[str, list[int]] | None = None) -> dict[str, dict[str, Any]]:
    """A wheel-command mission four ways: ``fault_free`` (its faults removed) and ``unmasked``
    (mode off), ``masked`` (mode mask, a cold service; ``times`` as in :func:`evaluate`) and
    ``no_desired`` (mode mask without the desired command shared)."""
    return {"fault_free": evaluate(with_changes(mission, faults=[]), mode="off"),
            "unmasked": evaluate(mission, mode="off"),
            "masked": evaluate(mission, mode="mask", service=PredictorService(), times=times),
            "no_desired": evaluate(with_changes(mission, **{"predictor.share_desired": False}), mode="mask")}


SLOW_FAULTS = [
    {"fault": "bias", "stream": IR.name, "indices": [1], "start_s": 2.0, "end_s": 6.0, "params": {"offset": 40}},
    {"fault": "bias", "stream": IR.name, "indices": [4], "start_s": 7.0, "end_s": 11.0, "params": {"offset": 100}},
    {"fault": "drift", "stream": IR.name, "indices": [2], "start_s": 3.0, "end_s": 9.0, "params": {"rate_per_s": 40}},
    {"fault": "drift", "stream": IR.name, "indices": [3], "start_s": 8.0, "end_s": 13.0, "params": {"rate_per_s": 15}},
]
"""Bias (+40, +100 counts) and drift ramps (40, 15 counts/s) on single front IR sensors."""


def slow_faults(mission: Mission, model: Path, seeds: Sequence[int], faults: Sequence[dict] = SLOW_FAULTS
                ) -> list[dict[str, Any]]:
    """``faults`` (each on one IR sensor) instead of ``mission``'s, at each seed, without and
    with the map prediction from the AGV's localisation, the service warm-started from
    ``model`` with learning off: per fault occurring, its readings and largest size
    (|observed - true|, counts), and when flagged the delay from its first sample to its first
    flag (s), its size then, and the fraction of its readings flagged."""
    period_s = IR.period_ms * 1e-3
    rows = []
    for seed, use_map in ((seed, use_map) for use_map in (False, True) for seed in seeds):
        m = with_changes(mission, seed, **{"predictor.learn": False, "agv.localise": use_map}, faults=list(faults))
        a = evaluate(m, mode="mask", service=load_service(model), arrays=True)["arrays"][IR.name]
        err = np.abs(a["observed"] - a["true"])
        for spec in faults:
            j = spec["indices"][0]
            on = np.flatnonzero(a["failed"][:, j])
            if not len(on):
                continue
            first = on[0]
            flagged = on[a["flags"][on, j]]
            row = {"seed": seed, "map": use_map, "fault": spec["fault"], "params": spec["params"], "sensor": j,
                   "readings": int(len(on)), "max_size": float(err[on, j].max())}
            if len(flagged):
                row.update(delay_s=float((flagged[0] - first) * period_s), size_at_detection=float(err[flagged[0], j]),
                           flagged=float(len(flagged) / len(on)))
            rows.append(row)
    return rows


def drift_curves(mission: Mission, train: Mapping[str, np.ndarray], model: Path, window: int = 40,
                 onset_s: float = 20.0) -> tuple[dict[str, Any], int]:
    """The prequential recall over ``mission`` (the drift mission: covers from ``onset_s``),
    learning on and off, from a service fitted on the IR dataset ``train`` without its
    episodes that have covers (saved to ``model``, ``learn_every`` 40): per ``window`` readings,
    every half window, (mid time s, recall on detectable values, false alarms per clean value);
    the recall before the onset, the lowest after it, the first time back within 5 points for
    two windows, and the mean recall and false alarms after the onset, learning on and off; and
    the number of training readings kept."""
    covered = fault_kinds().index("covered")
    episodes = np.unique(train["episode"][(train["fault"] == covered).any(axis=1)])
    keep = ~np.isin(train["episode"], episodes)
    service = PredictorService({"learn_every": 40})
    fit_ir(service, train["observed"][keep], train["failed"][keep], train["episode"][keep])
    model = save_service(service, model)
    period_s = IR.period_ms * 1e-3
    curves = {}
    for learn in (True, False):
        m = with_changes(mission, mission.seed, **{"predictor.learn": learn})
        a = evaluate(m, mode="mask", service=load_service(model, {"learn_every": 40, "ir_retrain_loaded": True}),
                     arrays=True)["arrays"][IR.name]
        found = detectable(a["true"], a["observed"], a["failed"], ir_noise(a["true"]), 1023.0)
        hit = (a["flags"] & found).sum(axis=1)
        n = found.sum(axis=1)
        false = (a["flags"] & ~a["failed"]).sum(axis=1)
        clean = (~a["failed"]).sum(axis=1)
        points = []
        for start in range(0, len(n) - window + 1, window // 2):
            sl = slice(start, start + window)
            if n[sl].sum():
                points.append(((start + window / 2) * period_s, hit[sl].sum() / n[sl].sum(), false[sl].sum() / clean[sl].sum()))
        curves[learn] = points
    before = [r for t, r, _ in curves[True] if t + window / 2 * period_s <= onset_s]
    level = float(np.mean(before)) if before else None
    after = [(t, r) for t, r, _ in curves[True] if t - window / 2 * period_s >= onset_s]
    dip = min((r for _, r in after), default=None)
    recovered = next((t for (t, r), (_, r2) in zip(after, after[1:]) if level is not None and r >= level - 0.05
                      and r2 >= level - 0.05 and t > (after[0][0] if after else 0)), None)
    means = {}
    for learn in (True, False):
        post = [(r, fa) for t, r, fa in curves[learn] if t - window / 2 * period_s >= onset_s]
        means[learn] = (float(np.mean([r for r, _ in post])), float(np.mean([fa for _, fa in post]))) if post else (None, None)
    return {"curve_learning": curves[True], "curve_frozen": curves[False], "before": level, "lowest_after": dip,
            "recovered_at_s": recovered, "onset_s": onset_s,
            "after_onset_learning": means[True], "after_onset_frozen": means[False]}, int(keep.sum())


def plot_drift(drift: Mapping[str, Any], out: Path) -> Path:
    """The recall curves of :func:`drift_curves`, learning on and off, as a PNG at ``out``."""
    import matplotlib  # deferred: only this figure plots

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.2))
    for key, style, label in (("curve_learning", "-", "learning on"), ("curve_frozen", "--", "learning off")):
        t, r, _ = zip(*drift[key])
        ax.plot(t, np.array(r) * 100, style, label=label)
    ax.axvline(drift["onset_s"], color="grey", lw=0.8)
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("recall per 2 s (%)")
    ax.set_title("IR recall when an unseen fault kind (covers) appears at 20 s")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
