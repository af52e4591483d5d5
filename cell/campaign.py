"""A grasp campaign: staged grasp outcomes, one approach after another, in one world.

A mission's ``campaign:`` section (:class:`CampaignSpec`) asks for ``approaches`` approaches to
one part with a class mix of staged outcomes (:mod:`faults.grasp_scenarios`: ``normal``, ``collision``,
``front_collision``, ``obstruction``). The classes follow ``mix``'s proportions (largest
remainders) in a seeded random order, and each approach draws its scenario's parameters, all
from the world's ``campaign`` generator, so the same mission and seed give the same campaign.

Each approach is the LP1 generator's episode (``missions.datasets_lp1``), staged by the same
:func:`stage_approach`, run inside the mission's world: the part is put back at rest where it
stood at the start, the scenario places its bodies, the arm is put at rest where the fingertips are ``lead_s`` of approach above the
contact height (kinematically) and rests there ``settle_s``, then a
:class:`robots.grasp_skill.MonitoredApproach` drives down to the grasp depth, its own detection rule
choosing the window (the scenario acts from the start of the motion). Once it has its window, the outcome
becomes an event on :data:`common.streams.GRASP_EVENTS` (kind ``window``) with the LP1 ``label``
(and the same as ``labels``, ``{"1": label}``, and ``family`` ``approach``, as every staged
window of a campaign carries them),
the ``window`` itself ((15, 6) counts), the ``scenario``, the approach's index, whether the rule
``detected`` a failure, the episode's start and the drawn parameters: what the predictor
service takes as learning feedback and ``celltwin logs export --lp1`` writes out. The bodies the
scenario placed are removed, and the next approach starts at the next control period. The
arm's skill phase (:attr:`Campaign.phase`) is ``approach`` while an approach is staged, ``idle``
in between and at the end.

Unlike the generator, a campaign does not draw again when a staged failure goes unnoticed by
the rule (or a normal approach trips it): the event says so (``detected``), and the summary
counts the approaches whose outcome matched their class.
"""

from __future__ import annotations

import math
from typing import Iterable, Optional

import numpy as np
from pydantic import Field, field_validator

from cell.config import period_steps
from cell.robot_units import ArmUnit
from cell.robot_units import APPROACH_PHASE, IDLE_PHASE
from cell.staging import FromTick, StagedEpisode, after_settle
from cell.world import World
from common.config import Strict
from common.errors import ConfigError
from common.events import Event
from common.streams import GRASP_EVENTS
from faults.grasp_scenarios import SCENARIOS, GraspScenario, Scene, scenario, tip_travel
from robots.arm import Arm, ArmConfig, down_orientation
from robots.ft_sensor import LP1_SENSOR, WristFTSensor
from robots.grasp_skill import DetectorConfig, MonitoredApproach

__all__ = ["APPROACH_PHASE", "IDLE_PHASE", "LP1_ARM", "Campaign", "CampaignSpec", "CampaignUnit", "approach_from", "opening_for", "place_for_approach",
           "plan_classes", "stage_approach"]

GRASP_DEPTH = 0.02
"""Tool point below the part's top at the end of an approach (m), as in the LP1 generator."""
OPENING_MARGIN = 0.03
"""Open gripper wider than the part by this (m), at most 0.08 m, as in the LP1 generator."""
MAX_APPROACH_S = 3.0
"""An approach that has no window after this long ends without one (s)."""
EVENT_KIND = "window"
"""Kind of the grasp event each approach ends with."""
LP1_ARM = ArmConfig(visuals=False, ft=LP1_SENSOR)
"""The arm of staged approaches: no visual meshes, the LP1-calibrated wrist sensor (21 ms)."""


def opening_for(size: tuple[float, float, float]) -> float:
    """The open gripper's width for a part of extent ``size`` (m): wider by OPENING_MARGIN, at most 0.08 m."""
    return min(0.08, size[1] + OPENING_MARGIN)


def place_for_approach(arm: Arm, staged: GraspScenario, top: tuple[float, float, float], opening: float,
                       speed: float, lead_s: float) -> np.ndarray:
    """Put ``arm`` at rest, tool down and open by ``opening``, where its fingertips are ``lead_s``
    of approach at ``speed`` above the scenario's contact height over the part's ``top``
    (kinematically); returns its joint targets ((7,) rad)."""
    start_z = staged.contact_z(top, opening) + tip_travel(lead_s, speed, arm.config.max_accel) + arm.fingertip_depth()
    return arm.reset_pose(np.array([top[0], top[1], start_z]), down_orientation(arm.client, 0.0), opening)


def approach_from(arm: Arm, top: tuple[float, float, float], speed: float, opening: float,
                  detector: DetectorConfig) -> MonitoredApproach:
    """The monitored approach from where the arm is down to GRASP_DEPTH below the part's ``top``."""
    return MonitoredApproach(arm, (top[0], top[1], top[2] - GRASP_DEPTH), speed, opening, detector)


