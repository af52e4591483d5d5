"""Grasp failures staged in the physics: the four LP1 outcomes of an approach to a grasp.

Each scenario is registered by a stable name (:func:`register_scenario`) and has its parameters
drawn from seeded distributions (:meth:`GraspScenario.draw`: sizes, masses, positions, speeds,
stiffness, friction), so that any instance can be rebuilt from its parameters alone. A scenario
places bodies in the world when it is built (:meth:`GraspScenario.build`) and acts as a Twin
hook (``before_step`` / ``after_step``) at its chosen phase of the approach; the arm does not know
about it, and its own failure-detection rule (:class:`robots.grasp_skill.MonitoredApproach`) starts the
window, as on the real robot.

- ``normal``: nothing in the way; the window is the end of the approach.
- ``collision``: a free body (a box of drawn size, mass and friction) is launched at the hand or
  the fingers from the side, at a drawn time of the descent and a drawn speed; it strikes, and
  bounces off. Short lateral transient, torque large beside the force.
- ``front_collision``: a sprung post (a cap on a slide held by a progressive spring) stands
  under one finger, beside the part; the finger meets it during the descent and the arm keeps
  driving: an axial ramp that steepens, off-axis (Tx), peaking at the end of the window.
- ``obstruction``: the descent is blocked by something rigid and the arm keeps pressing: a plate
  on the part under both fingertips (Fz deepens at the pads' stiffness), the same plate brittle
  (it breaks at a drawn force: the force rises and falls back), or a tall object between the
  fingers that reaches the palm, held or brittle (a stiff contact: the force is hundreds of
  counts deep within the first sample; a brittle one peaks within a few samples and is gone).

Scenarios import neither ``cell`` nor a robot: they get the twin in their hooks and the
:class:`Scene` (the pybullet client, the arm's tool as a :class:`Tool`, and the part) when they
are built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, ClassVar, Protocol

import numpy as np
import pybullet

from common.registry import Registry, UnknownName

__all__ = [
    "GraspScenario",
    "LP1_LABELS",
    "SCENARIOS",
    "Scene",
    "LaunchedBody",
    "Tool",
    "UnknownScenario",
    "register_scenario",
    "registrar",
    "scenario",
    "tip_travel",
]

LP1_LABELS: dict[str, str] = {
    "normal": "normal",
    "collision": "collision",
    "front_collision": "fr_collision",
    "obstruction": "obstruction",
}
"""Scenario name -> class name as the UCI LP1 file spells it."""

SCENARIOS: Registry[type["GraspScenario"]] = Registry("grasp scenario")
"""Registered scenarios by name."""


UnknownScenario = UnknownName
"""A scenario name that is not registered."""


def registrar(registry: Registry) -> Callable[[str], Callable[[type], type]]:
    """The class decorator of a family's scenarios: ``@registrar(REGISTRY)(name)`` gives the
    class its ``name`` and registers it under it."""

    def register(name: str) -> Callable[[type], type]:
        def add(cls: type) -> type:
            cls.name = name
            return registry.add(name, cls)

        return add

    return register


register_scenario = registrar(SCENARIOS)
"""Class decorator: register a :class:`GraspScenario` subclass under ``name``."""
scenario = SCENARIOS.lookup
"""The scenario registered as ``name``; UnknownScenario listing the known ones otherwise."""


def tip_travel(t: float, speed: float, accel: float) -> float:
    """Distance (m) the tool covers in ``t`` s from rest, accelerating at ``accel`` up to ``speed``
    (the start of :func:`robots.cartesian_path.trapezoid` on a long line)."""
    ramp = speed / accel
    if t <= ramp:
        return 0.5 * accel * t * t
    return 0.5 * speed * ramp + speed * (t - ramp)


class Tool(Protocol):
    """What a scenario may ask of the arm's tool (the hand and its fingers), now, in the world
    frame: the arm provides it (``robots.arm.Arm``)."""

    def hand_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,), (3,): the lowest and highest corners of the bounding box of the hand and its
        fingers (m)."""

    def finger_positions(self) -> list[np.ndarray]:
        """(3,) position of each finger (its link frame's origin, m)."""

    def fingertip_height(self) -> float:
        """Height of the fingertips' lowest point (m; the tool pointing down)."""

    def contact_force(self, body: int) -> float:
        """Sum of the normal forces of the tool's arm on ``body``'s contacts (N)."""


