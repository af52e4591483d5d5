"""The log's 3D view: the cell's bodies as one ``foxglove.SceneUpdate``, and the AGV's IR rays.

:func:`scene_update` turns a scene event's data (see :mod:`cell.poses`) into the message of
:data:`logs.topics.SCENE`: one entity per body or link, in its frame; boxes, spheres and
cylinders as Foxglove's primitives; a mesh as a ``ModelPrimitive`` embedding the mesh file as
GLB (:mod:`logs.meshes`), once per run; the AGV's desired path as a line in the world frame.

:class:`IrRays` draws the IR ring at every reading on :data:`logs.topics.IR_RAYS`: one line
per sensor, from the sensor along its axis, as long as the distance the observed reading
stands for (the calibration read backwards: 8 mm at 1023 counts, its farthest distance at
the floor and below), coloured by what the sensor's value is:

=================== ============ ===================================================
colour              state        meaning
=================== ============ ===================================================
green               ``ok``       no fault on the sensor, not flagged
amber               ``flagged``  flagged by the masker, no fault on it (a false alarm)
blue                ``caught``   a fault on it, and flagged
red                 ``missed``   a fault on it, not flagged
=================== ============ ===================================================

"A fault on it" is ground truth: from a ``fault_start`` event naming the IR stream and the
sensor until that fault's ``fault_end``; the flags are the reading's ``/flags`` value.
"""

from __future__ import annotations

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from common.events import Event
from common.streams import IR
from logs.meshes import GLB_MEDIA_TYPE, glb

__all__ = ["IR_COLORS", "IR_RAY_ID", "IR_STATES", "IrRays", "scene_update"]

IR_STATES = ("ok", "flagged", "missed", "caught")
"""What a sensor's value is, indexed by ``flagged + 2 * faulted``."""
IR_COLORS = {
    "ok": (0.2, 0.8, 0.3, 0.9),
    "flagged": (1.0, 0.7, 0.0, 1.0),
    "caught": (0.2, 0.45, 1.0, 1.0),
    "missed": (1.0, 0.1, 0.1, 1.0),
}
"""Colour (r, g, b, a) of a ray in each state."""
IR_RAY_ID = "agv/ir_rays"
"""Id of the entity that holds the rays."""
_RAY_THICKNESS = 0.003
"""Width of a ray (m)."""
_MODEL_FALLBACK_SIZE = 0.05
"""Edge of the cube drawn where a mesh cannot be read (m)."""


def _color(rgba) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _pose(prim, p) -> None:
    prim.pose.position.x, prim.pose.position.y, prim.pose.position.z = p[:3]
    q = prim.pose.orientation
    q.x, q.y, q.z, q.w = p[3:]


def scene_update(t_ns: int, data: dict) -> SceneUpdate:
    """The ``foxglove.SceneUpdate`` of a scene event's data: one entity per body or link, in its
    frame, and the AGV's desired path as a line in the world frame."""
    update = SceneUpdate()
    for spec in data["entities"]:
        entity = update.entities.add(id=spec["id"], frame_id=spec["frame"], frame_locked=True)
        entity.timestamp.FromNanoseconds(int(t_ns))
        for shape in spec["shapes"]:
            color = tuple(shape["color"])
            if shape["type"] == "model":
                try:
                    model_data = glb(shape["mesh"], color)
                except (OSError, ValueError) as exc:  # drawn as a cube, and the entity says why
                    entity.metadata.add(key="mesh", value=f"{shape['mesh']}: cannot be drawn: {exc}")
                    shape = {**shape, "type": "cube", "size": [_MODEL_FALLBACK_SIZE] * 3}
                else:
                    prim = entity.models.add(media_type=GLB_MEDIA_TYPE, data=model_data, override_color=False)
                    _pose(prim, shape["pose"])
                    prim.scale.x, prim.scale.y, prim.scale.z = shape.get("scale", (1.0, 1.0, 1.0))
                    prim.color.CopyFrom(_color(color))
                    continue
            prim = {"cube": entity.cubes, "cylinder": entity.cylinders, "sphere": entity.spheres}[shape["type"]].add()
            _pose(prim, shape["pose"])
            prim.size.x, prim.size.y, prim.size.z = shape["size"]
            prim.color.CopyFrom(_color(color))
    path = data.get("agv_desired_path") or []
    if path:
        entity = update.entities.add(id="agv/desired_path", frame_id=data.get("parent", "world"), frame_locked=True)
        entity.timestamp.FromNanoseconds(int(t_ns))
        line = entity.lines.add(type=LinePrimitive.LINE_STRIP, thickness=0.004, scale_invariant=False)
        line.pose.orientation.w = 1.0
        line.color.CopyFrom(Color(r=0.9, g=0.3, b=0.1, a=1.0))
        for x, y in path:
            line.points.add(x=x, y=y, z=0.002)
    return update


