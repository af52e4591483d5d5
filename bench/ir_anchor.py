"""The no-map IR path against its anchor: a per-sensor classifier on the current and previous
readings and Kalman residuals, and the service's no-map path, measured on the same readings under
two fault protocols.

Protocol (printed with the figures):

* **Readings**: ``celltwin dataset ir`` (:func:`missions.datasets_agv.generate_ir`), ``--episodes``
  (1,500) of ``--dataset-seed`` (31, a seed no model of the service was fitted on), cached as an
  npz in ``--cache``. Split by episode index in the anchor's proportions 18 / 4 / 8: the first 60%
  of the episodes train, the next 13.3% validate, the last 26.7% test.
* **Protocol (a), persistent faults**: the dataset's own ``observed`` and ``failed`` (faults of
  0.2-1 s, about one a second, on 1-3 of the six front sensors; covered white or black, replace,
  stuck, dead, spike of 400).
* **Protocol (b), independent faults**, the anchor's: on the dataset's ``true`` readings (the
  healthy sensor's noisy counts), each reading is faulted with probability 0.3 (:data:`RATE`);
  a faulted reading has 1-3 of the six front sensors (uniform count, then uniform sensors), each
  of a kind drawn uniformly from :data:`KINDS`, on that reading alone: ``covered_white`` reads
  1023; ``covered_black`` reads ``round(60 + 4.2 n)`` (n standard normal, 4.2 the device's noise
  deviation at 60 counts); ``dead`` 0; ``replace`` ``floor(uniform(0, 1024))``; ``spike`` the true
  reading plus a random sign times ``round(uniform(300, 800))``; ``stuck`` the sensor's true reading
  10-40 readings before (0.5-2 s at 20 Hz, uniform, clamped to the episode's first reading).
  Every result is clipped to 0..1023. One ``numpy.random.default_rng(--inject-seed)`` draws it all.
* **Anchor detector** (:func:`anchor_features`): per sensor value, its reading, its two previous
  readings and the steps to them, a constant-velocity Kalman filter's residual on this reading
  and the previous one (the service's gains, :data:`predictor.service.ir.KALMAN_Q` and ``KALMAN_R``;
  a reading beyond :data:`KALMAN_GATE` innovation deviations is not taken in, for at most
  :data:`KALMAN_HOLD` readings in a row), the two neighbouring sensors' readings, the mean of the
  other sensors, and the sensor's index. scikit-learn's ``HistGradientBoostingClassifier``
  (:func:`fit_anchor`, ``random_state`` ``--model-seed``) trained on the training episodes of the
  protocol named, with detectable failed values as positives and undetectable failed values left
  out; flagged above the threshold that lets 0.5% of the validation episodes' clean values
  through.
* **Service**: the shipped default model (``load_service("default")``, as a user gets it),
  every test reading replayed through ``observe`` with prequential feedback
  (:func:`missions.evaluation.agv.replay_ir`, as ``bench/service.py`` does). The anchor's
  training and validation episodes are not shown to it.
* **Scoring** (:func:`score`, the same for both): recall on detectable failed values
  (:func:`predictor.service.scoring.detectable` with :func:`logs.detection.noise_and_span`), false
  alarms per clean value and per reading, over all eight sensors; per fault kind, a covered
  value of the persistent data counting as white where it reads above 500 counts.

``--json FILE`` writes every figure, per kind, and the protocol (with ``os.getloadavg()``).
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

from sklearn.ensemble import HistGradientBoostingClassifier  # noqa: E402

from common.errors import UserError  # noqa: E402
from common.streams import IR  # noqa: E402
from faults import fault_kinds  # noqa: E402
from logs.detection import noise_and_span  # noqa: E402
from missions.datasets_agv import FRONT, generate_ir, write_npz  # noqa: E402
from missions.evaluation.agv import replay_ir  # noqa: E402
from predictor.service import load_service  # noqa: E402
from predictor.service.ir import KALMAN_Q, KALMAN_R  # noqa: E402
from predictor.service.ir_history import steady_state  # noqa: E402
from predictor.service.scoring import detectable, detection  # noqa: E402

KINDS = ("covered_white", "covered_black", "dead", "replace", "spike", "stuck")
"""The anchor's six fault kinds (per-value kind codes 1..6; 0 is a clean value)."""
PROJECT_KIND = {"covered_white": "covered", "covered_black": "covered", "dead": "dead", "replace": "replace",
                "spike": "spike", "stuck": "stuck"}
