"""The predictor service's figures, each beside its target, on missions, seeds and
datasets the tests do not use; every figure is computed by :mod:`missions.evaluation`.

What it runs (``--quick`` shrinks every count for a smoke run; figures then are not the ones
docs/service.md quotes):

* **IR, dataset replay**: the twin's IR dataset (``celltwin dataset ir``) — training file
  ``--ir-train-episodes`` episodes of seed 1 with the bundled ``service_ir`` mission's readings at
  seeds 101..108 (run without a masker), test file ``--ir-test-episodes`` of seed 2 — the
  service warm-started on the first (:func:`predictor.service.fit.fit_ir`), then every test
  reading replayed through ``observe`` (prequential feedback on; :func:`~missions.evaluation.agv.replay_ir`).
* **IR, in the loop** (the headline IR figures): the bundled ``service_ir`` mission at seeds
  21..28 and ``obstacle_detection`` at seeds 31..34 with that model, ``mode: mask``, learning on,
  ``agv.localise: true`` (the AGV's own localisation gives the service each expected reading);
  beside it, ``service_ir`` seeds 21..28 without the map, and with the map at the simulator's
  own pose (the bound of a perfect localisation) (:func:`~missions.evaluation.agv.ir_loop`).
* **Wheel commands, in the loop**: the bundled ``service_wheel`` mission (M-shaped) and the same
  on the labyrinth sequence, seeds 41, 42, 43: fault-free, ``mode: off``, ``mode: mask`` and
  without the desired command shared (:func:`~missions.evaluation.agv.wheel_runs`).
* **Slow faults**: bias and drift ramps on single front sensors of the ``service_ir`` square,
  seeds 61 and 62, learning off, without and with the map (:func:`~missions.evaluation.agv.slow_faults`).
* **Drift**: the bundled ``service_drift`` mission, learning on and off, from a model fitted on
  the IR dataset's episodes without covers (:func:`~missions.evaluation.agv.drift_curves`),
  docs/service_drift.png.
* **Grasps**: the real LP1 under ``RepeatedStratifiedKFold(5, --lp1-repeats, random_state=0)``
  replayed sample by sample through ``observe`` (:func:`~missions.evaluation.grasps.grasp_cv`);
  twin windows (``celltwin dataset lp1`` seed 1 (88) to train, seed 2 (88) and seed 3 (352) to
  test, :data:`TWIN_TEST`) replayed, and those files' staged episodes run again with the service
  as the Twin's masker (:func:`~missions.evaluation.grasps.grasp_loop`); and the bundled
  ``grasp_campaign`` at seeds 71..73, 30 approaches each in the real file's class mix
  (:func:`~missions.evaluation.grasps.grasp_campaign`).
* **Observe time**: every ``observe`` of the localised IR runs and the masked wheel runs
  (``evaluate``'s ``times``), against a filterpy predict + update; the same calls back to
  back (:mod:`missions.evaluation.timing`); and one run of each kind again with each observe's
  CPU time and a filterpy step after it in the same loop (``bench/observe_times.py``'s timer).
* **The default mission**: ``shift`` as ``celltwin run`` runs it with no argument (its own seed,
  every default), its run summary's detection figures per watched stream.
* **The other watchers' benches**, each run in its own process with its own protocol (see its
  docstring), their headline figures taken into this JSON: ``bench/wrench_watch.py`` (the wrist
  sensor's watcher, its false onsets, real LP1 with F/T faults), ``bench/ir_detect.py`` (every
  bundled IR mission with the map and without), ``bench/wheel_blind.py`` (wheel commands without
  the desired command) and ``bench/tick.py --mission shift`` (the full job's tick against bare
  stepping). ``--no-components`` leaves them out.

The real LP1 comes from ``--data`` (the folder or the file; default ``$CELLTWIN_UCI_DATA``);
without it that figure is not measured. ``--json FILE`` writes the headline figures under the
keys docs/service.md lists, plus ``details``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from common.streams import IR, WRENCH  # noqa: E402
from missions.datasets_agv import generate_ir, write_npz  # noqa: E402
from missions.evaluation import evaluate, pool, with_changes  # noqa: E402
from missions.evaluation.agv import drift_curves, ir_loop, plot_drift, replay_ir, slow_faults, wheel_runs  # noqa: E402
from missions.evaluation.grasps import grasp_campaign, grasp_cv, grasp_loop, grasp_replay  # noqa: E402
from missions.evaluation.timing import filterpy_step_us, isolated_observe_us, percentiles_us  # noqa: E402
from missions.files import bundled  # noqa: E402
from logs.detection import describe_detection  # noqa: E402
from missions.runner import load_mission, run_mission  # noqa: E402
from observe_times import run_once, summary  # noqa: E402  (the observe beside a filterpy step in the loop)
from predictor.datasets import DatasetError, read_lp, resolve_data_path  # noqa: E402
from predictor.service import PredictorService, load_service, save_service  # noqa: E402
from predictor.service.fit import fit_grasp, fit_ir  # noqa: E402
from predictor.service.scoring import confusion  # noqa: E402

IR_SEEDS = (21, 22, 23, 24, 25, 26, 27, 28)
OBSTACLE_SEEDS = (31, 32, 33, 34)
TRAIN_SEEDS = (101, 102, 103, 104, 105, 106, 107, 108)
WHEEL_SEEDS = (41, 42, 43)
CAMPAIGN_SEEDS = (71, 72, 73)
SLOW_SEEDS = (61, 62)
TWIN_TEST = ((2, 88), (3, 352))
"""The twin-window test files: (seed, instances) of ``celltwin dataset lp1``."""
CAMPAIGN_APPROACHES = 30
CAMPAIGN_MIX = {"normal": 21, "collision": 17, "front_collision": 16, "obstruction": 34}
"""The real lp1.data's class mix."""
DRIFT_WINDOW = 40


