"""The wheel commands without the desired command: what the blind wheel
watcher flags and what masking does to the tracking.

What it runs: the bundled ``service_wheel`` mission (M-shaped) and the same with
``agv.sequence: labyrinth``, as ``bench/service.py`` builds them, at the held-out seeds 41, 42, 43
(``--seeds``; the watcher's settings and rules were chosen on seeds 131-140 and 201-240,
``--seeds 131-140`` shows them), each with ``predictor.share_desired: false``, in ``mode: off``
(unmasked: the faults reach the motors), ``flag`` and ``mask``; and the same missions with
subtle faults in place of service_wheel's gain, noise and delay (:data:`SUBTLE`: gain 0.75 and
1.3, a drift ramp, noise of std 1, 4-sample delays), for the per-kind figures.

Figures (mask mode, pooled over the runs): false alarms per clean value; recall on gross failed
values (:data:`GROSS` kinds whose error is at least ``--gross`` units, 10 by default; beside it
at 5 units and on every detectable one); recall per fault kind on every failed value whose error
is not 0; the RMS distance of the true path from the model path
(:func:`predictor.service.scoring.path_rms`), masked over unmasked, per run; and the time of
``observe`` on ``agv/wheel_cmd`` in the masked runs (p50 / p99 µs) beside one filterpy predict +
update in the same process. ``--json FILE`` writes them (``wheel_blind_false_alarm``,
``wheel_blind_gross_recall``, ``wheel_blind_rms_ratios``, ``wheel_blind_per_kind``, ...).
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

from common.streams import WHEEL_CMD  # noqa: E402
from faults.registry import fault_kinds  # noqa: E402
from missions.evaluation import evaluate  # noqa: E402
from missions.evaluation.timing import filterpy_step_us, percentiles_us  # noqa: E402
from missions.files import bundled  # noqa: E402
from missions.runner import load_mission  # noqa: E402
from missions.schema import Mission  # noqa: E402
from predictor.service import PredictorService  # noqa: E402

SEQUENCES = ("m_shaped", "labyrinth")
HELD_OUT = (41, 42, 43)
TUNING = tuple(range(131, 141)) + tuple(range(201, 241))
GROSS = ("replace", "spike", "dead", "sign_flip", "stuck")
"""The gross fault kinds: a value of one of them counts as gross when its error is at least the
``--gross`` threshold (a stuck command while the command changes, a dead wheel while it moves)."""
SUBTLE = [
    {"fault": "gain", "stream": WHEEL_CMD.name, "targets": {"k_of": [0, 1], "k": [1, 2]},
     "schedule": {"rate_per_s": 0.3, "duration_s": [0.1, 0.3]}, "params": {"factor": 0.75}},
    {"fault": "gain", "stream": WHEEL_CMD.name, "targets": {"k_of": [0, 1], "k": [1, 2]},
     "schedule": {"rate_per_s": 0.3, "duration_s": [0.1, 0.3]}, "params": {"factor": 1.3}},
    {"fault": "drift", "stream": WHEEL_CMD.name, "targets": {"k_of": [0, 1], "k": [1, 2]},
     "schedule": {"rate_per_s": 0.3, "duration_s": [0.2, 0.4]}, "params": {"mode": "ramp", "rate_per_s": 10.0}},
    {"fault": "noise", "stream": WHEEL_CMD.name, "targets": {"k_of": [0, 1], "k": [1, 2]},
     "schedule": {"rate_per_s": 0.3, "duration_s": [0.1, 0.3]}, "params": {"std": 1.0}},
    {"fault": "delay", "stream": WHEEL_CMD.name, "targets": {"k_of": [0, 1], "k": [1, 2]},
     "schedule": {"rate_per_s": 0.3, "duration_s": [0.1, 0.3]}, "params": {"samples": 4}},
]
"""Subtle wheel-command faults, in place of service_wheel's gain, noise and delay."""