@dataclass(frozen=True)
class Scene:
    """What a scenario may use to stage itself.

    Attributes:
        client: the world's pybullet client.
        tool: the arm's tool (:class:`Tool`).
        part: body id of the part being approached.
        part_top: (3,) centre of the part's top face, world frame (m).
        part_size: (3,) the part's extent (m).
        opening: the open gripper's width (m).
        speed: approach speed (m/s).
        accel: the arm's acceleration at the start of a move (m/s²).
        dt_s: the physics step (s).
    """

    client: Any
    tool: Tool
    part: int
    part_top: tuple[float, float, float]
    part_size: tuple[float, float, float]
    opening: float
    speed: float
    accel: float
    dt_s: float


class GraspScenario:
    """A staged outcome of one approach. Subclasses set :attr:`ranges` (uniform draws),
    :attr:`log_ranges` (log-uniform draws, for a quantity whose spread spans a decade),
    :attr:`choices` (discrete draws, name -> (values, probabilities)), and override
    :meth:`contact_z` and :meth:`build`, and the hooks if they act during the episode.

    Every instance draws ``speed`` (approach speed, m/s) and ``lead_s`` (time from the start of
    the motion until the fingertips reach :meth:`contact_z`), from which the episode places the
    arm's start.
    """

    name: ClassVar[str] = ""
    ranges: ClassVar[dict[str, tuple[float, float]]] = {}
    log_ranges: ClassVar[dict[str, tuple[float, float]]] = {}
    choices: ClassVar[dict[str, tuple[tuple[float, ...], tuple[float, ...]]]] = {}

    def __init__(self, params: dict[str, float]) -> None:
        missing = (set(self.ranges) | set(self.log_ranges) | set(self.choices)) - set(params)
        if missing:
            raise ValueError(f"grasp scenario {self.name!r}: missing parameters {sorted(missing)}")
        self.params = dict(params)
        self.scene: Scene | None = None

    @property
    def label(self) -> str:
        """The LP1 class name of this outcome."""
        return LP1_LABELS[self.name]

    @classmethod
    def draw(cls, rng: np.random.Generator) -> dict[str, float]:
        """Parameters drawn from this scenario's distributions, in a fixed order (sorted names)."""
        out: dict[str, float] = {}
        for key in sorted(cls.ranges):
            low, high = cls.ranges[key]
            out[key] = float(rng.uniform(low, high))
        for key in sorted(cls.log_ranges):
            low, high = cls.log_ranges[key]
            out[key] = float(math.exp(rng.uniform(math.log(low), math.log(high))))
        for key in sorted(cls.choices):
            values, p = cls.choices[key]
            out[key] = float(values[int(rng.choice(len(values), p=p))])
        return out

    def contact_z(self, part_top: tuple[float, float, float], opening: float = 0.0) -> float:
        """Height (m) of the fingertips, the gripper ``opening`` (m) wide over the part's centre,
        when they meet what the scenario places (the part's top when nothing is in the way)."""
        return part_top[2]

    def build(self, scene: Scene) -> None:
        """Place the scenario's bodies (before the first step)."""
        self.scene = scene

    def before_step(self, twin) -> None:
        pass

    def after_step(self, twin) -> None:
        pass


SPEED = (0.03, 0.07)
"""Approach speeds drawn (m/s)."""


@register_scenario("normal")
class Normal(GraspScenario):
    """Nothing in the way: the approach runs to the grasp depth. Its :meth:`contact_z` is where
    the fingertips end (about 3 cm below the part's top, the pads straddling it), so ``lead_s``
    is the whole motion."""

    ranges = {"speed": SPEED, "lead_s": (0.4, 0.5)}

    def contact_z(self, part_top: tuple[float, float, float], opening: float = 0.0) -> float:
        return part_top[2] - 0.03


class LaunchedBody:
    """A scenario that launches a free body (``_launch``) ``t_strike_s`` after its first step
    and lets it fly straight, its weight cancelled (parameters ``t_strike_s`` and ``mass``)."""

    params: dict[str, float]
    scene: Any

    def arm_launch(self, dt_s: float) -> None:
        """Count the steps to the launch from now (at the scenario's build)."""
        self.body: int | None = None
        self._launch_tick = round(self.params["t_strike_s"] / dt_s)
        self._ticks = 0

    def _launch(self) -> None:
        raise NotImplementedError

    def before_step(self, twin) -> None:
        self._ticks += 1
        if self.body is None and self._ticks >= self._launch_tick:
            self._launch()
        if self.body is not None:  # float: cancel the weight
            p, c = self.params, self.scene.client
            pos = c.getBasePositionAndOrientation(self.body)[0]
            c.applyExternalForce(self.body, -1, (0.0, 0.0, 9.81 * p["mass"]), pos, pybullet.WORLD_FRAME)


