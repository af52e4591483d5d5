"""The place family (LP4, and LP5's share of it) generated in the twin, against the real files:
per-class statistics, the sim-to-real score, and the cost per kept instance.

Protocol (one invocation):

1. **Generation**: ``--instances`` instances (seed ``--seed``) in the LP4 mix of
   :data:`missions.family_place.MIX` (largest remainders), instance ``i``'s generator keyed by
   SHA-256 of (seed, i), run by ``FAMILY.run`` over ``--workers`` processes
   (:func:`missions.parallel.run_tasks`). CPU seconds of each kept instance (its draws that
   missed their outcome included) are measured in the worker; the wall time of the whole run
   gives instances per second, the pool's start-up included.
2. **Statistics** per class, twin against real (``lp4.data``; LP5 classes on LP5's place
   windows, the LP5 windows that are LP4 windows, matched sample for sample): peak |F| and peak
   |T| over the window, their ratio, and the sample of the force peak, each as median and
   p10..p90, in two conventions: deviations from the window's first sample, and absolute counts.
   ``inside`` says whether the twin's median lies inside the real p10..p90.
3. **Sim-to-real**: a ``RandomForestClassifier`` (300 trees) on
   :func:`predictor.window.features.window_features` of the twin windows alone, scored on the
   whole real LP4 file (its labels) and on LP5's place windows (theirs), ``--repeats`` forest
   seeds 0..R-1; the median accuracy is the headline, with per-class recall of that forest.

Each headline figure is printed on a line of its own; ``--json FILE`` writes them all with the
protocol and the machine's load average (``os.getloadavg()``) at the start and the end.

    python bench/lp_place.py [--data DIR] [--instances 117] [--seed 0] [--workers 2] [--repeats 3] [--json FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from sklearn.ensemble import RandomForestClassifier  # noqa: E402

from cell.campaign import plan_classes  # noqa: E402
from common.errors import UserError  # noqa: E402
from missions.family_place import FAMILY, MIX  # noqa: E402
from missions.parallel import run_tasks  # noqa: E402
from predictor.datasets import DatasetError, LPDataset, read_lp, resolve_data_path  # noqa: E402
from predictor.window.features import window_features  # noqa: E402


def instance_rng(seed: int, index: int) -> np.random.Generator:
    """The generator of instance ``index`` of a run seeded ``seed``."""
    digest = hashlib.sha256(f"celltwin/place/{int(seed)}/{int(index)}".encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def plan(instances: int, mix: dict[str, int], rng: np.random.Generator) -> list[str]:
    """``instances`` scenario names in ``mix``'s proportions (largest remainders), in random order."""
    return plan_classes(instances, mix, rng, known=mix)


def run_one(task: tuple[int, int, str]) -> tuple[np.ndarray, dict[int, str], float, int]:
    """One kept instance: (window, labels, CPU seconds, attempt)."""
    index, seed, name = task
    t0 = time.process_time()
    staged = FAMILY.run(name, instance_rng(seed, index))
    return staged.window, dict(staged.labels), time.process_time() - t0, int(staged.params["attempt"])


def figures(windows: np.ndarray, absolute: bool) -> dict[str, np.ndarray]:
    """Per window: peak |F|, peak |T|, their ratio and the force peak's sample (deviations from
    the first sample, or absolute counts)."""
    w = np.asarray(windows, dtype=float)
    x = w if absolute else w - w[:, :1]
    f, t = np.linalg.norm(x[:, :, :3], axis=2), np.linalg.norm(x[:, :, 3:], axis=2)
    return {"peak_F": f.max(1), "peak_T": t.max(1), "ratio": t.max(1) / np.maximum(f.max(1), 1.0),
            "peak_at": f.argmax(1).astype(float)}


def summary(values: np.ndarray) -> list[float]:
    """[median, p10, p90]."""
    return [float(np.median(values)), float(np.percentile(values, 10)), float(np.percentile(values, 90))]


def compare(real: LPDataset, twin_windows: np.ndarray, twin_labels: list[str]) -> dict:
    """Per class of ``real``, the twin's and the real figures in both conventions."""
    out = {}
    labels = np.array(twin_labels)
    for c in real.classes:
        tw = twin_windows[labels == c]
        entry: dict = {"n_real": int(len(real.of_class(c))), "n_twin": int(len(tw))}
        for convention, absolute in (("deviation", False), ("absolute", True)):
            r = figures(real.of_class(c), absolute)
            s = figures(tw, absolute) if len(tw) else None
            entry[convention] = {
                k: {"real": summary(r[k]), "twin": None if s is None else summary(s[k]),
                    "inside": None if s is None else bool(np.percentile(r[k], 10) <= np.median(s[k])
                                                          <= np.percentile(r[k], 90))}
                for k in r
            }
        out[c] = entry
    return out


