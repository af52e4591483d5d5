"""Per-call cost of the AGV's sensors and controllers, against one bare physics step of the same scene.

The scene is the default cell with a Khepera II at the arena centre, driving slowly so contacts
are live. Each figure is the best of ``--repeats`` timings of ``--calls`` calls (the best is the
least disturbed by other processes on the machine). Amortised cost spreads a call over its
period in physics steps (IR every ``IRConfig.period_ms``, encoders and controllers every
``KheperaConfig.control_period_ms``).

    python bench/agv_costs.py [--calls 2000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cell.config import period_steps
from cell.world import World
from common.streams import IR
from robots.ir import IRConfig, IRRing
from robots.khepera import Encoders, Khepera, KheperaConfig
from robots.khepera_position import PositionController
from robots.tracking import Odometry, WaypointReference, WaypointTracker


def best_us(fn, calls: int, repeats: int) -> float:
    """Best mean time of one call over ``repeats`` rounds of ``calls`` calls (µs)."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls)
    return best * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    config, ir_config = KheperaConfig(), IRConfig()
    with World(seed=0) as world:
        robot = Khepera(world.client, config, pose=(0.0, -1.2, 0.0))
        ring = IRRing(robot, ir_config, rng=world.generator(IR.name))
        encoders = Encoders(robot)
        control_steps = period_steps(config.control_period_ms, world.dt_ns, "agv.control_period_ms")
        ir_steps = period_steps(ir_config.period_ms, world.dt_ns, "agv.ir.period_ms")
        robot.apply(np.array([1.0, 1.0]))
        counts = encoders.counts()
        position = PositionController(config, counts)
        position.start(np.array([10**9, 10**9]))
        odometry = Odometry(config.axle_width, counts, robot.pose())
        tracker = WaypointTracker(WaypointReference(tuple(robot.pose()), np.array([[1e3, -1.2]]), 0.1, 2.0), config)
        command = np.array([1.0, 1.0])

        step = best_us(world.step, args.calls, args.repeats)
        def cost(fn) -> float:
            return best_us(fn, args.calls, args.repeats)

        figures = {
            "IR ring sample (8 sensors, 1 ray batch)": (cost(lambda: ring.sample(world.t_ns)), ir_steps),
            "encoder sample": (cost(lambda: encoders.sample(world.t_ns)), control_steps),
            "position mode update": (cost(lambda: position.update(counts)), control_steps),
            "odometry + tracker update": (cost(lambda: tracker.update(odometry.update(counts))), control_steps),
            "apply (set both motors)": (cost(lambda: robot.apply(command)), control_steps),
        }
    print(f"bare physics step (same scene): {step:7.1f} us")
    print(f"{'call':42s} {'us/call':>8s} {'x step':>7s} {'period':>7s} {'us/step':>8s} {'% step':>7s}")
    for name, (us, steps) in figures.items():
        print(f"{name:42s} {us:8.1f} {us / step:7.2f} {steps:7d} {us / steps:8.2f} {100 * us / steps / step:6.1f}%")
    sequence_control = sum(figures[k][0] for k in ("encoder sample", "position mode update", "apply (set both motors)"))
    amortised = figures["IR ring sample (8 sensors, 1 ray batch)"][0] / ir_steps + sequence_control / control_steps
    print(f"AGV playing a sequence with its IR ring on: {amortised:.2f} us per physics step, "
          f"{100 * amortised / step:.1f}% of a bare step (tick/bare ratio if alone: {step / (step + amortised):.2f})")


if __name__ == "__main__":
    main()
