"""A transfer campaign: the arm picks, carries and places parts, one staged episode after
another in one world, with staged failures of every UCI problem.

A mission's ``transfer_campaign:`` section (:class:`TransferCampaignSpec`) asks for a number of
episodes of each family, each with a class mix of its staged scenarios: ``approach`` (the
approach to a grasp, :mod:`faults.grasp_scenarios`: LP1), ``transfer`` (a held part moved along
a path, :mod:`faults.transfer_scenarios`: LP2, LP3, LP5) and ``place`` (the approach to an
ungrasp position, :mod:`faults.place_scenarios`: LP4, LP5). Each family's scenarios follow its
mix (largest remainders, :func:`cell.campaign.plan_classes`) in a seeded random order, and each
episode draws its scenario's parameters, all from the world's ``transfer_campaign`` generator:
the same mission and seed give the same campaign. Episodes run in cycles, approach, transfer,
place, until every family has had its count.

Each episode is its family's, built in the mission's world (:mod:`missions.cycle_episodes`):
the parts back at rest where they stood at the start, the arm given the family's settings and
wrist sensor, the scenario's bodies, the monitored motion under the robot's own detection rule.
Once it has its window (or after the family's longest episode), the outcome becomes an event on
:data:`common.streams.GRASP_EVENTS` (kind ``window``): ``labels`` (problem number as a string ->
class), the ``window`` ((15, 6) counts, or None), the ``family``, the ``scenario``, the episode's
index, whether the rule ``detected`` a failure, the episode's start (``start_ns``) and the drawn
``params``; an approach's event also has today's LP1 fields (``label``, ``approach``), so that
the LP1 tools (the service's learning feedback, ``celltwin logs export --lp1``) read it as a
:mod:`cell.campaign` event. The bodies the scenario placed are removed, and the next episode
starts at the next control period. The labels are the staged scenario's classes, except
LP3's, which is judged from where the carried part ended in the grip (``ok`` for a collision
that did not move it). Like :mod:`cell.campaign`, and unlike the families' generators, nothing
is drawn again when an outcome is not the one staged: the event says so (``detected``).

The arm's skill phase (:attr:`TransferCampaign.phase`) is the family of the episode under way
with the problems it serves, ``idle`` in between and at the end; the Twin shares its changes
(:data:`common.streams.PHASE_EVENTS`).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from pydantic import Field, field_validator, model_validator

from cell.campaign import APPROACH_PHASE, IDLE_PHASE, LP1_ARM, plan_classes
from cell.config import period_steps
from cell.robot_units import ArmUnit
from cell.twin import SensorSlot
from cell.world import World
from common.config import Strict
from common.errors import ConfigError
from common.events import Event
from common.streams import GRASP_EVENTS, WRENCH
from missions.cycle_episodes import BUILDERS, SCENARIO, SCENARIO_NAMES, Episode, Parts
from missions.lp_problems import FAMILY_PROBLEMS
from robots.arm import Arm
from robots.grasp_skill import DetectorConfig

__all__ = ["FAMILIES", "PHASES", "FamilyPlan", "TransferCampaign", "TransferCampaignSpec", "TransferCampaignUnit"]

FAMILIES = ("approach", "transfer", "place")
"""The families of a cycle, in its order."""
PHASES: dict[str, tuple[str, tuple[int, ...]]] = {
    "approach": APPROACH_PHASE, **{name: (name, FAMILY_PROBLEMS[name]) for name in ("transfer", "place")}}
"""Each family's skill phase: its name and the problems its windows serve."""
EVENT_KIND = "window"
"""Kind of the grasp event each episode ends with."""


class FamilyPlan(Strict):
    """How many episodes of one family, and the relative weight of each of its staged scenarios."""

    episodes: int = Field(0, ge=0, le=10_000)
    """Number of episodes (0: none of this family)."""
    mix: dict[str, int] = {}
    """Scenario name -> relative weight (names of the family's registry; empty: every scenario alike)."""

    @field_validator("mix")
    @classmethod
    def _weights(cls, v: dict[str, int]) -> dict[str, int]:
        for name, count in v.items():
            if count < 0:
                raise ValueError(f"{name}: a weight must be >= 0, got {count}")
        if v and sum(v.values()) == 0:
            raise ValueError("every weight is 0")
        return v


def _plan(episodes: int, **mix: int) -> FamilyPlan:
    return FamilyPlan(episodes=episodes, mix=mix)


