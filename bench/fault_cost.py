"""Cost of the fault layer per tick, with every fault kind active, against the fault-free tick.

The scene is the bundled default mission (three grasp approaches while the AGV drives the
M-shaped sequence, 240 Hz). The faulted run adds every registered fault kind at once, active
from the first tick to the last: eight on the IR ring, three on the wheel commands, one on the
wrench, half of them on random schedules with k-of-n targets (see ``FAULTS`` below). Both runs
are built fresh for every repeat and timed over the same ``--ticks`` in this process,
alternating (in reverse order every other repeat); each time is the median of ``--repeats``, each ratio the median of the ratios of
runs made one after the other.

The headline ratio is the tick with every fault computed but the healthy values handed on
(:class:`ShadowLayer`: the same motion, so only the layer's work differs) over the fault-free
tick. The faults acting change what the robots do (a noisy wrench trips the grasp guard), so that
tick's ratio is printed too, beside the time measured inside ``FaultLayer.apply``.

    python bench/fault_cost.py [--ticks 1500] [--repeats 7] [--json FILE]

(Not ``bench/faults.py``: this folder is on the test path, where that name would hide the
``faults`` package.)
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from faults import FAULTS, FaultLayer
from missions.files import bundled
from missions.runner import build_twin, load_mission
from missions.schema import Mission

FRONT = [0, 1, 2, 3, 4, 5]
FAULT_SECTION = [
    {"fault": "bias", "stream": "agv/ir", "indices": [0], "params": {"offset": 120}},
    {"fault": "stuck", "stream": "agv/ir", "indices": [1]},
    {"fault": "dead", "stream": "agv/ir", "indices": [6]},
    {"fault": "covered", "stream": "agv/ir", "targets": {"k_of": FRONT, "k": [1, 3]},
     "schedule": {"rate_per_s": 1.0, "duration_s": [0.2, 1.0]}},
    {"fault": "replace", "stream": "agv/ir", "targets": {"k_of": FRONT, "k": [1, 3]},
     "schedule": {"rate_per_s": 1.0, "duration_s": [0.2, 1.0]}},
    {"fault": "spike", "stream": "agv/ir", "indices": [7], "schedule": {"rate_per_s": 4.0}, "params": {"magnitude": 300}},
    {"fault": "drift", "stream": "agv/ir", "indices": [2], "params": {"mode": "random_walk", "std_per_sqrt_s": 5}},
    {"fault": "dropout", "stream": "agv/ir", "indices": [3], "schedule": {"rate_per_s": 0.5, "duration_s": 0.2}},
    {"fault": "noise", "stream": "arm/wrench", "params": {"std": 3}},
    {"fault": "gain", "stream": "agv/wheel_cmd", "indices": [0], "params": {"factor": 1.02}},
    {"fault": "sign_flip", "stream": "agv/wheel_cmd", "targets": {"k_of": [0, 1], "k": 1},
     "schedule": {"rate_per_s": 0.5, "duration_s": 0.0}},
    {"fault": "delay", "stream": "agv/wheel_cmd", "params": {"samples": 1}},
]
"""Every fault kind, once; a dropout only where no controller reads (the IR ring)."""


class TimedLayer(FaultLayer):
    """The fault layer, summing the time spent in :meth:`apply`."""

    spent = 0.0

    def apply(self, stream, t_ns, value):
        t0 = time.perf_counter()
        out = super().apply(stream, t_ns, value)
        self.spent += time.perf_counter() - t0
        return out


class ShadowLayer(FaultLayer):
    """The fault layer doing all its work (schedules, targets, models, events, history) but
    handing the Twin the healthy value: the same motion as the fault-free run, so the
    difference in tick time is the layer's own cost."""

    def apply(self, stream, t_ns, value):
        _, events = super().apply(stream, t_ns, value)
        return value, events


def run_once(mission: Mission, ticks: int, faults=None, layer_type=TimedLayer) -> tuple[float, float, dict]:
    """Wall time of ``ticks`` ticks of ``mission`` (s) with ``faults`` (fault specs, through a
    ``layer_type``) or none, the time inside the fault layer (s), and its counts."""
    twin = build_twin(mission)
    try:
        layer = None
        if faults is not None:
            layer = twin.faults = layer_type(faults, twin.world.generator, twin.world.dt_ns)
        t0 = time.perf_counter()
        for _ in range(ticks):
            twin.tick()
        wall = time.perf_counter() - t0
        return wall, getattr(layer, "spent", 0.0), (layer.counts() if layer else {})
    finally:
        twin.world.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=1500)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--json", default=None, help="Also write the figures to this JSON file.")
    args = parser.parse_args()
    base = load_mission(bundled("default"))
    clean = Mission.model_validate({**base.model_dump(), "faults": []})
    faulted = Mission.model_validate({**base.model_dump(), "faults": FAULT_SECTION})
    kinds = sorted({f.fault for f in faulted.faults})
    assert kinds == sorted(FAULTS), f"the bench should cover every kind: {sorted(FAULTS)}"
    run_once(clean, 100)  # warm up imports and caches
    times: dict[str, list[float]] = {"clean": [], "shadow": [], "live": [], "inside": []}
    counts: dict = {}
    for repeat in range(args.repeats):
        runs = ["clean", "shadow", "live"]
        if repeat % 2:  # every other repeat in the reverse order, so no run always goes first
            runs.reverse()
        for name in runs:
            if name == "clean":
                times["clean"].append(run_once(clean, args.ticks)[0])
            elif name == "shadow":
                times["shadow"].append(run_once(clean, args.ticks, faulted.faults, ShadowLayer)[0])
            else:
                wall, inside, counts = run_once(clean, args.ticks, faulted.faults)
                times["live"].append(wall)
                times["inside"].append(inside)
    per_tick = {name: statistics.median(v) / args.ticks * 1e6 for name, v in times.items()}
    # ratios of runs next to each other in time, then their median: robust to a machine whose
    # load drifts during the bench
    ratio = statistics.median(s / c for s, c in zip(times["shadow"], times["clean"]))
    live = statistics.median(s / c for s, c in zip(times["live"], times["clean"]))
    share = statistics.median((c + i) / c for i, c in zip(times["inside"], times["clean"]))
    print(f"scene: bundled default mission, {args.ticks} ticks at 240 Hz, median of {args.repeats}")
    print(f"fault kinds active: {len(kinds)} ({', '.join(kinds)}); occurrences in a run: "
          + ", ".join(f"{k} {n}" for k, n in sorted(counts.items())))
    print(f"fault-free tick                          {per_tick['clean']:8.1f} us")
    print(f"every fault computed, same motion        {per_tick['shadow']:8.1f} us")
    print(f"every fault acting (the motion changes)  {per_tick['live']:8.1f} us")
    print(f"inside FaultLayer.apply when acting      {per_tick['inside']:8.1f} us per tick")
    print(f"fault layer cost ratio: {ratio:.3f}x (target <= 1.10: {'met' if ratio <= 1.10 else 'NOT met'})")
    print(f"fault layer own share: {share:.3f}x (fault-free tick + time inside the layer, over the fault-free tick)")
    print(f"faults acting ratio: {live:.3f}x (includes what the faults make the robots do: a noisy wrench trips "
          "the grasp guard, faulted wheel commands change the AGV's contacts)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"ticks": args.ticks, "repeats": args.repeats, "us_per_tick": per_tick, "ratio": ratio,
                       "own_share": share, "acting_ratio": live, "kinds": kinds, "occurrences": counts},
                      f, indent=2, sort_keys=True)
            f.write("\n")


if __name__ == "__main__":
    main()