def stage_approach(world: World, arm: Arm, part: int, size: tuple[float, float, float],
                   top: tuple[float, float, float], staged: GraspScenario, t0_ns: int, settle_s: float,
                   detector: DetectorConfig, sensor: WristFTSensor | None = None) -> StagedEpisode:
    """The approach family's episode from ``t0_ns`` (a control period's start): ``arm`` put at rest,
    open for the part (of extent ``size``, its top face's centre at ``top``), ``lead_s`` of
    approach above the scenario's contact height (:func:`place_for_approach`), the scenario's
    bodies placed, and the monitored approach down to the grasp depth, which leaves the rest
    ``settle_s`` after ``t0_ns`` (the first control period's start then); the scenario acts from
    then on. ``sensor`` is the episode's wrist sensor (None: the arm's own, read as it is)."""
    opening = opening_for(size)
    speed = staged.params["speed"]
    q = place_for_approach(arm, staged, top, opening, speed, staged.params["lead_s"])
    staged.build(Scene(world.client, arm, part, top, size, opening, speed, arm.config.max_accel, world.dt_s))
    move_tick = after_settle(t0_ns, settle_s, round(arm.config.control_period_ms * 1e6)) // world.dt_ns
    return StagedEpisode(approach_from(arm, top, speed, opening, detector), (FromTick(staged, move_tick),), sensor,
                         lambda: {1: staged.label}, move_tick, np.concatenate([q, [opening]]))


class CampaignSpec(Strict):
    """Staged grasp approaches, one after another, on one part."""

    approaches: int = Field(6, ge=1, le=10_000)
    """Number of approaches."""
    mix: dict[str, int] = {"normal": 21, "collision": 17, "front_collision": 16, "obstruction": 34}
    """Relative weight of each staged outcome (scenario names; default: the real LP1 file's 88)."""
    part: str = "block1"
    """The part approached (a name from ``world.layout.parts``)."""
    robot: ArmConfig = LP1_ARM
    """The arm; by default the LP1 generator's (no visual meshes, the LP1-calibrated wrist
    sensor, 21 ms: physics.rate_hz 1000)."""
    detector: DetectorConfig = DetectorConfig()
    """The robot's failure-detection rule, which starts each window."""
    settle_s: float = Field(0.5, ge=0, le=10)
    """The arm rests at each approach's start this long before it moves (s), as between the
    transits of a real cell: a wrench monitor that re-arms on quiet samples (the predictor
    service's: 10 quiet samples, then 3 for its baseline) is armed again when the motion starts."""

    @field_validator("mix")
    @classmethod
    def _mix(cls, v: dict[str, int]) -> dict[str, int]:
        for name, count in v.items():
            if name not in SCENARIOS:
                raise ValueError(f"{name!r} is not a staged outcome (one of {', '.join(SCENARIOS)})")
            if count < 0:
                raise ValueError(f"{name}: a weight must be >= 0, got {count}")
        if sum(v.values()) == 0:
            raise ValueError("every weight is 0")
        return v


def plan_classes(approaches: int, mix: dict[str, int], rng: np.random.Generator,
                 known: Iterable[str] = SCENARIOS) -> list[str]:
    """``approaches`` scenario names in ``mix``'s proportions (largest remainders), in random
    order; ``known`` gives the names' order (by default the grasp scenarios')."""
    names = [n for n in known if mix.get(n, 0) > 0]
    total = sum(mix[n] for n in names)
    exact = [approaches * mix[n] / total for n in names]
    counts = [int(e) for e in exact]
    for k in sorted(range(len(names)), key=lambda k: (counts[k] - exact[k], k))[: approaches - sum(counts)]:
        counts[k] += 1
    order = [n for n, c in zip(names, counts) for _ in range(c)]
    return [order[j] for j in rng.permutation(len(order))]


