"""The mission: what the cell should do, under which seed, for how long at most, with which
faults, which predictor (masker) and which log.

A mission file is YAML; every key is validated (unknown keys, NaN and infinities rejected) and
every error names the file and the key path. Example (the bundled ``default``)::

    name: default
    seed: 7
    world: {physics: {rate_hz: 240}}
    arm: {parts: [block1, block2]}
    agv: {sequence: m_shaped}
    faults:
      - {fault: bias, stream: agv/ir, indices: [2], start_s: 2.0, end_s: 4.0, params: {offset: 300}}
    predictor: {masker: passthrough}
    log: {sink: none}
"""

from __future__ import annotations

from typing import Any, Literal, Optional

from pydantic import Field, field_validator, model_validator

from cell.campaign import CampaignSpec
from cell.config import WorldConfig
from cell.timeline import TimelineEntry
from cell.robot_units import AgvSpec, ArmSpec
from common.config import Strict
from faults import FaultSpec
from logs.sink import SINKS
from missions.transfer_campaign import TransferCampaignSpec
from predictor.maskers import MASKERS

__all__ = ["LogSection", "Mission", "PredictorSection"]

MAX_SEED = 2**63 - 1


class PredictorSection(Strict):
    """Which masker watches the streams, and what it may do."""

    masker: str = "passthrough"
    """Registry name of the masker (``passthrough``: flags nothing)."""
    mode: Literal["off", "flag", "mask"] = "mask"
    """off: the masker is not called; flag: its flags are logged but the raw values go on;
    mask: its masked values go on to the controllers and actuators."""
    learn: bool = False
    """Give the masker the fault layer's ground truth (and the staged grasp classes) as learning
    feedback, after each value is masked: the supervisor of a real cell, confirming what happened."""
    share_desired: bool = True
    """Show the masker each planned command before the fault layer, as a controller that shares
    its set-point with the safety unit does."""
    share_expected: bool = True
    """Show the masker the reading a unit expects before each of its sensors is read (the IR
    ring's reading from the AGV's localised pose and the map, with ``agv.localise``)."""
    params: dict[str, Any] = {}
    """The masker's own settings."""

    @field_validator("masker")
    @classmethod
    def _known(cls, v: str) -> str:
        return MASKERS.require(v)

    @field_validator("mode", mode="before")
    @classmethod
    def _off_unquoted(cls, v: Any) -> Any:
        """YAML reads an unquoted ``off`` as false: ``mode: off`` means the mode off."""
        return "off" if v is False else v


class LogSection(Strict):
    """Where the run's records go (besides the digest that the summary prints)."""

    sink: str = "none"
    """Registry name of the sink (``none``; ``mcap`` writes an MCAP file, see ``docs/logs.md``)."""
    path: Optional[str] = None
    """File the sink writes, if it writes one."""

    @field_validator("sink")
    @classmethod
    def _known(cls, v: str) -> str:
        return SINKS.require(v)


class Mission(Strict):
    name: str = "unnamed"
    """Shown in the summary and recorded in the log."""
    description: str = ""
    seed: int = Field(0, ge=0, le=MAX_SEED)
    """The mission seed: every component's generator is derived from it by name."""
    world: WorldConfig = WorldConfig()
    arm: Optional[ArmSpec] = None
    """The arm's grasp approaches; null for no arm."""
    agv: Optional[AgvSpec] = None
    """The AGV's path; null for no AGV."""
    campaign: Optional[CampaignSpec] = None
    """Staged grasp approaches one after another (see :mod:`cell.campaign`); it drives the arm,
    so it excludes ``arm``; null for none."""
    transfer_campaign: Optional[TransferCampaignSpec] = None
    """Staged pick, carry and place episodes of every UCI problem one after another (see
    :mod:`missions.transfer_campaign`); it drives the arm, so it excludes ``arm`` and
    ``campaign``; null for none."""
    max_duration_s: float = Field(300.0, gt=0, le=86_400)
    """Simulated time after which the run stops even if a unit is not done (s)."""
    faults: tuple[FaultSpec, ...] = ()
    """Faults on commands and readings (see :mod:`faults`)."""
    predictor: PredictorSection = PredictorSection()
    log: LogSection = LogSection()
    timeline: tuple[TimelineEntry, ...] = ()
    """Scripted events at given simulated times: notes, obstacles placed (see :mod:`cell.timeline`)."""

    @model_validator(mode="after")
    def _one_arm_user(self) -> "Mission":
        users = [key for key in ("arm", "campaign", "transfer_campaign") if getattr(self, key) is not None]
        if len(users) > 1:
            raise ValueError(f"give {' or '.join(users)}, not {'both' if len(users) == 2 else 'all three'}: "
                             f"the campaign drives the arm")
        return self

    @model_validator(mode="after")
    def _agv_in_arena(self) -> "Mission":
        if self.agv is None:
            return self
        arena = self.world.layout.arena
        (cx, cy), (sx, sy) = arena.center_xy, arena.size
        x, y, _ = self.agv.start
        margin = self.agv.robot.body_diameter / 2
        if not (abs(x - cx) <= sx / 2 - margin and abs(y - cy) <= sy / 2 - margin):
            raise ValueError(
                f"agv.start: ({x:g}, {y:g}) is not inside the arena (centre {arena.center_xy}, size {arena.size} m, "
                f"keeping the robot's {margin:g} m radius clear of the walls)"
            )
        return self

    @model_validator(mode="after")
    def _timeline_in_the_run(self) -> "Mission":
        """Every timeline entry happens within the run, and every placement inside the arena."""
        arena = self.world.layout.arena
        (cx, cy), (sx, sy) = arena.center_xy, arena.size
        for i, entry in enumerate(self.timeline):
            if entry.at_s > self.max_duration_s:
                raise ValueError(f"timeline.{i}.at_s: {entry.at_s:g} s is after max_duration_s ({self.max_duration_s:g} "
                                 f"s): the run ends before this {entry.do} happens")
            if entry.xy is not None and not (abs(entry.xy[0] - cx) <= sx / 2 and abs(entry.xy[1] - cy) <= sy / 2):
                raise ValueError(f"timeline.{i}.xy: ({entry.xy[0]:g}, {entry.xy[1]:g}) is not inside the arena "
                                 f"(centre {arena.center_xy}, size {arena.size} m)")
        return self