def _pct(v) -> str:
    return "n/a" if v is None else f"{100 * v:.2f}%"


def line(name: str, value: str, target: str, met: bool | None) -> str:
    mark = "" if met is None else ("  [met]" if met else "  [NOT met]")
    return f"{name:<44} {value:<28} target {target}{mark}"


def ir_dataset(cache: Path, episodes: int, seed: int) -> dict:
    """``celltwin dataset ir``'s arrays, kept in ``cache``."""
    path = cache / f"ir-{episodes}-s{seed}.npz"
    if not path.exists():
        write_npz(path, generate_ir(episodes, seed))
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in ("true", "observed", "failed", "fault", "episode")}


def twin_file(cache: Path, seed: int, instances: int):
    """``celltwin dataset lp1``'s file, kept in ``cache``."""
    path = cache / f"twin-lp1-s{seed}-{instances}.data"
    if not path.exists():
        subprocess.run([sys.executable, "-c", "from missions.cli import main; main()", "dataset", "lp1",
                        "--instances", str(instances), "--seed", str(seed), "--out", str(path), "--workers", "2"],
                       check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
    return read_lp(path)


COMPONENTS: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...] = (
    ("wrench_watch", ("--repeats", "3"),
     ("wrench_recall", "wrench_false_alarm", "wrench_false_onsets", "wrench_contact_recall",
      "wrench_contact_false_alarm", "grasp_accuracy_real_lp1_ft_faults", "grasp_accuracy_real_lp1_fault_free",
      "grasp_accuracy_campaign", "grasp_accuracy_campaign_monitor_alone")),
    ("ir_detect", (), ("ir_recall", "ir_false_alarm", "ir_recall_no_map", "ir_false_alarm_no_map",
                       "ir_observe_p50_us", "ir_observe_p99_us", "filterpy_step_us")),
    ("wheel_blind", (), ("wheel_blind_false_alarm", "wheel_blind_gross_recall", "wheel_blind_rms_ratio_worst")),
    ("tick", ("--mission", "shift"), ("tick_ratio", "tick_ratio_job", "real_time_factor")),
)
"""(script in bench/, its arguments, the keys taken from its JSON). Keys it shares with this
bench's own sections (``ir_recall``) are kept under ``<script>/<key>``."""


def components_section(args, out: dict, details: dict) -> list[str]:
    """Run each of :data:`COMPONENTS` in its own process; its headline lines printed, its keys taken."""
    lines = ["", "the other watchers' benches (each in its own process, its own protocol)"]
    for script, extra, keys in COMPONENTS:
        path = args.cache / f"{script}.json"
        cmd = [sys.executable, str(ROOT / "bench" / f"{script}.py"), *extra, "--json", str(path)]
        if script == "wrench_watch" and args.data is not None:
            cmd += ["--data", str(args.data)]
        if args.quick and script == "wrench_watch":
            cmd.append("--quick")
        started = time.perf_counter()
        run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if run.returncode != 0:
            lines.append(f"  {script}: failed (exit {run.returncode}): {run.stderr.strip().splitlines()[-1:]}")
            continue
        figures = json.loads(path.read_text())
        details[script] = figures
        lines.append(f"  bench/{script}.py ({time.perf_counter() - started:.0f} s):")
        lines += [f"    {text}" for text in run.stdout.splitlines() if text.strip()]
        for key in keys:
            if key in figures:
                out[f"{script}/{key}" if key in out else key] = figures[key]
    return lines