def sim_to_real(x_twin: np.ndarray, y_twin: list[str], real: LPDataset, seed: int) -> tuple[float, dict[str, float]]:
    """Accuracy on ``real`` of a forest trained on the twin's features alone, and per-class recall."""
    forest = RandomForestClassifier(n_estimators=300, random_state=seed, n_jobs=1)
    forest.fit(x_twin, y_twin)
    pred = forest.predict(window_features(real.windows))
    true = np.array(real.labels)
    return float(np.mean(pred == true)), {c: float(np.mean(pred[true == c] == c)) for c in real.classes}


def place_windows(lp4: LPDataset, lp5: LPDataset) -> LPDataset:
    """LP5's windows that are LP4 windows, sample for sample, with their LP5 labels."""
    known = {w.tobytes() for w in lp4.windows}
    keep = [i for i, w in enumerate(lp5.windows) if w.tobytes() in known]
    return LPDataset(lp5.windows[keep], tuple(lp5.labels[i] for i in keep), f"{lp5.source} (place windows)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", help="folder holding lp4.data and lp5.data (default $CELLTWIN_UCI_DATA)")
    ap.add_argument("--instances", type=int, default=117)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    try:
        if args.instances < 5:
            raise UserError(f"--instances: at least 5 (one per scenario), got {args.instances}")
        lp4 = read_lp(resolve_data_path(args.data, "lp4.data", "--data"))
        lp5 = place_windows(lp4, read_lp(resolve_data_path(args.data, "lp5.data", "--data")))
    except (UserError, DatasetError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    load_start = os.getloadavg()
    names = plan(args.instances, dict(MIX[4]), instance_rng(args.seed, -1))
    tasks = [(i, args.seed, n) for i, n in enumerate(names)]
    t0 = time.perf_counter()
    try:
        results = run_tasks(run_one, tasks, workers=args.workers)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    wall = time.perf_counter() - t0
    windows = np.stack([r[0] for r in results])
    cpu = np.array([r[2] for r in results])
    attempts = np.array([r[3] for r in results])
    y4 = [r[1][4] for r in results]
    y5 = [r[1][5] for r in results]
    x = window_features(windows)
    scores = {}
    for problem, real, y in ((4, lp4, y4), (5, lp5, y5)):
        runs = [sim_to_real(x, y, real, s) for s in range(args.repeats)]
        accs = [a for a, _ in runs]
        median = int(np.argsort(accs)[len(accs) // 2])
        scores[problem] = {"accuracies": accs, "median": float(np.median(accs)), "recall": runs[median][1]}
    out = {
        "protocol": {"instances": args.instances, "seed": args.seed, "workers": args.workers,
                     "repeats": args.repeats, "mix": MIX[4], "forest": "RandomForestClassifier(300 trees)",
                     "features": "predictor.window.features.window_features",
                     "train": "twin windows only", "test_lp4": f"the whole real lp4.data ({len(lp4)})",
                     "test_lp5": f"lp5.data's place windows ({len(lp5)}, those equal to an lp4 window)"},
        "cpu_s_per_instance": float(cpu.mean()), "cpu_s_per_instance_median": float(np.median(cpu)),
        "redrawn_fraction": float(np.mean(attempts > 0)),
        "instances_per_s": args.instances / wall, "wall_s": wall,
        "lp4": compare(lp4, windows, y4), "lp5": compare(lp5, windows, y5),
        "sim_to_real": {str(k): v for k, v in scores.items()},
        "load_average_start": load_start, "load_average": os.getloadavg(), "cpus": os.cpu_count(),
    }
    for problem in ("lp4", "lp5"):
        for c, entry in out[problem].items():
            for convention in ("deviation", "absolute"):
                parts = []
                for k, v in entry[convention].items():
                    t = v["twin"]
                    twin = "-" if t is None else f"{t[0]:.2f}" if k == "ratio" else f"{t[0]:.0f}"
                    r = v["real"]
                    real = f"[{r[1]:.2f}..{r[2]:.2f}]" if k == "ratio" else f"[{r[1]:.0f}..{r[2]:.0f}]"
                    parts.append(f"{k} {twin} {real}{'' if v['inside'] else ' OUT'}")
                print(f"{problem} {c:<19} {convention:<9} n {entry['n_twin']:>3}/{entry['n_real']:<3} " + ", ".join(parts))
    for k, v in scores.items():
        print(f"lp{k} sim-to-real: {100 * v['median']:.2f}%  (" + ", ".join(f"{c} {100 * r:.0f}%" for c, r in v["recall"].items()) + ")")
    print(f"cpu per kept instance: {cpu.mean():.3f} s")
    print(f"instances per second: {args.instances / wall:.2f}")
    print(f"load average: {load_start[0]:.2f} -> {os.getloadavg()[0]:.2f}")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