"""Each kind's fault in the project's registry (``faults.fault_kinds``)."""
RATE = 0.3
"""Share of readings faulted under protocol (b)."""
SPLIT = (18, 4, 8)
"""Train / validation / test, in episodes' proportion (the anchor's 18 / 4 / 8 missions)."""
FALSE_ALARM = 0.005
"""False alarms per clean value the anchor's threshold is set for on the validation episodes."""
KALMAN_GATE = 4.0
"""Innovation deviations beyond which the anchor's Kalman filter does not take a reading in."""
KALMAN_HOLD = 5
"""Readings in a row the filter may refuse before it takes the next one in whatever it reads."""
FEATURES = ("counts", "previous", "previous_2", "step", "step_2", "kalman_residual", "kalman_residual_previous",
            "kalman_error", "left", "right", "ring_mean", "sensor")
"""The anchor's features per sensor value, in column order."""
TARGET = (0.975, 0.005)
"""The no-map path's target: recall on detectable failed values at most false alarms per clean value."""
LOOP_REFERENCE = (0.8768, 0.0043)
"""The service's no-map path in the loop (``bench/ir_detect.py --paths no_map``, every bundled IR
mission, seeds 1-6), quoted from docs/service.md, not rerun here."""


def load_dataset(cache: Path, episodes: int, seed: int) -> dict[str, np.ndarray]:
    """``celltwin dataset ir``'s arrays for ``episodes`` of ``seed``, kept in ``cache``."""
    path = cache / f"ir-{episodes}-s{seed}.npz"
    if not path.exists():
        cache.mkdir(parents=True, exist_ok=True)
        write_npz(path, generate_ir(episodes, seed, workers=1))
    with np.load(path) as f:
        return {k: f[k] for k in f.files}


def split_episodes(episode: np.ndarray) -> dict[str, np.ndarray]:
    """Row masks ``train``, ``validation``, ``test``: consecutive episode indices in :data:`SPLIT`'s
    proportions."""
    n = int(episode.max()) + 1
    cuts = np.round(np.cumsum(SPLIT) / sum(SPLIT) * n).astype(int)
    if min(cuts[0], cuts[1] - cuts[0], n - cuts[1]) < 1:
        raise UserError(f"--episodes: {n} is too few to split {SPLIT[0]} / {SPLIT[1]} / {SPLIT[2]}; give at least 8")
    return {"train": episode < cuts[0], "validation": (episode >= cuts[0]) & (episode < cuts[1]),
            "test": episode >= cuts[1]}


def persistent_kinds(d: dict[str, np.ndarray]) -> np.ndarray:
    """Per value the :data:`KINDS` code (0 clean) of the dataset's own faults; a covered value
    reading above 500 counts is a white cover, the others a black cap."""
    names = [str(k) for k in d["fault_kinds"]]
    out = np.zeros(d["fault"].shape, dtype=np.int64)
    for code, kind in enumerate(KINDS, start=1):
        sel = d["fault"] == names.index(PROJECT_KIND[kind])
        if kind == "covered_white":
            sel &= d["observed"] > 500
        elif kind == "covered_black":
            sel &= d["observed"] <= 500
        out[sel & d["failed"]] = code
    return out