@register_scenario("collision")
class Collision(LaunchedBody, GraspScenario):
    """A box launched at the hand or the fingers from the side during the descent.

    Parameters: ``t_strike_s`` (launch, s after the motion starts), ``mass`` (kg), ``size`` (edge, m),
    ``hit_speed`` (m/s), ``side`` (+1: it comes from +x, -1: from -x, across the fingers' closing
    direction) and ``heading`` (rad about world z from that side; a strike along the closing
    direction would only push a finger back against its force-limited motor, which a real
    gripper's non-backdrivable fingers do not allow), ``height`` (aim point
    above the fingertips, on the finger on the side it comes from, m: low on the fingers, the
    longest lever the hand offers),
    ``gap`` (start distance from the hand's bounding box, m), ``stiffness`` (N/m) and ``damping``
    (N·s/m) of its contact (a rubbery body: the impact lasts tens of milliseconds, as the
    sensor's 21 ms samples saw), ``friction``, ``restitution``. The box floats (its weight is
    cancelled) so that it flies straight.
    """

    ranges = {
        "speed": SPEED, "lead_s": (0.1, 0.2), "t_strike_s": (0.07, 0.15), "mass": (0.1, 0.8),
        "size": (0.015, 0.04), "hit_speed": (0.2, 0.7), "stiffness": (1000.0, 6000.0), "damping": (0.5, 5.0), "heading": (-0.6, 0.6),
        "height": (0.003, 0.02), "gap": (0.003, 0.015), "friction": (0.05, 0.3), "restitution": (0.0, 0.5),
    }
    choices = {"side": ((1.0, -1.0), (0.5, 0.5))}

    def build(self, scene: Scene) -> None:
        super().build(scene)
        self.arm_launch(scene.dt_s)

    def _launch(self) -> None:
        p, s = self.params, self.scene
        c, tool = s.client, s.tool
        lo, hi = tool.hand_bounds()
        heading = p["heading"] + (0.0 if p["side"] > 0 else math.pi)
        d = np.array([math.cos(heading), math.sin(heading), 0.0])
        fingers = tool.finger_positions()
        tips = tool.fingertip_height()
        aim = max(fingers, key=lambda f: float(f @ d))
        aim[2] = tips + p["height"]
        # from the aim point out of the hand's bounding box along d, plus the gap and half the body
        reach = min(((hi[k] if d[k] > 0 else lo[k]) - aim[k]) / d[k] for k in (0, 1) if abs(d[k]) > 1e-9)
        start = aim + d * (reach + p["gap"] + p["size"] / 2)
        h = p["size"] / 2
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(h, h, h))
        self.body = c.createMultiBody(baseMass=p["mass"], baseCollisionShapeIndex=shape, basePosition=start.tolist())
        c.changeDynamics(self.body, -1, lateralFriction=p["friction"], restitution=p["restitution"],
                         contactStiffness=p["stiffness"], contactDamping=p["damping"])
        c.resetBaseVelocity(self.body, (-d * p["hit_speed"]).tolist(), (0.0, 0.0, 0.0))


