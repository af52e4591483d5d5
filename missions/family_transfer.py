"""The ``transfer`` family: a held part moved along a straight path, collisions on the part or
the tool, and where the part ends up (UCI LP2, LP3 and the transfer share of LP5).

One episode (:func:`run_episode`):

1. builds a world at 1 kHz (21 ms = 21 steps), its one part a box of :data:`PART_SIZE` and
   :data:`PART_MASS` (with the hand, 79 counts of Fz: the real transfers' level), and the arm of
   :data:`robots.transfer_skill.TRANSFER_ARM` (its wrist sensor calibrated to the real normal
   transfers);
2. puts the arm at rest holding the part (:func:`robots.transfer_skill.hold_part`,
   kinematically), lets the fingers squeeze it for :data:`SETTLE_S`, then runs a
   :class:`robots.transfer_skill.MonitoredTransfer` along world +x through ``Twin.tick`` (the
   ArmUnit with the arm's per-step interpolator and coupled fingers, the scenario of
   :mod:`faults.transfer_scenarios` as a hook) until the skill has its window;
3. judges where the part ended (:func:`faults.transfer_scenarios.outcome`) and returns a
   :class:`missions.lp_problems.Staged` with its LP2, LP3 and LP5 labels.

The family's scenarios (:data:`PLANNED`) are what a file's plan names: ``normal``, one per LP2
direction (``front_col``...: the target drawn), one per LP3 outcome (``slightly_moved``,
``moved``, ``lost``: the direction drawn, the blow on the part) and one per LP5 collision class
(``collision_in_part``, ``collision_in_tool``: the direction drawn), each drawing the staged
collision (``params["target"]``, ``params["direction"]``: indices into
:data:`faults.transfer_scenarios.TARGETS` and ``DIRECTIONS``) in the proportions of the real
files (LP2's windows relabelled in LP3 and LP5), and kept when the episode gives the planned
class: a collision must be detected (and, for an LP3 outcome, leave the part where the outcome
says, its blow as strong as that outcome needs), a normal move must not trip the rule. A blow
on the fingers from the left or right does not move the part in the twin's grip (0.1 mm; from
the front or back the box meets the part too), so most LP2 and LP5 collisions on the tool are
``ok`` in LP3, and the LP3 outcomes are staged on the part.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from cell.config import LayoutConfig, PartConfig, PhysicsConfig, WorldConfig
from cell.robot_units import ArmUnit
from cell.twin import Twin
from cell.world import World
from faults.transfer_scenarios import (DIRECTIONS, TARGETS, TransferScenario, TransferScene, corner_shift_mm, outcome,
                                       strike_name, transfer_scenario)
from logs.sink import NullSink, RunInfo
from missions.lp_problems import Family, Staged
from predictor.maskers import PassThrough
from robots.transfer_skill import GRIP_HEIGHT, TRANSFER_ARM, MonitoredTransfer, hold_part, part_in_tool

__all__ = ["FAMILY", "PLANNED", "Planned", "run", "run_episode"]

RATE_HZ = 1000
SOLVER_ITERATIONS = 15
"""Constraint solver iterations: at 10 a held part creeps in the grip (0.5 mm in 0.6 s, a
third of the slight moves' threshold), at 15 it stays within 0.1 mm, as at the cell's 20."""
MAX_EPISODE_S = 2.0
SETTLE_S = 0.1
"""The fingers squeeze the part this long before the move (s): two control periods."""
PART_SIZE = (0.03, 0.03, 0.2)
"""The held part (m): 3 cm across the fingers, 14 cm tall, gripped 2 cm below its top (a blow
low on it acts up to 0.225 m below the sensor)."""
PART_MASS = 0.36
"""Its mass (kg): with the hand, 79 counts of Fz at rest, the real normal transfers' level."""
START = (0.38, 0.0, 0.62)
"""The tool point at the start of every move (world, m); the move runs along +x."""
ATTEMPTS = 12
"""Draws tried per instance before giving up (a strike that misses, or does not move the part,
or moves it into another class than planned, is drawn again)."""


@dataclass(frozen=True)
class Planned:
    """A scenario of the family as a file's plan names it.

    Attributes:
        weights: staged collision (``target_direction``, or ``normal``) -> relative weight.
        problem: the problem whose class the scenario is, and ``label`` that class: the
            episode is kept when its label for that problem is ``label``.
        ranges: parameter ranges that replace the staged collision's own (the blow's strength).
    """

    weights: Mapping[str, float]
    problem: int
    label: str
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)


