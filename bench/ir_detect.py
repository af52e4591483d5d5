"""IR detection in every bundled mission that has IR faults and the predictor service, with the map
and without, over several seeds per mission; and the IR observe's time beside a filterpy step.

Protocol (printed with the figures):

* **Missions**: every bundled mission whose ``predictor.masker`` is ``service`` and whose faults
  touch ``agv/ir`` (today ``shift``, ``service_ir``, ``obstacle_detection``, ``service_drift``), run
  as a user gets them: ``mode: mask``, the mission's own predictor settings (the shipped warm start,
  :data:`predictor.bundled.DEFAULT_SERVICE_MODEL`, learning as the mission says), the service's
  seed from the mission's. ``--model none`` runs them from a cold start instead (the figures
  before the warm start was shipped), ``--model FILE`` from another model.
* **With the map**: ``agv.localise: true`` (the default): the service expects each IR reading from
  the AGV's own pose estimate (encoders and the IR ring against the map). **Without**:
  ``agv.localise: false``: the stream's own history, the ring and the classifier only.
* **Seeds**: the headline pools the held-out seeds (:data:`HELD_OUT`, default 1..6); the tuning
  seeds (:data:`TUNING`, 101..106), on which the IR thresholds were chosen, are measured apart with
  ``--tuning``. ``shift`` at its bundled seed (17) is the default mission's figure.
* **Figures**: recall on detectable failed values (:func:`predictor.service.scoring.detectable`)
  and false alarms per clean value, the counts pooled over the runs; per mission and seed in the
  JSON. Targets: 99.5% at <= 0.5% with the map in every mission, 97.5% at <= 0.5% without.
* **Time**: every IR observe of the localised runs (p50, p99), and one filterpy ``KalmanFilter``
  predict + update in the same process (:func:`predictor.service.kalman.filterpy_twin`).

``--json FILE`` writes the headline figures under ``ir_recall``, ``ir_false_alarm``,
``ir_recall_no_map``, ``ir_false_alarm_no_map``, ``default_mission_ir_recall``,
``default_mission_ir_false_alarm``, plus ``per_run`` and ``protocol``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.streams import IR  # noqa: E402
from missions.evaluation import evaluate  # noqa: E402
from missions.evaluation.timing import filterpy_step_us, percentiles_us  # noqa: E402
from missions.files import BUNDLED, RUN_DEFAULT, bundled  # noqa: E402
from missions.runner import load_mission  # noqa: E402
from missions.schema import Mission  # noqa: E402

HELD_OUT = (1, 2, 3, 4, 5, 6)
"""Seeds of the headline figures (not used to choose any threshold)."""
TUNING = (101, 102, 103, 104, 105, 106)
"""Seeds the IR thresholds were chosen on."""
DEFAULT_MISSION = RUN_DEFAULT
"""The mission ``celltwin run`` runs when none is named."""
TARGETS = {"map": (0.995, 0.005), "no_map": (0.975, 0.005)}
"""Per path: (least recall, most false alarms per clean value)."""


def ir_missions() -> list[str]:
    """The bundled missions with IR faults watched by the predictor service."""
    out = []
    for name in sorted(p.stem for p in BUNDLED.glob("*.yaml")):
        m = load_mission(bundled(name))
        if m.predictor.masker == "service" and any(f.stream == IR.name for f in m.faults):
            out.append(name)
    return out


def variant(mission: Mission, seed: int | None, localise: bool, model: str | None = "default") -> Mission:
    data = mission.model_dump()
    if seed is not None:
        data["seed"] = seed
    data["agv"]["localise"] = localise
    data["predictor"]["params"] = {**data["predictor"]["params"], "model": model}
    return Mission.model_validate(data)


def run_one(name: str, seed: int | None, localise: bool, times: list[int] | None = None,
            model: str | None = "default") -> dict:
    base = load_mission(bundled(name))
    m = variant(base, seed, localise, model)
    per_stream: dict[str, list[int]] = {}
    r = evaluate(m, mode="mask", times=per_stream)
    if times is not None:
        times.extend(per_stream.get(IR.name, []))
    d = r["ir"]
    clean = d["values"] - d["failed"]
    return {"mission": name, "seed": m.seed, "map": localise, "detectable": d["detectable"],
            "hit": round((d["recall"] or 0) * d["detectable"]), "clean": clean,
            "false": round((d["false_alarm"] or 0) * clean), "recall": d["recall"], "false_alarm": d["false_alarm"],
            "per_fault": {k: {"detectable": f["detectable"], "recall": f["recall"]} for k, f in d["per_fault"].items()}}


def pooled(runs: list[dict]) -> dict:
    det, hit = sum(r["detectable"] for r in runs), sum(r["hit"] for r in runs)
    clean, false = sum(r["clean"] for r in runs), sum(r["false"] for r in runs)
    return {"recall": hit / det if det else None, "false_alarm": false / clean if clean else None,
            "detectable": det, "missed": det - hit, "clean": clean, "false": false, "runs": len(runs)}


def pct(v) -> str:
    return "n/a" if v is None else f"{100 * v:.2f}%"


def met(p: dict, key: str) -> bool:
    lo, hi = TARGETS[key]
    return p["recall"] is not None and p["recall"] >= lo and p["false_alarm"] <= hi


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--seeds", type=str, default=",".join(map(str, HELD_OUT)),
                        help="held-out seeds of the headline (comma-separated)")
    parser.add_argument("--tuning", action="store_true", help="also the tuning seeds, reported apart")
    parser.add_argument("--missions", type=str, default=None, help="comma-separated (default: every IR mission)")
    parser.add_argument("--paths", type=str, default="map,no_map",
                        help="comma-separated: map (agv.localise: true), no_map (false); default both")
    parser.add_argument("--model", type=str, default="default",
                        help="the service model: default (the shipped warm start, as a user gets it), none (cold start) or a file")
    args = parser.parse_args()
    model = None if args.model.lower() in ("none", "null") else args.model
    seeds = tuple(int(s) for s in args.seeds.split(","))
    missions = args.missions.split(",") if args.missions else ir_missions()
    paths = {"map": True, "no_map": False}
    try:
        chosen = [paths[p] for p in args.paths.split(",")]
    except KeyError as e:
        parser.error(f"--paths: {e.args[0]!r} is not one of map, no_map")
    started = time.perf_counter()
    times: list[int] = []
    sets = {"held_out": seeds, **({"tuning": TUNING} if args.tuning else {})}
    per_run: list[dict] = []
    for set_name, set_seeds in sets.items():
        for name in missions:
            for seed in set_seeds:
                for localise in chosen:
                    r = run_one(name, seed, localise, times if localise and set_name == "held_out" else None, model)
                    r["set"] = set_name
                    per_run.append(r)
    default = {loc: run_one(DEFAULT_MISSION, None, loc, model=model) for loc in chosen}
    for r in default.values():
        r["set"] = "default"
    per_run += list(default.values())
    baseline = filterpy_step_us()
    p50, p99 = percentiles_us(times) if times else (float("nan"),) * 2

    lines = [f"IR detection in the bundled missions with IR faults and the service: {', '.join(missions)}; mode mask, "
             f"each mission's own settings ({'cold start' if model is None else 'warm start: ' + model}), the service's seed from the mission's; with the map "
             f"(agv.localise: true, the AGV's own pose estimate) and without (agv.localise: false); held-out seeds "
             f"{list(seeds)}" + (f", tuning seeds {list(TUNING)} apart" if args.tuning else "")
             + f"; {DEFAULT_MISSION} at its bundled seed {next(iter(default.values()))['seed']} as the default mission; counts pooled"]
    out: dict = {}
    for set_name in sets:
        for key, loc in (("map", True), ("no_map", False)):
            if loc not in chosen:
                continue
            runs = [r for r in per_run if r["set"] == set_name and r["map"] == loc]
            p = pooled(runs)
            suffix = "" if key == "map" else " no map"
            tag = "" if set_name == "held_out" else f" ({set_name} seeds)"
            lines.append(f"ir recall{suffix}{tag}: {pct(p['recall'])}")
            lines.append(f"ir false alarm{suffix}{tag}: {pct(p['false_alarm'])}")
            lines.append(f"  {p['detectable']} detectable, {p['missed']} missed; {p['false']} false alarms on "
                         f"{p['clean']} clean values; target {pct(TARGETS[key][0])} at <= {pct(TARGETS[key][1])}: "
                         f"{'met' if met(p, key) else 'missed'}")
            for name in missions:
                mine = [r for r in runs if r["mission"] == name]
                q = pooled(mine)
                lines.append(f"  {name:<20} {pct(q['recall'])} of {q['detectable']} at {pct(q['false_alarm'])} "
                             f"({'met' if met(q, key) else 'missed'}); per seed "
                             + ", ".join(f"{r['seed']}: {pct(r['recall'])}/{pct(r['false_alarm'])}" for r in mine))
            if set_name == "held_out":
                k = "ir" if key == "map" else "ir_no_map"
                out[f"{k.replace('ir', 'ir_recall', 1)}"] = p["recall"]
                out[f"{k.replace('ir', 'ir_false_alarm', 1)}"] = p["false_alarm"]
                out.setdefault("per_mission", {})[key] = {name: pooled([r for r in runs if r["mission"] == name])
                                                          for name in missions}
    for key, loc in (("", True), (" no map", False)):
        if loc not in chosen:
            continue
        d = default[loc]
        lines.append(f"default mission ir recall{key}: {pct(d['recall'])}")
        lines.append(f"default mission ir false alarm{key}: {pct(d['false_alarm'])}")
    for loc, suffix in ((True, ""), (False, "_no_map")):
        if loc in chosen:
            out[f"default_mission_ir_recall{suffix}"] = default[loc]["recall"]
            out[f"default_mission_ir_false_alarm{suffix}"] = default[loc]["false_alarm"]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines.append(f"ir observe p50: {p50:.1f} us")
    lines.append(f"ir observe p99: {p99:.1f} us")
    lines.append(f"  {len(times)} IR observes of the held-out runs with the map; filterpy predict + update {baseline:.1f} us "
                 f"(p50 ratio {p50 / baseline:.2f}, target 20 / 19 = 1.05); load average {load:.1f}")
    lines.append(f"took {time.perf_counter() - started:.0f} s")
    print("\n".join(lines))
    if args.json is not None:
        out.update({"ir_observe_p50_us": p50, "ir_observe_p99_us": p99, "filterpy_step_us": baseline,
                    "per_run": per_run,
                    "protocol": {"missions": missions, "held_out_seeds": list(seeds),
                                 "tuning_seeds": list(TUNING) if args.tuning else [],
                                 "default_mission": DEFAULT_MISSION, "mode": "mask", "model": model,
                                 "targets": TARGETS, "load_average": load}})
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
