"""The wrench watcher's figures, on missions and seeds the tests do not use.

* **In the loop**: the bundled ``shift`` at seeds 17, 18, 19 and ``service_wrench`` at seeds 5, 6
  (``--quick``: one seed each), the service as the masker in ``mode: mask``, learning on, the
  default classifier set. Each figure twice, on the same missions and seeds: with the wrench
  watcher (``wrench``, the catalogue's) and with the grasp monitor alone (``grasp``). Per
  value the fault layer's ground truth (a tap on it, never the service's input). Detectable: the
  error against the healthy reading beyond 3 noise deviations of the channel, or not finite
  (:func:`predictor.service.scoring.detectable`). Contact: the values of the grasp windows a
  monitor opens on the healthy wrench (the true stream, with the same joint commands and the
  arm's skill phases); the targets are out of contact. False onsets: windows the service opened
  on an onset that no onset window of the healthy wrench started within two samples of; the
  windows an approach phase closes at its end (no onset opened one in it: its verdict says
  ``"onset": false``) are counted apart, on both sides. These missions' approaches are normal
  (the rule does not fire in them), so they have no contact.
* **With contacts**: ``grasp_campaign`` at seeds 5, 6, 7 (``--quick``: 5) with the wrench faults
  of ``service_wrench``: the staged collisions, front collisions and obstructions give the
  contacts; the same figures, in and out of the healthy wrench's windows (a contact that lasts
  past its window's 15 samples counts out of it), the false onsets, and how many of the healthy
  wrench's windows the service opened on time (within two samples).
* **The grasp campaign**: the bundled ``grasp_campaign`` at seeds 5, 6, 7 (``--quick``: 5) in
  ``mode: mask`` with the default classifier, per watcher: the service's grasp accuracy (its
  paired verdicts) and the approaches the robot's own rule, which reads the masked wrench,
  reported as staged.
* **Grasps under F/T faults**: the 88 real LP1 windows, each replayed through a fresh service
  (onset from the file, no joint commands) with the default classifier
  (``predictor/bundled/grasp_twin_forest.npz``), per watcher: fault-free and, ``--repeats``
  times each, with one fault of the shift's kinds and parameters (cycled) injected by the fault
  layer from a random sample (1..10) for 2 to 6 samples, on every channel or on one to three of
  them (the same faulted windows for both), per fault kind too; beside them the classifier's own
  score on the file (``bench/grasp_ft_faults.py``, which runs this part alone).
* **Observe time**: the wrench's observe in the loop (p50, p99 µs of wall time, the classifier's
  call at a window's end left out), the CPU time of the same calls (``time.thread_time_ns``: on a
  shared machine the wall time's tail is the time the process waited for a core), beside a
  filterpy ``KalmanFilter`` predict + update in the same process.

``--runs NAME:SEED,...`` replaces the loop's missions and seeds (seeds the figures were not tuned
on: ``--runs shift:20,shift:21,shift:22,service_wrench:7,service_wrench:8,service_wrench:9``);
``--contact-seeds S,...`` the seeds of the runs with contacts (the contact figures were tuned on
31..42; 5, 6, 7 are held out).

``--json FILE`` writes the headline figures (``wrench_recall``, ``wrench_false_alarm``, ...; each
also ``..._monitor_alone``) and the machine's load (``os.getloadavg()``) before and after.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from common.devices import WRIST_FT  # noqa: E402
from common.errors import UserError  # noqa: E402
from common.streams import JOINT_CMD, PHASE_EVENTS, PREDICTOR_EVENTS, WRENCH  # noqa: E402
from faults.registry import fault_kinds  # noqa: E402
from grasp_ft_faults import lp1_figures  # noqa: E402  (the part "Grasps under F/T faults")
from missions.evaluation import StageRecorder, TruthTap, evaluate  # noqa: E402
from missions.evaluation.timing import filterpy_step_us, percentiles_us  # noqa: E402
from missions.files import bundled  # noqa: E402
from missions.runner import build_twin, load_mission, run_info, run_mission  # noqa: E402
from missions.schema import Mission  # noqa: E402
from predictor.datasets import DatasetError, resolve_data_path  # noqa: E402
from predictor.modelio import load_model  # noqa: E402
from predictor.service import PredictorService  # noqa: E402
from predictor.service.grasp_monitor import GraspMonitor  # noqa: E402
from predictor.service.scoring import detectable, detection  # noqa: E402
from predictor.service.settings import ServiceSettings  # noqa: E402

RUNS = (("shift", (17, 18, 19)), ("service_wrench", (5, 6)))
CONTACT_RUNS = (("grasp_campaign+service_wrench", (5, 6, 7)),)
"""Runs with contacts: the bundled ``grasp_campaign`` (staged collisions, front collisions and
obstructions, one approach after another) with the wrench faults of ``service_wrench``."""
NOISE = np.array(WRIST_FT.noise_std_counts)
MODEL = ROOT / "predictor" / "bundled" / "grasp_twin_forest.npz"
CAMPAIGN_SEEDS = (5, 6, 7)


def pct(v) -> str:
    return "n/a" if v is None else f"{100 * v:.2f}%"


def mission_at(name: str, seed: int, watcher: str | None = None) -> Mission:
    """The bundled mission ``name`` at ``seed`` (``NAME+OTHER``: NAME with the faults of OTHER);
    ``watcher`` chooses the wrench's watcher (the mission's, or the catalogue's, by default)."""
    name, _, faults_of = name.partition("+")
    data = load_mission(bundled(name)).model_dump()
    data["seed"] = seed
    if faults_of:  # NAME+OTHER: NAME with OTHER's faults
        data["faults"] = load_mission(bundled(faults_of)).model_dump()["faults"]
    if watcher is not None:
        params = dict(data["predictor"].get("params") or {})
        params["watchers"] = {**params.get("watchers", {}), WRENCH.name: watcher}
        data["predictor"]["params"] = params
    return Mission.model_validate(data)


