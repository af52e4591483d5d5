"""A staged episode of the arm: what one family's staging gives, and the unit that runs it alone.

Each family of staged episodes (the approach to a grasp, :func:`cell.campaign.stage_approach`;
the transfer of a held part, :func:`missions.family_transfer.stage`; the approach to an ungrasp
position, :func:`missions.family_place.stage`) stages an episode in a world with a given arm and
wrist sensor from its scenario and a start time, and returns a :class:`StagedEpisode`: the
monitored motion, the hooks to run around every physics step, the sensor to read and the
outcome's labels. A family's dataset generator runs it in a world of its own
(:class:`EpisodeUnit`); a campaign runs one after another in the mission's world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from cell.robot_units import ArmUnit
from cell.twin import SensorSlot
from cell.world import World
from robots.arm import Arm, ArmConfig
from robots.ft_sensor import WristFTSensor

__all__ = ["EpisodeUnit", "FromTick", "StagedEpisode", "after_settle"]


def after_settle(t0_ns: int, settle_s: float, period_ns: int) -> int:
    """The first control period's start at least ``settle_s`` after ``t0_ns`` (a period's start), ns."""
    return t0_ns + math.ceil(round(settle_s * 1e9) / period_ns) * period_ns


class FromTick:
    """A hook (``before_step``, ``after_step``) that acts from world tick ``tick`` on: a scenario
    that starts with the motion."""

    def __init__(self, hook, tick: int) -> None:
        self.hook, self.tick = hook, tick

    def before_step(self, twin) -> None:
        if twin.world.tick >= self.tick:
            self.hook.before_step(twin)

    def after_step(self, twin) -> None:
        if twin.world.tick >= self.tick:
            self.hook.after_step(twin)


@dataclass(frozen=True)
class StagedEpisode:
    """One episode staged in a world, to run from its start.

    Attributes:
        skill: the monitored motion (``plan``, ``observe``, ``done``, ``window()``, ``detected_at``).
        hooks: the scenario and the episode's other hooks, run around every physics step from the
            episode's start, after the arm's target interpolator; each acts when its family has
            it act (an approach's scenario from the motion's start).
        sensor: the wrist sensor ``arm/wrench`` is read from (``sample(t_ns)``, (6,) counts), as
            the family reads it.
        labels: the outcome's class per problem (problem number -> class), asked once the window is in.
        move_tick: the world tick at which the motion starts.
        hold: the arm's command until ``move_tick`` ((8,)), or None: the skill holds the arm itself.
    """

    skill: Any
    hooks: tuple
    sensor: Any
    labels: Callable[[], Mapping[int, str]]
    move_tick: int
    hold: np.ndarray | None = None


class EpisodeUnit(ArmUnit):
    """The arm running one staged episode in a world of its own, as a family's generator runs it:
    the arm built with ``config``, the episode staged by ``stage(arm, sensor)`` as soon as the arm
    and its wrist sensor exist (before the target interpolator is installed), the episode's
    skill, sensor and hooks (after the interpolator) the unit's.

    Attributes:
        episode: the :class:`StagedEpisode`.
    """

    def __init__(self, world: World, config: ArmConfig, stage: Callable[[Arm, WristFTSensor], StagedEpisode]) -> None:
        self._stage = stage
        super().__init__(world, config, self._skill, interpolate=True)
        self.sensors = (SensorSlot(self.episode.sensor, self.sensors[0].steps),)
        self.hooks = (*self.hooks, *self.episode.hooks)

    def _skill(self, arm: Arm):
        """Stage the episode (ArmUnit has built the arm and its wrist sensor ``wrench`` by now)."""
        self.episode = self._stage(arm, self.wrench)
        return self.episode.skill
