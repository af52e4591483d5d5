"""LP2 and LP3 regenerated from the twin (the transfer family) against the real files: per-class
window statistics, a sim-to-real score, and the generation rate.

Protocol (one invocation):

1. **Files**: problems 2 and 3, ``--instances`` each (100 by default, the real files' class
   proportions), seed ``--seed``, on ``--workers`` processes (``missions.datasets_lp.generate``,
   as ``celltwin dataset lp`` runs it); wall time and rate of each run.
2. **Statistics** per class, twin against real (``lp2.data``, ``lp3.data`` in ``--data`` or
   ``$CELLTWIN_UCI_DATA``), median [p10..p90] over the class's windows: peak |F| and peak |T|
   (counts, raw: the held part's weight included), their ratio, and the sample of the |F| peak;
   "in range" when the twin's median lies inside the real p10..p90.
3. **Sim-to-real**: a ``RandomForestClassifier`` (300 trees) on the 56 window features
   (``predictor.window.features``) trained on the twin file alone, scored on the whole real file:
   accuracy and per-class recall, ``--repeats`` forest seeds (0, 1, ...), mean and spread. The
   real file is never used to fit anything.
4. **Rate on 1 and 2 workers**: ``--rate-instances`` LP2 instances (20 by default) at seed
   ``--seed + 1`` on 1 worker (in this process; its CPU time per instance too) and on 2.

The machine's load average (``os.getloadavg``) is printed at the start and the end: the rates
depend on it. Each headline figure is on a line of its own (``lp2 sim-to-real accuracy:
62.00%``); ``--json FILE`` writes them all.

    python bench/lp_transfer.py [--instances 100] [--seed 0] [--workers 2] [--repeats 5] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from missions.datasets_lp import generate, write_dataset  # noqa: E402
from predictor.datasets import LPDataset, read_lp, resolve_data_path  # noqa: E402
from predictor.window.features import window_features  # noqa: E402


def figures(windows: np.ndarray) -> dict[str, np.ndarray]:
    """Per window: peak |F|, peak |T| (counts), their ratio, the sample of the |F| peak."""
    w = windows.astype(float)
    f = np.linalg.norm(w[:, :, :3], axis=2)
    t = np.linalg.norm(w[:, :, 3:], axis=2)
    return {"peak_f": f.max(1), "peak_t": t.max(1), "ratio": t.max(1) / np.maximum(f.max(1), 1.0),
            "peak_sample": f.argmax(1).astype(float)}


def summary(values: np.ndarray) -> list[float]:
    """[median, p10, p90]."""
    return [float(np.median(values)), float(np.percentile(values, 10)), float(np.percentile(values, 90))]


def compare(real: LPDataset, twin: LPDataset) -> dict:
    """Per class and figure: real and twin [median, p10, p90], and whether the twin's median is in range."""
    out = {}
    for c in real.classes:
        r, s = real.of_class(c), twin.of_class(c)
        if len(s) == 0:
            out[c] = {"n_real": len(r), "n_twin": 0}
            continue
        fr, fs = figures(r), figures(s)
        row = {"n_real": len(r), "n_twin": len(s)}
        for k in fr:
            real_s, twin_s = summary(fr[k]), summary(fs[k])
            row[k] = {"real": real_s, "twin": twin_s, "in_range": real_s[1] <= twin_s[0] <= real_s[2]}
        out[c] = row
    return out


def sim_to_real(real: LPDataset, twin: LPDataset, repeats: int) -> dict:
    """Accuracy and per-class recall on the real file of forests trained on the twin file alone."""
    from sklearn.ensemble import RandomForestClassifier

    x_twin, x_real = window_features(twin.windows), window_features(real.windows)
    y_real = np.array(real.labels)
    accs, recalls = [], {c: [] for c in real.classes}
    for seed in range(repeats):
        model = RandomForestClassifier(n_estimators=300, random_state=seed, n_jobs=1)
        model.fit(x_twin, np.array(twin.labels))
        pred = model.predict(x_real)
        accs.append(float(np.mean(pred == y_real)))
        for c in real.classes:
            recalls[c].append(float(np.mean(pred[y_real == c] == c)))
    return {"accuracy_mean": float(np.mean(accs)), "accuracy_std": float(np.std(accs)), "accuracies": accs,
            "recall_mean": {c: float(np.mean(v)) for c, v in recalls.items()}}


def timed(problem: int, instances: int, seed: int, workers: int) -> tuple[list, float, float]:
    """(results, wall s, this process's CPU s) of one generation."""
    wall, cpu = time.perf_counter(), time.process_time()
    results = generate(problem, instances, seed, workers=workers)
    return results, time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--instances", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--rate-instances", type=int, default=20)
    ap.add_argument("--data", default=None, help="Folder of the real lp2.data and lp3.data (default $CELLTWIN_UCI_DATA).")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    report: dict = {"protocol": {"instances": args.instances, "seed": args.seed, "workers": args.workers,
                                 "repeats": args.repeats, "rate_instances": args.rate_instances,
                                 "split": "train on the twin file only, test on the whole real file",
                                 "model": "RandomForestClassifier(300) on the 56 window features"},
                    "load_start": os.getloadavg()}
    print(f"load average at start: {report['load_start'][0]:.2f}")
    with tempfile.TemporaryDirectory() as folder:
        for problem in (2, 3):
            real = read_lp(resolve_data_path(args.data, f"lp{problem}.data", option="--data"))
            results, wall, _ = timed(problem, args.instances, args.seed, args.workers)
            path = Path(folder) / f"twin_lp{problem}.data"
            write_dataset(path, problem, results, args.seed)
            twin = read_lp(path)
            stats = compare(real, twin)
            score = sim_to_real(real, twin, args.repeats)
            redrawn = sum(r.params.get("attempt", 0) > 0 for r in results)
            report[f"lp{problem}"] = {"counts": twin.counts(), "wall_s": wall, "rate": len(results) / wall,
                                      "redrawn": redrawn, "classes": stats, "sim_to_real": score}
            print(f"lp{problem}: {len(results)} instances {twin.counts()}, {redrawn} redrawn, "
                  f"{len(results) / wall:.1f} instances/s on {args.workers} workers")
            for c, row in stats.items():
                if row["n_twin"] == 0:
                    print(f"  {c}: no twin windows")
                    continue
                cells = ", ".join(f"{k} real {v['real'][0]:.2f} [{v['real'][1]:.2f}..{v['real'][2]:.2f}] twin "
                                  f"{v['twin'][0]:.2f}{'' if v['in_range'] else ' (out)'}"
                                  for k, v in row.items() if isinstance(v, dict))
                print(f"  {c} ({row['n_real']} / {row['n_twin']}): {cells}")
            print(f"lp{problem} sim-to-real accuracy: {100 * score['accuracy_mean']:.2f}%")
            print(f"lp{problem} per-class recall: "
                  + ", ".join(f"{c} {100 * r:.1f}%" for c, r in score["recall_mean"].items()))
    for workers in (1, 2):
        results, wall, cpu = timed(2, args.rate_instances, args.seed + 1, workers)
        report[f"rate_{workers}_workers"] = len(results) / wall
        print(f"rate on {workers} worker{'s' if workers > 1 else ''}: {len(results) / wall:.1f} instances/s")
        if workers == 1:
            report["cpu_s_per_instance"] = cpu / len(results)
            print(f"cpu per instance: {cpu / len(results):.3f} s")
    report["load_end"] = os.getloadavg()
    print(f"load average at end: {report['load_end'][0]:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1, sort_keys=True))


if __name__ == "__main__":
    main()