class TransferCampaignSpec(Strict):
    """Staged pick, carry and place cycles: approach, transfer and place episodes in one world."""

    approach: FamilyPlan = _plan(3, normal=1, collision=1, front_collision=1, obstruction=1)
    """Approaches to a grasp (:mod:`faults.grasp_scenarios`: LP1)."""
    transfer: FamilyPlan = _plan(3, normal=1, part_front=1, tool_left=1)
    """Transfers of the carried part (:mod:`faults.transfer_scenarios`: LP2, LP3, LP5)."""
    place: FamilyPlan = _plan(3, normal=1, part_collision=1, obstruction=1)
    """Approaches to the ungrasp position (:mod:`faults.place_scenarios`: LP4, LP5)."""
    part: str = "block1"
    """The part approached and placed (a name from ``world.layout.parts``)."""
    carried: str = "rod"
    """The part transferred (a name from ``world.layout.parts``)."""
    detector: DetectorConfig = DetectorConfig()
    """The robot's failure-detection rule, which starts each window."""
    settle_s: float = Field(0.5, ge=0, le=10)
    """An approach's arm rests this long at its start before it moves (s), as in
    :class:`cell.campaign.CampaignSpec`; the transfer and place episodes settle as their families do."""

    @model_validator(mode="after")
    def _scenarios(self) -> "TransferCampaignSpec":
        for family in FAMILIES:
            known = SCENARIO_NAMES[family]
            for name in getattr(self, family).mix:
                if name not in known:
                    raise ValueError(f"{family}.mix: {name!r} is not a staged {family} scenario "
                                     f"(one of {', '.join(known)})")
        if not any(getattr(self, family).episodes for family in FAMILIES):
            raise ValueError("no episodes: give at least one family episodes >= 1")
        return self

    def order(self, rng: np.random.Generator) -> list[tuple[str, str]]:
        """(family, scenario) of every episode in running order: each family's plan drawn from
        ``rng`` in :data:`FAMILIES` order, then interleaved in cycles."""
        plans = {}
        for family in FAMILIES:
            plan = getattr(self, family)
            mix = plan.mix or {name: 1 for name in SCENARIO_NAMES[family]}
            plans[family] = plan_classes(plan.episodes, mix, rng, SCENARIO_NAMES[family]) if plan.episodes else []
        longest = max(len(p) for p in plans.values())
        return [(family, plans[family][k]) for k in range(longest) for family in FAMILIES if k < len(plans[family])]