def inject_independent(true: np.ndarray, episode: np.ndarray, rng: np.random.Generator, rate: float = RATE
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Protocol (b)'s ``(observed, kind)`` on ``true`` ((n, 8) counts): the faults of the module
    docstring, independent from reading to reading; ``kind`` (n, 8) is the :data:`KINDS` code, 0
    where the value is left as it was."""
    n, width = true.shape
    observed, kind = true.astype(float).copy(), np.zeros((n, width), dtype=np.int64)
    first = np.zeros(n, dtype=np.int64)  # each row's episode start
    starts = np.flatnonzero(np.r_[True, np.diff(episode) != 0])
    first[starts] = starts
    first = np.maximum.accumulate(first)
    front = np.array(FRONT)
    for i in np.flatnonzero(rng.random(n) < rate):
        sensors = rng.choice(front, size=rng.integers(1, 4), replace=False)
        for j in sensors:
            code = int(rng.integers(1, len(KINDS) + 1))
            name = KINDS[code - 1]
            if name == "covered_white":
                v = 1023.0
            elif name == "covered_black":
                v = float(np.round(60 + 4.2 * rng.standard_normal()))
            elif name == "dead":
                v = 0.0
            elif name == "replace":
                v = float(np.floor(rng.uniform(0, 1024)))
            elif name == "spike":
                v = true[i, j] + rng.choice((-1.0, 1.0)) * np.round(rng.uniform(300, 800))
            else:  # stuck at the sensor's reading 0.5-2 s before
                v = float(true[max(i - int(rng.integers(10, 41)), first[i]), j])
            observed[i, j] = min(max(v, 0.0), 1023.0)
            kind[i, j] = code
    return observed, kind


def kalman_track(z: np.ndarray, episode: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(prediction, residual)`` ((n, 8) counts and innovation deviations) of a fixed-gain
    constant-velocity filter per sensor, restarted at each episode: the prediction before each
    reading; a reading beyond :data:`KALMAN_GATE` deviations is not taken in (the level held,
    its rate zeroed), for at most :data:`KALMAN_HOLD` readings in a row."""
    dt = IR.period_ms * 1e-3
    k0, k1, inv_s = steady_state(dt, KALMAN_Q, KALMAN_R)
    pred, res = np.zeros_like(z, dtype=float), np.zeros_like(z, dtype=float)
    x = v = held = None
    for i in range(len(z)):
        if i == 0 or episode[i] != episode[i - 1]:
            x, v, held = z[i].astype(float).copy(), np.zeros(z.shape[1]), np.zeros(z.shape[1], dtype=int)
        xp = x + dt * v
        y = z[i] - xp
        pred[i], res[i] = xp, y * inv_s
        refuse = (np.abs(y) * inv_s > KALMAN_GATE) & (held < KALMAN_HOLD)
        held = np.where(refuse, held + 1, 0)
        x = np.where(refuse, xp, xp + k0 * y)
        v = np.where(refuse, 0.0, v + k1 * y)
    return pred, res


def anchor_features(z: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """The anchor's features (:data:`FEATURES`) of every value of ``z`` ((n, 8) counts): an
    ``(n * 8, len(FEATURES))`` array, row ``i * 8 + j`` for sensor ``j`` of reading ``i``; an
    episode's first readings take their own reading as the missing previous ones."""
    z = z.astype(float)
    new = np.r_[True, episode[1:] != episode[:-1]]
    prev = np.where(new[:, None], z, np.roll(z, 1, axis=0))
    prev2 = np.where(new[:, None], prev, np.roll(prev, 1, axis=0))
    pred, res = kalman_track(z, episode)
    res_prev = np.where(new[:, None], 0.0, np.roll(res, 1, axis=0))
    width = z.shape[1]
    ring_mean = (z.sum(axis=1, keepdims=True) - z) / (width - 1)
    sensor = np.broadcast_to(np.arange(width, dtype=float), z.shape)
    cols = (z, prev, prev2, z - prev, z - prev2, res, res_prev, z - pred, np.roll(z, 1, axis=1),
            np.roll(z, -1, axis=1), ring_mean, sensor)
    return np.stack(cols, axis=-1).reshape(-1, len(FEATURES))


def found_of(true: np.ndarray, observed: np.ndarray, failed: np.ndarray) -> np.ndarray:
    """The detectable failed values, by the project's definition."""
    noise, span = noise_and_span(IR.name, true)
    return detectable(true, observed, failed, noise, span)


def fit_anchor(x: np.ndarray, found: np.ndarray, failed: np.ndarray, seed: int) -> HistGradientBoostingClassifier:
    """The anchor's classifier on feature rows ``x`` (detectable failed values positive, the other
    failed values left out)."""
    keep = found | ~failed
    model = HistGradientBoostingClassifier(max_iter=300, learning_rate=0.1, max_leaf_nodes=31,
                                           early_stopping=False, random_state=seed)
    return model.fit(x[keep], found[keep])


def threshold_for(scores: np.ndarray, clean: np.ndarray, rate: float = FALSE_ALARM) -> float:
    """The score above which ``rate`` of the clean values lie."""
    return float(np.quantile(scores[clean], 1.0 - rate))


def score(flags: np.ndarray, true: np.ndarray, observed: np.ndarray, kind: np.ndarray) -> dict:
    """Recall on detectable failed values, false alarms per clean value and per reading, and per
    :data:`KINDS` (``kind`` codes, 0 clean)."""
    failed = kind > 0
    found = found_of(true, observed, failed)
    return detection(flags, failed, found, kind, ("none", *KINDS))


def protocol_data(d: dict, rows: np.ndarray, observed: np.ndarray, kind: np.ndarray) -> dict[str, np.ndarray]:
    """The arrays of ``rows`` as :func:`replay_ir` reads them, with ``observed`` and ``kind``."""
    names = list(fault_kinds())
    fault = np.zeros(kind.shape, dtype=np.int64)
    for code, k in enumerate(KINDS, start=1):
        fault[kind == code] = names.index(PROJECT_KIND[k])
    return {"true": d["true"][rows].astype(float), "observed": observed[rows], "failed": kind[rows] > 0,
            "fault": fault[rows], "episode": d["episode"][rows], "kind": kind[rows]}


def fit_on(train: dict, seed: int) -> HistGradientBoostingClassifier:
    """The anchor fitted on the protocol arrays ``train`` (:func:`protocol_data`)."""
    x = anchor_features(train["observed"], train["episode"])
    found = found_of(train["true"], train["observed"], train["failed"]).reshape(-1)
    return fit_anchor(x, found, train["failed"].reshape(-1), seed)


def scores_of(model: HistGradientBoostingClassifier, p: dict) -> np.ndarray:
    """The anchor's scores ((n, 8)) on the protocol arrays ``p``."""
    return model.predict_proba(anchor_features(p["observed"], p["episode"]))[:, 1].reshape(p["observed"].shape)


def run_anchor(model: HistGradientBoostingClassifier, validation: dict, tests: dict[str, dict],
               rate: float = FALSE_ALARM) -> tuple[dict[str, dict], float]:
    """``model``'s figures on each test, flagged above the threshold for ``rate`` false alarms per
    clean value on ``validation``; and that threshold."""
    threshold = threshold_for(scores_of(model, validation).reshape(-1), ~validation["failed"].reshape(-1), rate)
    out = {name: score(scores_of(model, t) > threshold, t["true"], t["observed"], t["kind"]) for name, t in tests.items()}
    return out, threshold


def run_service(test: dict) -> dict:
    """The shipped default model's no-map path over ``test`` (:func:`replay_ir`), scored by :func:`score`."""
    _, flags, _ = replay_ir(load_service("default"), test)
    return score(flags, test["true"], test["observed"], test["kind"])


def pct(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.2f}%"


def describe(key: str, r: dict) -> list[str]:
    """The headline lines of one detector on one protocol."""
    lines = [f"{key}_recall: {pct(r['recall'])}", f"{key}_false_alarm: {pct(r['false_alarm'])}",
             f"  {r['detectable']} detectable of {r['failed']} failed values; false alarms per reading "
             f"{pct(r['false_alarm_per_reading'])}; target {pct(TARGET[0])} at <= {pct(TARGET[1])}: "
             + ("met" if (r["recall"] or 0) >= TARGET[0] and r["false_alarm"] <= TARGET[1] else "missed")]
    lines.append("  per kind: " + ", ".join(f"{k} {pct(v['recall'])} of {v['detectable']}"
                                            for k, v in r.get("per_fault", {}).items()))
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    parser.add_argument("--episodes", type=int, default=1500, help="episodes of celltwin dataset ir")
    parser.add_argument("--dataset-seed", type=int, default=31, help="the seed of celltwin dataset ir")
    parser.add_argument("--inject-seed", type=int, default=7, help="the generator of protocol (b)'s faults")
    parser.add_argument("--model-seed", type=int, default=0, help="the anchor classifier's random_state")
    parser.add_argument("--cache", type=Path, default=Path("runs/ir_anchor"), help="folder of the cached dataset")
    parser.add_argument("--json", type=Path, default=None, help="write the figures as JSON to this file")
    args = parser.parse_args()
    try:
        figures(args)
    except UserError as exc:
        parser.exit(2, f"error: {exc}\n")


def figures(args: argparse.Namespace) -> None:
    started = time.perf_counter()
    d = load_dataset(args.cache, args.episodes, args.dataset_seed)
    parts = split_episodes(d["episode"])
    persistent = persistent_kinds(d)
    observed_b, kind_b = inject_independent(d["true"], d["episode"], np.random.default_rng(args.inject_seed))
    a = {name: protocol_data(d, rows, d["observed"].astype(float), persistent) for name, rows in parts.items()}
    b = {name: protocol_data(d, rows, observed_b, kind_b) for name, rows in parts.items()}
    results, thresholds = {}, {}
    fitted = {"persistent": fit_on(a["train"], args.model_seed), "independent": fit_on(b["train"], args.model_seed)}
    on_a, thresholds["trained_persistent"] = run_anchor(fitted["persistent"], a["validation"],
                                                        {"persistent": a["test"], "independent": b["test"]})
    on_b, thresholds["trained_independent"] = run_anchor(fitted["independent"], b["validation"],
                                                         {"independent": b["test"], "persistent": a["test"]})
    results["anchor_persistent"] = on_a["persistent"]
    results["anchor_independent"] = on_b["independent"]
    results["anchor_trained_independent_on_persistent"] = on_b["persistent"]
    results["anchor_trained_persistent_on_independent"] = on_a["independent"]
    results["service_persistent"] = run_service(a["test"])
    results["service_independent"] = run_service(b["test"])
    # the anchor at the false alarms the service gives on the same readings, its threshold set on validation
    rate = results["service_persistent"]["false_alarm"]
    at_rate, thresholds["trained_persistent_at_service_rate"] = run_anchor(
        fitted["persistent"], a["validation"], {"persistent": a["test"]}, rate)
    results["anchor_persistent_at_service_rate"] = at_rate["persistent"]

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    episodes = {name: int(np.unique(d["episode"][rows]).size) for name, rows in parts.items()}
    readings = {name: int(rows.sum()) for name, rows in parts.items()}
    lines = [f"IR no-map detection against its anchor: celltwin dataset ir, {args.episodes} episodes of seed "
             f"{args.dataset_seed}, split by episode {episodes['train']} / {episodes['validation']} / {episodes['test']} "
             f"(train / validation / test; {readings['train']} / {readings['validation']} / {readings['test']} readings); "
             f"(a) persistent faults as generated, (b) independent faults at {RATE:.0%} of readings (inject seed "
             f"{args.inject_seed}); anchor HistGradientBoosting (seed {args.model_seed}) at {pct(FALSE_ALARM)} false alarms "
             f"on validation; service: the shipped default model, test readings replayed with feedback"]
    for key, r in results.items():
        lines += describe(key, r)
    lines.append(f"service no-map in the loop (quoted, bench/ir_detect.py --paths no_map): {pct(LOOP_REFERENCE[0])} "
                 f"at {pct(LOOP_REFERENCE[1])}")
    lines.append(f"load average {load:.1f}; took {time.perf_counter() - started:.0f} s")
    print("\n".join(lines))
    if args.json is not None:
        out = {f"{k}_{m}": r[m] for k, r in results.items() for m in ("recall", "false_alarm")}
        out.update({"results": results, "thresholds": thresholds, "loop_reference": LOOP_REFERENCE,
                    "protocol": {"episodes": args.episodes, "dataset_seed": args.dataset_seed,
                                 "inject_seed": args.inject_seed, "model_seed": args.model_seed, "split": SPLIT,
                                 "episodes_per_part": episodes, "readings_per_part": readings, "rate": RATE,
                                 "false_alarm": FALSE_ALARM, "kinds": KINDS, "features": FEATURES,
                                 "kalman_gate": KALMAN_GATE, "kalman_hold": KALMAN_HOLD, "load_average": load}})
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
