"""The pose probe: the cell's bodies and the robots' frames, sent through the sink for the log.

A :class:`PoseProbe` is a hook. Before the first step it describes the scene once, as a
mission event of kind :data:`logs.topics.SCENE_KIND`: the frames it will report, the bodies
drawn in them (table, parts, arena walls, obstacles, the AGV, the arm's links), the AGV's
desired path and its IR ring. Then, every ``every``-th step and at the step where every unit
has finished, it writes the poses of those frames to the sink on
:data:`logs.topics.POSES` as one (n, 7) array: x y z (m) and the quaternion qx qy qz qw, world
frame, in the order the scene event lists them. A fixed base (the table, the walls, static obstacles,
the arm's base) is drawn in the world frame and has no frame of its own; a mobile body (a part,
an obstacle with mass, the AGV) has one frame, its links (wheels) not drawn; an arm has a frame
per link.

Boxes, spheres, cylinders and capsules are drawn as such; a mesh (the Panda's links) is drawn
from its own file, named by :func:`logs.meshes.mesh_name` (the log embeds it once, as a model).
The IR ring is described by where each sensor sits and looks in the AGV's frame and by the
calibration that turns a reading back into a distance, so that the log can draw each sensor's
ray at every reading (:mod:`logs.scene`).

The probe only reads the world.
"""

from __future__ import annotations

import math

import numpy as np

from cell.twin import Twin
from common.events import Event
from common.streams import MISSION_EVENTS
from logs.meshes import mesh_name
from logs.topics import POSES, SCENE_KIND, WORLD_FRAME
from robots.trajectories import unicycle_poses

__all__ = ["DEFAULT_RATE_HZ", "PoseProbe", "desired_path", "ir_ring", "shape_file"]

DEFAULT_RATE_HZ = 20.0
"""Pose samples per second of simulated time, by default."""

_SHAPES = {2: "sphere", 3: "cube", 4: "cylinder", 5: "model", 7: "cylinder"}
"""pybullet geometry type -> what the scene draws (5: a mesh, drawn from its file)."""
_OTHER_SIZE = 0.02
"""Edge of the cube that stands for a shape of another kind (a plane, a heightfield) (m)."""


class PoseProbe:
    """Describes the scene once and writes frame poses every ``every`` physics steps.

    Args:
        every: steps between samples (``round(rate_hz * dt)`` for a rate, see :meth:`at_rate`).
        source: the name the scene event is recorded under.
    """

    def __init__(self, every: int, source: str = "poses") -> None:
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.every = every
        self.source = source
        self.frames: list[str] = []
        self._reads: list = []
        self._started = False
        self._ended = False

    @classmethod
    def at_rate(cls, dt_ns: int, rate_hz: float = DEFAULT_RATE_HZ) -> "PoseProbe":
        """A probe sampling at about ``rate_hz`` for a physics step of ``dt_ns``."""
        return cls(max(1, round(1e9 / (rate_hz * dt_ns))))

    def before_step(self, twin: Twin) -> None:
        if not self._started:
            self._started = True
            twin.emit(Event(MISSION_EVENTS, twin.world.t_ns, SCENE_KIND, self.source, self._describe(twin)))
            self._write(twin)

    def after_step(self, twin: Twin) -> None:
        if twin.world.tick % self.every == 0 or (not self._ended and twin.done):
            self._write(twin)  # and at the step every unit finished: the poses the run ends with
        self._ended = self._ended or twin.done

    def _write(self, twin: Twin) -> None:
        if self._reads:
            poses = np.array([row for read in self._reads for row in read()], dtype=float)
            twin.sink.write(POSES, twin.world.t_ns, poses)

    def _describe(self, twin: Twin) -> dict:
        """The scene: frames (with a reader for each body's), bodies, the AGV's desired path and its IR ring."""
        c = twin.world.client
        layout = twin.world.layout
        bodies: list[tuple[str, int]] = [("table", layout.table)]
        bodies += [(f"parts/{name}", body) for name, body in layout.parts.items()]
        bodies += [(f"walls/{i}", body) for i, body in enumerate(layout.walls)]
        bodies += [(f"obstacles/{name}", body) for name, body in layout.obstacles.items()]
        paths, rings = [], []
        for unit in twin.units:
            robot = getattr(unit, "arm", None) or getattr(unit, "robot", None)
            body = getattr(robot, "body", None)
            if body is not None:
                bodies.append((unit.name, body))
            if hasattr(unit, "runner") or hasattr(unit, "tracker"):
                paths.append(desired_path(unit))
            if getattr(unit, "ir", None) is not None:
                rings.append(ir_ring(unit.name, unit.ir))
        entities = []
        for name, body in bodies:
            entities += self._body(c, name, body)
        return {
            "frames": list(self.frames),
            "parent": WORLD_FRAME,
            "entities": entities,
            "agv_desired_path": paths[0] if paths else [],
            "ir_ring": rings[0] if rings else None,
        }

    def _body(self, c, name: str, body: int) -> list[dict]:
        """Entities of one body; registers a frame (and its reader) for each part that can move."""
        fixed_base = c.getDynamicsInfo(body, -1)[0] == 0.0  # pybullet gives a fixed base zero mass
        mobile = not fixed_base
        by_link: dict[int, list[dict]] = {}
        for shape_data in c.getVisualShapeData(body):
            link, geom, dims, pos, orn, rgba = (shape_data[i] for i in (1, 2, 3, 5, 6, 7))
            if geom == 5 and not shape_file(shape_data):
                geom = -1  # a mesh made from vertices in memory has no file to draw it from
            kind = _SHAPES.get(geom, "cube")
            shape = {"type": kind, "pose": [*pos, *orn], "color": list(rgba)}
            if geom == 3:
                shape["size"] = list(dims)
            elif geom in (4, 7):
                shape["size"] = [2 * dims[1], 2 * dims[1], dims[0]]
            elif geom == 2:
                shape["size"] = [2 * dims[0]] * 3
            elif geom == 5:
                shape["mesh"], shape["scale"] = mesh_name(shape_file(shape_data)), list(dims)
            else:
                shape["size"] = [_OTHER_SIZE] * 3
            by_link.setdefault(link, []).append(shape)
        out = []
        base_shapes = by_link.pop(-1, [])
        if mobile:
            self.frames.append(name)
            get_base = c.getBasePositionAndOrientation
            self._reads.append(lambda: [(*p, *o) for p, o in (get_base(body),)])
            if base_shapes:
                out.append({"id": name, "frame": name, "shapes": base_shapes})
            return out  # a mobile robot's links (wheels) are not drawn
        pos, orn = c.getBasePositionAndOrientation(body)
        shapes = [{**s, "pose": _compose(pos, orn, s["pose"])} for s in base_shapes]
        if shapes:
            out.append({"id": name, "frame": WORLD_FRAME, "shapes": shapes})
        links = sorted(by_link)
        if links:
            get_links = c.getLinkStates
            for link in links:
                frame = f"{name}/{c.getJointInfo(body, link)[12].decode()}"
                self.frames.append(frame)
                out.append({"id": frame, "frame": frame, "shapes": by_link[link]})
            self._reads.append(lambda: [(*s[4], *s[5]) for s in get_links(body, links)])
        return out


