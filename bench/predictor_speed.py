"""Latency of one grasp prediction: the exported numpy forward pass against the torch path.

Trains, on LP1 (``--data FILE``, default lp1.data in ``$CELLTWIN_UCI_DATA``):

* the per-sample classifier ``sample_mlp`` (the dissertation's [10, 8, 5, 4] sigmoid MLP on one
  6-value sample);
* the whole-window classifier ``features_mlp`` with its default settings (56 engineered
  features of a 15×6 window, a sigmoid MLP, copies averaged in logit space).

then times, in this process, one call at a time on the file's own samples and windows (cycled):

* numpy: :class:`predictor.numpy_inference.FastSampleMLP` ``.predict_one(sample)`` and
  :class:`predictor.numpy_inference.FastWindowMLP` ``.predict_one(window)`` (raw counts in, class index out);
* torch: the same trained models through their torch modules, raw counts in, class index out
  (scaling or features in numpy, ``torch.as_tensor``, the module(s) under ``torch.no_grad``,
  argmax).

Prints p50 and p95 in µs and the ratio torch p50 / numpy p50, with the targets (per sample p50 ≤
15 µs, per window p50 ≤ 50 µs). Single thread (torch.set_num_threads(1)); garbage collection off
while timing. The figures depend on the machine and its load: the load average is printed.
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from predictor.datasets import DatasetError, read_lp, resolve_data_path  # noqa: E402
from predictor.numpy_inference import FastSampleMLP, FastWindowMLP  # noqa: E402
from predictor.window import FeatureMLPClassifier, SampleMLPClassifier, build, window_features  # noqa: E402

TARGET_SAMPLE_US = 15.0
TARGET_WINDOW_US = 50.0


def time_calls(fn: Callable[[np.ndarray], int], inputs: list[np.ndarray], calls: int, warmup: int = 500) -> np.ndarray:
    """(calls,) latencies in µs of ``fn(inputs[i % len(inputs)])``, one call per measurement."""
    for i in range(warmup):
        fn(inputs[i % len(inputs)])
    out = np.empty(calls)
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for i in range(calls):
            x = inputs[i % len(inputs)]
            t0 = clock()
            fn(x)
            out[i] = clock() - t0
    finally:
        gc.enable()
    return out / 1000.0


def torch_sample_path(model: SampleMLPClassifier) -> Callable[[np.ndarray], int]:
    """Raw (6,) sample -> class index through the torch module."""
    net, mean, std = model.nets[0], model.input_center, model.input_scale

    def predict(sample: np.ndarray) -> int:
        with torch.no_grad():
            return int(net(torch.as_tensor((sample - mean) / std)).argmax())

    return predict


def torch_window_path(model: FeatureMLPClassifier) -> Callable[[np.ndarray], int]:
    """Raw (15, 6) window -> class index: numpy features, then the torch modules (mean logits)."""
    nets, mean, std = model.nets, model.input_center, model.input_scale

    def predict(window: np.ndarray) -> int:
        x = torch.as_tensor((window_features(window[None]) - mean) / std)
        with torch.no_grad():
            return int(torch.stack([net(x) for net in nets]).mean(0).argmax())

    return predict


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=None, help="LP file (default lp1.data in $CELLTWIN_UCI_DATA)")
    parser.add_argument("--calls", type=int, default=20000, help="timed calls per path")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="also write a markdown report here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    try:
        dataset = read_lp(resolve_data_path(args.data))
    except DatasetError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    windows = dataset.windows.astype(np.float64)
    sample_model = build("sample_mlp", seed=args.seed).fit(dataset.windows, dataset.y, dataset.classes)
    window_model = build("features_mlp", seed=args.seed).fit(dataset.windows, dataset.y, dataset.classes)
    fast_sample, fast_window = FastSampleMLP(sample_model), FastWindowMLP(window_model)

    samples = [s.copy() for s in windows.reshape(-1, 6)]
    wins = [w.copy() for w in windows]
    torch_sample, torch_window = torch_sample_path(sample_model), torch_window_path(window_model)
    agree_s = np.mean([fast_sample.predict_one(s) == torch_sample(s) for s in samples])
    agree_w = np.mean([fast_window.predict_one(w) == torch_window(w) for w in wins])

    sample_name = f"per 6-value sample (sample_mlp {list(sample_model.settings.hidden)})"
    ws = window_model.settings
    window_name = f"per 15x6 window (features_mlp {ws.copies}x{list(ws.hidden)})"
    rows = []
    for name, fast, slow, inputs, target in (
        (sample_name, fast_sample.predict_one, torch_sample, samples, TARGET_SAMPLE_US),
        (window_name, fast_window.predict_one, torch_window, wins, TARGET_WINDOW_US),
    ):
        t_fast = time_calls(fast, inputs, args.calls)
        t_slow = time_calls(slow, inputs, args.calls)
        rows.append((name, t_fast, t_slow, target))

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        f"{dataset.source}: {len(dataset)} windows; {args.calls} timed calls per path; load average {load:.2f} "
        f"on {os.cpu_count()} cores; numpy {np.__version__}, torch {torch.__version__}",
        f"numpy == torch class on every input: samples {100 * agree_s:.1f}%, windows {100 * agree_w:.1f}%",
        f"{'path':<44} {'numpy p50':>10} {'p95':>8} {'torch p50':>10} {'p95':>8} {'torch/numpy':>12} {'target':>8}",
    ]
    table = ["| path | numpy p50 µs | numpy p95 µs | torch p50 µs | torch p95 µs | torch / numpy (p50) | target p50 |",
             "|---|---|---|---|---|---|---|"]
    for name, t_fast, t_slow, target in rows:
        f50, f95 = np.percentile(t_fast, [50, 95])
        s50, s95 = np.percentile(t_slow, [50, 95])
        verdict = "met" if f50 <= target else "NOT met"
        lines.append(f"{name:<44} {f50:9.1f}µ {f95:7.1f}µ {s50:9.1f}µ {s95:7.1f}µ {s50 / f50:11.2f}x  ≤{target:.0f}µ {verdict}")
        table.append(f"| {name} | {f50:.1f} | {f95:.1f} | {s50:.1f} | {s95:.1f} | {s50 / f50:.1f}× | ≤ {target:.0f} µs: {verdict} |")
    print("\n".join(lines))
    if args.out is not None:
        command = "python bench/predictor_speed.py " + " ".join(argv if argv is not None else sys.argv[1:])
        command = command.replace(str(args.data), "$CELLTWIN_UCI_DATA/lp1.data") if args.data else command
        doc = [
            "# Grasp-classifier latency: numpy forward pass against torch",
            "",
            *table,
            "",
            f"Measured by `bench/predictor_speed.py`: both classifiers trained on LP1 (seed {args.seed}); "
            f"{args.calls} calls per path, one input per call, cycling through the file's {len(samples)} samples "
            f"or {len(wins)} windows, after 500 warm-up calls; garbage collection off while timing; one thread. "
            f"Load average during the run: {load:.2f} on {os.cpu_count()} shared cores (other jobs were running). "
            f"numpy {np.__version__}, torch {torch.__version__}.",
            "",
            "- numpy path: `predictor.numpy_inference.FastSampleMLP.predict_one` / `FastWindowMLP.predict_one`, raw counts in, "
            "class index out; scaling folded into the first layer, sigmoids as tanh, biases on a constant unit, "
            "members stacked into one network; window features in ~20 numpy calls.",
            "- torch path: the same trained modules, raw counts in, class index out: scaling (or features) in numpy, "
            "`torch.as_tensor`, the module(s) under `torch.no_grad()`, argmax.",
            f"- The two paths gave the same class on every sample ({100 * agree_s:.1f}%) and window ({100 * agree_w:.1f}%).",
            "",
            "Reproduce:",
            "",
            "```",
            command.strip(),
            "```",
            "",
        ]
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(doc), encoding="utf-8")
        print(f"report: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
