"""Calibration experiments on the cell, run as episodes through the Twin: shared by the bench
scripts and the tests (pytest puts this folder on its path; a bench script finds it beside itself).

- :func:`press_curve`: the closed gripper pressed into a block, the wrist force every physics step;
- :func:`drive_sequence`: an increment sequence played through the Khepera's position mode, the
  true pose at every row start and every control period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cell.config import PhysicsConfig, WorldConfig
from cell.probes import Probe
from cell.twin import Twin
from cell.units import AgvSpec, AgvUnit, ArmUnit
from cell.world import World
from robots.arm import ArmConfig
from robots.grasp import press_path
from robots.khepera import KheperaConfig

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
    config = config or ArmConfig()
    # The wrench is read every step by the probe, so the unit's own F/T slot may run at the control period.
    config = config.model_copy(update={"ft": config.ft.model_copy(update={"period_ms": config.control_period_ms})})
    with World(WorldConfig(physics=PhysicsConfig(rate_hz=rate_hz)), seed=seed) as world:
        x, y, z = world.layout.stations["s1"]
        unit = ArmUnit(world, config, lambda arm: press_path(arm, (x, y, z + 0.05), depth, speed, hold_s=hold_s))
        # After each step: (phase under way, Fz in N). The phase is the one the last command was planned in.
        probe = Probe(lambda twin: (unit.skill.phase, unit.wrench.wrench()[2], twin.world.t_ns))
        Twin(world, (unit,), hooks=(probe,)).run(round(60 / world.dt_s))
        dt_ns, dt_s = world.dt_ns, world.dt_s
    phases = [p for p, _, _ in probe.values]
    fz = np.array([f for _, f, _ in probe.values])
    t_ns = np.array([t for _, _, t in probe.values])
    start = phases.index("press")  # the step after the first command of the press
    baseline = float(np.mean(fz[:start][-round(0.2 / dt_s):]))
    t0 = t_ns[start] - dt_ns  # the command went out one step before
    return {"t": (t_ns[start:] - t0) * 1e-9, "force": baseline - fz[start:], "phase": np.array(phases[start:])}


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
    world, then settle one control period with the wheels stopped.

    Raises RuntimeError if the sequence has not finished after ``max_s`` simulated seconds.
    """
    with World(seed=seed) as world:
        unit = AgvUnit(world, AgvSpec(robot=config, start=start), rows=rows)
        first, start_pose = unit.encoders.counts(), unit.robot.pose()
        steps = unit.control_steps
        rows_seen = Probe(lambda twin: (unit.runner.row, unit.robot.pose()), every=steps, when="before")
        path = Probe(lambda twin: unit.robot.pose(), every=steps)
        twin = Twin(world, (unit,), hooks=(rows_seen, path))
        twin.run(round(max_s / world.dt_s))
        if not twin.done:
            raise RuntimeError(f"the sequence did not finish in {max_s} s")
        driven = len(path.values)
        twin.run(steps, until=lambda twin: False)  # the last command (zero) held for one period
        checkpoints, row = [], -1
        for r, pose in rows_seen.values:
            if r != row:
                checkpoints.append(pose)
                row = r
        end = unit.robot.pose()
        pulses = unit.encoders.counts() - first
        return SequenceDrive(np.array(checkpoints + [end]), np.array([start_pose] + path.values[:driven] + [end]), pulses, world.tick)