def _compose(pos, orn, local: list[float]) -> list[float]:
    """World pose of a shape given its body's world pose and its local pose (x y z qx qy qz qw)."""
    x, y, z, w = orn
    lx, ly, lz = local[:3]
    # rotate the local offset by the body's quaternion
    tx, ty, tz = 2 * (y * lz - z * ly), 2 * (z * lx - x * lz), 2 * (x * ly - y * lx)
    rx = lx + w * tx + (y * tz - z * ty)
    ry = ly + w * ty + (z * tx - x * tz)
    rz = lz + w * tz + (x * ty - y * tx)
    qx, qy, qz, qw = local[3:]
    q = (w * qx + x * qw + y * qz - z * qy, w * qy - x * qz + y * qw + z * qx,
         w * qz + x * qy - y * qx + z * qw, w * qw - x * qx - y * qy - z * qz)
    return [pos[0] + rx, pos[1] + ry, pos[2] + rz, *q]


def shape_file(shape_data) -> str:
    """The mesh file of one row of ``getVisualShapeData``."""
    name = shape_data[4]
    return name.decode() if isinstance(name, bytes) else str(name)


def ir_ring(frame: str, ring) -> dict:
    """An IR ring as the scene records it: the frame it is drawn in (the AGV's), each sensor's
    position (m) and axis in that frame, and the calibration ``[mm, counts]`` points, distances
    increasing, that turn a reading back into a distance."""
    return {
        "frame": frame,
        "origins": np.round(ring.origins, 9).tolist(),
        "directions": np.round(ring.directions, 9).tolist(),
        "calibration": [[float(d), float(n)] for d, n in ring.config.calibration],
    }


def desired_path(unit) -> list[list[float]]:
    """The AGV's desired path as (x, y) points (m): the kinematic model of its sequence (each
    row cut in 16 steps, so arcs stay arcs), or its start and waypoints."""
    spec = unit.spec
    if getattr(unit, "runner", None) is not None:
        rows = np.repeat(np.asarray(unit.runner.rows, dtype=float) / 16.0, 16, axis=0)
        poses = unicycle_poses(rows, spec.robot.axle_width, spec.start)
        return [[float(x), float(y)] for x, y, _ in poses]
    points = [spec.start[:2], *unit.tracker.reference.waypoints]
    return [[float(p[0]), float(p[1])] for p in points if all(math.isfinite(v) for v in p)]
