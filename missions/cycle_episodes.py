"""The three staged episodes of a pick, carry and place cycle, built in a world that already has
its arm: an approach to a grasp (UCI LP1), the transfer of a held part (LP2, LP3, LP5) and the
approach to an ungrasp position (LP4, LP5).

Each builder stages its family's episode with the family's own staging, the one its dataset
generator runs (:func:`cell.campaign.stage_approach`, :func:`missions.family_transfer.stage`,
:func:`missions.family_place.stage`), from the episode's start ``t0_ns`` (a control period's
start). What is the campaign's own is what the generator's fresh world gives for free: the arm
is given the family's settings (:func:`configure_arm`) and a freshly drawn wrist sensor of the
family's calibration (its offsets and vibration level differ from one episode to the next, as
between the generator's worlds), and the parts are where the campaign put them back. What comes
back is an :class:`Episode`, the skill and hook of the arm for the episode's span, whose
:meth:`Episode.labels` gives the outcome's class in every problem it serves once its window is in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cell.campaign import LP1_ARM, stage_approach
from cell.staging import StagedEpisode
from cell.world import World
from faults.grasp_scenarios import SCENARIOS as GRASP_SCENARIOS
from faults.grasp_scenarios import scenario as grasp_scenario
from faults.place_scenarios import SCENARIOS as PLACE_SCENARIOS
from faults.place_scenarios import scenario as place_scenario
from faults.transfer_scenarios import TRANSFER_SCENARIOS, transfer_scenario
from missions import family_place, family_transfer
from robots.arm import Arm, ArmConfig
from robots.ft_sensor import WristFTSensor
from robots.grasp_skill import DetectorConfig
from robots.transfer_skill import TRANSFER_ARM

__all__ = ["BUILDERS", "SCENARIO", "SCENARIO_NAMES", "Episode", "Parts", "approach_episode", "configure_arm", "fresh_sensor", "place_episode", "transfer_episode"]

MAX_APPROACH_S = 3.0
"""An approach that has no window this long after its motion started ends without one (s)."""


@dataclass(frozen=True)
class Parts:
    """The bodies a cycle works with: ``grasped``, the part approached and placed (its extent
    ``grasped_size``, m), and ``carried``, the part transferred (``carried_size``)."""

    grasped: int
    grasped_size: tuple[float, float, float]
    carried: int
    carried_size: tuple[float, float, float]


@dataclass
class Episode:
    """One staged episode under way: the arm's skill (``plan``, ``observe``) and a hook
    (``before_step``, ``after_step``) from its start to its end.

    Attributes:
        family: ``approach``, ``transfer`` or ``place``.
        scenario: the staged scenario's name (the family's registry).
        params: its drawn parameters.
        staged: the family's staged episode (skill, hooks, sensor, labels, motion start, hold).
        end_tick: the episode ends at this tick even without a window.
        dt_ns: the world's physics step (ns).
    """

    family: str
    scenario: str
    params: dict[str, float]
    staged: StagedEpisode
    end_tick: int
    dt_ns: int

    @property
    def skill(self):
        """The monitored motion (``done``, ``window()``, ``detected_at``)."""
        return self.staged.skill

    @property
    def sensor(self):
        """The wrist sensor the episode reads ``arm/wrench`` from."""
        return self.staged.sensor

    def plan(self, t_ns: int) -> np.ndarray:
        """The hold command before the motion (where the family holds the arm so), then the skill's."""
        if self.staged.hold is not None and t_ns < self.staged.move_tick * self.dt_ns:
            return self.staged.hold
        return self.staged.skill.plan(t_ns)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        self.staged.skill.observe(stream, t_ns, value)

    def before_step(self, twin) -> None:
        for hook in self.staged.hooks:
            hook.before_step(twin)

    def after_step(self, twin) -> None:
        for hook in self.staged.hooks:
            hook.after_step(twin)

    @property
    def done(self) -> bool:
        """The skill has its window."""
        return self.staged.skill.done

    def over(self, tick: int) -> bool:
        """The episode is over at world tick ``tick``: the skill has its window, or ``end_tick`` is reached."""
        return self.done or tick >= self.end_tick

    def labels(self) -> dict[int, str]:
        """Problem number -> class of the outcome."""
        return dict(self.staged.labels())


