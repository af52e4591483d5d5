"""The ``place`` family: approaches to an ungrasp position with a held part, staged in the twin
(UCI LP4, and LP5's share of it).

One episode (:func:`run_episode`):

1. builds a world at 1 kHz (21 ms = 21 steps) with the default cell and an arm without visual
   meshes, its wrist sensor the place-calibrated model (:data:`robots.place_skill.PLACE_SENSOR`),
   vibrating while the tool moves (:class:`robots.place_skill.MovingVibration`: the unit samples
   it in place of the bare sensor);
2. stages the scenario (:mod:`faults.place_scenarios`) at the place position, station ``s2`` on
   the table;
3. puts the arm at rest (kinematically, no pick, no transfer) where the part's bottom is
   ``lead_s`` of approach above the scenario's contact height, with the part (``block1``)
   between the fingers, its top ``seat_gap`` below the palm, and the fingers closing on it with
   the drawn grip force; the arm holds there ``SETTLE_S`` (its sag under the part settles) and
   the recording's ``rest_s``, then a :class:`robots.place_skill.MonitoredPlace` drives it down
   to the ungrasp pose through ``Twin.tick`` (the ArmUnit, the arm's per-step target
   interpolator and coupled fingers, the scenario as a hook from the start of the motion) until
   the skill has its window;
4. returns a :class:`missions.lp_problems.Staged`: the window, its LP4 and LP5 labels, the
   parameters and a few figures.

:func:`run` draws the parameters and the world's seed from the caller's generator and draws
again when the outcome does not match the scenario (a failure the rule does not notice, a normal
approach that trips it), up to :data:`ATTEMPTS` times. :data:`FAMILY` is the family's contract.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from cell.robot_units import ArmUnit
from cell.twin import SensorSlot, Twin
from cell.world import World
from faults.grasp_scenarios import tip_travel
from faults.place_scenarios import CLEARANCE, PALM_TO_TIPS, SCENARIOS, PlaceScenario, PlaceScene, scenario
from logs.sink import NullSink, RunInfo
from missions.datasets_lp1 import episode_world
from missions.lp_problems import Family, Staged
from predictor.maskers import PassThrough
from robots.arm import Arm, ArmConfig, down_orientation
from robots.grasp_skill import DetectorConfig
from robots.place_skill import PLACE_SENSOR, PLACE_VIBRATION, MonitoredPlace, MovingVibration

__all__ = ["ATTEMPTS", "FAMILY", "MIX", "PLACE_ARM", "Episode", "run", "run_episode"]

PLACE_ARM = ArmConfig(visuals=False, ft=PLACE_SENSOR)
"""The arm of the place episodes: no visual meshes, the place-calibrated wrist sensor (21 ms)."""
PART = "block1"
"""The held part (a 50 mm cube of 0.2 kg in the default cell)."""
STATION = "s2"
"""The place position's station on the table."""
SETTLE_S = 0.22
"""The arm holds the part this long before the recording starts (s): the arm's servo (4 Hz)
sags about 3 mm under the part's weight, which its gravity offset does not carry, and has come
to rest (under 2 mm/s) by then."""
MAX_EPISODE_S = 2.0
ATTEMPTS = 8
"""Draws tried per instance before giving up."""

MIX: dict[int, dict[str, int]] = {
    4: {"normal": 24, "part_collision": 33, "tool_collision": 13, "bottom_collision": 26, "obstruction": 21},
    5: {"normal": 24, "part_collision": 33, "tool_collision": 13, "bottom_collision": 26, "obstruction": 21},
}
"""Scenario counts per problem: LP4's 117 windows (its 72 collisions split as LP5 labels them),
and LP5's share, the 117 LP5 windows that equal an LP4 window sample for sample (116 distinct:
LP4 holds one window twice), with the same counts."""


class _FromMotion:
    """The scenario's hooks, from the step the motion starts on."""

    def __init__(self, staged: PlaceScenario, skill: MonitoredPlace) -> None:
        self.staged, self.skill = staged, skill

    def before_step(self, twin) -> None:
        if self.skill.moving:
            self.staged.before_step(twin)

    def after_step(self, twin) -> None:
        if self.skill.moving:
            self.staged.after_step(twin)