class IrRays:
    """The IR ring's rays, one ``foxglove.SceneUpdate`` per reading.

    The message is built once and only its numbers change: feed it the fault events
    (:meth:`fault`) and each reading's observed value (:meth:`observed`), then ask for the
    message with the reading's flags (:meth:`encode`).

    Args:
        ring: the scene's ``ir_ring`` (frame, sensor origins and axes, calibration points).
    """

    def __init__(self, ring: dict) -> None:
        self.origins = np.asarray(ring["origins"], dtype=float).reshape(-1, 3)
        self.directions = np.asarray(ring["directions"], dtype=float).reshape(-1, 3)
        calibration = np.asarray(ring["calibration"], dtype=float)
        self._counts = calibration[::-1, 1]  # increasing, for np.interp
        self._metres = calibration[::-1, 0] * 1e-3
        n = len(self.origins)
        self.faulted: dict[str, np.ndarray] = {}
        """Fault name -> the sensors it targets, while it lasts."""
        self._faulted = np.zeros(n, dtype=bool)
        self._observed = np.zeros(n)
        self._states = np.full(n, -1)
        self._update = SceneUpdate()
        entity = self._update.entities.add(id=IR_RAY_ID, frame_id=ring["frame"], frame_locked=True)
        self._entity = entity
        self._ends, self._colors = [], []
        for origin in self.origins.tolist():
            line = entity.lines.add(type=LinePrimitive.LINE_STRIP, thickness=_RAY_THICKNESS, scale_invariant=False)
            line.pose.orientation.w = 1.0
            line.points.add(x=origin[0], y=origin[1], z=origin[2])
            self._ends.append(line.points.add())
            self._colors.append(line.color)
        self._palette = [_color(IR_COLORS[s]) for s in IR_STATES]

    def fault(self, event: Event) -> None:
        """Take a fault event: a fault on the IR stream starts or ends."""
        if event.data.get("stream") != IR.name:
            return
        if event.kind == "fault_start":
            self.faulted[event.source] = np.asarray(event.data.get("indices", []), dtype=int)
        elif event.kind == "fault_end":
            self.faulted.pop(event.source, None)
        else:
            return
        self._faulted[:] = False
        for index in self.faulted.values():
            self._faulted[index[(index >= 0) & (index < len(self._faulted))]] = True

    def observed(self, t_ns: int, value: np.ndarray) -> None:
        """Take a reading's observed value ((8,) counts)."""
        self._observed[:] = value

    def distances(self, counts: np.ndarray) -> np.ndarray:
        """The distance (m) each reading stands for: the calibration read backwards, clipped to
        its range; a value that is not a number reads as nothing seen."""
        counts = np.asarray(counts, dtype=float)
        if not np.isfinite(counts).all():  # checked first: the common case needs no copy
            counts = np.where(np.isnan(counts) | (counts == -np.inf), 0.0,
                              np.where(counts == np.inf, self._counts[-1], counts))
        return np.interp(counts, self._counts, self._metres)

    def states(self, flags: np.ndarray) -> np.ndarray:
        """Index in :data:`IR_STATES` of each sensor for a reading's flags."""
        return np.asarray(flags, dtype=bool).astype(int) + 2 * self._faulted

    def encode(self, t_ns: int, flags: np.ndarray) -> bytes:
        """The serialised ``SceneUpdate`` of the last observed reading with its ``flags``."""
        self._entity.timestamp.FromNanoseconds(int(t_ns))
        ends = (self.origins + self.directions * self.distances(self._observed)[:, None]).tolist()
        for point, (x, y, z) in zip(self._ends, ends):
            point.x, point.y, point.z = x, y, z
        states = self.states(flags)
        changed = np.flatnonzero(states != self._states)
        for i in changed.tolist():
            self._colors[i].CopyFrom(self._palette[states[i]])
        self._states = states
        return self._update.SerializeToString()
