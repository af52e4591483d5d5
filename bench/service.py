"""The predictor service's figures, each beside its target (issue 9), on missions, seeds and
datasets the tests do not use.

What it runs (``--quick`` shrinks every count for a smoke run; figures then are not the ones
docs/service.md quotes):

* **IR, dataset replay**: the twin's IR dataset (``celltwin dataset ir``) — training file
  ``--ir-train-episodes`` episodes of seed 1 with the bundled ``service_ir`` mission's readings at
  seeds 101..108 (run without a masker), test file ``--ir-test-episodes`` of seed 2 — the
  service warm-started on the first (:func:`predictor.service.fit.fit_ir`), then every test
  reading replayed through ``observe`` (prequential feedback on): recall on detectable failed
  values, false alarms per clean value and per reading, obstacle side from the masked readings,
  per fault kind, observe times.
* **IR, in the loop** (the headline IR figures): the bundled ``service_ir`` mission at seeds
  21..28 and ``obstacle_detection`` at seeds 31..34 with that model, ``mode: mask``, learning on,
  ``agv.localise: true``: the AGV localises itself from its encoders and its IR ring against the
  map (:mod:`robots.localise`) and shows the service each expected reading with its deviation
  (``predictor.share_expected``). Beside it, ``service_ir`` seeds 21..28 without the map
  (history, ring and classifier only), and with the map at the simulator's own pose (the twin's
  noise-free reading one physics step before the reading: the bound of a perfect localisation).
* **Wheel commands, in the loop**: the bundled ``service_wheel`` mission (M-shaped) and the same
  on the labyrinth sequence, seeds 41, 42, 43: fault-free (no faults), ``mode: off`` (unmasked)
  and ``mode: mask``; recall and false alarms, RMS distance of the true path from the model path
  (ratios to the fault-free run); and the fallback without the desired command shared.
* **Slow faults**: bias (+40, +100 counts) and drift ramps (40, 15 counts/s) on single front
  sensors of the ``service_ir`` square, seeds 61 and 62, the warm model with learning off, without
  and with the map prediction from the AGV's localisation: the delay to the first flag and the
  fault's size then.
* **Drift**: the bundled ``service_drift`` mission (covers, a kind the warm start never saw,
  from 20 s), learning on and off, from a model fitted on the IR dataset's episodes without
  covers; the prequential recall per 2 s, the recovery time, docs/service_drift.png.
* **Grasps**: the real LP1 under ``RepeatedStratifiedKFold(5, --lp1-repeats, random_state=0)``
  (the folds of ``bench/predictor_accuracy.py``), the fold's classifier trained by the service
  and every test window replayed sample by sample through ``observe`` (onset from the file, as
  the real monitor chose it); twin windows: ``celltwin dataset lp1`` seed 1 (88) to train, seed 2
  (88) and seed 3 (352) to test (:data:`TWIN_TEST`), replayed the same way, and those files'
  staged episodes run again with the service as the Twin's masker (its own onset detection,
  window and verdict; and whether its window is the robot's own); and a mission's own approaches:
  the bundled ``grasp_campaign`` at seeds 71..73, 30 approaches each in the real file's class mix,
  the service (with the twin-trained classifier) as the masker, its prequential verdicts judged
  against each approach's staged outcome (no verdict: normal).

The real LP1 comes from ``--data`` (the folder or the file; default ``$CELLTWIN_UCI_DATA``);
without it that figure is not measured. ``--json FILE`` writes the headline figures under the
keys of issue 9, plus ``details``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.streams import GRASP_EVENTS, IR, JOINT_CMD, WHEEL_CMD, WRENCH  # noqa: E402
from faults.registry import fault_kinds  # noqa: E402
from missions.cli_service import evaluate  # noqa: E402
from missions.files import bundled  # noqa: E402
from missions.runner import load_mission  # noqa: E402
from missions.schema import Mission  # noqa: E402
from predictor.service import PredictorService, load_service, save_service  # noqa: E402
from predictor.service.fit import fit_grasp, fit_ir  # noqa: E402
from predictor.service.scoring import confusion, detectable, detection, ir_noise, side_accuracy  # noqa: E402

IR_SEEDS = (21, 22, 23, 24, 25, 26, 27, 28)
OBSTACLE_SEEDS = (31, 32, 33, 34)
TRAIN_SEEDS = (101, 102, 103, 104, 105, 106, 107, 108)
WHEEL_SEEDS = (41, 42, 43)
CAMPAIGN_SEEDS = (71, 72, 73)
TWIN_TEST = ((2, 88), (3, 352))
"""The twin-window test files: (seed, instances) of ``celltwin dataset lp1``."""
CAMPAIGN_APPROACHES = 30


def _pct(v) -> str:
    return "n/a" if v is None else f"{100 * v:.2f}%"


def line(name: str, value: str, target: str, met: bool | None) -> str:
    mark = "" if met is None else ("  [met]" if met else "  [NOT met]")
    return f"{name:<44} {value:<28} target {target}{mark}"


def ir_dataset(cache: Path, episodes: int, seed: int) -> dict:
    from missions.datasets_agv import generate_ir, write_npz

    path = cache / f"ir-{episodes}-s{seed}.npz"
    if not path.exists():
        write_npz(path, generate_ir(episodes, seed))
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in ("true", "observed", "failed", "fault", "episode")}


def replay_ir(service: PredictorService, d: dict, learn: bool = True) -> tuple[dict, np.ndarray, list[int]]:
    watcher = service.watcher(IR.name)
    period = round(IR.period_ms * 1e6)
    flags, masked, times = [], [], []
    cuts = np.flatnonzero(np.diff(d["episode"]) != 0) + 1
    clock = time.perf_counter_ns
    for rows in np.split(np.arange(len(d["observed"])), cuts):
        watcher.reset_history()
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


def with_seed(mission: Mission, seed: int, **changes) -> Mission:
    data = mission.model_dump()
    data["seed"] = seed
    for key, value in changes.items():
        node = data
        *path, last = key.split(".")
        for p in path:
            node = node[p]
        node[last] = value
    return Mission.model_validate(data)


def merge(results: list[dict], key: str) -> dict:
    """Pooled detection counts over runs (recall and false alarms from summed counts)."""
    tot = {"detectable": 0, "hit": 0, "clean": 0, "false": 0, "readings": 0, "false_readings": 0}
    per: dict[str, list[int]] = {}
    for r in results:
        d = r[key]
        tot["detectable"] += d["detectable"]
        tot["hit"] += round((d["recall"] or 0) * d["detectable"])
        clean = d["values"] - d["failed"]
        tot["clean"] += clean
        tot["false"] += round((d["false_alarm"] or 0) * clean)
        n_read = d["values"] // (IR.size if key == "ir" else WHEEL_CMD.size)
        tot["readings"] += n_read
        tot["false_readings"] += round((d["false_alarm_per_reading"] or 0) * n_read)
        if d.get("noise_free_detectable"):
            tot["nf_detectable"] = tot.get("nf_detectable", 0) + d["noise_free_detectable"]
            tot["nf_hit"] = tot.get("nf_hit", 0) + round(d["noise_free_recall"] * d["noise_free_detectable"])
        if "world" in d:
            w, pool = d["world"], tot.setdefault("world", {"near_world": 0, "near_world_flagged": 0,
                                                            "far_detectable": 0, "far_hits": 0, "oracle_hits": 0,
                                                            "oracle_gates": []})
            for k in ("near_world", "near_world_flagged", "far_detectable", "far_hits", "oracle_hits"):
                pool[k] += w[k]
            pool["oracle_gates"].append(w["oracle_gate"])
        for kind, f in d.get("per_fault", {}).items():
            acc = per.setdefault(kind, [0, 0])
            acc[0] += round((f["recall"] or 0) * f["detectable"])
            acc[1] += f["detectable"]
    return {"recall": tot["hit"] / tot["detectable"] if tot["detectable"] else None, "detectable": tot["detectable"],
            "false_alarm": tot["false"] / tot["clean"] if tot["clean"] else None,
            "false_alarm_per_reading": tot["false_readings"] / tot["readings"] if tot["readings"] else None,
            "noise_free_recall": tot["nf_hit"] / tot["nf_detectable"] if tot.get("nf_detectable") else None,
            "noise_free_detectable": tot.get("nf_detectable", 0),
            "per_fault": {k: {"recall": h / n if n else None, "detectable": n} for k, (h, n) in per.items()},
            **({"world": _world(tot["world"], tot["detectable"])} if "world" in tot else {})}


def _world(pool: dict, detectable: int) -> dict:
    """Pooled :func:`predictor.service.scoring.against_world` counts."""
    return {"near_world": pool["near_world"], "near_world_flagged": pool["near_world_flagged"],
            "far_detectable": pool["far_detectable"],
            "recall_far": pool["far_hits"] / pool["far_detectable"] if pool["far_detectable"] else None,
            "oracle_recall": pool["oracle_hits"] / detectable if detectable else None,
            "oracle_gate": [min(pool["oracle_gates"]), max(pool["oracle_gates"])]}


def timed_observe(service: PredictorService) -> dict[str, list[int]]:
    """Wrap ``service.observe`` to record its time per stream (ns)."""
    times: dict[str, list[int]] = {}
    inner = service.observe
    clock = time.perf_counter_ns

    def observe(stream, t_ns, values):
        t0 = clock()
        v = inner(stream, t_ns, values)
        times.setdefault(stream, []).append(clock() - t0)
        return v

    service.observe = observe
    return times


def filterpy_step_us(n: int = 3000) -> float:
    """Median time of one filterpy ``KalmanFilter`` predict + update (constant velocity, one
    element): the cost the issue quotes for the hot path, measured in this process."""
    from predictor.service.kalman import filterpy_twin

    kf = filterpy_twin(IR.period_ms * 1e-3, 4e6, 25.0)
    z = np.array([[60.0]])
    clock = time.perf_counter_ns
    times = []
    for _ in range(n):
        t0 = clock()
        kf.predict()
        kf.update(z)
        times.append(clock() - t0)
    return float(np.median(times)) / 1e3


def isolated_observe_us(model: Path, n: int = 3000) -> dict[str, list[float]]:
    """Observe times of the headline configuration's calls made back to back: a wheel command
    with its desired one shared, encoder counts, an IR reading with its expected reading (p50,
    p99 in us); the service warm-started from ``model``."""
    service = load_service(model)
    rng = np.random.default_rng(0)
    desired = np.array([10.0, 12.0])
    expected = np.full(IR.size, 60.0)
    spread = np.full(IR.size, 0.5)
    clock = time.perf_counter_ns
    out = {}
    calls = (
        (WHEEL_CMD.name, lambda k: service.plan(WHEEL_CMD.name, k, desired), lambda k: desired.copy()),
        ("agv/encoders", lambda k: None, lambda k: np.array([5.0 * k, 5.0 * k])),
        (IR.name, lambda k: service.expect(IR.name, k, expected, spread),
         lambda k: np.round(expected + 4.2 * rng.standard_normal(IR.size))),
    )
    for stream, before, value in calls:
        times = []
        for k in range(n):
            before(k)
            v = value(k)
            t0 = clock()
            service.observe(stream, k, v)
            times.append(clock() - t0)
        out[stream] = [float(np.percentile(times, q)) / 1e3 for q in (50, 99)]
    return out


def grasp_replay(service: PredictorService, windows: np.ndarray) -> list[str | None]:
    period = round(WRENCH.period_ms * 1e6)
    out = []
    for k, w in enumerate(windows):
        t0 = k * 100 * period
        service.trigger_window(t0)
        for j, sample in enumerate(w):
            service.observe(WRENCH.name, t0 + j * period, sample)
        (event,) = service.take_events()
        out.append(event.data["class"])
    return out


def grasp_loop(classifier, instances: int, seed: int) -> dict:
    """The twin's staged grasp episodes (``celltwin dataset lp1``'s tasks for ``seed``) run again
    with the service as the Twin's masker: its own onset detection, window and verdict per
    episode ("normal" when no onset fired), against the staged class. ``agree``: per episode,
    whether the service's onset matched the robot's monitor: no window where the robot saw no
    failure, else the very window the robot recorded (the same samples: the same onset)."""
    from unittest import mock

    import missions.datasets_lp1 as lp1gen
    from cell.twin import Twin

    class Keeping:
        """The classifier, keeping each window it is given."""

        def __init__(self) -> None:
            self.classes, self.windows = classifier.classes, []

        def predict_proba(self, windows):
            self.windows.extend(windows)
            return classifier.predict_proba(windows)

    class Recording:
        """The service as a masker, keeping the verdicts it hands the Twin and their windows."""

        def __init__(self) -> None:
            self.service = PredictorService({"streams": [WRENCH.name, JOINT_CMD.name]})
            self.kept = Keeping()
            self.service.watcher(WRENCH.name).classifier = self.kept
            self.events: list = []

        def mask(self, stream, t_ns, value):
            return self.service.mask(stream, t_ns, value)

        def take_events(self):
            events = self.service.take_events()
            self.events.extend(events)
            return events

        def plan(self, stream, t_ns, desired):
            pass

        def feedback(self, topic, t_ns, truth):
            pass

    last: list[Recording] = []

    def twin(world, units, hooks=()):
        last.append(Recording())
        return Twin(world, units, masker=last[-1], hooks=hooks)

    true, pred, agree = [], [], []
    with mock.patch.object(lp1gen, "Twin", twin):
        for task in lp1gen.plan_tasks(instances, seed):
            instance = lp1gen.run_instance(task)
            events = last[-1].events
            fired = bool(events)
            windows = last[-1].kept.windows
            agree.append(np.array_equal(windows[0], instance.window) if instance.detected else not fired)
            true.append(instance.label)
            pred.append(events[0].data["class"] if fired else "normal")
    return {"true": true, "pred": pred, "agree": agree, "onset_agreement": float(np.mean(agree))}


def grasp_campaign(classifier, seeds, approaches: int) -> dict:
    """The bundled ``grasp_campaign`` mission (``approaches`` staged outcomes in the real file's
    class mix, one after another in one world) with the service, holding ``classifier``, as the
    Twin's masker: its verdicts as the service itself pairs them with each approach's staged
    outcome (its prequential record), "normal" where no onset fired. A campaign does not draw
    again when a staged failure does not happen (the box misses the hand, the object breaks
    between two readings): ``matched`` marks the approaches whose outcome the robot's own
    detection rule confirmed (a failure detected, a normal approach not)."""
    base = load_mission(bundled("grasp_campaign"))
    true, pred, matched, verdicts = [], [], [], 0
    for seed in seeds:
        mission = with_seed(base, seed, **{"campaign.approaches": approaches,
                                           "campaign.mix": {"normal": 21, "collision": 17, "front_collision": 16,
                                                            "obstruction": 34},
                                           "max_duration_s": 3.0 * approaches})
        service = PredictorService()
        service.watcher(WRENCH.name).classifier = classifier
        outcomes: list[bool] = []
        feedback = service.feedback

        def confirmed(topic, t_ns, truth, feedback=feedback, outcomes=outcomes):
            if topic == GRASP_EVENTS:
                outcomes.append(bool(truth["detected"]) == (truth["label"] != "normal"))
            feedback(topic, t_ns, truth)

        service.feedback = confirmed
        result = evaluate(mission, mode="mask", service=service)
        if result["grasp"]["staged"] != approaches or len(service.grasp_outcomes) != approaches:
            raise RuntimeError(f"grasp_campaign seed {seed}: {result['grasp']['staged']} of {approaches} approaches ran")
        verdicts += result["grasp"]["verdicts"]
        for predicted, staged in service.grasp_outcomes:
            true.append(staged)
            pred.append(predicted or "normal")
        matched += outcomes
    return {"true": true, "pred": pred, "matched": matched, "verdicts": verdicts, "seeds": list(seeds)}


SLOW_SEEDS = (61, 62)
SLOW_FAULTS = [
    {"fault": "bias", "stream": "agv/ir", "indices": [1], "start_s": 2.0, "end_s": 6.0, "params": {"offset": 40}},
    {"fault": "bias", "stream": "agv/ir", "indices": [4], "start_s": 7.0, "end_s": 11.0, "params": {"offset": 100}},
    {"fault": "drift", "stream": "agv/ir", "indices": [2], "start_s": 3.0, "end_s": 9.0, "params": {"rate_per_s": 40}},
    {"fault": "drift", "stream": "agv/ir", "indices": [3], "start_s": 8.0, "end_s": 13.0, "params": {"rate_per_s": 15}},
]


def slow_faults(model: Path) -> tuple[list[str], list[dict]]:
    """Bias and drift on the service_ir square: per occurrence, the delay to the first flag and
    the fault's size (|observed - true|, counts) then; learning off (the warm model alone)."""
    base = load_mission(bundled("service_ir"))
    period_s = IR.period_ms * 1e-3
    rows = []
    for seed, use_map in ((seed, use_map) for use_map in (False, True) for seed in SLOW_SEEDS):
        m = Mission.model_validate({**with_seed(base, seed, **{"predictor.learn": False, "agv.localise": use_map}).model_dump(),
                                    "faults": SLOW_FAULTS})
        a = evaluate(m, mode="mask", service=load_service(model), arrays=True)["arrays"][IR.name]
        err = np.abs(a["observed"] - a["true"])
        for spec in SLOW_FAULTS:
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
    return lines, rows