def run(name: str, seed: int, watcher: str | None = None) -> dict:
    """One mission run with its stages, ground truth, the service's windows and observe times;
    ``watcher`` as in :func:`mission_at`."""
    mission = mission_at(name, seed, watcher)
    streams = (WRENCH.name, JOINT_CMD.name)
    recorder = StageRecorder(streams)
    twin = build_twin(mission, sink=recorder)
    tap = TruthTap(twin.faults, streams)
    twin.faults = tap
    service = twin.masker
    # the default classifier, timed apart: its call at a window's end is not the watcher's
    classifier = Timed(load_model(MODEL))
    service.set_classifier(classifier)
    times: list[int] = []
    cpu_times: list[int] = []
    inner, clock, cpu = service.observe, time.perf_counter_ns, time.thread_time_ns

    def observe(stream, t_ns, values):
        classifier.spent = classifier.spent_cpu = 0
        t0, c0 = clock(), cpu()
        v = inner(stream, t_ns, values)
        if stream == WRENCH.name:
            times.append(clock() - t0 - classifier.spent)
            cpu_times.append(cpu() - c0 - classifier.spent_cpu)
        return v

    service.observe = observe
    twin.run_episode(run_info(mission, twin.world.dt_ns), math.ceil(mission.max_duration_s / twin.world.dt_s))
    out = {k: recorder.stage(WRENCH.name, k) for k in ("true", "observed", "masked", "flags")}
    out["t"] = np.array(recorder.times[WRENCH.topic("true")])
    out["failed"] = np.array([f for _, f, _ in tap.truth[WRENCH.name]])
    out["kind"] = np.array([k for _, _, k in tap.truth[WRENCH.name]])
    out["cmd"] = recorder.stage(JOINT_CMD.name, "true")
    out["cmd_t"] = np.array(recorder.times[JOINT_CMD.topic("true")])
    out["phases"] = [(e.t_ns, e.data) for e in recorder.events if e.topic == PHASE_EVENTS]
    verdicts = [e for e in recorder.events if e.topic == PREDICTOR_EVENTS and e.kind == "grasp_verdict"]
    out["onsets"] = [e.data["window_start_ns"] for e in verdicts if e.data.get("onset", True)]
    out["phase_ends"] = len(verdicts) - len(out["onsets"])
    out["times"], out["cpu_times"], out["classify_times"] = times, cpu_times, classifier.calls
    return out


class Timed:
    """A window classifier whose calls are timed (wall and CPU ns), so an observe's time can
    leave its classifier's call out."""

    def __init__(self, inner) -> None:
        self.inner, self.classes = inner, inner.classes
        self.spent = self.spent_cpu = 0
        self.calls: list[int] = []

    def predict_proba(self, windows):
        t0, c0 = time.perf_counter_ns(), time.thread_time_ns()
        out = self.inner.predict_proba(windows)
        self.spent, self.spent_cpu = time.perf_counter_ns() - t0, time.thread_time_ns() - c0
        self.calls.append(self.spent)
        return out


