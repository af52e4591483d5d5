"""Calibration experiments on the cell, run as episodes through the Twin: shared by the bench
scripts and the tests (pytest puts this folder on its path; a bench script finds it beside itself).

- :func:`press_curve`: the closed gripper pressed into a block, the wrist force every physics step;
- :func:`drive_sequence`: an increment sequence played through the Khepera's position mode, the
  true pose at every row start and every control period;
- :class:`RecordingClient` and :class:`Replay`: the bare-stepping baselines of ``tick.py`` and
  ``lp1_generation.py``; the calls a twin run sends to pybullet recorded by tick, then made again
  at their ticks in the same scene built afresh and stepped by hand (the same physics, none of
  the twin's planning, sensing, faults, hooks or detection).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from cell.config import PhysicsConfig, WorldConfig
from cell.probes import Probe
from cell.twin import Twin
from cell.robot_units import AgvSpec, AgvUnit, ArmUnit
from cell.world import World
from robots.arm import ArmConfig
from robots.grasp_skill import press_path
from robots.khepera import KheperaConfig

__all__ = ["BODY_CALLS", "MOTOR_CALLS", "RecordingClient", "Replay", "SequenceDrive", "drive_sequence", "press_curve"]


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


MOTOR_CALLS = ("setJointMotorControlArray", "setJointMotorControl2")
"""The pybullet calls by which the units set their motors."""

BODY_CALLS = (
    "createCollisionShape", "createMultiBody", "changeDynamics", "resetBasePositionAndOrientation",
    "resetBaseVelocity", "applyExternalForce", "removeBody",
)
"""The pybullet calls by which a staged scenario changes the scene while it runs (a body
launched, held afloat by a force, removed)."""


class RecordingClient:
    """A pybullet client proxy that records the calls named ``names`` by tick and passes
    everything through.

    Install it as ``world.client`` before the robots are built, so that they bind it.
    :attr:`calls` maps a tick to the recorded calls made while the world was at that tick, in
    order, each ``(name, args, kwargs)``: a call made after physics step n (an ``after_step``
    hook) is under tick n + 1, before that tick's step, where :class:`Replay` makes it again.
    """

    def __init__(self, client, world, names: tuple[str, ...] = MOTOR_CALLS) -> None:
        self._client, self._world, self._names = client, world, frozenset(names)
        self.calls: dict[int, list[tuple[str, tuple, dict]]] = defaultdict(list)

    def __getattr__(self, name):
        attr = getattr(self._client, name)
        if name not in self._names:
            return attr

        def record(*args, **kwargs):
            self.calls[self._world.tick].append((name, args, kwargs))
            return attr(*args, **kwargs)

        return record


class Replay:
    """Recorded calls (:attr:`RecordingClient.calls`) bound to ``world``'s client, made again
    at their ticks while :meth:`run` steps the world by hand (``World.step``).

    The world must be the recorded run's scene built afresh the same way (bodies created in the
    same order), so that the recorded body ids name the same bodies.
    """

    def __init__(self, world: World, calls: dict[int, list[tuple[str, tuple, dict]]]) -> None:
        self._world = world
        bound = {name: getattr(world.client, name) for batch in calls.values() for name, _, _ in batch}
        self._script = {tick: [(bound[name], args, kwargs) for name, args, kwargs in batch]
                        for tick, batch in calls.items()}

    def run(self, ticks: int) -> None:
        """Step the world ``ticks`` times from tick 0, making each tick's calls before its step,
        then the calls recorded after the last step."""
        script, step = self._script, self._world.step
        for tick in range(ticks):
            for call, args, kwargs in script.get(tick, ()):
                call(*args, **kwargs)
            step()
        for call, args, kwargs in script.get(ticks, ()):
            call(*args, **kwargs)