def mission(sequence: str, seed: int, subtle: bool = False) -> Mission:
    """service_wheel on ``sequence`` at ``seed``, without the desired command shared."""
    data = load_mission(bundled("service_wheel")).model_dump()
    data["seed"] = seed
    data["agv"]["sequence"] = sequence
    data["predictor"]["share_desired"] = False
    if subtle:
        data["faults"] = [f for f in data["faults"] if f["fault"] not in ("gain", "noise", "delay")] + SUBTLE
    return Mission.model_validate(data)


class Pool:
    """Counts pooled over runs."""

    def __init__(self, gross: float) -> None:
        self.gross = gross
        self.clean = self.false = 0
        self.bins = {t: [0, 0] for t in ("gross", "5", "any")}
        self.kinds: dict[str, list[int]] = {}

    def add(self, arrays: dict) -> None:
        kinds = np.array(fault_kinds())
        flags, failed = arrays["flags"].astype(bool), arrays["failed"].astype(bool)
        err = np.abs(arrays["observed"] - arrays["true"])
        kind = kinds[arrays["fault"]]
        self.clean += int((~failed).sum())
        self.false += int((flags & ~failed).sum())
        gross = failed & np.isin(kind, GROSS)
        for key, sel in (("gross", gross & (err >= self.gross)), ("5", gross & (err >= 5.0)), ("any", gross & (err > 0))):
            self.bins[key][0] += int((flags & sel).sum())
            self.bins[key][1] += int(sel.sum())
        for k in sorted(set(kind[failed])):
            sel = failed & (kind == k) & (err > 0)
            acc = self.kinds.setdefault(str(k), [0, 0])
            acc[0] += int((flags & sel).sum())
            acc[1] += int(sel.sum())

    def figures(self) -> dict:
        def rate(h, n):
            return h / n if n else None
        return {"false_alarm": rate(self.false, self.clean), "clean": self.clean, "false": self.false,
                "gross_recall": rate(*self.bins["gross"]), "gross": self.bins["gross"][1],
                "gross_recall_5": rate(*self.bins["5"]), "gross_5": self.bins["5"][1],
                "gross_recall_any": rate(*self.bins["any"]), "gross_any": self.bins["any"][1],
                "per_kind": {k: {"recall": rate(h, n), "failed": n} for k, (h, n) in self.kinds.items()}}


def pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.1f}%"


def run(seeds, gross: float, params: dict, subtle: bool, times: list[int] | None = None) -> dict:
    pools = {"mask": Pool(gross), "flag": Pool(gross)}
    rms = []
    for sequence in SEQUENCES:
        for seed in seeds:
            m = mission(sequence, seed, subtle)
            off = evaluate(m, mode="off")
            flag = evaluate(m, mode="flag", service=PredictorService(params), arrays=True)
            per_stream: dict[str, list[int]] = {}
            masked = evaluate(m, mode="mask", service=PredictorService(params), arrays=True, times=per_stream)
            if times is not None:
                times.extend(per_stream.get(WHEEL_CMD.name, []))
            pools["flag"].add(flag["arrays"][WHEEL_CMD.name])
            pools["mask"].add(masked["arrays"][WHEEL_CMD.name])
            rms.append({"sequence": sequence, "seed": seed, "unmasked_mm": 1e3 * off["rms_m"],
                        "masked_mm": 1e3 * masked["rms_m"], "ratio": masked["rms_m"] / off["rms_m"]})
    return {"mask": pools["mask"].figures(), "flag": pools["flag"].figures(), "rms": rms}