def healthy_windows(r: dict) -> list[int]:
    """Starts of the windows an onset opened for a grasp monitor on the healthy wrench, with the
    same joint commands and the arm's skill phases, in the Twin's order at one time: the reading,
    the phase, the next command (the windows closed at an approach phase's end left out)."""
    monitor = GraspMonitor(WRENCH, ServiceSettings())
    events = sorted([(t, 2, c) for t, c in zip(r["cmd_t"], r["cmd"])] + [(t, 0, v) for t, v in zip(r["t"], r["true"])]
                    + [(t, 1, d) for t, d in r["phases"]], key=lambda e: (e[0], e[1]))
    nothing = np.zeros(6, dtype=bool)
    for t, k, value in events:
        if k == 2:
            monitor.command(int(t), value)
        elif k == 1:
            monitor.share(PHASE_EVENTS, int(t), value)
        else:
            monitor.observe(int(t), value, nothing)
    return [e.data["window_start_ns"] for e in monitor.events if e.data.get("onset", True)]


def loop_figures(quick: bool, watcher: str, missions=RUNS) -> tuple[dict, list[str]]:
    runs, protocol = [], []
    for name, seeds in missions:
        for seed in seeds[:1] if quick else seeds:
            runs.append(run(name, seed, watcher))
            protocol.append(f"{name} seed {seed}")
    flags, failed, found, kind, contact, times, cpu_times, classify = [], [], [], [], [], [], [], []
    false_onsets = onsets = on_time = healthy = phase_ends = 0
    period = round(WRENCH.period_ms * 1e6)
    for r in runs:
        fd = detectable(r["true"], r["observed"], r["failed"], NOISE, 8190.0)
        starts = healthy_windows(r)
        inside = np.zeros(len(r["t"]), dtype=bool)
        for s in starts:
            inside |= (r["t"] >= s) & (r["t"] < s + 15 * period)
        contact.append(np.repeat(inside[:, None], 6, axis=1))
        flags.append(r["flags"]), failed.append(r["failed"]), found.append(fd), kind.append(r["kind"])
        onsets += len(r["onsets"])
        phase_ends += r["phase_ends"]
        false_onsets += sum(1 for o in r["onsets"] if not any(abs(o - s) <= 2 * period for s in starts))
        healthy += len(starts)
        on_time += sum(1 for s in starts if any(abs(o - s) <= 2 * period for o in r["onsets"]))
        times += r["times"]
        cpu_times += r["cpu_times"]
        classify += r["classify_times"]
    flags, failed, found, kind, contact = (np.vstack(a) for a in (flags, failed, found, kind, contact))
    free = detection(flags[~contact], failed[~contact], found[~contact], kind[~contact], fault_kinds())
    touch = detection(flags[contact], failed[contact], found[contact])
    return {"protocol": protocol, "free": free, "contact": touch, "false_onsets": false_onsets, "onsets": onsets,
            "phase_ends": phase_ends,
            "healthy_windows": healthy, "on_time": on_time,
            "observe_us": percentiles_us(times), "observe_cpu_us": percentiles_us(cpu_times),
            "over_1ms": float(np.mean(np.array(times) > 1e6)),
            "classify_us": float(np.median(classify)) / 1e3 if classify else None}, protocol


def campaign_figures(seeds: tuple[int, ...], watchers: tuple[str, ...]) -> dict:
    """Per watcher: the bundled ``grasp_campaign`` in ``mode: mask`` with the default classifier,
    per seed: the service's grasp accuracy (paired verdicts over staged approaches) and how many
    approaches the robot's own detector (reading the masked wrench) reported as staged."""
    classifier = load_model(MODEL)
    out: dict = {}
    for watcher in watchers:
        rows = []
        for seed in seeds:
            service = PredictorService({"watchers": {WRENCH.name: watcher}})
            service.set_classifier(classifier)
            g = evaluate(mission_at("grasp_campaign", seed), mode="mask", service=service)["grasp"]
            # the robot's own detector in the same mission (it reads the masked wrench)
            summary = run_mission(mission_at("grasp_campaign", seed, watcher))
            rows.append({"seed": seed, "accuracy": g["accuracy"], "judged": g["judged"], "staged": g["staged"],
                         "as_staged": summary.units["campaign"]["as_staged"]})
        out[watcher] = {"runs": rows, "accuracy": float(np.mean([r["accuracy"] for r in rows])),
                        "as_staged": int(sum(r["as_staged"] for r in rows)),
                        "approaches": int(sum(r["staged"] for r in rows))}
    return out


def parse_runs(text: str) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """``NAME:SEED,...`` as (mission, seeds) pairs in the order first named."""
    out: dict[str, list[int]] = {}
    for item in text.split(","):
        name, sep, seed = item.strip().partition(":")
        if not sep or not seed.strip().isdigit():
            raise UserError(f"--runs: expected NAME:SEED, got {item!r}")
        bundled(name)  # an unknown mission is a UserError naming it
        out.setdefault(name, []).append(int(seed))
    return tuple((name, tuple(seeds)) for name, seeds in out.items())


