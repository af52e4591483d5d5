"""Running a mission: build the world and its units, tick the Twin, summarise the run."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from cell.errors import ConfigError
from cell.twin import Sink, Twin, NullSink
from cell.units import AgvUnit, ArmUnit
from cell.world import World
from missions.files import load_model
from missions.schema import Mission

__all__ = ["RunSummary", "build_twin", "load_mission", "run_mission"]


def load_mission(path: str | Path) -> Mission:
    """A validated mission from a YAML file (ConfigError naming file and key otherwise)."""
    return load_model(path, Mission)


def build_twin(mission: Mission, gui: bool = False, sink: Sink | None = None, world: World | None = None) -> Twin:
    """The world and units of ``mission``, composed into a Twin (not yet ticked).

    ``world``, if given, is a fresh world built from ``mission.world`` and ``mission.seed``
    (for callers that instrument its client); otherwise one is built here. Checks that need
    the world (sensor and control periods against the physics step, part names against the
    layout) raise ConfigError naming the mission key.
    """
    world = world or World(mission.world, seed=mission.seed, gui=gui)
    units = []
    try:
        if mission.arm is not None:
            units.append(ArmUnit(world, mission.arm, key="arm"))
        if mission.agv is not None:
            units.append(AgvUnit(world, mission.agv, key="agv"))
    except ValueError as exc:
        world.close()
        raise ConfigError(f"mission {mission.name!r}: {exc}") from exc
    if not units:
        world.close()
        raise ConfigError(f"mission {mission.name!r}: give at least one of arm and agv")
    return Twin(world, tuple(units), sink=sink or NullSink())


@dataclass
class RunSummary:
    """What a run did, in figures."""

    mission: str
    seed: int
    ticks: int
    sim_time_s: float
    wall_time_s: float
    completed: bool
    """Every unit finished before max_duration_s."""
    units: dict[str, dict] = field(default_factory=dict)
    state_hash: str = ""

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def lines(self) -> list[str]:
        """The summary as text lines for a terminal."""
        out = [
            f"mission      {self.mission} (seed {self.seed})" + ("" if self.completed else "  [stopped at max_duration_s]"),
            f"ticks        {self.ticks}",
            f"sim time     {self.sim_time_s:.3f} s",
            f"wall time    {self.wall_time_s:.3f} s",
            f"real-time    x{self.real_time_factor:.1f}",
        ]
        arm = self.units.get("arm")
        if arm:
            out.append(f"grasps       {arm['grasps_made']} made of {arm['approaches']} approaches")
        agv = self.units.get("agv")
        if agv:
            x, y, yaw = agv["end_pose"]
            mx, my, myaw = agv["model_end_pose"]
            out.append(f"agv path     {agv['path']}")
            out.append(f"agv end      x {x:+.4f} m  y {y:+.4f} m  yaw {math.degrees(yaw):+.2f} deg")
            out.append(f"model end    x {mx:+.4f} m  y {my:+.4f} m  yaw {math.degrees(myaw):+.2f} deg")
            out.append(
                f"difference   {agv['position_error_m'] * 1e3:.2f} mm, {math.degrees(agv['yaw_error_rad']):+.2f} deg"
            )
        out.append(f"state hash   {self.state_hash[:16]}")
        return out


def run_mission(
    mission: Mission, gui: bool = False, sink: Sink | None = None, progress: Callable[[int], None] | None = None
) -> RunSummary:
    """Run ``mission`` to completion (or max_duration_s) and summarise it."""
    twin = build_twin(mission, gui=gui, sink=sink)
    world = twin.world
    max_ticks = math.ceil(mission.max_duration_s / world.dt_s)
    try:
        start = time.perf_counter()
        ticks = twin.run(max_ticks, progress=progress)
        wall = time.perf_counter() - start
        return RunSummary(
            mission=mission.name,
            seed=mission.seed,
            ticks=ticks,
            sim_time_s=world.t_ns * 1e-9,
            wall_time_s=wall,
            completed=twin.done,
            units={unit.name: unit.summary() for unit in twin.units},
            state_hash=world.state_hash(),
        )
    finally:
        world.close()
