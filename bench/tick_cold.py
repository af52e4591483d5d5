"""The cold start: the first job of a fresh process against a later one in the same process.

``celltwin run`` is always the first job of its process: every cache a process fills once is
filled there, and the log's first scene embeds the arm's meshes as GLB. Converted meshes are kept
on disk between processes (:mod:`logs.mesh_cache`), so the first job differs with the cache's
state. Protocol: ``--runs`` fresh processes per state, interleaved, each running the mission's job
(``tick.job_times``: what ``celltwin run`` does for N ticks, its MCAP log in a temporary folder)
twice, the first cold and the second warm, timed in wall and CPU time over the span the run
summary's wall time covers (imports and the world's build are outside it). The states:

- **filled**: the cache folder holds the meshes (a folder filled by one job before the runs),
  what every run after the first on a machine meets;
- **empty**: a fresh, empty cache folder for each process, what the first run on a machine meets,
  and what every run met before the cache.

Printed: per state, the median over the runs of the cold job's and the warm job's µs per tick and
their ratio (cold over warm), in wall and in CPU time, with the load average.

``--root DIR`` runs the processes on another checkout's code (a version before the cache, to
compare with: there both states are the same).

    python bench/tick_cold.py [--mission shift] [--ticks 3000] [--runs 3] [--root DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from logs.mesh_cache import CACHE_ENV

ROOT = Path(__file__).resolve().parents[1]
CHILD = """
import json, sys, tempfile
sys.path.insert(0, "bench")
from tick import job_times
from missions.files import mission_path
from missions.runner import load_mission
mission = load_mission(mission_path(sys.argv[1]))
folder = tempfile.mkdtemp(prefix="celltwin-tick-cold-")
print(json.dumps([job_times(mission, int(sys.argv[2]), folder) for _ in range(2)]))
"""


def one_process(mission: str, ticks: int, cache: str, root: Path = ROOT) -> list[list[float]]:
    """[[cold wall, cold CPU], [warm wall, warm CPU]] seconds of a fresh process running the code
    of the checkout ``root``, with the mesh cache in ``cache``."""
    env = {**os.environ, CACHE_ENV: cache}
    out = subprocess.run([sys.executable, "-c", CHILD, mission, str(ticks)], cwd=root, env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="shift", help="bundled mission name or a mission file")
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--root", type=Path, default=ROOT, help="the checkout whose code the processes run")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    root = args.root.resolve()
    top = Path(tempfile.mkdtemp(prefix="celltwin-tick-cold-cache-"))
    filled = top / "filled"
    one_process(args.mission, 10, str(filled), root)  # a short job fills the cache
    runs: dict[str, list[list[list[float]]]] = {"filled": [], "empty": []}
    for i in range(args.runs):
        runs["filled"].append(one_process(args.mission, args.ticks, str(filled), root))
        runs["empty"].append(one_process(args.mission, args.ticks, str(top / f"empty-{i}"), root))
    load = os.getloadavg()[0]
    n = args.ticks
    print(f"mission {args.mission}, {n} ticks, median of {args.runs} fresh processes per state, "
          f"load average {load:.2f} on {os.cpu_count()} cores, the code of {'this checkout' if root == ROOT else root}")
    figures: dict[str, float] = {}
    for state, results in runs.items():
        for clock, k in (("wall", 0), ("cpu", 1)):
            cold = statistics.median(r[0][k] for r in results) / n * 1e6
            warm = statistics.median(r[1][k] for r in results) / n * 1e6
            ratio = statistics.median(r[0][k] / r[1][k] for r in results)
            figures.update({f"{state}_cold_us_{clock}": cold, f"{state}_warm_us_{clock}": warm,
                            f"{state}_cold_over_warm_{clock}": ratio})
            print(f"mesh cache {state:<6} {clock:<4}: cold {cold:7.1f} µs per tick, warm {warm:7.1f}")
        print(f"cold over warm, mesh cache {state}: {figures[f'{state}_cold_over_warm_wall']:.2f} "
              f"(CPU time {figures[f'{state}_cold_over_warm_cpu']:.2f})")
    if args.json:
        args.json.write_text(json.dumps({**figures, "ticks": n, "runs": args.runs, "mission": args.mission,
                                         "load_average": load, "another_checkout": root != ROOT}, indent=2) + "\n")


if __name__ == "__main__":
    main()