def configure_arm(arm: Arm, config: ArmConfig) -> None:
    """Give ``arm`` the settings of ``config`` that it reads while it runs (acceleration ramp, IK
    rate, grip force, the F/T model its wrist sensor is drawn from). The families' arms differ in
    these alone; the settings read when an arm is built (model, servo, pads) are the same."""
    arm.reconfigure(config)


def fresh_sensor(world: World, arm: Arm, config, rng: np.random.Generator) -> WristFTSensor:
    """A wrist sensor with the F/T model ``config`` on ``arm``, its offsets drawn from ``rng`` now
    (the joint's force/torque sensing switched off first: the new sensor switches it on again)."""
    world.client.enableJointForceTorqueSensor(arm.body, arm.sensor_joint, False)
    return WristFTSensor(world.client, arm.body, arm.sensor_joint, config, rng)


def _end_tick(world: World, start_tick: int, seconds: float) -> int:
    return start_tick + math.ceil(round(seconds * 1e9) / world.dt_ns)


def approach_episode(world: World, arm: Arm, parts: Parts, name: str, params: dict[str, float], t0_ns: int,
                     settle_s: float, detector: DetectorConfig, rng: np.random.Generator) -> Episode:
    """An approach to the grasped part where it rests (a :mod:`faults.grasp_scenarios` scenario),
    the arm at rest ``settle_s`` before it moves, as in :class:`cell.campaign.Campaign`."""
    configure_arm(arm, LP1_ARM)
    sensor = fresh_sensor(world, arm, LP1_ARM.ft, rng)
    size = parts.grasped_size
    pos = world.client.getBasePositionAndOrientation(parts.grasped)[0]
    top = (pos[0], pos[1], pos[2] + size[2] / 2)
    staged = stage_approach(world, arm, parts.grasped, size, top, grasp_scenario(name)(params), t0_ns, settle_s,
                            detector, sensor)
    return Episode("approach", name, dict(params), staged, _end_tick(world, staged.move_tick, MAX_APPROACH_S),
                   world.dt_ns)


def transfer_episode(world: World, arm: Arm, parts: Parts, name: str, params: dict[str, float], t0_ns: int,
                     settle_s: float, detector: DetectorConfig, rng: np.random.Generator) -> Episode:
    """The carried part held and moved along +x (a :mod:`faults.transfer_scenarios` scenario,
    :func:`missions.family_transfer.stage`); ``settle_s`` is the family's own (the argument is
    ignored, for one signature with the other builders)."""
    configure_arm(arm, TRANSFER_ARM)
    sensor = fresh_sensor(world, arm, TRANSFER_ARM.ft, rng)
    staged = family_transfer.stage(world, arm, parts.carried, parts.carried_size, transfer_scenario(name)(params),
                                   t0_ns, detector, sensor)
    end_tick = _end_tick(world, t0_ns // world.dt_ns, family_transfer.MAX_EPISODE_S)
    return Episode("transfer", name, dict(params), staged, end_tick, world.dt_ns)


def place_episode(world: World, arm: Arm, parts: Parts, name: str, params: dict[str, float], t0_ns: int,
                  settle_s: float, detector: DetectorConfig, rng: np.random.Generator) -> Episode:
    """The grasped part held above its place position and carried straight down to its ungrasp
    pose (a :mod:`faults.place_scenarios` scenario, :func:`missions.family_place.stage`);
    ``settle_s`` is the family's own (the argument is ignored)."""
    config = family_place.arm_config(params)
    configure_arm(arm, config)
    sensor = fresh_sensor(world, arm, config.ft, rng)
    staged = family_place.stage(world, arm, parts.grasped, parts.grasped_size, place_scenario(name)(params), t0_ns,
                                detector, sensor)
    end_tick = _end_tick(world, t0_ns // world.dt_ns, family_place.MAX_EPISODE_S)
    return Episode("place", name, dict(params), staged, end_tick, world.dt_ns)


BUILDERS = {"approach": approach_episode, "transfer": transfer_episode, "place": place_episode}
"""The episode builder of each family."""
SCENARIO_NAMES = {"approach": tuple(GRASP_SCENARIOS), "transfer": tuple(TRANSFER_SCENARIOS),
                  "place": tuple(PLACE_SCENARIOS)}
"""The staged scenarios of each family, in their registries' order."""
SCENARIO = {"approach": grasp_scenario, "transfer": transfer_scenario, "place": place_scenario}
"""The scenario class of each family by name (its ``draw(rng)`` draws the parameters)."""