class Episode:
    """One episode built in its world: the arm unit running the place approach with the held part,
    the scene, and the Twin that runs it."""

    def __init__(self, world: World, staged: PlaceScenario, params: Mapping[str, float]) -> None:
        c = world.client
        self.world, self.staged = world, staged
        self.part = world.layout.parts[PART]
        self.size = next(p.size for p in world.config.layout.parts if p.name == PART)
        xy = next(s.xy for s in world.config.layout.stations if s.name == STATION)
        self.place = (xy[0], xy[1], world.config.layout.table.top_z)
        config = PLACE_ARM.model_copy(update={"grip_force": params["grip"]})
        self.unit = unit = ArmUnit(world, config, self._skill, interpolate=True)
        unit.sensors = (SensorSlot(MovingVibration(unit.wrench, PLACE_VIBRATION), unit.sensors[0].steps),)
        staged.build(PlaceScene(c, unit.arm, self.part, self.size, self.place, world.dt_s))
        self.twin = Twin(world, (unit,), masker=PassThrough(), sink=NullSink(),
                         hooks=(_FromMotion(staged, self.skill),))  # after the unit's own interpolator

    def _skill(self, arm: Arm) -> MonitoredPlace:
        """Hold the part at the start pose and make the monitored place approach."""
        staged, p, c = self.staged, self.staged.params, self.world.client
        size = self.size
        below = arm.fingertip_depth() - PALM_TO_TIPS + p["seat_gap"] + size[2]  # tool point above the part's bottom (m)
        travel = tip_travel(p["lead_s"], p["speed"], arm.config.max_accel)
        start = np.array([self.place[0], self.place[1], staged.contact_z(self.place) + travel + below])
        q = arm.reset_pose(start, down_orientation(c, 0.0), size[1])
        tool = c.getLinkState(arm.body, arm.tool_link)[4]
        c.resetBasePositionAndOrientation(self.part, (tool[0], tool[1], tool[2] - below + size[2] / 2), (0, 0, 0, 1))
        c.resetBaseVelocity(self.part, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        period_ns = round(arm.config.control_period_ms * 1e6)
        move_ns = math.ceil(round((SETTLE_S + staged.rest_s) * 1e9) / period_ns) * period_ns
        goal = (self.place[0], self.place[1], self.place[2] + CLEARANCE + below)
        self.skill = MonitoredPlace(arm, goal, p["speed"], move_ns, staged.rest_s, np.concatenate([q, [0.0]]),
                                    arm.config.max_opening, DetectorConfig())
        return self.skill


def run_episode(name: str, params: dict[str, float], world_seed: int) -> Staged:
    """One episode of scenario ``name`` with ``params`` in a world seeded ``world_seed``
    (``detected`` says whether the rule fired)."""
    staged = scenario(name)(params)
    with episode_world(world_seed) as world:
        episode = Episode(world, staged, params)
        run = RunInfo(f"place/{name}", world_seed, world.dt_ns, extra={"params": dict(params)})
        skill = episode.skill
        until = None
        if name == "normal":  # its window is the first readings: stop once they are in
            def until(twin) -> bool:
                return len(skill.readings) >= skill.detector.window
        ticks = episode.twin.run_episode(run, round(MAX_EPISODE_S / world.dt_s), until=until)
        w = skill.detector.window
        # a normal draw that tripped the rule early still has its first readings (and is redrawn)
        window = np.array(skill.readings[:w]) if name == "normal" and len(skill.readings) >= w else skill.window()
    if window is None:
        raise RuntimeError(f"place scenario {name}: the episode gave no window in {MAX_EPISODE_S} s")
    return Staged(window.astype(np.int64), dict(staged.labels), name, dict(params), skill.detected_at is not None,
                  ticks)


def run(name: str, rng: np.random.Generator) -> Staged:
    """Draw scenario ``name``'s parameters and a world seed from ``rng`` and stage it, drawing
    again (up to :data:`ATTEMPTS`) until the outcome matches: a failure the rule detects, a
    normal approach it does not; ``params["attempt"]`` says which draw was kept and
    ``params["world_seed"]`` its world's seed (with the other parameters, what :func:`run_episode`
    rebuilds it from)."""
    kind = scenario(name)
    for attempt in range(ATTEMPTS):
        params = kind.draw(rng)
        world_seed = int(rng.integers(2**31))
        staged = run_episode(name, params, world_seed)
        if staged.detected == (name != "normal"):
            staged.params["attempt"] = float(attempt)
            staged.params["world_seed"] = float(world_seed)
            return staged
    raise RuntimeError(f"place scenario {name}: no draw in {ATTEMPTS} gave the staged outcome")


FAMILY = Family(name="place", problems=(4, 5), scenarios=tuple(SCENARIOS), mix=MIX, run=run)
"""The place family (see :mod:`missions.lp_problems`)."""
