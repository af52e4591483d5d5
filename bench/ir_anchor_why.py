"""Why the anchor finds more on persistent faults than the service's no-map path: the service's
decision taken apart on the persistent-fault split of ``bench/ir_anchor.py`` (protocol (a)).

Protocol: the readings, split, scoring and the anchor of ``bench/ir_anchor.py`` (its defaults:
1,500 episodes of dataset seed 31, 900 / 200 / 400 episodes). Each variant changes one thing:

* **threshold**: the shipped default model with its classifier's threshold set on the validation
  episodes for 0.5% false alarms per clean value (:func:`missions.service_model.calibrate`), the
  test episodes replayed (:func:`~missions.evaluation.agv.replay_ir`);
* **training data**: the service's classifier fitted on the training episodes
  (:func:`predictor.service.fit.fit_ir`, seed 0), its threshold set the same way;
* **classifier**: the service's own fifteen features per sensor value
  (:data:`predictor.service.ir_features.FEATURES`, as the shipped model's replay computes them,
  with its own flags feeding the history) given offline to ``HistGradientBoostingClassifier``
  (seed 0) and to the service's ``TinyNet`` of 16 and of 64 tanh units (the fit's schedule: 1,500
  Adam steps in rounds of 25 on batches of 16,384 rows, lr 0.01); the net's flag is joined by the
  readings :func:`~predictor.service.ir_features.certain` fails; each threshold for 0.5% of the
  validation episodes' clean values;
* **both feature sets**: gradient boosting on the service's fifteen and the anchor's twelve;
* **settling**: the shipped model's and the anchor's recall on an episode's first
  ``ir_settle`` (6) readings and on the rest, where the service sets its classifier aside on
  the first ones.

Every figure is recall on detectable failed values and false alarms per clean value on the test
episodes; ``--json FILE`` writes them with the protocol (and ``os.getloadavg()``).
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
sys.path.insert(0, str(ROOT / "bench"))

import ir_anchor as anchor  # noqa: E402
from sklearn.ensemble import HistGradientBoostingClassifier  # noqa: E402

from common.streams import IR  # noqa: E402
from missions.evaluation.agv import replay_ir  # noqa: E402
from missions.service_model import calibrate  # noqa: E402
from predictor.service import PredictorService, load_service, save_service  # noqa: E402
from predictor.service.fit import fit_ir  # noqa: E402
from predictor.service.ir_features import FEATURES, certain  # noqa: E402
from predictor.service.net import TinyNet  # noqa: E402
from predictor.service.settings import ServiceSettings  # noqa: E402

SETTLE = ServiceSettings().ir_settle
"""The readings at an episode's start on which the service sets its classifier aside."""


def episodes_of(p: dict) -> list[dict[str, np.ndarray]]:
    """``p``'s readings as one run per episode, as :func:`calibrate` takes them."""
    cuts = np.flatnonzero(np.diff(p["episode"]) != 0) + 1
    return [{"observed": o, "failed": f} for o, f in zip(np.split(p["observed"], cuts), np.split(p["failed"], cuts))]


