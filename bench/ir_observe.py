"""The IR observe's time in the mission loop, with the map and without, beside a filterpy step; and
a digest of every IR verdict, so that two versions of the code can be shown to decide alike.

Protocol (printed with the figures):

* **Missions**: ``obstacle_detection``, ``service_ir`` and ``shift`` by default (``--missions``), at
  seed 1 (``--seeds``), as ``bench/ir_detect.py`` runs them (``mode: mask``, the shipped warm start,
  each mission's own settings); **with the map** ``agv.localise: true``, **without** ``false``
  (``--paths``).
* **Time**: the wall time of every IR ``observe`` of the service in the loop
  (:class:`missions.evaluation.loop.TimedMasker`), pooled per path (p50, p99); one filterpy
  ``KalmanFilter`` predict + update in the same process (:func:`missions.evaluation.timing.
  filterpy_step_us`), the ratio of the p50 to it, and the load average (``os.getloadavg``).
* **Digest**: the first 16 hex digits of a SHA-256 over every run's IR flags and masked values, in
  order: equal digests, equal verdicts.

Comparing two versions of the code: run this script from each version's tree in turn, several
rounds interleaved (the machine is shared, and its speed moves from minute to minute).
``--json FILE`` writes the figures and the protocol.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from common.streams import IR  # noqa: E402
from ir_detect import variant  # noqa: E402
from missions.evaluation import evaluate  # noqa: E402
from missions.evaluation.timing import filterpy_step_us, percentiles_us  # noqa: E402
from missions.files import bundled  # noqa: E402
from common.errors import ConfigError  # noqa: E402
from missions.runner import load_mission  # noqa: E402

MISSIONS = ("obstacle_detection", "service_ir", "shift")
"""The missions timed by default."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--missions", type=str, default=",".join(MISSIONS), help="comma-separated bundled missions")
    parser.add_argument("--seeds", type=str, default="1", help="comma-separated mission seeds")
    parser.add_argument("--paths", type=str, default="map,no_map", help="comma-separated: map, no_map")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    paths = {"map": True, "no_map": False}
    chosen = args.paths.split(",")
    for p in chosen:
        if p not in paths:
            parser.error(f"--paths: {p!r} is not one of map, no_map")
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        parser.error(f"--seeds: {args.seeds!r} is not a comma-separated list of integers")
    missions = args.missions.split(",")
    for name in missions:
        try:
            bundled(name)
        except ConfigError as e:
            parser.error(f"--missions: {e}")
    started = time.perf_counter()
    digest = hashlib.sha256()
    out: dict = {"per_path": {}}
    lines = []
    for path in chosen:
        times: list[int] = []
        for name in missions:
            for seed in seeds:
                per_stream: dict[str, list[int]] = {}
                m = variant(load_mission(bundled(name)), seed, paths[path])
                r = evaluate(m, mode="mask", times=per_stream, arrays=True)
                times.extend(per_stream.get(IR.name, []))
                ir = r["arrays"][IR.name]
                for key in ("flags", "masked"):
                    digest.update(np.ascontiguousarray(ir[key], dtype=float).tobytes())
        p50, p99 = percentiles_us(times)
        out["per_path"][path] = {"ir_observe_p50_us": p50, "ir_observe_p99_us": p99, "observes": len(times)}
        label = path.replace("_", " ")
        lines += [f"ir observe p50 {label}: {p50:.1f} us", f"ir observe p99 {label}: {p99:.1f} us"]
    baseline = filterpy_step_us()
    load = os.getloadavg()[0]
    for path in chosen:
        ratio = out["per_path"][path]["ir_observe_p50_us"] / baseline
        out["per_path"][path]["p50_ratio_to_filterpy"] = ratio
        lines.append(f"ir observe p50 / filterpy {path.replace('_', ' ')}: {ratio:.2f}")
    counts = ", ".join(f"{p}: {out['per_path'][p]['observes']} observes" for p in chosen)
    lines += [f"filterpy predict + update: {baseline:.1f} us", f"load average: {load:.2f}",
              f"ir verdicts digest: {digest.hexdigest()[:16]}",
              f"  missions {missions}, seeds {seeds}, mode mask, the shipped warm start; {counts}",
              f"took {time.perf_counter() - started:.0f} s"]
    print("\n".join(lines))
    if args.json is not None:
        out.update({"filterpy_step_us": baseline, "load_average": load, "ir_verdicts_digest": digest.hexdigest()[:16],
                    "protocol": {"missions": missions, "seeds": seeds, "paths": chosen, "mode": "mask",
                                 "model": "default", "time": "wall, every IR observe in the loop"}})
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
