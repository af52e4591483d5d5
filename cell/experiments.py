"""Small physics experiments on the cell, shared by the tests and the bench scripts."""

from __future__ import annotations

import numpy as np

from cell.config import PhysicsConfig, WorldConfig, period_steps
from cell.world import World
from robots.arm import Arm, ArmConfig
from robots.grasp import press_path

__all__ = ["press_curve"]


def press_curve(
    rate_hz: int,
    seed: int = 0,
    config: ArmConfig | None = None,
    depth: float = 0.003,
    speed: float = 0.01,
    hold_s: float = 0.5,
) -> dict[str, np.ndarray]:
    """The closed gripper pressed ``depth`` (m) into block1's top at ``speed`` (m/s), then held.

    Returns, for every physics step from the start of the press: ``t`` (s since the press
    began), ``force`` (N, the push of the block on the tool: the wrist sensor's Fz at rest minus
    Fz, from its wrench in N), ``phase`` (``press`` or ``hold``).
    """
    with World(WorldConfig(physics=PhysicsConfig(rate_hz=rate_hz)), seed=seed) as world:
        arm = Arm(world.client, config, dt_ns=world.dt_ns)
        sensor = arm.wrist_sensor(world.generator("arm/wrench"))
        steps = period_steps(arm.config.control_period_ms, world.dt_ns, "arm.control_period_ms")
        x, y, z = world.layout.stations["s1"]
        path = press_path(arm, (x, y, z + 0.05), depth, speed, hold_s=hold_s)
        rest, t0, rows = [], None, []
        while not path.done:
            if world.tick % steps == 0:
                arm.apply(path.plan(world.t_ns))
                if t0 is None and path.phase == "press":
                    t0 = world.t_ns
            world.step()
            fz = sensor.wrench()[2]
            if t0 is None:
                rest.append(fz)
            else:
                rows.append(((world.t_ns - t0) * 1e-9, fz, path.phase))
        baseline = float(np.mean(rest[-round(0.2 / world.dt_s):]))
    return {
        "t": np.array([r[0] for r in rows]),
        "force": baseline - np.array([r[1] for r in rows]),
        "phase": np.array([r[2] for r in rows]),
    }