def _by(target: str | None = None, direction: str | None = None, **counts: float) -> dict[str, float]:
    """Weights of staged collisions: ``part_front=3`` style keywords, or one target (direction)
    fixed and the other drawn from ``counts`` keyed by the other."""
    if target is not None:
        return {strike_name(target, d): w for d, w in counts.items()}
    if direction is not None:
        return {strike_name(t, direction): w for t, w in counts.items()}
    return dict(counts)


PLANNED: dict[str, Planned] = {
    "normal": Planned({"normal": 1.0}, 2, "normal"),
    # LP2: per direction, the real windows' targets (from their LP5 labels)
    "front_col": Planned(_by(direction="front", part=5, tool=1), 2, "front_col"),
    "back_col": Planned(_by(direction="back", part=3, tool=3), 2, "back_col"),
    "left_col": Planned(_by(direction="left", part=2, tool=7), 2, "left_col"),
    "right_col": Planned(_by(direction="right", part=2, tool=3), 2, "right_col"),
    # LP3: per outcome, the real windows' directions, on the part (a blow on the fingers seldom
    # moves the part in the twin's grip), as hard as the outcome needs
    "slightly_moved": Planned(_by(target="part", back=2, left=5, right=2), 3, "slightly_moved",
                              {"mass": (0.2, 0.6), "hit_speed": (0.4, 0.8)}),
    "moved": Planned(_by(target="part", back=4, front=4, left=4, right=3), 3, "moved",
                     {"mass": (0.5, 1.0), "hit_speed": (0.7, 1.1)}),
    "lost": Planned(_by(target="part", back=1, front=2), 3, "lost", {"mass": (1.0, 1.5), "hit_speed": (1.1, 1.5)}),
    # LP5: per target, the real windows' directions
    "collision_in_part": Planned(_by(target="part", front=5, back=3, left=2, right=2), 5, "collision_in_part"),
    "collision_in_tool": Planned(_by(target="tool", front=1, back=3, left=7, right=3), 5, "collision_in_tool"),
}
"""The family's scenarios by name."""


def episode_world(world_seed: int) -> World:
    """The world of one episode: RATE_HZ, SOLVER_ITERATIONS, the one part."""
    part = PartConfig(name="part", station="s1", size=PART_SIZE, mass=PART_MASS)
    config = WorldConfig(physics=PhysicsConfig(rate_hz=RATE_HZ, solver_iterations=SOLVER_ITERATIONS),
                         layout=LayoutConfig(parts=(part,)))
    return World(config, seed=world_seed)


class _Judge:
    """A hook that keeps the part's pose in the tool frame at ``start_tick`` (a blow's launch,
    or the move's start)."""

    def __init__(self, unit: ArmUnit, part: int, start_tick: int) -> None:
        self.unit, self.part, self.start_tick = unit, part, start_tick
        self.start: tuple[np.ndarray, np.ndarray] | None = None

    def before_step(self, twin) -> None:
        if self.start is None and twin.world.tick >= self.start_tick:
            self.start = part_in_tool(self.unit.arm, self.part)

    def after_step(self, twin) -> None:
        pass

    def verdict(self) -> tuple[float, bool]:
        """(largest corner shift in the grip, mm; the part still touches a finger)."""
        arm = self.unit.arm
        fingers = set(arm.finger_links)
        held = any(cp[3] in fingers for cp in arm.client.getContactPoints(arm.body, self.part))
        return corner_shift_mm(PART_SIZE, self.start, part_in_tool(arm, self.part)), held


def move_length(params: Mapping[str, float], accel: float) -> float:
    """Length of the move (m): a normal move cruises ``travel_s``; a collision's move lasts
    until well after the window has closed."""
    v = params["speed"]
    cruise = params["travel_s"] if "travel_s" in params else params["t_strike_s"] + 0.6
    return v * cruise + v * v / accel