@register_scenario("front_collision")
class FrontCollision(GraspScenario):
    """A sprung post under one finger, beside the part: the finger meets it and the arm drives on.

    The post's cap rides on a vertical slide held up by a progressive spring (a rubber buffer or
    a spring-loaded locating pin): pushed down by ``d`` m it pushes back with
    ``stiffness * d * (1 + (d / stiffening) ** 2)`` N plus ``damping`` times its speed, so the
    force ramps up slowly when the finger meets it and steepens as the arm drives on, as the
    real front collisions' ramps do.

    Parameters: ``side`` (+1 / -1: which finger), ``width`` (cap footprint edge, m: wide enough
    that the finger does not slip off it), ``dx`` (cap offset along world x from the finger, m),
    ``dz`` (cap top above the part top, m: high enough that the arm is still driving down through
    the whole window), ``stiffness`` (N/m, at first touch), ``stiffening`` (m: the compression at
    which the spring is four times as stiff), ``damping`` (N·s/m), ``friction``.
    The stiffness is drawn log-uniformly over 150-1200 N/m: posts from a soft buffer to a firm pin.
    """

    ranges = {
        "speed": SPEED, "lead_s": (0.08, 0.2), "width": (0.03, 0.045), "dx": (-0.006, 0.006),
        "dz": (0.02, 0.04), "stiffening": (0.015, 0.05), "damping": (2.0, 10.0), "friction": (0.2, 0.6),
    }
    log_ranges = {"stiffness": (150.0, 1200.0)}
    choices = {"side": ((-1.0, 1.0), (0.85, 0.15))}
    """Which finger meets the post: -1 mostly, the side whose contact reads Tx < 0 as in most of
    the real front collisions."""

    CAP = 0.01
    """Height of the post's cap (m): the body on the slide, the finger's only contact."""
    CAP_MASS = 0.05
    """Mass of the cap (kg); the slide's force carries its weight besides the spring's push."""

    def contact_z(self, part_top: tuple[float, float, float], opening: float = 0.0) -> float:
        return part_top[2] + self.params["dz"]

    def build(self, scene: Scene) -> None:
        super().build(scene)
        p, c = self.params, scene.client
        x, y, top = scene.part_top[0], scene.part_top[1], self.contact_z(scene.part_top, scene.opening)
        # under the finger, its inner edge clear of the part so that it can be pushed down past it
        cy = y + p["side"] * (max(scene.opening / 2 + 0.002, scene.part_size[1] / 2 + 0.002 + p["width"] / 2))
        cap = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(p["width"] / 2, p["width"] / 2, self.CAP / 2))
        # a static base (no shape) with the cap on a prismatic joint along world z
        self.body = c.createMultiBody(
            baseMass=0.0, baseCollisionShapeIndex=-1, basePosition=(x + p["dx"], cy, top - self.CAP / 2),
            linkMasses=[self.CAP_MASS], linkCollisionShapeIndices=[cap], linkVisualShapeIndices=[-1],
            linkPositions=[(0.0, 0.0, 0.0)], linkOrientations=[(0.0, 0.0, 0.0, 1.0)],
            linkInertialFramePositions=[(0.0, 0.0, 0.0)], linkInertialFrameOrientations=[(0.0, 0.0, 0.0, 1.0)],
            linkParentIndices=[0], linkJointTypes=[pybullet.JOINT_PRISMATIC], linkJointAxis=[(0.0, 0.0, 1.0)])
        # until the approach moves, a position motor holds the cap at the top of its slide; from
        # the first step of the approach on, the spring (before_step) acts on a free slide
        c.setJointMotorControl2(self.body, 0, pybullet.POSITION_CONTROL, targetPosition=0.0,
                                force=2 * 9.81 * self.CAP_MASS)
        c.changeDynamics(self.body, 0, lateralFriction=p["friction"], linearDamping=0.0)
        self._sprung = False

    def before_step(self, twin) -> None:
        p, c = self.params, self.scene.client
        if not self._sprung:
            c.setJointMotorControl2(self.body, 0, pybullet.VELOCITY_CONTROL, force=0.0)
            self._sprung = True
        q, v = c.getJointState(self.body, 0)[:2]
        d = max(0.0, -q)  # compression (m)
        push = p["stiffness"] * d * (1.0 + (d / p["stiffening"]) ** 2) - p["damping"] * v
        c.setJointMotorControl2(self.body, 0, pybullet.TORQUE_CONTROL, force=push + 9.81 * self.CAP_MASS)


def _tilt_matrix(tilt_x: float, tilt_y: float) -> np.ndarray:
    """The rotation of a body tilted ``tilt_x`` about world x, then ``tilt_y`` about world y
    (pybullet's Euler order, no yaw)."""
    cx, sx, cy, sy = math.cos(tilt_x), math.sin(tilt_x), math.cos(tilt_y), math.sin(tilt_y)
    about_x = np.array([[1.0, 0.0, 0.0], [0.0, cx, -sx], [0.0, sx, cx]])
    about_y = np.array([[cy, 0.0, sy], [0.0, 1.0, 0.0], [-sy, 0.0, cy]])
    return about_y @ about_x


