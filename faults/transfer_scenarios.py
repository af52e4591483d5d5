"""Transfer failures staged in the physics: collisions of a held part, or of the tool holding
it, from the front, back, left or right, and where the part ends up (UCI LP2, LP3, LP5).

Each scenario is registered by a stable name (:data:`TRANSFER_SCENARIOS`: ``normal`` and one
``{target}_{direction}`` per target ``part``, ``tool`` and direction ``front``, ``back``,
``left``, ``right``), draws its parameters from seeded ranges (:meth:`TransferScenario.draw`),
and is rebuilt from its parameters alone. A collision is a floating rubbery box launched, in
the moving tool's frame, at the held part (below the pads) or at the tool (the fingers and the
hand above the part) from the side its direction names, at a drawn time of the move; it
strikes and bounces off. The arm does not know about it: the wrist sensor reads the blow, and
the real robot's detection rule opens the window. The grip is friction alone (two
force-limited fingers), so a blow that pushes the part harder than the pads hold it makes the
part slide or turn in the grip, or knocks it out.

Directions are the sensor's (``panda_hand``: x along world x, y against world y): the tool
moves along +x; a ``front`` collision pushes the tool back (-x, Fx < 0), a ``back`` one
forward (+x), a ``left`` one towards +y (Fy > 0, Tx < 0: the real left collisions' first
sample), a ``right`` one towards -y (Fy < 0, Tx > 0).

Where the part ends up (:func:`outcome`, the LP3 label) is judged at the end of the window from
the part's pose in the tool frame against its pose just before the blow (the launch): by the
largest displacement of its eight corners, ``ok`` under :data:`SLIGHT_MM`, ``slightly_moved``
up to :data:`MOVED_MM`, ``moved`` up to :data:`LOST_MM`, ``lost`` beyond or when no finger
touches it any more.

Scenarios import neither ``cell`` nor a robot: they get the twin in their hooks and the
:class:`TransferScene` when they are built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import pybullet

from common.registry import Registry
from faults.grasp_scenarios import GraspScenario, Tool

__all__ = [
    "DIRECTIONS",
    "LP2_LABELS",
    "LP5_LABELS",
    "LOST_MM",
    "MOVED_MM",
    "SLIGHT_MM",
    "TARGETS",
    "TRANSFER_SCENARIOS",
    "Normal",
    "Strike",
    "TransferScenario",
    "TransferScene",
    "corner_shift_mm",
    "outcome",
    "strike_name",
    "transfer_scenario",
]

DIRECTIONS = ("front", "back", "left", "right")
"""Where a collision comes from, in the sensor frame (the tool moving along +x)."""
TARGETS = ("part", "tool")
"""What a collision strikes: the held part, or the tool (fingers and hand) holding it."""
PUSH: dict[str, tuple[float, float]] = {"front": (-1.0, 0.0), "back": (1.0, 0.0), "left": (0.0, -1.0), "right": (0.0, 1.0)}
"""Direction -> the world (x, y) direction a collision pushes the tool (sensor y is world -y)."""
LP2_LABELS: dict[str, str] = {d: f"{d}_col" for d in DIRECTIONS}
"""Direction -> LP2 class."""
LP5_LABELS: dict[str, str] = {"part": "collision_in_part", "tool": "collision_in_tool"}
"""Target -> LP5 class."""

SLIGHT_MM = 1.0
"""A part whose corners moved less than this in the grip (mm) is where it was (``ok``; a
normal move's part moves 0.1-0.2 mm)."""
MOVED_MM = 6.0
"""...up to this, ``slightly_moved``; beyond, ``moved`` (mm)..."""
LOST_MM = 40.0
"""...and beyond this, or touching no finger, ``lost`` (mm): the 20 cm part has slid or turned
out of the grip, the pads holding its end if anything."""

TRANSFER_SCENARIOS: Registry[type["TransferScenario"]] = Registry("transfer scenario")
"""Registered transfer scenarios by name."""


transfer_scenario = TRANSFER_SCENARIOS.lookup
"""The scenario registered as ``name``; KeyError (:class:`common.registry.UnknownName`) listing the known ones otherwise."""


def strike_name(target: str, direction: str) -> str:
    """The registered name of a collision on ``target`` from ``direction``."""
    return f"{target}_{direction}"


def corner_shift_mm(size: tuple[float, float, float], before: tuple[np.ndarray, np.ndarray],
                    after: tuple[np.ndarray, np.ndarray]) -> float:
    """Largest displacement (mm) of the eight corners of a box of extent ``size`` between two
    poses (position (3,), quaternion (4,) x y z w) in the same frame."""
    half = np.asarray(size) / 2
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half

    def place(pose: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
        rot = np.array(pybullet.getMatrixFromQuaternion(pose[1])).reshape(3, 3)
        return corners @ rot.T + pose[0]

    return float(np.linalg.norm(place(after) - place(before), axis=1).max() * 1000)


def outcome(shift_mm: float, held: bool) -> str:
    """The LP3 class of where the part ended: ``lost`` unless ``held``, else by ``shift_mm``."""
    if not held or shift_mm >= LOST_MM:
        return "lost"
    if shift_mm < SLIGHT_MM:
        return "ok"
    return "slightly_moved" if shift_mm < MOVED_MM else "moved"


@dataclass(frozen=True)
class TransferScene:
    """What a transfer scenario may use to stage itself.

    Attributes:
        client: the world's pybullet client.
        tool: the arm's tool (:class:`faults.grasp_scenarios.Tool`).
        part: body id of the held part.
        part_size: (3,) its extent (m).
        grip_height: how far below the part's top face the tool point is (m).
        speed: the move's cruise speed (m/s), along world +x.
        start_tick: the world tick at which the move starts.
        dt_s: the physics step (s).
    """

    client: Any
    tool: Tool
    part: int
    part_size: tuple[float, float, float]
    grip_height: float
    speed: float
    start_tick: int
    dt_s: float


class TransferScenario(GraspScenario):
    """A staged outcome of one transfer. Parameters are drawn as for the grasp scenarios
    (:meth:`GraspScenario.draw`: ``ranges``, ``log_ranges``, ``choices``). Every instance draws
    ``speed`` (cruise speed, m/s); the episode builds the move from it."""

    target: ClassVar[str] = ""
    direction: ClassVar[str] = ""

    @classmethod
    def draw(cls, rng: np.random.Generator, ranges: dict[str, tuple[float, float]] | None = None) -> dict[str, float]:
        """Parameters drawn from this scenario's distributions (:meth:`GraspScenario.draw`), with
        ``ranges`` replacing the uniform ranges of the parameters it names."""
        out = super().draw(rng)
        if ranges:
            for key in sorted(ranges):  # drawn after the others: the same order for every draw
                if key not in cls.ranges:
                    raise ValueError(f"transfer scenario {cls.name!r} has no parameter {key!r}")
                out[key] = float(rng.uniform(*ranges[key]))
        return out

    @property
    def label(self) -> str:
        """The LP2 class of this scenario."""
        return LP2_LABELS.get(self.direction, "normal")

    @property
    def lp5_label(self) -> str:
        """The LP5 class of this scenario."""
        return LP5_LABELS.get(self.target, "normal")

    def build(self, scene: TransferScene) -> None:  # type: ignore[override]
        """Give the part its drawn friction and place the scenario's bodies (before the first step)."""
        self.scene = scene
        scene.client.changeDynamics(scene.part, -1, lateralFriction=self.params["part_friction"])


SPEED = (0.06, 0.15)
"""Cruise speeds of a transfer (m/s)."""
PART_FRICTION = (0.4, 0.6)
"""Friction coefficient of the held part's faces (with the fingers' 1.0, the grip's): the two
25 N fingers hold 20-30 N against the part's 3.5 N weight."""


@TRANSFER_SCENARIOS.register("normal")
class Normal(TransferScenario):
    """Nothing in the way: the move runs to its end; ``travel_s`` is its cruise time,
    ``part_friction`` the held part's friction."""

    name = "normal"
    ranges = {"speed": SPEED, "travel_s": (0.35, 0.45), "part_friction": PART_FRICTION}


class Strike(TransferScenario):
    """A floating rubbery box launched at the part or the tool during the move.

    Parameters: ``part_friction`` (the held part's), ``t_strike_s`` (launch, s after the move starts), ``mass`` (kg), ``size`` (edge,
    m), ``hit_speed`` (m/s, relative to the moving part), ``heading`` (rad about world z from
    the direction it comes from), ``height`` (aim point: on the part, this far below the tool
    point; on the tool, this far above it, m), ``gap`` (start distance from the bounding box of
    the tool and the part, m), ``stiffness`` (N/m) and ``damping`` (N·s/m) of its contact (the
    impact lasts tens of milliseconds), ``friction``, ``restitution``. Its weight is cancelled
    so that it flies straight.
    """

    ranges = {
        "speed": SPEED, "part_friction": PART_FRICTION, "t_strike_s": (0.08, 0.2), "mass": (0.2, 1.0), "size": (0.02, 0.04),
        "hit_speed": (0.3, 1.2), "heading": (-0.3, 0.3), "gap": (0.002, 0.01),
        "stiffness": (2000.0, 8000.0), "damping": (2.0, 10.0), "friction": (0.1, 0.5), "restitution": (0.0, 0.4),
    }
    heights: ClassVar[dict[str, tuple[float, float]]] = {"part": (0.11, 0.155), "tool": (0.005, 0.03)}
    """Aim heights by target (m): low on the part (its lower half, 0.21-0.26 m below the sensor),
    or on the fingers' outer faces."""
    headings: ClassVar[dict[str, tuple[float, float]]] = {"right": (-0.75, 0.0)}
    """Heading ranges by direction where the real windows' first samples lean (rad; otherwise
    ``ranges["heading"]``): the real right collisions push the tool back as well as sideways
    (first sample Fx +62 beside Fy -130 counts, a median 25 degrees), so theirs come from behind
    the right side."""

    def __init__(self, params: dict[str, float]) -> None:
        super().__init__(params)
        self.body: int | None = None
        self._launched = False

    @classmethod
    def draw(cls, rng: np.random.Generator, ranges: dict[str, tuple[float, float]] | None = None) -> dict[str, float]:
        out = super().draw(rng, ranges)
        low, high = cls.heights[cls.target]
        out["height"] = float(rng.uniform(low, high))
        if cls.direction in cls.headings:
            out["heading"] = float(rng.uniform(*cls.headings[cls.direction]))
        return out

    def before_step(self, twin) -> None:
        s = self.scene
        if not self._launched and twin.world.tick >= s.start_tick + round(self.params["t_strike_s"] / s.dt_s):
            self._launch()
        if self.body is not None:  # float: cancel the weight
            pos = s.client.getBasePositionAndOrientation(self.body)[0]
            s.client.applyExternalForce(self.body, -1, (0.0, 0.0, 9.81 * self.params["mass"]), pos, pybullet.WORLD_FRAME)

    def _launch(self) -> None:
        p, s = self.params, self.scene
        c = s.client
        self._launched = True
        push = PUSH[self.direction]
        heading = math.atan2(push[1], push[0]) + p["heading"]
        d = np.array([math.cos(heading), math.sin(heading), 0.0])  # the body's flight direction
        lo, hi = s.tool.hand_bounds()
        plo, phi = (np.array(v) for v in c.getAABB(s.part))
        lo, hi = np.minimum(lo, plo), np.maximum(hi, phi)
        centre = np.array(c.getBasePositionAndOrientation(s.part)[0])
        tool_z = centre[2] + s.part_size[2] / 2 - s.grip_height
        aim = centre.copy()
        aim[2] = tool_z - p["height"] if self.target == "part" else tool_z + p["height"]
        # back from the aim point against d, out of the bounding box, plus the gap and half the body
        reach = min(((lo[k] if d[k] > 0 else hi[k]) - aim[k]) / -d[k] for k in (0, 1) if abs(d[k]) > 1e-9)
        start = aim - d * (reach + p["gap"] + p["size"] / 2)
        h = p["size"] / 2
        shape = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(h, h, h))
        self.body = c.createMultiBody(baseMass=p["mass"], baseCollisionShapeIndex=shape, basePosition=start.tolist())
        c.changeDynamics(self.body, -1, lateralFriction=p["friction"], restitution=p["restitution"],
                         contactStiffness=p["stiffness"], contactDamping=p["damping"])
        velocity = d * p["hit_speed"] + np.array(c.getBaseVelocity(s.part)[0])  # in the moving part's frame
        c.resetBaseVelocity(self.body, velocity.tolist(), (0.0, 0.0, 0.0))


def _register_strike(target: str, direction: str) -> type[Strike]:
    name = strike_name(target, direction)
    cls = type(f"Strike_{name}", (Strike,), {
        "name": name, "target": target, "direction": direction,
        "__doc__": f"A collision on the {target} from the {direction} (see :class:`Strike`).",
    })
    return TRANSFER_SCENARIOS.register(name)(cls)


STRIKES: dict[str, type[Strike]] = {strike_name(t, d): _register_strike(t, d) for t in TARGETS for d in DIRECTIONS}
"""The eight collisions by name."""
