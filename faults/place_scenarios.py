"""Place failures staged in the physics: the outcomes of an approach to an ungrasp position with
a held part (UCI LP4, and LP5's share of it).

Each scenario is registered by a stable name (:data:`SCENARIOS`) with its parameters drawn from
seeded distributions (:meth:`PlaceScenario.draw`, as :class:`faults.grasp_scenarios.GraspScenario`),
so that an instance is rebuilt from its parameters alone. It places bodies in the world when
built and acts as a Twin hook from the start of the motion; the arm's own detection rule
(:class:`robots.place_skill.MonitoredPlace`) opens the window. Every scenario carries its class
in both problems (:attr:`PlaceScenario.labels`):

- ``normal`` (LP4 ``normal``, LP5 ``normal``): nothing in the way.
- ``part_collision`` (``collision``, ``collision_in_part``): a free box strikes the held part
  from the side during the descent, and bounces off.
- ``tool_collision`` (``collision``, ``collision_in_tool``): the same box strikes the hand
  above the part.
- ``bottom_collision`` (``collision``, ``bottom_collision``): the part's bottom meets a small
  object on the place surface: a brittle one that breaks at a drawn force (a knock, axial, and
  the force falls back), or a hard low one met at the end of the motion (a step, held).
- ``obstruction`` (``obstruction``, ``bottom_obstruction``): a rigid object stands at the place
  position; the part's bottom lands on it and the arm keeps driving. The part slips up in the
  force-limited grip until its top seats against the palm, then the arm presses through it:
  Fz falls by a thousand counts and more, held, or until the object gives way.

Scenarios import neither ``cell`` nor a robot: they get the twin in their hooks and a
:class:`PlaceScene` when they are built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pybullet

from common.registry import Registry
from faults.grasp_scenarios import GraspScenario, LaunchedBody, Tool, UnknownScenario, registrar

__all__ = ["CLEARANCE", "PlaceScenario", "PlaceScene", "SCENARIOS", "UnknownScenario", "register_scenario", "scenario"]

SCENARIOS: Registry[type["PlaceScenario"]] = Registry("place scenario")
"""Registered place scenarios by name."""


register_scenario = registrar(SCENARIOS)
"""Class decorator: register a :class:`PlaceScenario` subclass under ``name``."""
scenario = SCENARIOS.lookup
"""The place scenario registered as ``name``; UnknownScenario listing the known ones otherwise."""


@dataclass(frozen=True)
class PlaceScene:
    """What a place scenario may use to stage itself.

    Attributes:
        client: the world's pybullet client.
        tool: the arm's tool (:class:`faults.grasp_scenarios.Tool`).
        part: body id of the held part.
        part_size: (3,) the part's extent (m).
        place: (3,) the place position: the centre of the part's footprint on the place
            surface, world frame (m).
        dt_s: the physics step (s).
    """

    client: Any
    tool: Tool
    part: int
    part_size: tuple[float, float, float]
    place: tuple[float, float, float]
    dt_s: float


class PlaceScenario(GraspScenario):
    """A staged outcome of one place approach (see :class:`faults.grasp_scenarios.GraspScenario`
    for :attr:`ranges`, :attr:`log_ranges`, :attr:`choices` and :meth:`draw`).

    Every instance draws ``speed`` (approach speed, m/s), ``lead_s`` (time from the start of the
    motion until the part's bottom reaches :meth:`contact_z`), ``rest_s`` (time the recording
    runs at rest before the motion), ``grip`` (each finger's force on the part, N) and
    ``seat_gap`` (between the part's top and the palm, m).
    """

    labels: ClassVar[dict[int, str]] = {}
    """Problem number -> class name as the UCI file spells it."""

    def __init__(self, params: dict[str, float]) -> None:
        missing = (set(self.ranges) | set(self.log_ranges) | set(self.choices)) - set(params)
        if missing:
            raise ValueError(f"place scenario {self.name!r}: missing parameters {sorted(missing)}")
        super().__init__(params)

    @property
    def label(self) -> str:
        """The LP4 class name of this outcome."""
        return self.labels[4]

    @property
    def rest_s(self) -> float:
        """Time the recording runs at rest before the motion starts (s)."""
        return self.params["rest_s"]

    def contact_z(self, place: tuple[float, float, float]) -> float:
        """Height (m) of the part's bottom when it meets what the scenario places (the place
        surface when nothing is in the way)."""
        return place[2]

    def build(self, scene: PlaceScene) -> None:  # type: ignore[override]
        self.scene = scene


CLEARANCE = 0.002
"""The part's bottom above the place surface at the ungrasp pose (m)."""
SAMPLE_S = 0.021
"""Time between two wrist readings of an LP window (s)."""
PALM_TO_TIPS = 0.047
"""Height of the hand's palm (its collision shape's lowest point) above the fingertips (m)."""
COMMON = {"speed": (0.04, 0.08), "grip": (15.0, 40.0), "seat_gap": (0.0, 0.006)}
"""Ranges every scenario draws: approach speed (m/s), grip force per finger (N), part-to-palm gap (m)."""
REST = {"rest_s": (0.04, 0.1)}
"""Recording at rest before the motion (s), for a window the detection rule opens: it feeds the
rule's baseline (3 readings, 63 ms; a shorter rest takes the motion's first readings into it)."""


@register_scenario("normal")
class Normal(PlaceScenario):
    """Nothing in the way: the approach runs to the ungrasp pose, the part's bottom ``clearance``
    above the surface. The window is the first readings: ``rest_s`` at rest (mostly 7-11
    samples, in a quarter of the windows 1-3, as in the real normal windows), then the motion."""

    labels = {4: "normal", 5: "normal"}
    ranges = {**COMMON, "lead_s": (0.3, 0.4)}
    choices = {"rest_samples": ((1.0, 2.0, 3.0, 7.0, 8.0, 9.0, 10.0),
                                (0.08, 0.09, 0.08, 0.2, 0.2, 0.18, 0.17))}

    @property
    def rest_s(self) -> float:
        return self.params["rest_samples"] * SAMPLE_S + 0.01

    def contact_z(self, place: tuple[float, float, float]) -> float:
        return place[2] + CLEARANCE


class Strike(LaunchedBody, PlaceScenario):
    """A floating rubbery box launched across the descent at the held part or the tool.

    Parameters (beside the common ones): ``t_strike_s`` (launch, s after the motion starts),
    ``mass`` (kg), ``size`` (edge, m), ``hit_speed`` (m/s), ``side`` (+1: it comes from +x, -1:
    from -x, across the fingers' closing direction), ``heading`` (rad about world z from that
    side), ``height`` (aim point above the part's bottom, or above the palm, m), ``gap`` (start
    distance from the target, m), ``stiffness`` (N/m) and ``damping`` (N·s/m) of its contact, ``friction``,
    ``restitution``. Its weight is cancelled so that it flies straight.
    """

    ranges = {
        **COMMON, **REST, "lead_s": (0.25, 0.35), "t_strike_s": (0.05, 0.15), "mass": (0.1, 0.8),
        "size": (0.015, 0.04), "hit_speed": (0.2, 0.7), "damping": (0.5, 5.0), "heading": (-0.6, 0.6),
        "gap": (0.003, 0.015), "friction": (0.05, 0.3), "restitution": (0.0, 0.5),
    }
    log_ranges = {"stiffness": (250.0, 4000.0)}
    """Contact stiffness (N/m), log-uniform: a soft body stays on the target for several samples
    (the real collisions last 1-7 samples of 21 ms)."""
    choices = {"side": ((1.0, -1.0), (0.5, 0.5))}

    def aim(self, d: np.ndarray) -> tuple[np.ndarray, float]:
        """The aim point (3,) and how far along ``d`` (m) the target's box reaches past it."""
        raise NotImplementedError

    def build(self, scene: PlaceScene) -> None:  # type: ignore[override]
        super().build(scene)
        self.arm_launch(scene.dt_s)

    def _launch(self) -> None:
        p, c = self.params, self.scene.client
        heading = p["heading"] + (0.0 if p["side"] > 0 else math.pi)
        d = np.array([math.cos(heading), math.sin(heading), 0.0])
        aim, reach = self.aim(d)
        start = aim + d * (reach + p["gap"] + p["size"] / 2)
        h = p["size"] / 2
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(h, h, h))
        self.body = c.createMultiBody(baseMass=p["mass"], baseCollisionShapeIndex=shape, basePosition=start.tolist())
        c.changeDynamics(self.body, -1, lateralFriction=p["friction"], restitution=p["restitution"],
                         contactStiffness=p["stiffness"], contactDamping=p["damping"])
        c.resetBaseVelocity(self.body, (-d * p["hit_speed"]).tolist(), (0.0, 0.0, 0.0))


