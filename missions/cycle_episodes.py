"""The three staged episodes of a pick, carry and place cycle, built in a world that already has
its arm: an approach to a grasp (UCI LP1), the transfer of a held part (LP2, LP3, LP5) and the
approach to an ungrasp position (LP4, LP5).

Each builder stages one episode exactly as its family's generator does in a world of its own
(:mod:`cell.campaign` for the approach, :mod:`missions.family_transfer`,
:mod:`missions.family_place`), from the episode's start ``t0_ns`` (a control period's start):
the arm is given the family's settings (:func:`configure_arm`) and a freshly drawn wrist sensor
of the family's calibration (its offsets and vibration level differ from one episode to the
next, as between the generator's worlds), the part is put where the family puts it
(kinematically), the scenario places its bodies, and the skill is the family's monitored
motion under the real robot's detection rule. The scenario acts from the start of the motion.
What comes back is an :class:`Episode`, whose :meth:`Episode.labels` gives the outcome's class
in every problem it serves once its window is in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from cell.campaign import LP1_ARM, approach_from, opening_for, place_for_approach
from cell.world import World
from faults.grasp_scenarios import Scene, tip_travel
from faults.grasp_scenarios import scenario as grasp_scenario
from faults.grasp_scenarios import SCENARIOS as GRASP_SCENARIOS
from faults.place_scenarios import CLEARANCE, PALM_TO_TIPS, PlaceScene
from faults.place_scenarios import SCENARIOS as PLACE_SCENARIOS
from faults.place_scenarios import scenario as place_scenario
from faults.transfer_scenarios import TRANSFER_SCENARIOS, TransferScene, corner_shift_mm, outcome, transfer_scenario
from missions import family_place, family_transfer
from robots.arm import Arm, ArmConfig, down_orientation
from robots.ft_sensor import WristFTSensor
from robots.grasp_skill import DetectorConfig
from robots.place_skill import PLACE_VIBRATION, MonitoredPlace, MovingVibration
from robots.transfer_skill import GRIP_HEIGHT, TRANSFER_ARM, MonitoredTransfer, hold_part, part_in_tool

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
    """One staged episode under way.

    Attributes:
        family: ``approach``, ``transfer`` or ``place``.
        scenario: the staged scenario's name (the family's registry).
        params: its drawn parameters.
        skill: the monitored motion (``plan``, ``observe``, ``done``, ``window()``, ``detected_at``).
        scenario_hook: the scenario (``before_step``, ``after_step``), acting from ``move_tick``.
        move_tick: the world tick at which the motion starts.
        end_tick: the episode ends at this tick even without a window.
        hold: the arm's command until ``move_tick`` (None: the skill holds the arm itself).
        labels_of: the outcome's class per problem, asked once the window is in.
        extra_hooks: further hooks of the episode (the transfer's judge of the part's pose).
    """

    family: str
    scenario: str
    params: dict[str, float]
    skill: Any
    scenario_hook: Any
    move_tick: int
    end_tick: int
    hold: np.ndarray | None
    labels_of: Callable[[], Mapping[int, str]]
    extra_hooks: tuple = field(default=())

    def labels(self) -> dict[int, str]:
        """Problem number -> class of the outcome."""
        return dict(self.labels_of())


def configure_arm(arm: Arm, config: ArmConfig) -> None:
    """Give ``arm`` the settings of ``config`` that it reads while it runs (acceleration ramp, IK
    rate, grip force, the F/T model its wrist sensor is drawn from). The families' arms differ in
    these alone; the settings read when an arm is built (model, servo, pads) are the same."""
    arm.config = config
    arm._mimic_force = 4 * config.grip_force  # the second finger follows the first (robots.arm)


def fresh_sensor(world: World, arm: Arm, config, rng: np.random.Generator) -> WristFTSensor:
    """A wrist sensor with the F/T model ``config`` on ``arm``, its offsets drawn from ``rng`` now
    (the joint's force/torque sensing switched off first: the new sensor switches it on again)."""
    world.client.enableJointForceTorqueSensor(arm.body, arm.sensor_joint, False)
    return WristFTSensor(world.client, arm.body, arm.sensor_joint, config, rng)


def _ticks(world: World, seconds: float) -> int:
    return math.ceil(round(seconds * 1e9) / world.dt_ns)


def _after_settle(t0_ns: int, settle_s: float, period_ns: int) -> int:
    """The first control period's start at least ``settle_s`` after ``t0_ns`` (ns)."""
    return t0_ns + math.ceil(round(settle_s * 1e9) / period_ns) * period_ns


def approach_episode(world: World, arm: Arm, parts: Parts, name: str, params: dict[str, float], t0_ns: int,
                     settle_s: float, detector: DetectorConfig, rng: np.random.Generator) -> tuple[Episode, Any]:
    """An approach to the grasped part where it rests (a :mod:`faults.grasp_scenarios` scenario),
    the arm at rest ``settle_s`` before it moves, as in :class:`cell.campaign.Campaign`. Returns
    the episode and its wrist sensor."""
    configure_arm(arm, LP1_ARM)
    sensor = fresh_sensor(world, arm, LP1_ARM.ft, rng)
    c, size = world.client, parts.grasped_size
    pos = c.getBasePositionAndOrientation(parts.grasped)[0]
    top = (pos[0], pos[1], pos[2] + size[2] / 2)
    opening = opening_for(size)
    staged = grasp_scenario(name)(params)
    q = place_for_approach(arm, staged, top, opening, params["speed"], params["lead_s"])
    staged.build(Scene(c, arm, parts.grasped, top, size, opening, params["speed"], arm.config.max_accel, world.dt_s))
    period_ns = round(arm.config.control_period_ms * 1e6)
    move_tick = _after_settle(t0_ns, settle_s, period_ns) // world.dt_ns
    episode = Episode("approach", name, dict(params), approach_from(arm, top, params["speed"], opening, detector),
                      staged, move_tick, move_tick + _ticks(world, MAX_APPROACH_S),
                      np.concatenate([q, [opening]]), lambda: {1: staged.label})
    return episode, sensor


class _Judge:
    """Where the carried part sits in the tool when the move starts, and after (the LP3 class)."""

    def __init__(self, arm: Arm, part: int, size: tuple[float, float, float], start_tick: int) -> None:
        self.arm, self.part, self.size, self.start_tick = arm, part, size, start_tick
        self.start: tuple[np.ndarray, np.ndarray] | None = None

    def before_step(self, twin) -> None:
        if self.start is None and twin.world.tick >= self.start_tick:
            self.start = part_in_tool(self.arm, self.part)

    def after_step(self, twin) -> None:
        pass

    def outcome(self) -> str:
        """``ok``, ``slightly_moved``, ``moved`` or ``lost`` (:func:`faults.transfer_scenarios.outcome`)."""
        arm = self.arm
        fingers = set(arm.finger_links)
        held = any(cp[3] in fingers for cp in arm.client.getContactPoints(arm.body, self.part))
        if self.start is None:
            return "ok"
        return outcome(corner_shift_mm(self.size, self.start, part_in_tool(arm, self.part)), held)


def transfer_episode(world: World, arm: Arm, parts: Parts, name: str, params: dict[str, float], t0_ns: int,
                     settle_s: float, detector: DetectorConfig, rng: np.random.Generator) -> tuple[Episode, Any]:
    """The carried part held at :data:`missions.family_transfer.START` and moved along +x (a
    :mod:`faults.transfer_scenarios` scenario), the fingers squeezing it
    :data:`missions.family_transfer.SETTLE_S` first (``settle_s`` is the family's own: the
    argument is ignored, for one signature with the other builders)."""
    configure_arm(arm, TRANSFER_ARM)
    sensor = fresh_sensor(world, arm, TRANSFER_ARM.ft, rng)
    staged = transfer_scenario(name)(params)
    size = parts.carried_size
    period_ns = round(TRANSFER_ARM.control_period_ms * 1e6)
    start_ns = _after_settle(t0_ns, family_transfer.SETTLE_S, period_ns)
    hold = hold_part(arm, parts.carried, size, family_transfer.START)
    goal = np.array(family_transfer.START) + (family_transfer.move_length(params, arm.config.max_accel), 0.0, 0.0)
    skill = MonitoredTransfer(arm, goal, params["speed"], hold, start_ns, detector)
    start_tick = start_ns // world.dt_ns
    staged.build(TransferScene(world.client, arm, parts.carried, size, GRIP_HEIGHT, params["speed"], start_tick,
                               world.dt_s))
    judge = _Judge(arm, parts.carried, size, start_tick)

    def labels() -> dict[int, str]:
        return {2: staged.label, 3: "ok" if name == "normal" else judge.outcome(), 5: staged.lp5_label}

    end_tick = t0_ns // world.dt_ns + _ticks(world, family_transfer.MAX_EPISODE_S)
    return Episode("transfer", name, dict(params), skill, staged, start_tick, end_tick, None, labels, (judge,)), sensor


def place_episode(world: World, arm: Arm, parts: Parts, name: str, params: dict[str, float], t0_ns: int,
                  settle_s: float, detector: DetectorConfig, rng: np.random.Generator) -> tuple[Episode, Any]:
    """The grasped part held above station :data:`missions.family_place.STATION` and carried
    straight down to its ungrasp pose (a :mod:`faults.place_scenarios` scenario), as in
    :class:`missions.family_place.Episode`; ``settle_s`` is the family's own (the argument is
    ignored)."""
    config = family_place.PLACE_ARM.model_copy(update={"grip_force": params["grip"]})
    configure_arm(arm, config)
    c = world.client
    sensor = MovingVibration(fresh_sensor(world, arm, config.ft, rng), PLACE_VIBRATION)
    staged = place_scenario(name)(params)
    size, part = parts.grasped_size, parts.grasped
    xy = next(s.xy for s in world.config.layout.stations if s.name == family_place.STATION)
    place = (xy[0], xy[1], world.config.layout.table.top_z)
    below = arm.fingertip_depth() - PALM_TO_TIPS + params["seat_gap"] + size[2]
    """Tool point above the part's bottom (m)."""
    travel = tip_travel(params["lead_s"], params["speed"], arm.config.max_accel)
    start = np.array([place[0], place[1], staged.contact_z(place) + travel + below])
    q = arm.reset_pose(start, down_orientation(c, 0.0), size[1])
    tool = c.getLinkState(arm.body, arm.tool_link)[4]
    c.resetBasePositionAndOrientation(part, (tool[0], tool[1], tool[2] - below + size[2] / 2), (0, 0, 0, 1))
    c.resetBaseVelocity(part, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    period_ns = round(config.control_period_ms * 1e6)
    move_ns = _after_settle(t0_ns, family_place.SETTLE_S + staged.rest_s, period_ns)
    goal = (place[0], place[1], place[2] + CLEARANCE + below)
    skill = MonitoredPlace(arm, goal, params["speed"], move_ns, staged.rest_s, np.concatenate([q, [0.0]]),
                           config.max_opening, detector)
    staged.build(PlaceScene(c, arm, part, size, place, world.dt_s))
    end_tick = t0_ns // world.dt_ns + _ticks(world, family_place.MAX_EPISODE_S)
    return (Episode("place", name, dict(params), skill, staged, move_ns // world.dt_ns, end_tick, None,
                    lambda: staged.labels), sensor)


BUILDERS = {"approach": approach_episode, "transfer": transfer_episode, "place": place_episode}
"""The episode builder of each family."""
SCENARIO_NAMES = {"approach": tuple(GRASP_SCENARIOS), "transfer": tuple(TRANSFER_SCENARIOS),
                  "place": tuple(PLACE_SCENARIOS)}
"""The staged scenarios of each family, in their registries' order."""
SCENARIO = {"approach": grasp_scenario, "transfer": transfer_scenario, "place": place_scenario}
"""The scenario class of each family by name (its ``draw(rng)`` draws the parameters)."""