def run_episode(name: str, params: dict[str, float], world_seed: int) -> tuple[Staged, float, bool]:
    """One episode of the staged scenario ``name`` (a registered transfer scenario) with
    ``params`` in a world seeded ``world_seed``: its Staged outcome (labelled, ``scenario`` the
    staged name), the part's shift in the grip (mm) and whether it is still held."""
    staged: TransferScenario = transfer_scenario(name)(params)
    with episode_world(world_seed) as world:
        part = world.layout.parts["part"]
        control_ns = round(TRANSFER_ARM.control_period_ms * 1e6)
        start_ns = -(-round(SETTLE_S * 1e9) // control_ns) * control_ns
        holder: dict[str, MonitoredTransfer] = {}

        def skill(arm):
            hold = hold_part(arm, part, PART_SIZE, START)
            goal = np.array(START) + (move_length(params, arm.config.max_accel), 0.0, 0.0)
            holder["skill"] = MonitoredTransfer(arm, goal, params["speed"], hold, start_ns)
            return holder["skill"]

        unit = ArmUnit(world, TRANSFER_ARM, skill, interpolate=True)
        start_tick = start_ns // world.dt_ns
        staged.build(TransferScene(world.client, unit.arm, part, PART_SIZE, GRIP_HEIGHT, params["speed"], start_tick,
                                   world.dt_s))
        judge = _Judge(unit, part, start_tick + round(params.get("t_strike_s", 0.0) / world.dt_s))
        twin = Twin(world, (unit,), masker=PassThrough(), sink=NullSink(), hooks=(staged, judge))
        ticks = twin.run_episode(RunInfo(f"transfer/{name}", world_seed, world.dt_ns, extra={"params": dict(params)}),
                                 round(MAX_EPISODE_S / world.dt_s))
        transfer = holder["skill"]
        window = transfer.window()
        shift, held = judge.verdict()
    if window is None:
        raise RuntimeError(f"transfer scenario {name}: the episode gave no window in {MAX_EPISODE_S} s")
    lp3 = "ok" if name == "normal" else outcome(shift, held)
    labels = {2: staged.label, 3: lp3, 5: staged.lp5_label}
    return Staged(window.astype(np.int64), labels, name, dict(params), transfer.detected_at is not None, ticks), shift, held


def _staged_name(planned: Planned, rng: np.random.Generator) -> str:
    names = sorted(planned.weights)
    p = np.array([planned.weights[n] for n in names], dtype=float)
    return names[int(rng.choice(len(names), p=p / p.sum()))]


def accepted(staged: Staged, planned: Planned) -> bool:
    """An episode as planned: a normal move not detected, a collision detected, with the planned
    class (where the part ended, for an LP3 outcome)."""
    if staged.scenario == "normal":
        return not staged.detected
    return staged.detected and staged.labels[planned.problem] == planned.label


def run(scenario: str, rng: np.random.Generator) -> Staged:
    """One instance of the family's scenario ``scenario`` (:data:`PLANNED`): draws the staged
    collision, its parameters and the world's seed from ``rng``, up to :data:`ATTEMPTS` times,
    until the episode gives the planned class; ``params["attempt"]`` says which draw was kept,
    ``params["target"]`` and ``params["direction"]`` what was staged. The returned scenario is
    ``scenario``."""
    planned = PLANNED[scenario]
    for attempt in range(ATTEMPTS):
        name = _staged_name(planned, rng)
        kind = transfer_scenario(name)
        params = kind.draw(rng, dict(planned.ranges))
        world_seed = int(rng.integers(2**31))
        staged, _, _ = run_episode(name, params, world_seed)
        if accepted(staged, planned):
            out = dict(staged.params, attempt=float(attempt))
            if kind.target:
                out.update(target=float(TARGETS.index(kind.target)), direction=float(DIRECTIONS.index(kind.direction)))
            return Staged(staged.window, staged.labels, scenario, out, staged.detected, staged.ticks)
    raise RuntimeError(f"transfer scenario {scenario}: no draw in {ATTEMPTS} gave the planned outcome")


FAMILY = Family(
    name="transfer",
    problems=(2, 3, 5),
    scenarios=tuple(PLANNED),
    mix={
        2: {"normal": 20, "front_col": 6, "back_col": 7, "left_col": 9, "right_col": 5},
        3: {"normal": 20, "slightly_moved": 9, "moved": 15, "lost": 3},
        5: {"normal": 20, "collision_in_part": 12, "collision_in_tool": 13},
    },
    run=run,
)
"""The transfer family: the real files' class counts (LP2 47, LP3 47, LP5's transfer share 45)."""