def _reach(aim: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """How far (m) from ``aim`` along the horizontal ``d`` the box ``lo``..``hi`` extends."""
    return min(((hi[k] if d[k] > 0 else lo[k]) - aim[k]) / d[k] for k in (0, 1) if abs(d[k]) > 1e-9)


@register_scenario("part_collision")
class PartCollision(Strike):
    """A box strikes the held part's face between the fingers, ``height`` above its bottom (3-40
    mm of a 50 mm part) and ``offset`` m beside its centre along the fingers' closing direction:
    an off-centre blow twists the part, and the tool with it, about the tool's axis."""

    labels = {4: "collision", 5: "collision_in_part"}
    ranges = {**Strike.ranges, "height": (0.003, 0.04), "offset": (-0.02, 0.02)}

    def aim(self, d: np.ndarray) -> tuple[np.ndarray, float]:
        s, c = self.scene, self.scene.client
        lo, hi = (np.array(v) for v in c.getAABB(s.part))
        centre = (lo + hi) / 2
        aim = np.array([centre[0], centre[1] + self.params["offset"], lo[2] + self.params["height"]])
        return aim, _reach(aim, d, lo, hi)


@register_scenario("tool_collision")
class ToolCollision(Strike):
    """A box strikes the hand, on its centreline (between the fingers' roots, over the part),
    ``height`` above the palm, coming across the fingers' closing direction: a blow into the
    tool itself. (Lower down the part fills the space between the fingers and sticks out past
    them along x, so a blow there meets the part; a blow on a finger's outer face, along the
    closing direction, slides both fingers and the part against the force-limited finger motor.)"""

    labels = {4: "collision", 5: "collision_in_tool"}
    ranges = {**Strike.ranges, "height": (0.0, 0.03)}

    def aim(self, d: np.ndarray) -> tuple[np.ndarray, float]:
        s = self.scene
        lo, hi = s.tool.hand_bounds()
        fingers = s.tool.finger_positions()
        aim = (fingers[0] + fingers[1]) / 2
        aim[2] = s.tool.fingertip_height() + PALM_TO_TIPS + self.params["height"]
        return aim, _reach(aim, d, lo, hi)


@register_scenario("bottom_collision")
class BottomCollision(PlaceScenario):
    """The part's bottom meets a small object on the place surface, under its footprint, one of
    two ways (``form``, drawn):

    - 0, brittle (a chip, a thin shell), ``tall`` m high: the part lands on it and it breaks (is
      removed) once pressed with more than ``break_force`` N (log-uniform: from a crumb to a
      hard shell): a knock, and the force falls back;
    - 1, hard and low: its top ``overshoot`` m above the ungrasp pose's part bottom, so the part
      lands on it at the end of the motion and the arm presses it by that much: a step, held.

    Parameters: ``width`` (its square footprint, m), ``dx``, ``dy`` (its offset from the place
    position, m), ``stiffness`` (N/m) and ``damping`` (N·s/m) of its contact.
    """

    labels = {4: "collision", 5: "bottom_collision"}
    ranges = {
        **COMMON, **REST, "lead_s": (0.08, 0.2), "tall": (0.003, 0.015), "overshoot": (0.0005, 0.003),
        "width": (0.01, 0.03), "dx": (-0.018, 0.018), "dy": (-0.018, 0.018), "stiffness": (5e3, 5e4),
        "damping": (20.0, 200.0),
    }
    log_ranges = {"break_force": (6.0, 120.0)}
    choices = {"form": ((0.0, 1.0), (0.5, 0.5))}

    @property
    def height(self) -> float:
        """The object's height above the place surface (m)."""
        p = self.params
        return p["tall"] if p["form"] == 0.0 else CLEARANCE + p["overshoot"]

    def contact_z(self, place: tuple[float, float, float]) -> float:
        return place[2] + self.height

    def build(self, scene: PlaceScene) -> None:  # type: ignore[override]
        super().build(scene)
        p, c = self.params, scene.client
        x, y, z = scene.place
        h = self.height
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(p["width"] / 2, p["width"] / 2, h / 2))
        self.body: int | None = c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                                  basePosition=(x + p["dx"], y + p["dy"], z + h / 2))
        c.changeDynamics(self.body, -1, contactStiffness=p["stiffness"], contactDamping=p["damping"])
        self.brittle = p["form"] == 0.0

    def after_step(self, twin) -> None:
        if self.body is None or not self.brittle:
            return
        c = self.scene.client
        push = sum(cp[9] for cp in c.getContactPoints(self.scene.part, self.body))
        if push > self.params["break_force"]:
            c.removeBody(self.body)  # it breaks: nothing is left in the way
            self.body = None


