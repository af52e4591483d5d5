"""Grasps classified under wrist F/T faults: the real LP1 windows replayed through the service.

Protocol: the 88 real LP1 windows, each replayed through a fresh service (onset from the file,
no joint commands) with a window classifier (the default,
``predictor/bundled/grasp_twin_forest.npz``, unless ``--model`` names another), per watcher of
``arm/wrench``: fault-free and, ``--repeats`` times each, with one fault of the shift's kinds
and parameters (cycled through :data:`KINDS`) injected by the fault layer from a random sample
(1..10) for 2 to 6 samples, on every channel or on one to three of them (the same faulted
windows for every watcher and model; generator seed 19). Beside them the classifier's own score
on the file. Printed: each figure on its own line, and the accuracy per fault kind.

``--twin-seeds 31,32,33,34,35,36`` measures the same on twin LP1 windows of those generation
seeds (88 each, none of the default classifier's training seeds), faulted the same way from
generator seed 5: the tuning set, the one the window repair's thresholds
(:mod:`predictor.service.window_repair`), and the evidence beyond which the grasp monitor reads
the repaired window whatever its classifier makes of it, are chosen on. The real windows are held
out: they check that the repair changes no fault-free window's class. The JSON's protocol holds
the machine's load before and after and the repair's settings.

``python bench/grasp_ft_faults.py --data DIR [--repeats 3] [--model FILE] [--twin-seeds S,..] [--json FILE]``;
``bench/wrench_watch.py`` prints the same figures as its part "Grasps under F/T faults".
"""

from __future__ import annotations

import argparse
import dataclasses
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
from predictor.service.window_repair import RepairSettings  # noqa: E402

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
    return window_figures(np.asarray(ds.windows), list(ds.labels), repeats, watchers, model, SEED)


def window_figures(windows: np.ndarray, labels: list[str], repeats: int, watchers: tuple[str, ...],
                   model: Path = DEFAULT_GRASP_MODEL, seed: int = SEED) -> dict:
    """:func:`lp1_figures` on any windows ((n, 15, 6) counts) and labels, faulted from ``seed``."""
    classifier = load_model(model)
    direct = np.array(classifier.classes)[classifier.predict_proba(np.asarray(windows)).argmax(axis=1)]
    faulted = faulted_windows(windows, labels, repeats, seed)
    out = {"classifier": float(np.mean(direct == np.array(labels))), "windows": len(labels),
           "faulted_windows": len(faulted), "model": model.name}
    for watcher in watchers:
        free = np.array([replayed_class(w, watcher, classifier) for w in windows])
        hits = [replayed_class(w, watcher, classifier) == y for w, y, _ in faulted]
        per_kind = {k: float(np.mean([h for h, (_, _, kind) in zip(hits, faulted) if kind == k])) for k in KINDS}
        out[watcher] = {"fault_free": float(np.mean(free == np.array(labels))), "ft_faults": float(np.mean(hits)),
                        "fault_free_classes_changed": int(np.sum(free != direct)), "per_kind": per_kind}
    return out


def print_figures(g: dict, watchers: tuple[str, ...], name: str = "real LP1") -> None:
    """The headline lines (each figure, the watchers side by side) and the per-kind lines."""
    side = " | ".join
    print(f"grasp accuracy {name} F/T faults: {side(pct(g[w]['ft_faults']) for w in watchers)} "
          f"({g['faulted_windows']} faulted windows; watchers {side(watchers)})")
    print(f"grasp accuracy {name} fault-free: {side(pct(g[w]['fault_free']) for w in watchers)} "
          f"({g['windows']} windows; classes other than the classifier's on the file: "
          f"{side(str(g[w]['fault_free_classes_changed']) for w in watchers)})")
    print(f"grasp accuracy {name} classifier on the windows: {pct(g['classifier'])} ({g['model']})")
    for k in KINDS:
        print(f"  {name} F/T faults {k}: {side(pct(g[w]['per_kind'][k]) for w in watchers)}")


def twin_windows(seeds: tuple[int, ...]) -> tuple[np.ndarray, list[str]]:
    """Twin LP1 windows (88 per generation seed, the real file's mix) and their staged labels."""
    # deferred: generating drives the twin (pybullet), which the real file's figures do not need
    from missions.datasets_lp1 import generate

    instances = [inst for seed in seeds for inst in generate(88, seed)]
    return np.stack([inst.window for inst in instances]), [inst.label for inst in instances]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--data", help="the LP1 file, or its folder (default: lp1.data in $CELLTWIN_UCI_DATA)")
    ap.add_argument("--model", type=Path, default=DEFAULT_GRASP_MODEL, help="window classifier file")
    ap.add_argument("--watchers", default="wrench,grasp", help="watchers of arm/wrench, comma-separated")
    ap.add_argument("--twin-seeds", default="",
                    help="also twin LP1 windows of these generation seeds (comma-separated), faulted from seed 5: "
                         "the repair's tuning set, 31..36 (none of the default classifier's training seeds)")
    ap.add_argument("--json")
    args = ap.parse_args()
    try:
        if args.repeats < 1:
            raise UserError(f"--repeats: must be at least 1, got {args.repeats}")
        try:
            twin_seeds = tuple(int(x) for x in args.twin_seeds.split(",") if x)
        except ValueError:
            raise UserError(f"--twin-seeds: expected seeds separated by commas, got {args.twin_seeds!r}") from None
        data = resolve_data_path(args.data)
    except (UserError, DatasetError) as e:
        sys.exit(f"error: {e}")
    watchers = tuple(w for w in args.watchers.split(",") if w)
    load_before = os.getloadavg()
    g = lp1_figures(data, args.repeats, watchers, args.model)
    print_figures(g, watchers)
    out = {"grasp_accuracy_real_lp1_ft_faults": g[watchers[0]]["ft_faults"],
           "grasp_accuracy_real_lp1_fault_free": g[watchers[0]]["fault_free"],
           "grasp_accuracy_real_lp1_classifier": g["classifier"],
           "grasp_accuracy_real_lp1_ft_faults_per_kind": g[watchers[0]]["per_kind"], "real_lp1": g}
    if twin_seeds:
        windows, labels = twin_windows(twin_seeds)
        out["twin"] = t = window_figures(windows, labels, args.repeats, watchers, args.model, seed=5)
        print_figures(t, watchers, f"twin LP1 (seeds {', '.join(map(str, twin_seeds))})")
    out["protocol"] = {"tuning_set": "twin LP1 of the twin seeds", "held_out": "real LP1", "repeats": args.repeats, "seed": SEED, "twin_seeds": list(twin_seeds), "twin_fault_seed": 5,
                       "kinds": list(KINDS), "params": PARAMS, "watchers": list(watchers), "model": str(args.model.name),
                       "repair": dataclasses.asdict(RepairSettings()),
                       "load_before": load_before, "load_after": os.getloadavg()}
    print("machine load (1, 5, 15 min) before: " + ", ".join(f"{x:.1f}" for x in load_before) + "; after: "
          + ", ".join(f"{x:.1f}" for x in out["protocol"]["load_after"]) + f" on {os.cpu_count()} cores")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
