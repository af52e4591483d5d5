"""Small physics experiments on the cell, shared by the tests and the bench scripts."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.config import PhysicsConfig, WorldConfig, period_steps
from cell.world import World
from robots.arm import Arm, ArmConfig
from robots.grasp import press_path
from robots.khepera import Encoders, Khepera, KheperaConfig, PositionController
from robots.tracking import SequenceRunner

__all__ = ["SequenceDrive", "drive_sequence", "press_curve"]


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


@dataclass(frozen=True)
class SequenceDrive:
    """What :func:`drive_sequence` saw.

    Attributes:
        checkpoints: (n + 1, 3) true poses (x, y, yaw) at the start of each row and at the end.
        path: (k, 3) true poses after every control period, the start first and the end last.
        pulses: (2,) encoder pulses counted from start to end (left, right).
        ticks: physics steps taken.
    """

    checkpoints: np.ndarray
    path: np.ndarray
    pulses: np.ndarray
    ticks: int


def drive_sequence(
    rows: np.ndarray,
    config: KheperaConfig,
    start: tuple[float, float, float],
    seed: int = 0,
    max_s: float = 60.0,
) -> SequenceDrive:
    """Play increment ``rows`` ((n, 2) pulses) through the Khepera's position mode in a fresh
    world, in the Twin's order (command, step, sense), then stop and settle one control period.

    Raises RuntimeError if the sequence has not finished after ``max_s`` simulated seconds.
    """
    with World(seed=seed) as world:
        robot = Khepera(world.client, config, pose=start)
        encoders = Encoders(robot)
        steps = period_steps(config.control_period_ms, world.dt_ns, "agv.control_period_ms")
        counts = first = encoders.counts()
        runner = SequenceRunner(PositionController(config, first), rows)
        path, checkpoints, row = [robot.pose()], [], -1
        limit = round(max_s / world.dt_s)
        while not runner.finished:
            if world.tick >= limit:
                raise RuntimeError(f"the sequence did not finish in {max_s} s")
            if world.tick % steps == 0:
                command = runner.update(counts)
                if runner.row != row:
                    checkpoints.append(robot.pose())
                    row = runner.row
                robot.apply(command, world.t_ns)
            world.step()
            if world.tick % steps == 0:
                counts = encoders.sample(world.t_ns).observed
                path.append(robot.pose())
        robot.apply(np.zeros(2))
        for _ in range(steps):
            world.step()
        checkpoints.append(robot.pose())
        path.append(robot.pose())
        return SequenceDrive(np.array(checkpoints), np.array(path), encoders.counts() - first, world.tick)