@register_scenario("obstruction")
class Obstruction(PlaceScenario):
    """A rigid object at the place position, wider than the part, ``tall`` m above the surface
    and tilted (``tilt_x``, ``tilt_y`` rad), with ``friction``: the part lands on it and the arm
    drives on towards the ungrasp pose, ``tall`` below where the part met it. The part first
    slips up in the grip (the force held at what the fingers' friction gives, for ``seat_gap``
    of travel), then seats against the palm, and the arm presses through it until its joints'
    torque limits hold it (about 1,300-1,800 counts on the Panda). The approach is faster than
    the others' (0.1-0.18 m/s): the real windows' force rises by hundreds of counts a sample,
    which the arm's 4 Hz servo gives only at such speeds.

    ``form`` (drawn) 0: the object holds, and so does the press; 1: it gives way (a stack that
    collapses, a fixture that breaks; removed) once pressed with more than ``break_force`` N
    (sustained: over :attr:`LOAD_TIME_S`), and
    the wrist is back near rest: 12 of the 21 real obstructions end below 0.3 of their peak."""

    labels = {4: "obstruction", 5: "bottom_obstruction"}
    ranges = {
        **COMMON, **REST, "speed": (0.1, 0.18), "lead_s": (0.06, 0.15), "tall": (0.025, 0.05),
        "tilt_x": (-0.02, 0.02), "tilt_y": (-0.02, 0.02), "friction": (0.1, 0.5), "break_force": (150.0, 280.0),
    }
    choices = {"form": ((0.0, 1.0), (0.43, 0.57))}

    def contact_z(self, place: tuple[float, float, float]) -> float:
        return place[2] + self.params["tall"]

    def build(self, scene: PlaceScene) -> None:  # type: ignore[override]
        super().build(scene)
        p, c = self.params, scene.client
        x, y, z = scene.place
        tilt = c.getQuaternionFromEuler((p["tilt_x"], p["tilt_y"], 0.0))
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(0.05, 0.05, p["tall"] / 2))
        self.body: int | None = c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape,
                                                  basePosition=(x, y, z + p["tall"] / 2), baseOrientation=tilt)
        c.changeDynamics(self.body, -1, lateralFriction=p["friction"])
        self._load = 0.0
        """The press on the object, low-passed over LOAD_TIME_S (N)."""

    LOAD_TIME_S = 0.01
    """Time constant (s) of the load that breaks a giving object: a sustained press, not the
    one-step spike of the part seating against the palm."""

    def after_step(self, twin) -> None:
        if self.params["form"] == 0.0 or self.body is None:
            return
        c = self.scene.client
        push = sum(cp[9] for cp in c.getContactPoints(self.scene.part, self.body))
        self._load += (push - self._load) * self.scene.dt_s / self.LOAD_TIME_S
        if self._load > self.params["break_force"]:
            c.removeBody(self.body)  # it gives way: nothing is left in the way
            self.body = None