def seeds_arg(text: str) -> tuple[int, ...]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return tuple(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=seeds_arg, default=HELD_OUT, help="seeds, e.g. 41-43 or 131-140 (default 41-43)")
    ap.add_argument("--gross", type=float, default=10.0, help="error (units) from which a gross-kind value counts as gross")
    ap.add_argument("--params", type=json.loads, default={}, help="service settings as JSON, e.g. '{\"wheel_blind_mask\": true}'")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = ap.parse_args()

    times: list[int] = []
    main_run = run(args.seeds, args.gross, args.params, subtle=False, times=times)
    subtle = run(args.seeds, args.gross, args.params, subtle=True)
    load = os.getloadavg()
    base_us = filterpy_step_us()
    p50, p99 = percentiles_us(times)
    m, ratios = main_run["mask"], [r["ratio"] for r in main_run["rms"]]
    held = "held out" if set(args.seeds) <= set(HELD_OUT) else "tuning" if set(args.seeds) <= set(TUNING) else "other"

    print(f"wheel blind false alarm: {pct(m['false_alarm'])}")
    print(f"wheel blind gross recall: {pct(m['gross_recall'])}")
    print(f"wheel blind masked/unmasked rms worst: {max(ratios):.2f}")
    print(f"protocol: service_wheel on {', '.join(SEQUENCES)}, seeds {list(args.seeds)} ({held}; settings chosen on "
          f"seeds 131-140 and 201-240), predictor.share_desired false, mode off / flag / mask, service settings "
          f"{args.params or 'default'}; gross: {', '.join(GROSS)} with |observed - true| >= {args.gross:g} units; "
          f"machine load {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} (1 / 5 / 15 min) on {os.cpu_count()} cores")
    print(f"  false alarms per clean value: mask {m['false']} of {m['clean']} ({pct(m['false_alarm'])}), "
          f"flag {pct(main_run['flag']['false_alarm'])}   target <= 0.5%")
    print(f"  gross recall: >= {args.gross:g} units {pct(m['gross_recall'])} of {m['gross']}, >= 5 units "
          f"{pct(m['gross_recall_5'])} of {m['gross_5']}, any error {pct(m['gross_recall_any'])} of {m['gross_any']}; "
          f"flag mode {pct(main_run['flag']['gross_recall'])}   target >= 99%")
    print("  masked / unmasked RMS per run: " + ", ".join(
        f"{r['sequence']} {r['seed']} {r['ratio']:.2f} ({r['masked_mm']:.3f} / {r['unmasked_mm']:.3f} mm)" for r in main_run["rms"])
        + f"; worse in {sum(x > 1 for x in ratios)} of {len(ratios)}   target <= 1 in every run")
    for name, fig in (("service_wheel's faults", m), ("subtle faults (gain 0.75 / 1.3, drift 10 units/s, noise 1, delay 4)",
                                                      subtle["mask"])):
        print(f"  per kind, {name} (recall on failed values with an error): " + ", ".join(
            f"{k} {pct(v['recall'])} of {v['failed']}" for k, v in sorted(fig["per_kind"].items())))
    print(f"  subtle faults: false alarms {pct(subtle['mask']['false_alarm'])}, gross recall {pct(subtle['mask']['gross_recall'])}, "
          f"masked/unmasked RMS worst {max(r['ratio'] for r in subtle['rms']):.2f}")
    print(f"  observe agv/wheel_cmd in the masked runs: p50 {p50:.1f} us, p99 {p99:.1f} us; one filterpy predict + update "
          f"{base_us:.1f} us (p50 / it {p50 / base_us:.2f})   target p50 <= 20, p99 <= 100 us, or the same ratio to filterpy")
    if args.json:
        out = {"wheel_blind_false_alarm": m["false_alarm"], "wheel_blind_gross_recall": m["gross_recall"],
               "wheel_blind_gross_recall_5": m["gross_recall_5"], "wheel_blind_gross_recall_any": m["gross_recall_any"],
               "wheel_blind_rms_ratios": main_run["rms"], "wheel_blind_rms_ratio_worst": max(ratios),
               "wheel_blind_per_kind": m["per_kind"], "wheel_blind_subtle_per_kind": subtle["mask"]["per_kind"],
               "wheel_blind_observe_us": {"p50": p50, "p99": p99, "filterpy_step": base_us},
               "details": {"seeds": list(args.seeds), "gross_units": args.gross, "params": args.params,
                           "load": list(load), "cores": os.cpu_count(),
                           "main": main_run, "subtle": subtle}}
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