def default_mission_section(out: dict, details: dict) -> list[str]:
    """The run summary's detection figures of ``shift`` as ``celltwin run`` runs it."""
    mission = with_changes(load_mission(bundled("shift")), **{"log.sink": "none"})
    summary = run_mission(mission)
    details["default_mission"] = {"seed": mission.seed, "detection": summary.detection, "grasps": summary.grasps}
    lines = ["", f"the default mission (`celltwin run`: shift, seed {mission.seed}, every default)"]
    for stream, d in summary.detection.items():
        name = stream.split("/")[-1]
        out[f"default_mission_{name}_recall"], out[f"default_mission_{name}_false_alarm"] = d["recall"], d["false_alarm"]
        lines.append(f"  detection {stream:<14}{describe_detection(d)}")
    return lines


def per_fault_lines(per_fault: dict, target: bool = False) -> list[str]:
    return [line(f"    {kind}", f"{_pct(f['recall'])} of {f['detectable']}", ">= 99.5%" if target else "",
                 (f["recall"] is not None and f["recall"] >= 0.995) if target else None)
            for kind, f in sorted(per_fault.items())]


def ir_dataset_section(args, out: dict, details: dict) -> tuple[list[str], Path, dict, list[int]]:
    train = ir_dataset(args.cache, args.ir_train_episodes, 1)
    dataset_train = dict(train)
    test = ir_dataset(args.cache, args.ir_test_episodes, 2)
    # and the bundled service_ir mission at seeds of its own, run without a masker
    base = load_mission(bundled("service_ir"))
    runs = [evaluate(with_changes(base, seed), mode="off", arrays=True)["arrays"][IR.name]
            for seed in TRAIN_SEEDS[: 2 if args.quick else None]]
    offset = int(train["episode"].max()) + 1
    for key in ("observed", "failed"):
        train[key] = np.concatenate([train[key]] + [r[key] for r in runs])
    train["episode"] = np.concatenate([train["episode"]] + [np.full(len(r["observed"]), offset + i) for i, r in enumerate(runs)])
    service = PredictorService()
    details["ir_fit"] = fit_ir(service, train["observed"], train["failed"], train["episode"])
    model = save_service(service, args.cache / "service.npz")
    ir, _, ir_times = replay_ir(load_service(model), test)
    details["ir_dataset"] = ir
    out["ir_dataset_recall"], out["ir_dataset_false_alarm"] = ir["recall"], ir["false_alarm"]
    out["ir_dataset_false_alarm_per_reading"] = ir["false_alarm_per_reading"]
    out["side_accuracy_dataset"] = ir["side"]["faulted_accuracy"]
    lines = [f"IR, dataset replay (no pose, so no map prediction): train {len(train['observed'])} readings (celltwin dataset ir, {args.ir_train_episodes} "
             f"episodes, seed 1; service_ir seeds {TRAIN_SEEDS[0]}..{TRAIN_SEEDS[-1]}), test {len(test['observed'])} readings ({args.ir_test_episodes} episodes, seed 2)",
             line("  IR failed-value recall", f"{_pct(ir['recall'])} of {ir['detectable']}", ">= 99.5%",
                  ir["recall"] is not None and ir["recall"] >= 0.995),
             line("  IR false alarms per clean value", _pct(ir["false_alarm"]), "<= 0.5%", ir["false_alarm"] <= 0.005),
             line("  IR false alarms per reading", _pct(ir["false_alarm_per_reading"]), "(reported)", None),
             line("  IR precision", _pct(ir["precision"]), "(reported)", None),
             line("  IR recall, error above 3 noise AND 2% range", _pct(ir["recall_error_above_both"]), "(reported)", None),
             line("  undetectable failed values, flagged", f"{ir['undetectable_flagged']} of {ir['undetectable']}",
                  "(reported apart)", None),
             line("  obstacle side, faulted readings (masked)",
                  f"{_pct(ir['side']['faulted_accuracy'])} of {ir['side']['faulted_readings']}", ">= 99.5%",
                  (ir["side"]["faulted_accuracy"] or 0) >= 0.995),
             line("  obstacle side, faulted readings (unmasked)", _pct(ir["side_unmasked"]["faulted_accuracy"]),
                  "(baseline)", None)]
    return lines + per_fault_lines(ir["per_fault"], target=True), model, dataset_train, ir_times