def parse_contact_seeds(text: str) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """``S,...`` as the runs with contacts at those seeds."""
    items = [item.strip() for item in text.split(",")]
    if not items or not all(item.isdigit() for item in items):
        raise UserError(f"--contact-seeds: expected comma-separated seeds, got {text!r}")
    return ((CONTACT_RUNS[0][0], tuple(int(item) for item in items)),)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--runs", help="the loop's missions and seeds instead of the bench's, as NAME:SEED,... "
                                   "(e.g. seeds the figures were not tuned on: shift:20,shift:21,service_wrench:7)")
    ap.add_argument("--contact-seeds", help="the seeds of the runs with contacts instead of 5,6,7 (e.g. 31,32,...,42)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--data", help="the LP1 file, or its folder (default: lp1.data in $CELLTWIN_UCI_DATA)")
    ap.add_argument("--json")
    args = ap.parse_args()
    load_before = os.getloadavg()
    try:
        missions = RUNS if args.runs is None else parse_runs(args.runs)
        contact_runs = CONTACT_RUNS if args.contact_seeds is None else parse_contact_seeds(args.contact_seeds)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    loop, protocol = loop_figures(args.quick, "wrench", missions)
    alone, _ = loop_figures(args.quick, "grasp", missions)
    free, touch, afree = loop["free"], loop["contact"], alone["free"]
    print("protocol: " + "; ".join(protocol) + f" (mode mask, learning on, the default classifier); {free['detectable']} "
          f"detectable failed values out of contact, {free['values'] - free['failed']} clean; {touch['detectable']} "
          f"and {touch['values'] - touch['failed']} in the healthy wrench's grasp windows; {loop['onsets']} windows "
          f"opened ({alone['onsets']} with the monitor alone)")
    print("figure: the wrench watcher | the grasp monitor alone (watchers: {arm/wrench: grasp}), same runs")
    print(f"wrench recall: {pct(free['recall'])} | {pct(afree['recall'])}   (target >= 99%)")
    print(f"wrench false alarm: {pct(free['false_alarm'])} | {pct(afree['false_alarm'])}   (target <= 0.5% per clean value)")
    print(f"wrench false onsets: {loop['false_onsets']} of {loop['onsets']} | {alone['false_onsets']} of "
          f"{alone['onsets']}   (target 0; windows closed at an approach's end, no onset: {loop['phase_ends']} | "
          f"{alone['phase_ends']})")
    for k, v in free.get("per_fault", {}).items():
        print(f"  recall {k}: {pct(v['recall'])} | {pct(afree['per_fault'][k]['recall'])} of {v['detectable']}")
    base = filterpy_step_us()
    p50, p99 = loop["observe_us"]
    a50, a99 = alone["observe_us"]
    (c50, c99), (ac50, ac99) = loop["observe_cpu_us"], alone["observe_cpu_us"]
    classify = "no window classified" if loop["classify_us"] is None else f"{loop['classify_us']:.0f} us at the median"
    print(f"wrench observe p50: {p50:.1f} us, p99: {p99:.1f} us | {a50:.1f}, {a99:.1f} us (target 20 / 100 us; the "
          f"classifier's call left out, {classify}); filterpy predict+update "
          f"{base:.1f} us: ratio p50 {p50 / base:.2f}, p99 {p99 / base:.2f}")
    print(f"  CPU time of the same calls (without the time the machine gave other processes): p50 {c50:.1f}, p99 "
          f"{c99:.1f} us | {ac50:.1f}, {ac99:.1f} us; calls over 1 ms of wall time: {pct(loop['over_1ms'])} | "
          f"{pct(alone['over_1ms'])}")
    out = {"wrench_recall": free["recall"], "wrench_false_alarm": free["false_alarm"],
           "wrench_false_onsets": loop["false_onsets"], "wrench_onsets": loop["onsets"],
           "wrench_phase_end_windows": loop["phase_ends"], "monitor_alone_phase_end_windows": alone["phase_ends"],
           "wrench_recall_per_kind": {k: v["recall"] for k, v in free.get("per_fault", {}).items()},
           "wrench_observe_us": loop["observe_us"], "wrench_observe_cpu_us": loop["observe_cpu_us"],
           "monitor_alone_observe_cpu_us": alone["observe_cpu_us"], "classify_us": loop["classify_us"],
           "filterpy_us": base, "protocol": protocol,
           "monitor_alone_recall": afree["recall"], "monitor_alone_false_alarm": afree["false_alarm"],
           "monitor_alone_false_onsets": alone["false_onsets"], "monitor_alone_onsets": alone["onsets"],
           "monitor_alone_observe_us": alone["observe_us"]}
    contact, contact_protocol = loop_figures(args.quick, "wrench", contact_runs)
    cf, ct = contact["free"], contact["contact"]
    print(f"with contacts: {'; '.join(contact_protocol)} (the campaign's approaches, the wrench faults of "
          f"service_wrench); {ct['detectable']} detectable failed values and {ct['values'] - ct['failed']} clean in "
          f"the healthy wrench's grasp windows, {cf['detectable']} and {cf['values'] - cf['failed']} out of them")
    print(f"wrench contact recall: {pct(ct['recall'])}; contact false alarm: {pct(ct['false_alarm'])} (no target)")
    print(f"wrench recall out of contact, with contacts: {pct(cf['recall'])}; false alarm: {pct(cf['false_alarm'])}; "
          f"false onsets: {contact['false_onsets']} of {contact['onsets']} (windows closed at an approach's end, "
          f"no onset: {contact['phase_ends']})")
    print(f"healthy windows opened on time, with contacts: {contact['on_time']} of {contact['healthy_windows']} "
          f"(a window of the service within two samples of the healthy wrench's)")
    for k, v in cf.get("per_fault", {}).items():
        print(f"  with contacts, out of their windows, recall {k}: {pct(v['recall'])} of {v['detectable']}")
    out.update({"wrench_contact_recall": ct["recall"], "wrench_contact_false_alarm": ct["false_alarm"],
                "wrench_contact_protocol": contact_protocol, "wrench_recall_with_contacts": cf["recall"],
                "wrench_false_alarm_with_contacts": cf["false_alarm"],
                "wrench_false_onsets_with_contacts": contact["false_onsets"],
                "wrench_onsets_with_contacts": contact["onsets"],
                "wrench_phase_end_windows_with_contacts": contact["phase_ends"],
                "wrench_healthy_windows_on_time_with_contacts": [contact["on_time"], contact["healthy_windows"]],
                "wrench_recall_with_contacts_per_kind": {k: v["recall"] for k, v in cf.get("per_fault", {}).items()}})
    seeds = (5,) if args.quick else CAMPAIGN_SEEDS
    c = campaign_figures(seeds, ("wrench", "grasp"))
    w, a = c["wrench"], c["grasp"]
    print(f"grasp_campaign seeds {', '.join(map(str, seeds))} (mode mask, default classifier): grasp accuracy "
          f"{pct(w['accuracy'])} | {pct(a['accuracy'])}; the robot's own rule as staged {w['as_staged']} | "
          f"{a['as_staged']} of {w['approaches']} approaches")
    out["grasp_accuracy_campaign"], out["grasp_accuracy_campaign_monitor_alone"] = w["accuracy"], a["accuracy"]
    out["campaign_as_staged"], out["campaign_as_staged_monitor_alone"] = ([x["as_staged"], x["approaches"]] for x in (w, a))
    try:
        data = resolve_data_path(args.data)
    except DatasetError:
        data = None
    if data is not None:
        g = lp1_figures(data, args.repeats, ("wrench", "grasp"))
        w, a = g["wrench"], g["grasp"]
        print(f"grasp accuracy real LP1 F/T faults: {pct(w['ft_faults'])} | {pct(a['ft_faults'])} "
              f"({g['faulted_windows']} faulted windows); fault-free: {pct(w['fault_free'])} | {pct(a['fault_free'])} "
              f"({g['windows']} windows; the classifier on the file: {pct(g['classifier'])})")
        for k, v in w["per_kind"].items():
            print(f"  F/T faults {k}: {pct(v)} | {pct(a['per_kind'][k])}")
        out["grasp_accuracy_real_lp1_ft_faults_per_kind"] = w["per_kind"]
        for field in ("ft_faults", "fault_free"):
            out[f"grasp_accuracy_real_lp1_{field}"], out[f"grasp_accuracy_real_lp1_{field}_monitor_alone"] = w[field], a[field]
        out["grasp_accuracy_real_lp1_classifier"] = g["classifier"]
    else:
        print("grasp accuracy real LP1: not measured (no --data / CELLTWIN_UCI_DATA)")
    out["load_before"], out["load_after"] = load_before, os.getloadavg()
    print("machine load (1, 5, 15 min) before: " + ", ".join(f"{x:.1f}" for x in load_before) + "; after: "
          + ", ".join(f"{x:.1f}" for x in out["load_after"]) + f" on {os.cpu_count()} cores")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
