"""The AGV localiser's precision against the simulator's pose and dead reckoning, how honest its
expected IR reading's deviation is, and IR detection with the map, over seeds of the IR missions.

Protocol (printed with the figures):

* **Missions and seeds**: every bundled mission with IR faults watched by the service
  (:func:`bench.ir_detect.ir_missions`), each at the tuning seeds 101..106 unless ``--seeds``
  says otherwise, run as :mod:`bench.ir_detect` runs them with the map (``mode: mask``, the
  shipped warm start, ``agv.localise: true``); ``--set KEY=VALUE`` changes the missions first
  (``--set agv.localiser.start_std_m=0.0001``, the value read as JSON).
* **Pose error**: at every IR reading, after the localiser's correction, the distance in the
  plane from its estimate to the simulator's pose of the same physics step, and that of dead
  reckoning on the same encoder counts (the localiser's own odometry); medians, p90 and maxima
  pooled over every reading of every run (mm).
* **Consistency**: the pose error (x, y, yaw) against the localiser's covariance, ``e' P^-1 e``
  (NEES; its mean is 3 for a filter whose covariance is right), and dead reckoning's error fitted
  as random walks in the distance driven and the angle turned (:func:`walks`).
* **Prediction error**: the expected reading the localiser gives before each reading against the
  ring's noise-free reading at the simulator's pose of that step (:meth:`robots.ir.IRRing.mean_counts`):
  ``|expected - noise-free|`` in counts, and the share of values beyond 2 and 3 of the stated
  deviations, over the values where either is non-zero, and over the near ones apart (noise-free
  reading above 150 counts, a post or a wall within about 4 cm).
* **Timing**: the ring's noise-free reading against the map's (:meth:`robots.ir.IRRing.mean_counts_at`)
  at the simulator's pose of the same physics step and of the step before, mean and largest
  ``|difference|`` (counts): which instant the reading belongs to.
* **Oracle** (``--oracle``): the values the fault layer failed are left out of the localiser's
  correction (the ground truth, which the product never has): what a perfect gate would give.
* **Detection**: recall on detectable failed IR values and false alarms per clean value, pooled
  per mission and over all, as :mod:`bench.ir_detect` counts them.

    python bench/localise_precision.py [--seeds 101,...] [--missions shift,...] [--set KEY=VALUE ...]
                                       [--oracle] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.ir_detect import TUNING, ir_missions, variant  # noqa: E402
from cell.robot_units import AgvUnit  # noqa: E402
from cell.world import World  # noqa: E402
from common.streams import IR  # noqa: E402
from faults.layer import FaultLayer  # noqa: E402
from missions.evaluation import evaluate  # noqa: E402
from missions.files import bundled  # noqa: E402
from missions.runner import load_mission, with_changes  # noqa: E402
from robots.localise import IRLocaliser  # noqa: E402

NEAR_COUNTS = 150.0
"""A noise-free reading above this is near (counts)."""


class Recorder:
    """Wraps the AGV unit's ``observe``, the localiser's ``expect`` and ``correct`` and the fault
    layer's ``apply`` while a run lasts, keeping per IR reading the errors this bench reports."""

    def __init__(self, oracle: bool) -> None:
        self.oracle = oracle
        self.pose, self.dead, self.expected, self.std, self.noise_free = [], [], [], [], []
        self.at_pose, self.at_before = [], []
        self.true, self.dead_pose, self.nees = [], [], []
        self._failed: np.ndarray | None = None
        self._units: list[AgvUnit] = []
        self._before: np.ndarray | None = None

    def __enter__(self) -> "Recorder":
        self._saved = AgvUnit.observe, IRLocaliser.expect, IRLocaliser.correct, FaultLayer.apply, AgvUnit.__init__, World.step
        observe, expect, correct, apply, init, step = self._saved
        rec = self

        def init_(unit, *args, **kwargs):
            init(unit, *args, **kwargs)
            rec._units.append(unit)

        def step_(world):
            rec._before = rec._units[-1].robot.pose() if rec._units else None
            step(world)

        def observe_(unit, stream, t_ns, value):
            observe(unit, stream, t_ns, value)
            if stream == IR.name and unit.localiser is not None:
                loc, pose = unit.localiser, unit.robot.pose()
                true = pose[:2]
                rec.pose.append(np.hypot(*(loc.pose[:2] - true)))
                rec.dead.append(np.hypot(*(loc.odometry.pose[:2] - true)))
                rec.true.append(pose)
                rec.dead_pose.append(loc.odometry.pose.copy())
                e = loc.pose - pose
                e[2] = np.arctan2(np.sin(e[2]), np.cos(e[2]))
                rec.nees.append(float(e @ np.linalg.solve(loc.cov, e)))
                rec.noise_free.append(unit.ir.mean_counts())
                rec.at_pose.append(unit.ir.mean_counts_at(unit.robot.pose()[None])[0])
                rec.at_before.append(unit.ir.mean_counts_at(rec._before[None])[0])

        def expect_(loc):
            counts, std = expect(loc)
            rec.expected.append(counts.copy())
            rec.std.append(std.copy())
            return counts, std

        def correct_(loc, reading):
            if rec.oracle and rec._failed is not None and loc._expected is not None:
                reading = np.where(rec._failed, loc._expected[0], reading)  # the value correct() leaves out
            return correct(loc, reading)

        def apply_(layer, stream, t_ns, value):
            out = apply(layer, stream, t_ns, value)
            if stream == IR.name:
                rec._failed = layer.last_truth(stream)[0].copy()
            return out

        (AgvUnit.observe, IRLocaliser.expect, IRLocaliser.correct, FaultLayer.apply, AgvUnit.__init__,
         World.step) = observe_, expect_, correct_, apply_, init_, step_
        return self

    def __exit__(self, *exc) -> None:
        (AgvUnit.observe, IRLocaliser.expect, IRLocaliser.correct, FaultLayer.apply, AgvUnit.__init__,
         World.step) = self._saved