def ir_loop_section(args, model: Path, details: dict, loop_times: dict, other_times: dict) -> list[str]:
    base, obstacle = load_mission(bundled("service_ir")), load_mission(bundled("obstacle_detection"))
    n = 2 if args.quick else None
    variants = (
        ("ir_loop", "history, ring and classifier only (no map)", ((base, IR_SEEDS),), {"agv.localise": False}, False),
        ("ir_loop_localised", "with the map prediction from the AGV's own localisation (encoders + IR against the map)",
         ((base, IR_SEEDS), (obstacle, OBSTACLE_SEEDS)), {"agv.localise": True}, False),
        ("ir_loop_map", "with the map prediction at the simulator's pose (the bound of a perfect localisation)",
         ((base, IR_SEEDS),), {"agv.localise": False}, True),
    )
    lines = []
    for key, what, plan, changes, use_map in variants:
        plan = tuple((m, seeds[:n]) for m, seeds in plan)
        times = loop_times if key == "ir_loop_localised" else other_times.setdefault(key, {})
        pooled, runs = ir_loop(model, plan, changes, use_map, times=times)
        details[key] = {"pooled": pooled, "runs": runs}
        where = "; ".join(f"{m.name} seeds {list(seeds)}" for m, seeds in plan)
        lines += [f"IR in the loop, {where}, mode mask, learning on, {what}:",
                  line("  IR failed-value recall", f"{_pct(pooled['recall'])} of {pooled['detectable']}", ">= 99.5%",
                       (pooled["recall"] or 0) >= 0.995),
                  line("  IR false alarms per clean value / reading",
                       f"{_pct(pooled['false_alarm'])} / {_pct(pooled['false_alarm_per_reading'])}", "<= 0.5% per value",
                       (pooled["false_alarm"] or 0) <= 0.005),
                  line("  obstacle side, faulted readings",
                       f"{_pct(pooled['side_faulted_accuracy'])} of {pooled['side_faulted_readings']}",
                       ">= 99.5%", (pooled["side_faulted_accuracy"] or 0) >= 0.995),
                  line("  IR recall, error > 3 noise deviations from the noise-free reading",
                       f"{_pct(pooled['noise_free_recall'])} of {pooled['noise_free_detectable']}", "(reported)", None)]
        if "world" in pooled:
            w = pooled["world"]
            lines.append(line("  of them, reading within 3 noise deviations of the noise-free reading",
                              f"{w['near_world']} ({w['near_world_flagged']} flagged); recall on the other "
                              f"{w['far_detectable']}: {_pct(w['recall_far'])}", "(reported)", None))
            lines.append(line("  a per-reading test knowing the noise-free reading, at 0.5% false alarms",
                              f"recall {_pct(w['oracle_recall'])} (gate {w['oracle_gate'][0]:.2f}.."
                              f"{w['oracle_gate'][1]:.2f} deviations)", "(bound)", None))
        if pooled["localisation_error_mm"]:
            loc, dead = pooled["localisation_error_mm"], pooled["dead_reckoning_error_mm"]
            for name, errors in (("  localisation error against the simulator's pose", loc),
                                 ("  dead reckoning on the same counts", dead)):
                lines.append(line(name, f"median {np.median([e['median'] for e in errors]):.2f} mm, "
                                        f"worst run p90 {max(e['p90'] for e in errors):.2f} mm", "(reported)", None))
        lines += per_fault_lines(pooled["per_fault"])
    return lines


