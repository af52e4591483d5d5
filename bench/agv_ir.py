"""How well the simulated IR ring reproduces the K-Team calibration curve, and its far-field floor.

For every sensor of the ring (each an opening of a fan of rays, see ``robots.ir``) and every
calibration distance, the Khepera is placed so that the
sensor looks square onto the arena's white east wall from that distance, and ``--samples``
readings are taken. The script prints, per distance, the K-Team count, the mean and standard
deviation of the readings over all sensors, and the worst |mean - table| of any sensor; then
the readings with nothing in range (the ambient floor) against the dissertation's 48-100.

    python bench/agv_ir.py [--samples 200] [--seed 0]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from cell.world import World
from robots.ir import CALIBRATION, IRRing
from robots.khepera import Khepera

EAST_WALL_X = 0.6
"""Inner face of the default arena's east wall (m)."""
ARENA_Y = -1.2


def face_wall(robot: Khepera, ring: IRRing, sensor: int, distance_m: float) -> None:
    """Place the robot so that ``sensor`` looks straight at the east wall from ``distance_m``."""
    yaw = -math.radians(ring.config.headings_deg[sensor])
    ox, oy, _ = ring.origins[sensor]
    c, s = math.cos(yaw), math.sin(yaw)
    robot.reset_pose((EAST_WALL_X - distance_m - (c * ox - s * oy), ARENA_Y - (s * ox + c * oy), yaw))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with World(seed=args.seed) as world:
        robot = Khepera(world.client)
        ring = IRRing(robot, rng=world.generator("agv/ir"))
        n = ring.config.n_sensors
        print(f"{'mm':>5s} {'K-Team':>7s} {'mean':>8s} {'sd':>6s} {'worst |mean-table|':>19s} {'(sensor)':>8s}")
        worst_rel = 0.0
        for distance_mm, counts in CALIBRATION:
            means, sds = np.zeros(n), np.zeros(n)
            for sensor in range(n):
                face_wall(robot, ring, sensor, distance_mm * 1e-3)
                reads = np.array([ring.sample(world.t_ns)[sensor] for _ in range(args.samples)])
                means[sensor], sds[sensor] = reads.mean(), reads.std()
            off = np.abs(means - counts)
            worst_rel = max(worst_rel, float(off.max() / counts))
            print(
                f"{distance_mm:5.0f} {counts:7d} {means.mean():8.1f} {sds.mean():6.1f} "
                f"{off.max():19.1f} {int(off.argmax()):8d}"
            )
        print(f"worst relative offset of a sensor's mean from the table: {100 * worst_rel:.1f}% "
              "(at 8 mm the readings clip at 1023, which pulls the mean down)")
        c = ring.config
        print(f"IR curve check: {100 * worst_rel:.1f}% worst (target <= 5%: {'met' if worst_rel <= 0.05 else 'NOT met'}), "
              f"{c.rays_per_sensor} rays per sensor over +-{c.cone_half_angle_deg:g} deg, cos^{c.weight_power:g} weights")
        robot.reset_pose((0.0, ARENA_Y, 0.3))
        far = np.array([ring.sample(world.t_ns) for _ in range(args.samples)])
        print(f"nothing in range: floors {np.round(ring.floor, 1).tolist()}")
        print(f"  readings min {far.min():.0f}, max {far.max():.0f}, mean {far.mean():.1f}, "
              f"share inside the dissertation's 48-100: {100 * np.mean((far >= 48) & (far <= 100)):.1f}%")


if __name__ == "__main__":
    main()