def service_features(p: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(features (n * 8, 15), flags (n, 8))``: the shipped model's replay of ``p`` (feedback on)."""
    service = load_service("default")
    watcher = service.watcher(IR.name)
    period = round(IR.period_ms * 1e6)
    rows_x, flags = [], []
    for run in np.split(np.arange(len(p["observed"])), np.flatnonzero(np.diff(p["episode"]) != 0) + 1):
        watcher.reset_history()
        for k, i in enumerate(run):
            flags.append(service.observe(IR.name, k * period, p["observed"][i]).failed)
            rows_x.append(watcher.last_x)
            service.learn(IR.name, k * period, p["failed"][i])
    return np.concatenate(rows_x), np.array(flags)


def boosted(x_train, y_train, keep, x_val, clean_val, x_test, seed: int) -> np.ndarray:
    """Gradient boosting's scores on ``x_test`` above its 0.5% threshold on the validation rows."""
    model = HistGradientBoostingClassifier(max_iter=300, early_stopping=False, random_state=seed)
    model.fit(x_train[keep], y_train[keep])
    threshold = anchor.threshold_for(model.predict_proba(x_val)[:, 1], clean_val)
    return model.predict_proba(x_test)[:, 1] > threshold


def tiny(hidden: int, x_train, failed_train, x_val, clean_val, x_test, seed: int) -> np.ndarray:
    """The service's net of ``hidden`` units trained on the rows as :func:`fit_ir`'s final training
    does, flagged above its 0.5% threshold on the validation rows it decides, or where
    :func:`certain`."""
    rng = np.random.default_rng(seed)
    net = TinyNet(len(FEATURES), hidden=hidden, seed=seed)
    net.set_scaling(x_train)
    y = failed_train.astype(float)
    weight = max(1.0, (len(y) - y.sum()) / y.sum() / 4)
    for _ in range(1500 // 25):
        pick = rng.choice(len(y), min(16384, len(y)), replace=False)
        net.train(x_train[pick], y[pick], steps=25, lr=0.01, pos_weight=weight)
    decides = clean_val & ~certain(x_val)
    threshold = float(np.quantile(net.proba(x_val)[decides], 1 - anchor.FALSE_ALARM))
    return (net.proba(x_test) > threshold) | certain(x_test)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=1500)
    parser.add_argument("--dataset-seed", type=int, default=31)
    parser.add_argument("--seed", type=int, default=0, help="seed of every fitted classifier")
    parser.add_argument("--cache", type=Path, default=Path("runs/ir_anchor"))
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    started = time.perf_counter()
    d = anchor.load_dataset(args.cache, args.episodes, args.dataset_seed)
    parts = anchor.split_episodes(d["episode"])
    kinds = anchor.persistent_kinds(d)
    tr, va, te = (anchor.protocol_data(d, parts[n], d["observed"].astype(float), kinds)
                  for n in ("train", "validation", "test"))
    shape = te["observed"].shape
    results, flags_of = {}, {}

    def keep(name: str, flags: np.ndarray) -> None:
        flags_of[name] = flags.reshape(shape)
        results[name] = anchor.score(flags_of[name], te["true"], te["observed"], te["kind"])

    _, shipped, _ = replay_ir(load_service("default"), te)
    keep("service_shipped", shipped)
    threshold = calibrate(load_service("default"), episodes_of(va), anchor.FALSE_ALARM)
    service = load_service("default")
    service.watcher(IR.name).learner.threshold = threshold
    keep("service_threshold_on_validation", replay_ir(service, te)[1])
    service = PredictorService({"streams": [IR.name], "seed": args.seed})
    fit_ir(service, tr["observed"], tr["failed"], tr["episode"])
    calibrate(service, episodes_of(va), anchor.FALSE_ALARM)
    path = save_service(service, args.cache / "service-fitted-on-train.npz")
    keep("service_fitted_on_train", replay_ir(load_service(path), te)[1])

    (x_tr, _), (x_va, _), (x_te, _) = service_features(tr), service_features(va), service_features(te)
    found = anchor.found_of(tr["true"], tr["observed"], tr["failed"]).reshape(-1)
    failed = tr["failed"].reshape(-1)
    usable, clean_val = found | ~failed, ~va["failed"].reshape(-1)
    keep("boosting_on_service_features", boosted(x_tr, found, usable, x_va, clean_val, x_te, args.seed))
    for hidden in (16, 64):
        keep(f"tiny_{hidden}_on_service_features", tiny(hidden, x_tr, failed, x_va, clean_val, x_te, args.seed))
    a_tr, a_va, a_te = (anchor.anchor_features(p["observed"], p["episode"]) for p in (tr, va, te))
    keep("boosting_on_both_features", boosted(np.c_[x_tr, a_tr], found, usable, np.c_[x_va, a_va], clean_val,
                                              np.c_[x_te, a_te], args.seed))
    keep("anchor", boosted(a_tr, found, usable, a_va, clean_val, a_te, args.seed))

    episode = te["episode"]
    first = np.r_[True, episode[1:] != episode[:-1]]
    index = np.arange(len(episode)) - np.maximum.accumulate(np.where(first, np.arange(len(episode)), 0))
    detectable = anchor.found_of(te["true"], te["observed"], te["failed"])
    settling = {}
    for name in ("service_shipped", "anchor"):
        for part, rows in (("first", index < SETTLE), ("rest", index >= SETTLE)):
            sel, clean = rows[:, None] & detectable, rows[:, None] & ~te["failed"]
            settling[f"{name}_{part}"] = {"detectable": int(sel.sum()), "recall": float(flags_of[name][sel].mean()),
                                          "false_alarm": float(flags_of[name][clean].mean())}

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [f"The service's no-map decision taken apart on persistent faults: celltwin dataset ir, {args.episodes} "
             f"episodes of seed {args.dataset_seed}, split as bench/ir_anchor.py; classifiers seeded {args.seed}; "
             "thresholds for 0.5% false alarms per clean value on the validation episodes"]
    for name, r in results.items():
        lines.append(f"{name}_recall: {anchor.pct(r['recall'])}")
        lines.append(f"{name}_false_alarm: {anchor.pct(r['false_alarm'])}")
        lines.append("  per kind: " + ", ".join(f"{k} {anchor.pct(v['recall'])}" for k, v in r["per_fault"].items()))
    for name, s in settling.items():
        lines.append(f"  {name} (an episode's first {SETTLE} readings or the rest): {anchor.pct(s['recall'])} of "
                     f"{s['detectable']} at {anchor.pct(s['false_alarm'])}")
    lines.append(f"load average {load:.1f}; took {time.perf_counter() - started:.0f} s")
    print("\n".join(lines))
    if args.json is not None:
        out = {f"{k}_{m}": r[m] for k, r in results.items() for m in ("recall", "false_alarm")}
        out.update({"results": results, "settling": settling, "shipped_threshold_on_validation": threshold,
                    "protocol": {"episodes": args.episodes, "dataset_seed": args.dataset_seed, "seed": args.seed,
                                 "split": anchor.SPLIT, "false_alarm": anchor.FALSE_ALARM, "settle": SETTLE,
                                 "load_average": load}})
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