def wheel_section(out: dict, details: dict, loop_times: dict) -> tuple[list[str], dict, dict]:
    wheel_base = load_mission(bundled("service_wheel"))
    masked_runs, fallback_runs = [], []
    for sequence in ("m_shaped", "labyrinth"):
        ratios, unmasked = [], []
        for seed in WHEEL_SEEDS:
            r = wheel_runs(with_changes(wheel_base, seed, **{"agv.sequence": sequence}), times=loop_times)
            masked_runs.append(r["masked"])
            fallback_runs.append(r["no_desired"])
            ratios.append(r["masked"]["rms_m"] / r["fault_free"]["rms_m"])
            unmasked.append(r["unmasked"]["rms_m"] / r["fault_free"]["rms_m"])
            details.setdefault("wheel_rms_mm", []).append({"sequence": sequence, "seed": seed,
                                                           **{k: 1e3 * v["rms_m"] for k, v in r.items()}})
        out[f"rms_ratio_{sequence}"] = float(max(ratios))
        out[f"rms_unmasked_ratio_{sequence}"] = float(max(unmasked))
    wheel, fallback = pool(masked_runs, "wheel"), pool(fallback_runs, "wheel")
    details["wheel"], details["wheel_no_desired"] = wheel, fallback
    out["wheel_recall"], out["wheel_false_alarm"] = wheel["recall"], wheel["false_alarm"]
    lines = [f"Wheel commands in the loop, service_wheel (M-shaped, labyrinth), seeds {list(WHEEL_SEEDS)}, desired shared:",
             line("  wheel failed-command recall", f"{_pct(wheel['recall'])} of {wheel['detectable']}", ">= 99.9%",
                  (wheel["recall"] or 0) >= 0.999),
             line("  wheel false alarms per clean value", _pct(wheel["false_alarm"]), "<= 0.1%",
                  (wheel["false_alarm"] or 0) <= 0.001)]
    for seq in ("m_shaped", "labyrinth"):
        lines.append(line(f"  masked RMS / fault-free RMS, {seq} (worst)", f"{out[f'rms_ratio_{seq}']:.3f}", "<= 1.1",
                          out[f"rms_ratio_{seq}"] <= 1.1))
        lines.append(line(f"  unmasked RMS / fault-free RMS, {seq} (worst)", f"{out[f'rms_unmasked_ratio_{seq}']:.3f}",
                          "(printed beside)", None))
    # without the desired command: what masking does to the tracking, against leaving the commands alone
    no_desired = [r["no_desired"] / r["unmasked"] for r in details["wheel_rms_mm"]]
    out["rms_no_desired_over_unmasked"] = no_desired
    lines += ["  without the desired command shared (Kalman fallback on the command plus the controller's gain times the counts):",
              line("    wheel recall / false alarms", f"{_pct(fallback['recall'])} / {_pct(fallback['false_alarm'])}",
                   "(reported)", None),
              line("    masked RMS / unmasked RMS, per run", " ".join(f"{x:.2f}" for x in no_desired)
                   + f" (worse than unmasked in {sum(x > 1 for x in no_desired)} of {len(no_desired)})", "(reported)", None)]
    for kind, f in sorted(wheel["per_fault"].items()):
        fb = fallback["per_fault"].get(kind, {})
        lines.append(line(f"    {kind}", f"{_pct(f['recall'])} (fallback {_pct(fb.get('recall'))})", "", None))
    return lines, wheel, fallback


def accuracy(true, pred) -> float:
    return float(np.mean([t == p for t, p in zip(true, pred)]))