def drift(args, train_kinds: dict) -> list[str]:
    """The prequential recall over the service_drift mission, learning on and off, from a warm
    start that never saw a cover; the recovery time after the covers appear at 20 s."""
    covered = fault_kinds().index("covered")
    episodes = np.unique(train_kinds["episode"][(train_kinds["fault"] == covered).any(axis=1)])
    keep = ~np.isin(train_kinds["episode"], episodes)
    service = PredictorService({"learn_every": 40})
    fit_ir(service, train_kinds["observed"][keep], train_kinds["failed"][keep], train_kinds["episode"][keep])
    model = save_service(service, args.cache / "service-no-covers.npz")
    mission = load_mission(bundled("service_drift"))
    window, onset_s, period_s = 40, 20.0, IR.period_ms * 1e-3
    curves = {}
    for learn in (True, False):
        m = with_seed(mission, mission.seed, **{"predictor.learn": learn})
        a = evaluate(m, mode="mask", service=load_service(model, {"learn_every": 40}), arrays=True)["arrays"][IR.name]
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
    lines = [f"Drift: service_drift seed {mission.seed}, warm start without covers ({keep.sum()} readings), covers from "
             f"{onset_s:.0f} s; prequential recall per {window} readings ({window * period_s:.0f} s), learning on / off:"]
    for (t, r, fa), (_, r_off, fa_off) in zip(curves[True], curves[False]):
        lines.append(f"    t {t:5.1f} s  recall {_pct(r):>8} / {_pct(r_off):>8}   false alarms {_pct(fa):>6} / {_pct(fa_off):>6}")
    if level is not None and dip is not None:
        lines.append(f"  before the covers {_pct(level)}; lowest after {_pct(dip)}; first back within 5 points for two "
                     f"windows " + (f"at t = {recovered:.1f} s ({recovered - onset_s:.1f} s after the onset)" if recovered else
                                    "not within the mission"))
    means = {}
    for learn in (True, False):
        post = [(r, fa) for t, r, fa in curves[learn] if t - window / 2 * period_s >= onset_s]
        means[learn] = (float(np.mean([r for r, _ in post])), float(np.mean([fa for _, fa in post]))) if post else (None, None)
    lines.append(f"  after the onset, mean windowed recall / false alarms: learning on {_pct(means[True][0])} / "
                 f"{_pct(means[True][1])}, off {_pct(means[False][0])} / {_pct(means[False][1])}")
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(7, 3.2))
        for learn, style in ((True, "-"), (False, "--")):
            t, r, _ = zip(*curves[learn])
            ax.plot(t, np.array(r) * 100, style, label="learning on" if learn else "learning off")
        ax.axvline(onset_s, color="grey", lw=0.8)
        ax.set_xlabel("mission time (s)")
        ax.set_ylabel("recall per 2 s (%)")
        ax.set_title("IR recall when an unseen fault kind (covers) appears at 20 s")
        ax.legend()
        fig.tight_layout()
        out = ROOT / "docs" / "service_drift.png"
        fig.savefig(out, dpi=110)
        lines.append(f"  plot: {out.relative_to(ROOT)}")
    except ImportError:
        lines.append("  plot: not drawn: matplotlib is not installed")
    args.drift = {"curve_learning": curves[True], "curve_frozen": curves[False], "before": level, "lowest_after": dip,
                  "recovered_at_s": recovered, "onset_s": onset_s,
                  "after_onset_learning": means[True], "after_onset_frozen": means[False]}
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
    args = parser.parse_args()
    if args.quick:
        args.ir_train_episodes, args.ir_test_episodes, args.lp1_repeats = 30, 10, 1
    args.cache.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    out: dict = {}
    details: dict = {}
    lines: list[str] = []

    # IR: dataset replay ---------------------------------------------------------------------
    train = ir_dataset(args.cache, args.ir_train_episodes, 1)
    dataset_train = dict(train)
    test = ir_dataset(args.cache, args.ir_test_episodes, 2)
    # and the bundled service_ir mission at seeds of its own, run without a masker
    base = load_mission(bundled("service_ir"))
    runs = [evaluate(with_seed(base, seed), mode="off", arrays=True)["arrays"][IR.name] for seed in TRAIN_SEEDS[: 2 if args.quick else None]]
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
    lines += [f"IR, dataset replay (no pose, so no map prediction): train {len(train['observed'])} readings (celltwin dataset ir, {args.ir_train_episodes} "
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
    for kind, f in sorted(ir["per_fault"].items()):
        lines.append(line(f"    {kind}", f"{_pct(f['recall'])} of {f['detectable']}", ">= 99.5%",
                          f["recall"] is not None and f["recall"] >= 0.995))

    # IR: in the loop ------------------------------------------------------------------------
    loop_times: dict[str, list[int]] = {}
    """Observe times of the headline configuration: the localised IR runs and the masked wheel runs."""
    other_times: dict[str, dict[str, list[int]]] = {}
    obstacle = load_mission(bundled("obstacle_detection"))
    variants = (
        ("ir_loop", "history, ring and classifier only (no map)", ((base, IR_SEEDS),), {"agv.localise": False}, False),
        ("ir_loop_localised", "with the map prediction from the AGV's own localisation (encoders + IR against the map)",
         ((base, IR_SEEDS), (obstacle, OBSTACLE_SEEDS)), {"agv.localise": True}, False),
        ("ir_loop_map", "with the map prediction at the simulator's pose (the bound of a perfect localisation)",
         ((base, IR_SEEDS),), {"agv.localise": False}, True),
    )
    for key, what, plan, changes, use_map in variants:
        runs = []
        for mission, seeds in plan:
            for seed in seeds[: 2 if args.quick else None]:
                svc = load_service(model)
                times = timed_observe(svc)
                runs.append(evaluate(with_seed(mission, seed, **changes), mode="mask", map_expectation=use_map, service=svc))
                keep = loop_times if key == "ir_loop_localised" else other_times.setdefault(key, {})
                for s, t in times.items():
                    keep.setdefault(s, []).extend(t)
        pooled = merge(runs, "ir")
        side = [r["side_masked"] for r in runs]
        n_side = sum(s["faulted_readings"] for s in side)
        ok_side = sum(round((s["faulted_accuracy"] or 0) * s["faulted_readings"]) for s in side)
        pooled["side_faulted_accuracy"] = ok_side / n_side if n_side else None
        pooled["side_faulted_readings"] = n_side
        pooled["localisation_error_mm"] = [r["localisation_error_mm"] for r in runs if "localisation_error_mm" in r]
        pooled["dead_reckoning_error_mm"] = [r["dead_reckoning_error_mm"] for r in runs if "dead_reckoning_error_mm" in r]
        details[key] = {"pooled": pooled, "runs": runs}
        where = "; ".join(f"{m.name} seeds {list(seeds[: 2 if args.quick else None])}" for m, seeds in plan)
        lines += [f"IR in the loop, {where}, mode mask, learning on, {what}:",
                  line("  IR failed-value recall", f"{_pct(pooled['recall'])} of {pooled['detectable']}", ">= 99.5%",
                       (pooled["recall"] or 0) >= 0.995),
                  line("  IR false alarms per clean value / reading",
                       f"{_pct(pooled['false_alarm'])} / {_pct(pooled['false_alarm_per_reading'])}", "<= 0.5% per value",
                       (pooled["false_alarm"] or 0) <= 0.005),
                  line("  obstacle side, faulted readings", f"{_pct(pooled['side_faulted_accuracy'])} of {n_side}",
                       ">= 99.5%", (pooled["side_faulted_accuracy"] or 0) >= 0.995)]
        lines.append(line("  IR recall, error > 3 noise deviations from the noise-free reading",
                          f"{_pct(pooled['noise_free_recall'])} of {pooled['noise_free_detectable']}", "(reported)", None))
        if "world" in pooled:
            w = pooled["world"]
            lines.append(line("  of them, reading within 3 noise deviations of the noise-free reading",
                              f"{w['near_world']} ({w['near_world_flagged']} flagged); recall on the other "
                              f"{w['far_detectable']}: {_pct(w['recall_far'])}", "(reported)", None))
            lines.append(line("  a per-reading test knowing the noise-free reading, at 0.5% false alarms",
                              f"recall {_pct(w['oracle_recall'])} (gate {w['oracle_gate'][0]:.2f}.."
                              f"{w['oracle_gate'][1]:.2f} deviations)", "(bound)", None))
        if pooled["localisation_error_mm"]:
            worst = max(e["p90"] for e in pooled["localisation_error_mm"])
            dead = pooled["dead_reckoning_error_mm"]
            lines.append(line("  localisation error against the simulator's pose",
                              f"median {np.median([e['median'] for e in pooled['localisation_error_mm']]):.2f} mm, "
                              f"worst run p90 {worst:.2f} mm", "(reported)", None))
            lines.append(line("  dead reckoning on the same counts",
                              f"median {np.median([e['median'] for e in dead]):.2f} mm, "
                              f"worst run p90 {max(e['p90'] for e in dead):.2f} mm", "(reported)", None))
        for kind, f in sorted(pooled["per_fault"].items()):
            lines.append(line(f"    {kind}", f"{_pct(f['recall'])} of {f['detectable']}", "", None))
    headline = details["ir_loop_localised"]["pooled"]
    out["ir_recall"], out["ir_false_alarm"] = headline["recall"], headline["false_alarm"]
    out["ir_false_alarm_per_reading"] = headline["false_alarm_per_reading"]
    out["side_accuracy"] = headline["side_faulted_accuracy"]
    out["ir_loop_map_recall"] = details["ir_loop_map"]["pooled"]["recall"]
    out["ir_loop_map_false_alarm"] = details["ir_loop_map"]["pooled"]["false_alarm"]
    out["side_accuracy_loop_map"] = details["ir_loop_map"]["pooled"]["side_faulted_accuracy"]

    # Wheel commands in the loop ----------------------------------------------------------------
    wheel_base = load_mission(bundled("service_wheel"))
    wheel_runs, fallback_runs = [], []
    for sequence in ("m_shaped", "labyrinth"):
        ratios, unmasked = [], []
        for seed in WHEEL_SEEDS:
            m = with_seed(wheel_base, seed, **{"agv.sequence": sequence})
            clean = evaluate(Mission.model_validate({**m.model_dump(), "faults": []}), mode="off")
            off = evaluate(m, mode="off")
            svc = PredictorService()
            times = timed_observe(svc)
            masked = evaluate(m, mode="mask", service=svc)
            for s, t in times.items():
                loop_times.setdefault(s, []).extend(t)
            nodesired = evaluate(with_seed(wheel_base, seed, **{"agv.sequence": sequence,
                                                                 "predictor.share_desired": False}), mode="mask")
            wheel_runs.append(masked)
            fallback_runs.append(nodesired)
            ratios.append(masked["rms_m"] / clean["rms_m"])
            unmasked.append(off["rms_m"] / clean["rms_m"])
            details.setdefault("wheel_rms_mm", []).append({"sequence": sequence, "seed": seed,
                                                           "fault_free": 1e3 * clean["rms_m"], "unmasked": 1e3 * off["rms_m"],
                                                           "masked": 1e3 * masked["rms_m"],
                                                           "no_desired": 1e3 * nodesired["rms_m"]})
        out[f"rms_ratio_{sequence}"] = float(max(ratios))
        out[f"rms_unmasked_ratio_{sequence}"] = float(max(unmasked))
    wheel = merge(wheel_runs, "wheel")
    fallback = merge(fallback_runs, "wheel")
    details["wheel"], details["wheel_no_desired"] = wheel, fallback
    out["wheel_recall"], out["wheel_false_alarm"] = wheel["recall"], wheel["false_alarm"]
    lines += [f"Wheel commands in the loop, service_wheel (M-shaped, labyrinth), seeds {list(WHEEL_SEEDS)}, desired shared:",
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

    # Grasps ---------------------------------------------------------------------------------
    from predictor.datasets import DatasetError, read_lp, resolve_data_path
    from sklearn.model_selection import RepeatedStratifiedKFold

    try:
        lp1 = resolve_data_path(args.data)
    except DatasetError as exc:
        lp1, missing = None, str(exc)
    if lp1 is not None:
        d = read_lp(lp1)
        true, pred = [], []
        splitter = RepeatedStratifiedKFold(n_splits=5, n_repeats=args.lp1_repeats, random_state=0)
        for fold, (tr, te) in enumerate(splitter.split(d.windows, d.y)):
            svc = PredictorService({"streams": [WRENCH.name]})
            fit_grasp(svc, d.windows[tr], d.y[tr], d.classes, seed=fold)
            pred += grasp_replay(svc, d.windows[te])
            true += [d.classes[i] for i in d.y[te]]
        acc = float(np.mean([t == p for t, p in zip(true, pred)]))
        out["grasp_accuracy_real_lp1"] = acc
        details["grasp_real_lp1"] = {"accuracy": acc, "windows": len(true), "classes": list(d.classes),
                                     "confusion": confusion(true, pred, d.classes), "repeats": args.lp1_repeats}
        lines += [f"Grasps, real LP1 replayed through the service, 5-fold CV x {args.lp1_repeats} (random_state 0):",
                  line("  accuracy", f"{_pct(acc)} of {len(true)}", ">= 97.84%", acc >= 0.9784),
                  f"  confusion (rows true, columns predicted; {', '.join(d.classes)}): {details['grasp_real_lp1']['confusion']}"]
    else:
        out["grasp_accuracy_real_lp1"] = None
        lines.append(f"Grasps, real LP1: not measured: {missing}")

    def twin_file(seed: int, instances: int):
        path = args.cache / f"twin-lp1-s{seed}-{instances}.data"
        if not path.exists():
            subprocess.run([sys.executable, "-c", "from missions.cli import main; main()", "dataset", "lp1",
                            "--instances", str(instances), "--seed", str(seed), "--out", str(path), "--workers", "2"],
                           check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        return read_lp(path)

    tr_d = twin_file(1, 24 if args.quick else 88)
    svc = PredictorService({"streams": [WRENCH.name]})
    fit_grasp(svc, tr_d.windows, tr_d.y, tr_d.classes)
    classifier = svc.watcher(WRENCH.name).classifier
    true, pred, loop_true, loop_pred, agree, per_set = [], [], [], [], [], {}
    for seed, instances in TWIN_TEST[:1] if args.quick else TWIN_TEST:
        n = 24 if args.quick else instances
        te_d = twin_file(seed, n)
        got = grasp_replay(svc, te_d.windows)
        loop = grasp_loop(classifier, n, seed)
        per_set[f"seed {seed}"] = {
            "windows": n, "accuracy": float(np.mean([t == p for t, p in zip(te_d.labels, got)])),
            "loop_accuracy": float(np.mean([t == p for t, p in zip(loop["true"], loop["pred"])])),
            "onset_agreement": loop["onset_agreement"]}
        true += list(te_d.labels)
        pred += got
        loop_true += loop["true"]
        loop_pred += loop["pred"]
        agree += loop["agree"]
    acc = float(np.mean([t == p for t, p in zip(true, pred)]))
    out["grasp_accuracy_twin"] = acc
    details["grasp_twin"] = {"accuracy": acc, "windows": len(true), "classes": list(tr_d.classes),
                             "confusion": confusion(true, pred, tr_d.classes), "per_set": per_set}
    sets = ", ".join(f"{k}: {_pct(v['accuracy'])} of {v['windows']}" for k, v in per_set.items())
    lines += [f"Grasps, twin windows (celltwin dataset lp1: seed 1's {len(tr_d.y)} windows train; "
              f"{' and '.join(per_set)} test), replayed through the service:",
              line("  accuracy", f"{_pct(acc)} of {len(true)}", ">= 99%", acc >= 0.99),
              f"  per test file: {sets}",
              f"  confusion (rows true, columns predicted; {', '.join(tr_d.classes)}): {details['grasp_twin']['confusion']}",
              ]
    acc_loop = float(np.mean([t == p for t, p in zip(loop_true, loop_pred)]))
    out["grasp_accuracy_twin_loop"] = acc_loop
    details["grasp_twin_loop"] = {"accuracy": acc_loop, "episodes": len(loop_true),
                                  "onset_agreement": float(np.mean(agree)),
                                  "confusion": confusion(loop_true, loop_pred, tr_d.classes)}
    sets = ", ".join(f"{k}: {_pct(v['loop_accuracy'])} (onset agreement {_pct(v['onset_agreement'])})"
                     for k, v in per_set.items())
    lines += ["Grasps in the loop: the same staged episodes run again with the service as the Twin's masker "
              "(its own onset, window and verdict; no onset = normal):",
              line("  accuracy", f"{_pct(acc_loop)} of {len(loop_true)}", ">= 99%", acc_loop >= 0.99),
              f"  onset fired exactly where the robot's monitor fired: {_pct(float(np.mean(agree)))}",
              f"  per test file: {sets}",
              f"  confusion: {details['grasp_twin_loop']['confusion']}"]
    campaign = grasp_campaign(classifier, CAMPAIGN_SEEDS[: 1 if args.quick else None],
                              8 if args.quick else CAMPAIGN_APPROACHES)
    kept = [(t, p) for t, p, m in zip(campaign["true"], campaign["pred"], campaign["matched"]) if m]
    other = [(t, p) for t, p, m in zip(campaign["true"], campaign["pred"], campaign["matched"]) if not m]
    acc_mission = float(np.mean([t == p for t, p in kept]))
    out["grasp_accuracy_twin_mission"] = acc_mission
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

    # Timing ---------------------------------------------------------------------------------
    every = [t for ts in loop_times.values() for t in ts]
    p50, p99 = (float(np.percentile(every, q)) / 1e3 for q in (50, 99))
    out["observe_p50_us"], out["observe_p99_us"] = p50, p99
    per_stream = {s: [float(np.percentile(t, q)) / 1e3 for q in (50, 99)] for s, t in loop_times.items()}
    per_stream["agv/ir (dataset replay, no map)"] = [float(np.percentile(ir_times, q)) / 1e3 for q in (50, 99)]
    for key, times in other_times.items():
        if IR.name in times:
            per_stream[f"agv/ir ({key})"] = [float(np.percentile(times[IR.name], q)) / 1e3 for q in (50, 99)]
    details["observe_us"] = per_stream
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    details["observe_load_average"] = load
    baseline = filterpy_step_us()
    isolated = isolated_observe_us(model)
    details["observe_isolated_us"] = isolated
    details["filterpy_predict_update_us"] = baseline
    out["observe_p50_ratio_to_filterpy"] = p50 / baseline
    lines += [f"Per observe (every call of the localised IR runs and the masked wheel runs above; load average "
              f"{load:.1f} on {os.cpu_count()} cores):",
              line("  p50", f"{p50:.1f} us", "<= 20 us", p50 <= 20), line("  p99", f"{p99:.1f} us", "<= 100 us", p99 <= 100)]
    for s, (a, b) in per_stream.items():
        lines.append(line(f"    {s}", f"p50 {a:.1f} us, p99 {b:.1f} us", "", None))
    lines.append(line("  baseline: one filterpy predict + update (1 element), same process", f"{baseline:.1f} us",
                      "(reported)", None))
    lines.append(line("  observe p50 / filterpy predict + update", f"{p50 / baseline:.2f}", "(reported)", None))
    lines.append("  the same calls back to back, outside the twin's loop (warm caches), p50 / p99:")
    for s, (a, b) in isolated.items():
        lines.append(line(f"    {s}", f"p50 {a:.1f} us, p99 {b:.1f} us", "", None))

    per_fault = {f"ir/{k}": v for k, v in details["ir_loop_localised"]["pooled"]["per_fault"].items()}
    per_fault.update({f"ir_dataset/{k}": v for k, v in ir["per_fault"].items()})
    per_fault.update({f"ir_loop_map/{k}": v for k, v in details["ir_loop_map"]["pooled"]["per_fault"].items()})
    per_fault.update({f"wheel/{k}": v for k, v in wheel["per_fault"].items()})
    per_fault.update({f"wheel_no_desired/{k}": v for k, v in fallback["per_fault"].items()})
    out["per_fault"] = per_fault
    slow_lines, details["slow_faults"] = slow_faults(model)
    lines += slow_lines
    lines += drift(args, train_kinds=dataset_train)
    details["drift"] = args.drift
    lines.append(f"wall time {time.perf_counter() - started:.0f} s; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print("\n".join(lines))
    if args.json is not None:
        args.json.write_text(json.dumps({**out, "details": details}, indent=1, default=float))
        print(f"json: {args.json}")


if __name__ == "__main__":
    main()
