"""Grasps classified under wrist F/T faults: the real LP1 windows replayed through the service.

Protocol: the 88 real LP1 windows, each replayed through a fresh service (onset from the file,
no joint commands) with a window classifier (the default,
``predictor/bundled/grasp_twin_forest.npz``, unless ``--model`` names another), per watcher of
``arm/wrench``: fault-free and, ``--repeats`` times each, with one fault of the shift's kinds
and parameters (cycled through :data:`KINDS`) injected by the fault layer from a random sample
(1..10) for 2 to 6 samples, on every channel or on one to three of them (the same faulted
windows for every watcher and model; generator seed 19). Beside them the classifier's own score
on the file. Printed: each figure on its own line, and the accuracy per fault kind.

``python bench/grasp_ft_faults.py --data DIR [--repeats 3] [--model FILE] [--json FILE]``;
``bench/wrench_watch.py`` prints the same figures as its part "Grasps under F/T faults".
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.errors import UserError  # noqa: E402
from common.streams import WRENCH  # noqa: E402
from faults import FaultLayer  # noqa: E402
from faults.layer import FaultSpec  # noqa: E402
from predictor.bundled import DEFAULT_GRASP_MODEL  # noqa: E402
from predictor.datasets import DatasetError, read_lp, resolve_data_path  # noqa: E402
from predictor.modelio import load_model  # noqa: E402
from predictor.service import PredictorService  # noqa: E402

KINDS = ("bias", "spike", "noise", "drift", "gain", "stuck", "dead", "replace", "sign_flip", "delay", "dropout")
"""The shift's fault kinds on the wrench, in the order the faulted windows cycle through them."""
PARAMS = {"bias": {"offset": 200}, "spike": {"magnitude": 600}, "noise": {"std": 50},
          "drift": {"mode": "ramp", "rate_per_s": 500}, "gain": {"factor": 3.0}, "delay": {"samples": 5}}
"""The shift's parameters of those kinds (counts, seconds)."""
SEED = 19
PERIOD_NS = round(WRENCH.period_ms * 1e6)


def pct(v) -> str:
    return "n/a" if v is None else f"{100 * v:.2f}%"


def faulted_windows(windows, labels, repeats: int, seed: int = SEED) -> list[tuple[np.ndarray, str, str]]:
    """``repeats`` faulted copies of every window: (faulted (15, 6) counts, label, fault kind)."""
    rng = np.random.default_rng(seed)
    out, i = [], 0
    for _ in range(repeats):
        for w, y in zip(windows, labels):
            kind = KINDS[i % len(KINDS)]
            i += 1
            first, length = int(rng.integers(1, 11)), int(rng.integers(2, 7))
            k = int(rng.integers(1, 7))
            indices = None if k == 6 else sorted(rng.choice(6, size=k, replace=False).tolist())
            spec = FaultSpec(fault=kind, stream=WRENCH.name, indices=indices, start_s=first * PERIOD_NS * 1e-9,
                             end_s=(first + length) * PERIOD_NS * 1e-9, params=PARAMS.get(kind, {}))
            layer = FaultLayer([spec], lambda name, s=int(rng.integers(2**31)): np.random.default_rng(s), PERIOD_NS)
            faulted = np.array([layer.apply(WRENCH.name, j * PERIOD_NS, np.asarray(x, dtype=float))[0]
                                for j, x in enumerate(w)])
            out.append((faulted, y, kind))
    return out


def replayed_class(window: np.ndarray, watcher: str, classifier) -> str:
    """The class a fresh service gives ``window`` replayed sample by sample, its onset triggered."""
    service = PredictorService({"streams": [WRENCH.name], "watchers": {WRENCH.name: watcher}})
    service.set_classifier(classifier)
    service.trigger_window(0)
    for j, sample in enumerate(window):
        service.observe(WRENCH.name, j * PERIOD_NS, sample)
    (event,) = service.take_events()
    return event.data["class"]


def lp1_figures(data: Path, repeats: int, watchers: tuple[str, ...], model: Path = DEFAULT_GRASP_MODEL) -> dict:
    """Per watcher: accuracy on the fault-free and on the faulted windows (the same windows for
    every watcher), per fault kind too; and the classifier's own accuracy on the file."""
    ds = read_lp(data)
    classifier = load_model(model)
    labels = list(ds.labels)
    direct = np.array(classifier.classes)[classifier.predict_proba(np.asarray(ds.windows)).argmax(axis=1)]
    faulted = faulted_windows(ds.windows, labels, repeats)
    out = {"classifier": float(np.mean(direct == np.array(labels))), "windows": len(labels),
           "faulted_windows": len(faulted), "model": model.name}
    for watcher in watchers:
        free = [replayed_class(w, watcher, classifier) == y for w, y in zip(ds.windows, labels)]
        hits = [replayed_class(w, watcher, classifier) == y for w, y, _ in faulted]
        per_kind = {k: float(np.mean([h for h, (_, _, kind) in zip(hits, faulted) if kind == k])) for k in KINDS}
        out[watcher] = {"fault_free": float(np.mean(free)), "ft_faults": float(np.mean(hits)), "per_kind": per_kind}
    return out


def print_figures(g: dict, watchers: tuple[str, ...]) -> None:
    """The headline lines (each figure, the watchers side by side) and the per-kind lines."""
    side = " | ".join
    print(f"grasp accuracy real LP1 F/T faults: {side(pct(g[w]['ft_faults']) for w in watchers)} "
          f"({g['faulted_windows']} faulted windows; watchers {side(watchers)})")
    print(f"grasp accuracy real LP1 fault-free: {side(pct(g[w]['fault_free']) for w in watchers)} "
          f"({g['windows']} windows)")
    print(f"grasp accuracy real LP1 classifier on the file: {pct(g['classifier'])} ({g['model']})")
    for k in KINDS:
        print(f"  F/T faults {k}: {side(pct(g[w]['per_kind'][k]) for w in watchers)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", help="the LP1 file, or its folder (default: lp1.data in $CELLTWIN_UCI_DATA)")
    ap.add_argument("--model", type=Path, default=DEFAULT_GRASP_MODEL, help="window classifier file")
    ap.add_argument("--watchers", default="wrench,grasp", help="watchers of arm/wrench, comma-separated")
    ap.add_argument("--json")
    args = ap.parse_args()
    try:
        if args.repeats < 1:
            raise UserError(f"--repeats: must be at least 1, got {args.repeats}")
        data = resolve_data_path(args.data)
    except (UserError, DatasetError) as e:
        sys.exit(f"error: {e}")
    watchers = tuple(w for w in args.watchers.split(",") if w)
    load_before = os.getloadavg()
    g = lp1_figures(data, args.repeats, watchers, args.model)
    print_figures(g, watchers)
    g["protocol"] = {"repeats": args.repeats, "seed": SEED, "kinds": list(KINDS), "params": PARAMS,
                     "watchers": list(watchers), "load_before": load_before, "load_after": os.getloadavg()}
    print("machine load (1, 5, 15 min) before: " + ", ".join(f"{x:.1f}" for x in load_before) + "; after: "
          + ", ".join(f"{x:.1f}" for x in g["protocol"]["load_after"]) + f" on {os.cpu_count()} cores")
    if args.json:
        Path(args.json).write_text(json.dumps(g, indent=2))


if __name__ == "__main__":
    main()