def grasp_section(args, out: dict, details: dict) -> list[str]:
    try:
        lp1 = resolve_data_path(args.data)
    except DatasetError as exc:
        lp1, missing = None, str(exc)
    if lp1 is not None:
        d = read_lp(lp1)
        true, pred = grasp_cv(d, args.lp1_repeats)
        acc = out["grasp_accuracy_real_lp1"] = accuracy(true, pred)
        details["grasp_real_lp1"] = {"accuracy": acc, "windows": len(true), "classes": list(d.classes),
                                     "confusion": confusion(true, pred, d.classes), "repeats": args.lp1_repeats}
        lines = [f"Grasps, real LP1 replayed through the service, 5-fold CV x {args.lp1_repeats} (random_state 0):",
                 line("  accuracy", f"{_pct(acc)} of {len(true)}", ">= 97.84%", acc >= 0.9784),
                 f"  confusion (rows true, columns predicted; {', '.join(d.classes)}): {details['grasp_real_lp1']['confusion']}"]
    else:
        out["grasp_accuracy_real_lp1"] = None
        lines = [f"Grasps, real LP1: not measured: {missing}"]

    tr_d = twin_file(args.cache, 1, 24 if args.quick else 88)
    svc = PredictorService({"streams": [WRENCH.name]})
    fit_grasp(svc, tr_d.windows, tr_d.y, tr_d.classes)
    classifier = svc.classifier
    true, pred, loop_true, loop_pred, agree, per_set = [], [], [], [], [], {}
    for seed, instances in TWIN_TEST[:1] if args.quick else TWIN_TEST:
        n = 24 if args.quick else instances
        te_d = twin_file(args.cache, seed, n)
        got = grasp_replay(svc, te_d.windows)
        loop = grasp_loop(classifier, n, seed)
        per_set[f"seed {seed}"] = {"windows": n, "accuracy": accuracy(te_d.labels, got),
                                   "loop_accuracy": accuracy(loop["true"], loop["pred"]),
                                   "onset_agreement": loop["onset_agreement"]}
        true += list(te_d.labels)
        pred += got
        loop_true += loop["true"]
        loop_pred += loop["pred"]
        agree += loop["agree"]
    acc = out["grasp_accuracy_twin"] = accuracy(true, pred)
    details["grasp_twin"] = {"accuracy": acc, "windows": len(true), "classes": list(tr_d.classes),
                             "confusion": confusion(true, pred, tr_d.classes), "per_set": per_set}
    sets = ", ".join(f"{k}: {_pct(v['accuracy'])} of {v['windows']}" for k, v in per_set.items())
    lines += [f"Grasps, twin windows (celltwin dataset lp1: seed 1's {len(tr_d.y)} windows train; "
              f"{' and '.join(per_set)} test), replayed through the service:",
              line("  accuracy", f"{_pct(acc)} of {len(true)}", ">= 99%", acc >= 0.99),
              f"  per test file: {sets}",
              f"  confusion (rows true, columns predicted; {', '.join(tr_d.classes)}): {details['grasp_twin']['confusion']}"]
    acc_loop = out["grasp_accuracy_twin_loop"] = accuracy(loop_true, loop_pred)
    details["grasp_twin_loop"] = {"accuracy": acc_loop, "episodes": len(loop_true), "onset_agreement": float(np.mean(agree)),
                                  "confusion": confusion(loop_true, loop_pred, tr_d.classes)}
    sets = ", ".join(f"{k}: {_pct(v['loop_accuracy'])} (onset agreement {_pct(v['onset_agreement'])})"
                     for k, v in per_set.items())
    lines += ["Grasps in the loop: the same staged episodes run again with the service as the Twin's masker "
              "(its own onset, window and verdict; no onset = normal):",
              line("  accuracy", f"{_pct(acc_loop)} of {len(loop_true)}", ">= 99%", acc_loop >= 0.99),
              f"  onset fired exactly where the robot's monitor fired: {_pct(float(np.mean(agree)))}",
              f"  per test file: {sets}",
              f"  confusion: {details['grasp_twin_loop']['confusion']}"]
    campaign = grasp_campaign(load_mission(bundled("grasp_campaign")), classifier, CAMPAIGN_SEEDS[: 1 if args.quick else None],
                              8 if args.quick else CAMPAIGN_APPROACHES, CAMPAIGN_MIX)
    kept = [(t, p) for t, p, m in zip(campaign["true"], campaign["pred"], campaign["matched"]) if m]
    other = [(t, p) for t, p, m in zip(campaign["true"], campaign["pred"], campaign["matched"]) if not m]
    acc_mission = out["grasp_accuracy_twin_mission"] = float(np.mean([t == p for t, p in kept]))
    details["grasp_twin_mission"] = {
        "accuracy": acc_mission, "approaches": len(campaign["true"]), "confirmed": len(kept),
        "verdicts": campaign["verdicts"], "seeds": campaign["seeds"],
        "confusion": confusion([t for t, _ in kept], [p for _, p in kept], tr_d.classes),
        "unconfirmed": [{"staged": t, "service": p} for t, p in other]}
    lines += [f"Grasps in a mission's own approaches: grasp_campaign seeds {campaign['seeds']}, "
              f"{len(campaign['true']) // len(campaign['seeds'])} approaches each in the real file's mix, the service "
              f"as the masker (its prequential verdicts; no verdict = normal):",
              line("  accuracy, approaches whose staged outcome the robot's rule confirmed",
                   f"{_pct(acc_mission)} of {len(kept)}", ">= 99%", acc_mission >= 0.99),
              f"  confusion: {details['grasp_twin_mission']['confusion']}",
              f"  staged failures that did not happen (the robot's rule saw none; a campaign does not draw again): "
              f"{len(other)}, the service read {sum(p == 'normal' for _, p in other)} of them as normal"]
    return lines


def timing_section(model: Path, out: dict, details: dict, loop_times: dict, other_times: dict, ir_times: list) -> list[str]:
    p50, p99 = percentiles_us(t for ts in loop_times.values() for t in ts)
    out["observe_p50_us"], out["observe_p99_us"] = p50, p99
    per_stream = {s: percentiles_us(t) for s, t in loop_times.items()}
    per_stream[f"{IR.name} (dataset replay, no map)"] = percentiles_us(ir_times)
    for key, times in other_times.items():
        if IR.name in times:
            per_stream[f"{IR.name} ({key})"] = percentiles_us(times[IR.name])
    details["observe_us"] = per_stream
    load = details["observe_load_average"] = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    baseline = filterpy_step_us()
    isolated = details["observe_isolated_us"] = isolated_observe_us(model)
    details["filterpy_predict_update_us"] = baseline
    out["observe_p50_ratio_to_filterpy"] = p50 / baseline
    lines = [f"Per observe (every call of the localised IR runs and the masked wheel runs above; load average "
             f"{load:.1f} on {os.cpu_count()} cores):",
             line("  p50", f"{p50:.1f} us", "<= 20 us", p50 <= 20), line("  p99", f"{p99:.1f} us", "<= 100 us", p99 <= 100)]
    lines += [line(f"    {s}", f"p50 {a:.1f} us, p99 {b:.1f} us", "", None) for s, (a, b) in per_stream.items()]
    lines += [line("  baseline: one filterpy predict + update (1 element), same process", f"{baseline:.1f} us", "(reported)", None),
              line("  observe p50 / filterpy predict + update", f"{p50 / baseline:.2f}", "(reported)", None),
              "  the same calls back to back, outside the twin's loop (warm caches), p50 / p99:"]
    lines += [line(f"    {s}", f"p50 {a:.1f} us, p99 {b:.1f} us", "", None) for s, (a, b) in isolated.items()]
    return lines + loop_baseline_lines(model, out, details)


