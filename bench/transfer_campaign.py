"""The bundled ``transfer_campaign`` as ``celltwin run`` runs it: its outcomes per problem and
class, how often the robot's own detection rule agreed with the staged outcome, wall time and
the size of its MCAP log.

Protocol: the bundled mission (its seed, or ``--seeds``), each run once after the other in one
process (:func:`missions.runner.run_mission` with an MCAP log in a temporary folder, as
``celltwin run`` writes it); the wall time is the run summary's (the episode, not the start-up);
the digest of a second run of the first seed is compared with the first (determinism). The
machine's load (``os.getloadavg()``) is printed before and after.

    python bench/transfer_campaign.py [--seeds 11] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

from missions.files import bundled
from missions.runner import load_mission, run_mission, with_changes


def run_once(mission, folder: Path) -> dict:
    """One logged run: its campaign figures, wall and simulated time, log size and digest."""
    path = folder / f"{mission.name}-{mission.seed}.mcap"
    logged = mission.model_copy(update={"log": mission.log.model_copy(update={"sink": "mcap", "path": str(path)})})
    summary = run_mission(logged)
    return {"seed": mission.seed, "figures": summary.units["transfer_campaign"], "wall_s": summary.wall_time_s,
            "sim_s": summary.sim_time_s, "log_bytes": path.stat().st_size, "digest": summary.digest,
            "grasps": summary.grasps, "status": summary.status}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default=None, help="comma-separated seeds (default: the mission's)")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    mission = load_mission(bundled("transfer_campaign"))
    seeds = [int(s) for s in args.seeds.split(",")] if args.seeds else [mission.seed]
    load_before = os.getloadavg()
    runs = []
    with tempfile.TemporaryDirectory() as folder:
        for seed in seeds:
            runs.append(run_once(with_changes(mission, seed=seed), Path(folder)))
        again = run_once(with_changes(mission, seed=seeds[0]), Path(folder))
    load_after = os.getloadavg()
    for run in runs:
        f = run["figures"]
        print(f"seed {run['seed']}: {f['episodes']} episodes of {f['planned']}, {run['status']}")
        for problem, classes in f["problems"].items():
            print(f"  LP{problem}: " + ", ".join(f"{label} {n}" for label, n in classes.items()))
        for family, g in f["families"].items():
            print(f"  {family} as staged: {g['as_staged']} of {g['episodes']}")
        print(f"as staged: {f['as_staged']} of {f['episodes']}")
        print(f"windows: {f['windows']} of {f['episodes']}")
        print(f"wall time: {run['wall_s']:.1f} s for {run['sim_s']:.1f} s simulated")
        print(f"log size: {run['log_bytes'] / 1e6:.2f} MB")
    print(f"same digest on a second run: {again['digest'] == runs[0]['digest']}")
    print(f"load: {load_before[0]:.1f} before, {load_after[0]:.1f} after (1-minute average, {os.cpu_count()} cores)")
    if args.json:
        protocol = {"mission": "transfer_campaign", "seeds": seeds, "repeats": 1,
                    "load_before": load_before, "load_after": load_after, "cores": os.cpu_count()}
        args.json.write_text(json.dumps({"protocol": protocol, "runs": runs,
                                         "deterministic": again["digest"] == runs[0]["digest"]}, indent=2))


if __name__ == "__main__":
    main()