@register_scenario("obstruction")
class Obstruction(GraspScenario):
    """The descent blocked by something rigid while the arm keeps pressing, one of four ways
    (``form``, drawn):

    - 0, a plate: a rigid plate (a foreign object, a part seated wrong) lies on the part, wider
      than the open gripper; both fingertips land on it, the force deepening at the pads'
      stiffness;
    - 1, a brittle plate: the same, breaking (removed) once the fingers push it with more than
      ``break_force`` N: the force rises and falls back;
    - 2, a tall object: something standing on the part between the open fingers, ``tall`` m high,
      reaches the palm of the hand. The palm has no compliant pad, so the contact is as stiff as
      the object (``stiffness``, 30-150 kN/m, and ``damping``): the arm's motors drive the hand
      into it at the approach speed, the force rises by hundreds of counts within the first
      sample and is held at what the arm's joints give;
    - 3, a brittle tall object: the same, breaking (removed) once the palm pushes it with more
      than ``break_force`` N: deep at once, a peak within a few samples, then nothing.

    Whatever is in the way is tilted (``tilt_x``, ``tilt_y``: rad about world x and y), as a
    plate resting on a chip or a leaning object is, so that its face pushes the tool sideways
    one way or the other, and its ``friction`` is low: the tool slides on it rather than
    holding the sideways pull of the arm's own deflection under the push.

    Parameters: ``thickness`` (plate, m), ``length`` (along the fingers' closing direction, m;
    a plate is wider than the opening), ``depth`` (across it, m; also a tall object's footprint),
    ``dx``, ``dy`` (offset from the part's centre, m), ``tilt_x``, ``tilt_y`` (rad),
    ``friction``, ``break_force`` (N), ``tall`` (m), ``stiffness`` (N/m) and ``damping``
    (N·s/m) of a tall object's contact (a plate meets the fingers' pads, whose own contact
    parameters set its contact).
    """

    ranges = {
        "speed": (0.045, 0.09), "lead_s": (0.07, 0.15), "thickness": (0.004, 0.02), "length": (0.1, 0.14),
        "depth": (0.02, 0.035), "dx": (-0.01, 0.01), "dy": (-0.012, 0.012), "tilt_x": (-0.15, 0.15),
        "tilt_y": (-0.15, 0.15), "friction": (0.02, 0.2), "break_force": (90.0, 250.0), "tall": (0.04, 0.065),
        "stiffness": (3e4, 1.5e5), "damping": (500.0, 2000.0),
    }
    choices = {"form": ((0.0, 1.0, 2.0, 3.0), (0.16, 0.06, 0.12, 0.66))}
    """Plates (a ramp at the pads' stiffness, peaking late) in 35 %, tall objects (deep from the
    first sample) in 65 %, most of them brittle: about the real mix of windows that ramp up
    and windows that start deep and peak early."""

    PALM_TO_TIPS = 0.047
    """Height of the hand's palm (its collision shape's lowest point) above the fingertips (m)."""

    @property
    def tall_form(self) -> bool:
        """A tall object reaching the palm (forms 2 and 3), not a plate under the fingertips."""
        return self.params["form"] >= 2.0

    def contact_z(self, part_top: tuple[float, float, float], opening: float = 0.0) -> float:
        """Where the tool first meets the tilted body: a tall object's highest top corner under
        the palm (wider than the object); a plate's top face under either fingertip, the
        fingers ``opening`` apart along y over the part's centre (a tilt of 0.15 rad lifts the
        face under one finger by several millimetres, more than the shortest leads)."""
        p = self.params
        x, y, z = part_top
        rot = _tilt_matrix(p["tilt_x"], p["tilt_y"])
        if self.tall_form:
            half = np.array([p["depth"] / 2, p["depth"] / 2, p["tall"] / 2])
            corners = np.array([[sx, sy, 1.0] for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)]) * half
            return z + p["tall"] / 2 + float((corners @ rot.T)[:, 2].max()) - self.PALM_TO_TIPS
        centre = np.array([x + p["dx"], y + p["dy"], z + p["thickness"] / 2])
        normal = rot[:, 2]
        face = centre + normal * p["thickness"] / 2  # the top face's centre
        return max(float(face[2] - (normal[0] * (x - face[0]) + normal[1] * (fy - face[1])) / normal[2])
                   for fy in (y - opening / 2, y + opening / 2))

    def build(self, scene: Scene) -> None:
        super().build(scene)
        p, c = self.params, scene.client
        x, y, z = scene.part_top
        if self.tall_form:
            half = (p["depth"] / 2, p["depth"] / 2, p["tall"] / 2)
            centre = (x + p["dx"], y + p["dy"] * 0.5, z + p["tall"] / 2)
        else:
            half = (p["depth"] / 2 + 0.015, p["length"] / 2, p["thickness"] / 2)
            centre = (x + p["dx"], y + p["dy"], z + p["thickness"] / 2)
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
        tilt = c.getQuaternionFromEuler((p["tilt_x"], p["tilt_y"], 0.0))
        self.brittle = p["form"] in (1.0, 3.0)
        self.body: int | None = c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=shape, basePosition=centre,
                                                  baseOrientation=tilt)
        c.changeDynamics(self.body, -1, lateralFriction=p["friction"])
        if self.tall_form:  # the palm has no pad: the object's own stiffness sets the contact
            c.changeDynamics(self.body, -1, contactStiffness=p["stiffness"], contactDamping=p["damping"])

    def after_step(self, twin) -> None:
        if not self.brittle or self.body is None:
            return
        c = self.scene.client
        push = self.scene.tool.contact_force(self.body)
        if push > self.params["break_force"]:
            c.removeBody(self.body)  # it breaks: nothing is left in the way
            self.body = None