def loop_baseline_lines(model: Path, out: dict, details: dict) -> list[str]:
    """The headline configuration's calls again, on one run of each kind (``service_ir`` at
    ``IR_SEEDS[0]`` localised, warm-started from ``model``; ``service_wheel`` at ``WHEEL_SEEDS[0]``,
    a cold service), each observe's wall and CPU time beside a filterpy step taken right after it in
    the same loop (:class:`observe_times.LoopTimer`): the baseline with caches as cold as the
    observe's, and the observe's time without the time the machine gave other processes."""
    rows: list = []
    run_once("service_ir", IR_SEEDS[0], hashlib.sha256(), rows, service=load_service(model))
    run_once("service_wheel", WHEEL_SEEDS[0], hashlib.sha256(), rows)
    pooled = summary(rows, lambda r: True)
    per_stream = {s: summary(rows, lambda r, s=s: r[1] == s) for s in dict.fromkeys(r[1] for r in rows)}
    details["observe_beside_filterpy"] = {"pooled": pooled, "per_stream": per_stream}
    (w50, w99), (c50, c99), f50 = pooled["wall_us"], pooled["cpu_us"], pooled["filterpy_wall_us"][0]
    fc50 = pooled["filterpy_cpu_us"][0]
    out["observe_cpu_p50_us"], out["observe_cpu_p99_us"], out["filterpy_loop_p50_us"] = c50, c99, f50
    out["observe_p50_ratio_to_filterpy_loop"], out["observe_p99_ratio_to_filterpy_loop"] = w50 / f50, w99 / f50
    lines = [f"  in the loop beside a filterpy step after each observe (service_ir seed {IR_SEEDS[0]} localised, "
             f"service_wheel seed {WHEEL_SEEDS[0]}; {pooled['calls']} calls; the targets as ratios: 20 and 100 us "
             f"over a 19 us step):",
             line("    observe wall p50 / p99", f"{w50:.1f} / {w99:.1f} us", "<= 20 / <= 100 us", w50 <= 20 and w99 <= 100),
             line("    observe CPU p50 / p99 (the thread's own time)", f"{c50:.1f} / {c99:.1f} us", "(reported)", None),
             line("    filterpy predict + update in the loop, p50 wall / CPU", f"{f50:.1f} / {fc50:.1f} us", "(reported)", None),
             line("    observe wall p50 and p99 / filterpy's p50", f"{w50 / f50:.2f} and {w99 / f50:.2f}", "<= 1.05 and <= 5.3",
                  w50 <= 1.05 * f50 and w99 <= 5.3 * f50),
             line("    the same on CPU times", f"{c50 / fc50:.2f} and {c99 / fc50:.2f}", "(reported)", None)]
    return lines + [line(f"      {s}", f"wall {f['wall_us'][0]:.1f} / {f['wall_us'][1]:.1f}, CPU {f['cpu_us'][0]:.1f} / "
                                      f"{f['cpu_us'][1]:.1f} us", "", None) for s, f in per_stream.items()]


def slow_lines(rows: list[dict]) -> list[str]:
    lines = [f"Slow faults (bias, drift) on service_ir seeds {list(SLOW_SEEDS)}, warm model, learning off, without "
             f"and with the map prediction (from the AGV's own localisation):"]
    for r in rows:
        what = (f"{'map ' if r['map'] else ''}{r['fault']} {', '.join(f'{k} {v:g}' for k, v in r['params'].items())} "
                f"on sensor {r['sensor']}")
        if "delay_s" in r:
            lines.append(f"    seed {r['seed']} {what:<38} detected after {r['delay_s']:.2f} s at {r['size_at_detection']:.0f} "
                         f"counts off; {100 * r['flagged']:.0f}% of its {r['readings']} readings flagged (largest error "
                         f"{r['max_size']:.0f})")
        else:
            lines.append(f"    seed {r['seed']} {what:<38} not detected in {r['readings']} readings (largest error "
                         f"{r['max_size']:.0f} counts)")
    return lines