class Campaign:
    """The campaign's skill and hook: plans and observes through the approach under way, stages
    its scenario around the physics step, and between approaches emits the outcome, clears the
    scenario's bodies and sets up the next one.

    Args:
        world: the mission's world.
        arm: the arm (built by the unit).
        spec: the campaign.
        control_steps: the arm's control period in physics steps (approaches start on one).
        key: the section's key path, for errors.
    """

    def __init__(self, world: World, arm: Arm, spec: CampaignSpec, control_steps: int, key: str = "campaign") -> None:
        layout = world.layout
        if spec.part not in layout.parts:
            raise ConfigError(f"{key}.part: no part {spec.part!r} in the layout (parts: {sorted(layout.parts)})")
        self.world, self.arm, self.spec, self.control_steps = world, arm, spec, control_steps
        c = world.client
        self.part = layout.parts[spec.part]
        self.size = next(p.size for p in world.config.layout.parts if p.name == spec.part)
        self._part_pose = c.getBasePositionAndOrientation(self.part)
        if self.size[1] >= spec.robot.max_opening:
            raise ConfigError(f"{key}.part: part {spec.part!r} is {self.size[1]} m wide, wider than the gripper "
                              f"opens ({spec.robot.max_opening} m)")
        self.rng = world.generator("campaign")
        self.classes = plan_classes(spec.approaches, spec.mix, self.rng)
        self.max_ticks = math.ceil(MAX_APPROACH_S / world.dt_s)
        self.outcomes: list[dict] = []
        """Per finished approach: scenario, label, detected, whether a window came out."""
        self.index = -1
        self.approach: Optional[MonitoredApproach] = None
        self.staged: Optional[GraspScenario] = None
        self.episode: Optional[StagedEpisode] = None
        self._bodies: set[int] = set()
        self._start_ns = 0
        self._begin()

    # the skill ---------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.approach is None and self.index >= len(self.classes) - 1

    @property
    def phase(self) -> tuple[str, tuple[int, ...]]:
        """The skill phase: :data:`APPROACH_PHASE` while an approach is staged, else :data:`IDLE_PHASE`."""
        return IDLE_PHASE if self.approach is None else APPROACH_PHASE

    @property
    def moving(self) -> bool:
        """The approach under way has left its rest (its scenario acts from then on)."""
        return self.approach is not None and self.world.tick >= self.episode.move_tick

    def plan(self, t_ns: int) -> np.ndarray:
        if not self.moving:
            return self.episode.hold
        return self.approach.plan(t_ns)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        if self.approach is not None:
            self.approach.observe(stream, t_ns, value)

    def summary(self) -> dict:
        by_label: dict[str, int] = {}
        for o in self.outcomes:
            by_label[o["label"]] = by_label.get(o["label"], 0) + 1
        return {
            "approaches": len(self.outcomes),
            "planned": len(self.classes),
            "labels": by_label,
            "as_staged": sum(o["detected"] == (o["scenario"] != "normal") for o in self.outcomes),
            "windows": sum(o["window"] for o in self.outcomes),
        }

    # the hook ----------------------------------------------------------------------------------
    def before_step(self, twin) -> None:
        if self.episode is not None:
            for hook in self.episode.hooks:
                hook.before_step(twin)

    def after_step(self, twin) -> None:
        world = self.world
        if self.episode is not None:
            for hook in self.episode.hooks:
                hook.after_step(twin)
        if self.moving:
            if self.approach.done or world.tick - self.episode.move_tick >= self.max_ticks:
                self._finish(twin)
        if self.approach is None and not self.done and world.tick % self.control_steps == 0:
            self._begin()

    # approaches --------------------------------------------------------------------------------
    def _begin(self) -> None:
        """Stage approach ``index + 1``: part back in place, the scenario's bodies, the arm at its start."""
        self.index += 1
        name = self.classes[self.index]
        c, world = self.world.client, self.world
        pos, orn = self._part_pose
        c.resetBasePositionAndOrientation(self.part, pos, orn)
        c.resetBaseVelocity(self.part, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        top = (pos[0], pos[1], pos[2] + self.size[2] / 2)
        staged = scenario(name)(scenario(name).draw(self.rng))
        self._bodies = {c.getBodyUniqueId(i) for i in range(c.getNumBodies())}
        self.episode = stage_approach(world, self.arm, self.part, self.size, top, staged, world.t_ns,
                                      self.spec.settle_s, self.spec.detector)
        self.approach, self.staged = self.episode.skill, staged
        self._start_ns = world.t_ns

    def _finish(self, twin) -> None:
        """The approach's outcome as a grasp event; the scenario's bodies removed."""
        approach, staged = self.approach, self.staged
        window = approach.window()
        detected = approach.detected_at is not None
        data = {
            "label": staged.label,
            "labels": {"1": staged.label},
            "family": APPROACH_PHASE[0],
            "scenario": staged.name,
            "approach": self.index,
            "detected": detected,
            "window": None if window is None else window.astype(np.int64),
            "start_ns": self._start_ns,
            "params": staged.params,
        }
        twin.emit(Event(GRASP_EVENTS, self.world.t_ns, EVENT_KIND, "campaign", data))
        self.outcomes.append({"scenario": staged.name, "label": staged.label, "detected": detected,
                              "window": window is not None})
        c = self.world.client
        placed = {c.getBodyUniqueId(i) for i in range(c.getNumBodies())} - self._bodies
        for body in sorted(placed):
            c.removeBody(body)
        self.approach, self.staged, self.episode = None, None, None


class CampaignUnit(ArmUnit):
    """The arm running a :class:`Campaign`: ``arm/wrench`` is its sensor, the campaign its skill,
    and, after the arm's target interpolator (on, as in the LP1 generator), its hook."""

    name = "campaign"

    def __init__(self, world: World, spec: CampaignSpec, key: str = "campaign") -> None:
        steps = period_steps(spec.robot.control_period_ms, world.dt_ns, f"{key}.robot.control_period_ms")
        super().__init__(world, spec.robot, lambda arm: Campaign(world, arm, spec, steps, key), key, interpolate=True)
        self.hooks = (*self.hooks, self.skill)

    @property
    def phase(self) -> tuple[str, tuple[int, ...]]:
        """The campaign's skill phase (see :attr:`cell.twin.Unit`)."""
        return self.skill.phase