def run_one(name: str, seed: int, changes: dict, oracle: bool) -> dict:
    mission = variant(load_mission(bundled(name)), seed, True)
    if changes:
        mission = with_changes(mission, **changes)
    with Recorder(oracle) as rec:
        d = evaluate(mission, mode="mask")["ir"]
    clean = d["values"] - d["failed"]
    return {"mission": name, "seed": seed, "detectable": d["detectable"],
            "hit": round((d["recall"] or 0) * d["detectable"]), "clean": clean,
            "false": round((d["false_alarm"] or 0) * clean),
            "pose": np.array(rec.pose), "dead": np.array(rec.dead), "expected": np.array(rec.expected),
            "std": np.array(rec.std), "noise_free": np.array(rec.noise_free),
            "at_pose": np.array(rec.at_pose), "at_before": np.array(rec.at_before),
            "true_pose": np.array(rec.true), "dead_pose": np.array(rec.dead_pose), "nees": np.array(rec.nees)}


def walks(runs: list[dict]) -> dict:
    """Dead reckoning's error fitted as random walks: per axis in the distance driven (m per
    sqrt(m)), and in yaw, ``var = a^2 turned + b^2 driven`` by least squares (rad per sqrt(rad),
    rad per sqrt(m); a negative variance read as 0), over every reading of every run."""
    driven, turned, square, yaw = [], [], [], []
    for r in runs:
        true, dead = r["true_pose"], r["dead_pose"]
        driven.append(np.cumsum(np.hypot(*np.diff(true[:, :2], axis=0, prepend=true[:1, :2]).T)))
        turned.append(np.cumsum(np.abs(np.diff(np.unwrap(true[:, 2]), prepend=true[0, 2]))))
        e = dead - true
        square.append(e[:, 0] ** 2 + e[:, 1] ** 2)
        yaw.append(np.arctan2(np.sin(e[:, 2]), np.cos(e[:, 2])) ** 2)
    d, t, sq, y = (np.concatenate(x) for x in (driven, turned, square, yaw))
    (a2, b2), *_ = np.linalg.lstsq(np.stack([t, d], axis=1), y, rcond=None)
    return {"position_m_per_sqrt_m": float(np.sqrt(sq.sum() / (2 * d.sum()))),
            "yaw_rad_per_sqrt_rad": float(np.sqrt(max(a2, 0.0))), "yaw_rad_per_sqrt_m": float(np.sqrt(max(b2, 0.0)))}


def spread(mm: np.ndarray) -> dict:
    return {"median": float(np.median(mm)), "p90": float(np.quantile(mm, 0.9)), "max": float(mm.max())}


def honesty(err: np.ndarray, std: np.ndarray) -> dict:
    live = (std > 0) | (err > 0)
    ratio = err[live] / np.maximum(std[live], 1e-12)
    return {"values": int(live.sum()), "median_counts": float(np.median(err[live])),
            "p90_counts": float(np.quantile(err[live], 0.9)), "deviation_median": float(np.median(std[live])),
            "beyond_2": float(np.mean(ratio > 2)), "beyond_3": float(np.mean(ratio > 3))}


def detection(runs: list[dict]) -> dict:
    det, hit = sum(r["detectable"] for r in runs), sum(r["hit"] for r in runs)
    clean, false = sum(r["clean"] for r in runs), sum(r["false"] for r in runs)
    return {"recall": hit / det, "false_alarm": false / clean, "detectable": det, "missed": det - hit, "false": false}