def drift_lines(mission, d: dict, readings: int) -> list[str]:
    window, onset_s = DRIFT_WINDOW, d["onset_s"]
    period_s = IR.period_ms * 1e-3
    level, dip, recovered = d["before"], d["lowest_after"], d["recovered_at_s"]
    lines = [f"Drift: service_drift seed {mission.seed}, warm start without covers ({readings} readings), covers from "
             f"{onset_s:.0f} s; prequential recall per {window} readings ({window * period_s:.0f} s), learning on / off:"]
    for (t, r, fa), (_, r_off, fa_off) in zip(d["curve_learning"], d["curve_frozen"]):
        lines.append(f"    t {t:5.1f} s  recall {_pct(r):>8} / {_pct(r_off):>8}   false alarms {_pct(fa):>6} / {_pct(fa_off):>6}")
    if level is not None and dip is not None:
        lines.append(f"  before the covers {_pct(level)}; lowest after {_pct(dip)}; first back within 5 points for two "
                     f"windows " + (f"at t = {recovered:.1f} s ({recovered - onset_s:.1f} s after the onset)" if recovered else
                                    "not within the mission"))
    on, off = d["after_onset_learning"], d["after_onset_frozen"]
    lines.append(f"  after the onset, mean windowed recall / false alarms: learning on {_pct(on[0])} / "
                 f"{_pct(on[1])}, off {_pct(off[0])} / {_pct(off[1])}")
    try:
        lines.append(f"  plot: {plot_drift(d, ROOT / 'docs' / 'service_drift.png').relative_to(ROOT)}")
    except ImportError:
        lines.append("  plot: not drawn: matplotlib is not installed")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--data", type=Path, default=None,
                        help="folder with lp1.data, or the file (default $CELLTWIN_UCI_DATA); without it the real LP1 figure is not measured")
    parser.add_argument("--cache", type=Path, default=ROOT / "runs" / "bench_service")
    parser.add_argument("--ir-train-episodes", type=int, default=240)
    parser.add_argument("--ir-test-episodes", type=int, default=100)
    parser.add_argument("--lp1-repeats", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="small counts for a smoke run")
    parser.add_argument("--no-components", action="store_true",
                        help="leave out the default mission and the other watchers' benches (COMPONENTS)")
    args = parser.parse_args()
    if args.quick:
        args.ir_train_episodes, args.ir_test_episodes, args.lp1_repeats = 30, 10, 1
    args.cache.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    out: dict = {}
    details: dict = {}
    loop_times: dict[str, list[int]] = {}
    """Observe times of the headline configuration: the localised IR runs and the masked wheel runs."""
    other_times: dict[str, dict[str, list[int]]] = {}

    lines, model, dataset_train, ir_times = ir_dataset_section(args, out, details)
    lines += ir_loop_section(args, model, details, loop_times, other_times)
    headline, by_map = details["ir_loop_localised"]["pooled"], details["ir_loop_map"]["pooled"]
    out["ir_recall"], out["ir_false_alarm"] = headline["recall"], headline["false_alarm"]
    out["ir_false_alarm_per_reading"] = headline["false_alarm_per_reading"]
    out["side_accuracy"] = headline["side_faulted_accuracy"]
    out["ir_loop_map_recall"], out["ir_loop_map_false_alarm"] = by_map["recall"], by_map["false_alarm"]
    out["side_accuracy_loop_map"] = by_map["side_faulted_accuracy"]
    wheel_text, wheel, fallback = wheel_section(out, details, loop_times)
    lines += wheel_text
    lines += grasp_section(args, out, details)
    lines += timing_section(model, out, details, loop_times, other_times, ir_times)

    per_fault = {f"ir/{k}": v for k, v in headline["per_fault"].items()}
    per_fault.update({f"ir_dataset/{k}": v for k, v in details["ir_dataset"]["per_fault"].items()})
    per_fault.update({f"ir_loop_map/{k}": v for k, v in by_map["per_fault"].items()})
    per_fault.update({f"wheel/{k}": v for k, v in wheel["per_fault"].items()})
    per_fault.update({f"wheel_no_desired/{k}": v for k, v in fallback["per_fault"].items()})
    out["per_fault"] = per_fault
    details["slow_faults"] = slow_faults(load_mission(bundled("service_ir")), model, SLOW_SEEDS)
    lines += slow_lines(details["slow_faults"])
    drift_mission = load_mission(bundled("service_drift"))
    details["drift"], readings = drift_curves(drift_mission, dataset_train, args.cache / "service-no-covers.npz",
                                              window=DRIFT_WINDOW)
    lines += drift_lines(drift_mission, details["drift"], readings)
    if not args.no_components:
        lines += default_mission_section(out, details)
        lines += components_section(args, out, details)
    lines.append(f"wall time {time.perf_counter() - started:.0f} s; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("\n".join(lines))
    if args.json is not None:
        args.json.write_text(json.dumps({**out, "details": details}, indent=1, default=float))
        print(f"json: {args.json}")


if __name__ == "__main__":
    main()
