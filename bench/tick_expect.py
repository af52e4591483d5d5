"""The localiser's expected IR reading with the rays that meet nothing left out, against every ray cast.

Protocol (one process): the mission's twin runs ``--ticks`` ticks; at every IR reading the
localiser's estimate, its sigma points and the robot's base pose are kept. Then, for each kept
reading, the robot is put back where it was and :meth:`robots.ir.IRRing.predict_around` runs
``--repeats`` times with the ray caster as it is (the rays that provably meet nothing left out of
the batch) and as often with every ray cast, alternating; each reading's time is the best of its
repeats (process CPU time), and the figures are the means over the readings. The two give the
same numbers bit for bit (printed), and the rays cast per reading are counted.

    python bench/tick_expect.py [--mission shift] [--ticks 3445] [--repeats 5] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from missions.files import mission_path
from missions.runner import build_twin, load_mission
from robots.localise import IRLocaliser


def record(mission, ticks: int):
    """The twin after ``ticks`` ticks, its localising unit, and per IR reading (estimate, sigma
    points, base position, base orientation)."""
    twin = build_twin(mission)
    unit = next(u for u in twin.units if getattr(u, "localiser", None) is not None)
    kept, original = [], IRLocaliser.expect

    def expect(self):
        pos, orn = self.ring.client.getBasePositionAndOrientation(self.ring.robot.body)
        kept.append((self.pose.copy(), self._sigma_poses().copy(), pos, orn))
        return original(self)

    IRLocaliser.expect = expect
    try:
        for _ in range(ticks):
            twin.tick()
    finally:
        IRLocaliser.expect = original
    return twin, unit, kept


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="shift", help="bundled mission name or a mission file")
    parser.add_argument("--ticks", type=int, default=3445)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    mission = load_mission(mission_path(args.mission))
    twin, unit, kept = record(mission, args.ticks)
    ring, caster = unit.ir, unit.ir._caster
    place = ring.client.resetBasePositionAndOrientation
    every_ray = lambda start, *_: np.ones(len(start), dtype=bool)  # noqa: E731
    every_pose = lambda poses, *_: np.full(len(poses), np.inf)  # noqa: E731
    cast_counts, spy = [], caster._cast

    def counting(start, end, cast, **frame):
        cast_counts.append(int(cast.sum()))
        return spy(start, end, cast, **frame)

    left_out, every, same = [], [], True
    for pose, sigma, pos, orn in kept:
        place(ring.robot.body, pos, orn)
        caster._cast = counting
        a = ring.predict_around(pose, sigma)
        del caster._cast
        caster._near_others, caster._shift = every_ray, every_pose
        b = ring.predict_around(pose, sigma)
        del caster._near_others, caster._shift
        same &= all(x.tobytes() == y.tobytes() for x, y in zip(a, b))
        best = [np.inf, np.inf]
        for _ in range(args.repeats):
            for k in (0, 1):
                if k:
                    caster._near_others, caster._shift = every_ray, every_pose
                start = time.process_time()
                ring.predict_around(pose, sigma)
                best[k] = min(best[k], time.process_time() - start)
                if k:
                    del caster._near_others, caster._shift
        left_out.append(best[0])
        every.append(best[1])
    twin.world.close()
    rays = (len(sigma) + 1) * len(caster.start)
    figures = {"readings": len(kept), "rays_per_reading": rays, "rays_cast_mean": float(np.mean(cast_counts)),
               "us_left_out": float(np.mean(left_out) * 1e6), "us_every_ray": float(np.mean(every) * 1e6),
               "same_numbers": bool(same), "repeats": args.repeats, "mission": mission.name,
               "load_average": os.getloadavg()[0]}
    print(f"mission {mission.name}, {len(kept)} IR readings, best of {args.repeats} each, CPU time, "
          f"load average {figures['load_average']:.2f} on {os.cpu_count()} cores")
    print(f"rays cast per reading: {figures['rays_cast_mean']:.1f} of {rays}")
    print(f"expected reading, rays left out: {figures['us_left_out']:.1f} us")
    print(f"expected reading, every ray cast: {figures['us_every_ray']:.1f} us")
    print(f"ratio: {figures['us_left_out'] / figures['us_every_ray']:.3f}")
    print(f"the same numbers bit for bit: {same}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n")


if __name__ == "__main__":
    main()