def parse_set(items: list[str], parser: argparse.ArgumentParser) -> dict:
    changes = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            parser.error(f"--set {item!r}: give KEY=VALUE, e.g. agv.localiser.start_std_m=0.0001")
        try:
            changes[key] = json.loads(value)
        except json.JSONDecodeError:
            parser.error(f"--set {item!r}: the value is not JSON (a number, true/false, a quoted string)")
    return changes


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--seeds", default=",".join(map(str, TUNING)), help="comma-separated (default: the tuning seeds)")
    parser.add_argument("--missions", default=None, help="comma-separated (default: every IR mission)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a mission change (repeatable)")
    parser.add_argument("--oracle", action="store_true", help="leave the failed values out of the correction")
    parser.add_argument("--json", type=Path, default=None, help="write the figures as JSON to this file")
    args = parser.parse_args()
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        parser.error(f"--seeds {args.seeds!r}: give whole numbers separated by commas")
    missions = args.missions.split(",") if args.missions else ir_missions()
    changes = parse_set(args.set, parser)
    try:
        with_changes(load_mission(bundled(missions[0])), **changes)
    except (KeyError, TypeError, ValueError) as exc:
        first = " ".join(line.strip() for line in str(exc).splitlines()[:3])
        parser.error(f"--set: {', '.join(changes)} cannot be set on mission {missions[0]!r}: {first}")
    started = time.perf_counter()
    runs = [run_one(name, seed, changes, args.oracle) for name in missions for seed in seeds]
    pose, dead = (np.concatenate([r[k] for r in runs]) * 1e3 for k in ("pose", "dead"))
    err = np.concatenate([np.abs(r["expected"] - r["noise_free"]) for r in runs]).ravel()
    std = np.concatenate([r["std"] for r in runs]).ravel()
    near = np.concatenate([r["noise_free"] for r in runs]).ravel() > NEAR_COUNTS
    nees = np.concatenate([r["nees"] for r in runs])
    out = {"localiser_error_mm": spread(pose), "dead_reckoning_error_mm": spread(dead),
           "nees": {"mean": float(nees.mean()), "median": float(np.median(nees))}, "dead_reckoning_walk": walks(runs),
           "prediction": honesty(err, std), "prediction_near": honesty(err[near], std[near]),
           "ring_vs_map": {key: {"mean": float(np.mean(d)), "max": float(d.max())} for key, d in
                           (("same_step", np.concatenate([np.abs(r["noise_free"] - r["at_pose"]) for r in runs])),
                            ("step_before", np.concatenate([np.abs(r["noise_free"] - r["at_before"]) for r in runs])))},
           "detection": detection(runs), "per_mission": {n: detection([r for r in runs if r["mission"] == n]) for n in missions}}
    load = os.getloadavg()[0]
    lines = [f"The localiser in {', '.join(missions)} at seeds {seeds}, mode mask, the map on"
             + (f", changes {changes}" if changes else "") + (", failed values left out of the correction (oracle)"
                                                                 if args.oracle else "")
             + f"; {len(pose)} IR readings; load average {load:.1f}"]
    for key, label in (("localiser_error_mm", "localiser error"), ("dead_reckoning_error_mm", "dead reckoning error")):
        for stat in ("median", "p90", "max"):
            lines.append(f"{label} {stat}: {out[key][stat]:.3f} mm")
    lines.append(f"localiser nees mean: {out['nees']['mean']:.2f}")
    lines.append(f"  the pose error against the localiser's covariance, 3 degrees of freedom (median {out['nees']['median']:.2f})")
    w = out["dead_reckoning_walk"]
    lines.append(f"dead reckoning walk: {1e3 * w['position_m_per_sqrt_m']:.3f} mm per sqrt(m)")
    lines.append(f"  yaw {1e3 * w['yaw_rad_per_sqrt_rad']:.2f} mrad per sqrt(rad) turned and {1e3 * w['yaw_rad_per_sqrt_m']:.2f} "
                 "mrad per sqrt(m) driven (least squares)")
    for key, label in (("prediction", "prediction"), ("prediction_near", "near prediction")):
        h = out[key]
        lines.append(f"{label} beyond 2 deviations: {100 * h['beyond_2']:.2f}%")
        lines.append(f"{label} beyond 3 deviations: {100 * h['beyond_3']:.2f}%")
        lines.append(f"  {h['values']} values; |expected - noise-free| median {h['median_counts']:.2f}, p90 "
                     f"{h['p90_counts']:.2f} counts; deviation median {h['deviation_median']:.2f} counts")
    for key, label in (("same_step", "the same physics step"), ("step_before", "the physics step before")):
        m = out["ring_vs_map"][key]
        lines.append(f"ring against the map at the simulator's pose of {label}: mean |difference| {m['mean']:.2f}, "
                     f"max {m['max']:.1f} counts")
    d = out["detection"]
    lines.append(f"ir recall: {100 * d['recall']:.2f}%")
    lines.append(f"ir false alarm: {100 * d['false_alarm']:.2f}%")
    lines.append(f"  {d['detectable']} detectable, {d['missed']} missed, {d['false']} false alarms")
    for name, q in out["per_mission"].items():
        lines.append(f"  {name:<20} {100 * q['recall']:.2f}% of {q['detectable']} ({q['missed']} missed) at "
                     f"{100 * q['false_alarm']:.2f}% ({q['false']})")
    lines.append(f"took {time.perf_counter() - started:.0f} s")
    print("\n".join(lines))
    if args.json is not None:
        out["protocol"] = {"missions": missions, "seeds": seeds, "changes": changes, "oracle": args.oracle,
                           "mode": "mask", "near_counts": NEAR_COUNTS, "load": load}
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