class TransferCampaign:
    """The campaign's skill and hook: plans and observes through the episode under way, stages
    its scenario around the physics step, and between episodes emits the outcome, clears the
    scenario's bodies and sets up the next one.

    Args:
        world: the mission's world.
        arm: the arm (built by the unit).
        spec: the campaign.
        sensor: the unit's wrist sensor slot, handed each episode's sensor.
        control_steps: the arm's control period in physics steps (episodes start on one).
        key: the section's key path, for errors.
    """

    def __init__(self, world: World, arm: Arm, spec: TransferCampaignSpec, sensor: "EpisodeSensor",
                 control_steps: int, key: str = "transfer_campaign") -> None:
        layout, c = world.layout, world.client
        for field in ("part", "carried"):
            name = getattr(spec, field)
            if name not in layout.parts:
                raise ConfigError(f"{key}.{field}: no part {name!r} in the layout (parts: {sorted(layout.parts)})")
        if spec.part == spec.carried:
            raise ConfigError(f"{key}.carried: the carried part must be another than {key}.part ({spec.part!r})")
        sizes = {p.name: p.size for p in world.config.layout.parts}
        for field in ("part", "carried"):
            name = getattr(spec, field)
            if sizes[name][1] >= arm.config.max_opening:
                raise ConfigError(f"{key}.{field}: part {name!r} is {sizes[name][1]} m wide, wider than the "
                                  f"gripper opens ({arm.config.max_opening} m)")
        self.world, self.arm, self.spec, self.sensor, self.control_steps = world, arm, spec, sensor, control_steps
        self.parts = Parts(layout.parts[spec.part], sizes[spec.part], layout.parts[spec.carried], sizes[spec.carried])
        self._rest = {body: c.getBasePositionAndOrientation(body) for body in (self.parts.grasped, self.parts.carried)}
        self.rng = world.generator("transfer_campaign")
        self._sensor_rng = world.generator("transfer_campaign/wrench")
        self.order = spec.order(self.rng)
        self.outcomes: list[dict] = []
        """Per finished episode: family, scenario, labels, detected, whether a window came out."""
        self.index = -1
        self.episode: Optional[Episode] = None
        self._bodies: set[int] = set()
        self._start_ns = 0
        self._begin()

    # the skill ---------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        return self.episode is None and self.index >= len(self.order) - 1

    @property
    def phase(self) -> tuple[str, tuple[int, ...]]:
        """The family of the episode under way and its problems (:data:`PHASES`), or ``idle``."""
        return IDLE_PHASE if self.episode is None else PHASES[self.episode.family]

    @property
    def moving(self) -> bool:
        """The episode under way has started its motion (its scenario acts from then on)."""
        return self.episode is not None and self.world.tick >= self.episode.move_tick

    def plan(self, t_ns: int) -> np.ndarray:
        episode = self.episode
        if episode.hold is not None and not self.moving:
            return episode.hold
        return episode.skill.plan(t_ns)

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        if self.episode is not None:
            self.episode.skill.observe(stream, t_ns, value)

    def summary(self) -> dict:
        """Episodes run and planned, outcomes per problem and class, per family the episodes whose
        rule agreed with the staged outcome (``as_staged``), and the windows that came out."""
        per_problem: dict[str, dict[str, int]] = {}
        families: dict[str, dict[str, int]] = {}
        for o in self.outcomes:
            for problem, label in sorted(o["labels"].items()):
                row = per_problem.setdefault(str(problem), {})
                row[label] = row.get(label, 0) + 1
            f = families.setdefault(o["family"], {"episodes": 0, "as_staged": 0, "windows": 0})
            f["episodes"] += 1
            f["as_staged"] += o["detected"] == (o["scenario"] != "normal")
            f["windows"] += o["window"]
        return {
            "episodes": len(self.outcomes),
            "planned": len(self.order),
            "problems": {k: dict(sorted(v.items())) for k, v in sorted(per_problem.items())},
            "families": families,
            "as_staged": sum(f["as_staged"] for f in families.values()),
            "windows": sum(f["windows"] for f in families.values()),
        }

    # the hook ----------------------------------------------------------------------------------
    def before_step(self, twin) -> None:
        if self.moving:
            for hook in (self.episode.scenario_hook, *self.episode.extra_hooks):
                hook.before_step(twin)

    def after_step(self, twin) -> None:
        world, episode = self.world, self.episode
        if self.moving:
            for hook in (episode.scenario_hook, *episode.extra_hooks):
                hook.after_step(twin)
        if episode is not None and (episode.skill.done or world.tick >= episode.end_tick):
            self._finish(twin)
        if self.episode is None and not self.done and world.tick % self.control_steps == 0:
            self._begin()

    # episodes ----------------------------------------------------------------------------------
    def _begin(self) -> None:
        """Stage episode ``index + 1``: the parts back at rest, the family's arm and sensor, the
        scenario's bodies, the motion."""
        self.index += 1
        family, name = self.order[self.index]
        c, world = self.world.client, self.world
        for body, (pos, orn) in self._rest.items():
            c.resetBasePositionAndOrientation(body, pos, orn)
            c.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        params = SCENARIO[family](name).draw(self.rng)
        self._bodies = {c.getBodyUniqueId(i) for i in range(c.getNumBodies())}
        self._start_ns = world.t_ns
        self.episode, self.sensor.device = BUILDERS[family](world, self.arm, self.parts, name, params, world.t_ns,
                                                            self.spec.settle_s, self.spec.detector, self._sensor_rng)

    def _finish(self, twin) -> None:
        """The episode's outcome as a grasp event; the scenario's bodies removed."""
        episode = self.episode
        window = episode.skill.window()
        detected = episode.skill.detected_at is not None
        labels = episode.labels()
        data = {
            "labels": {str(n): label for n, label in sorted(labels.items())},
            "family": episode.family,
            "scenario": episode.scenario,
            "episode": self.index,
            "detected": detected,
            "window": None if window is None else np.asarray(window).astype(np.int64),
            "start_ns": self._start_ns,
            "params": episode.params,
        }
        if episode.family == "approach":
            data["label"] = labels[1]
            data["approach"] = sum(o["family"] == "approach" for o in self.outcomes)
        twin.emit(Event(GRASP_EVENTS, self.world.t_ns, EVENT_KIND, "transfer_campaign", data))
        self.outcomes.append({"family": episode.family, "scenario": episode.scenario, "labels": labels,
                              "detected": detected, "window": window is not None})
        c = self.world.client
        placed = {c.getBodyUniqueId(i) for i in range(c.getNumBodies())} - self._bodies
        for body in sorted(placed):
            c.removeBody(body)
        self.episode = None


class EpisodeSensor:
    """The wrist sensor slot of a campaign: ``arm/wrench`` read from the episode's own sensor
    (each family's calibration, drawn afresh per episode)."""

    stream = WRENCH.name

    def __init__(self, device) -> None:
        self.device = device

    def sample(self, t_ns: int) -> np.ndarray:
        return self.device.sample(t_ns)


class TransferCampaignUnit(ArmUnit):
    """The arm running a :class:`TransferCampaign`: ``arm/wrench`` (the episode's sensor) is its
    sensor, the campaign its skill and, after the arm's target interpolator, its hook."""

    name = "transfer_campaign"

    def __init__(self, world: World, spec: TransferCampaignSpec, key: str = "transfer_campaign") -> None:
        steps = period_steps(LP1_ARM.control_period_ms, world.dt_ns, f"{key}: the arm's control period")
        sensor_steps = period_steps(LP1_ARM.ft.period_ms, world.dt_ns, f"{key}: the wrist sensor's period")
        holder: dict[str, EpisodeSensor] = {}

        def skill(arm: Arm) -> TransferCampaign:
            holder["sensor"] = EpisodeSensor(None)
            return TransferCampaign(world, arm, spec, holder["sensor"], steps, key)

        super().__init__(world, LP1_ARM, skill, key, interpolate=True)
        self.wrench = holder["sensor"]
        self.sensors = (SensorSlot(self.wrench, sensor_steps),)
        self.hooks = (*self.hooks, self.skill)

    @property
    def phase(self) -> tuple[str, tuple[int, ...]]:
        """The campaign's skill phase (see :class:`cell.twin.Unit`)."""
        return self.skill.phase
