"""The arm's model file: the Panda's URDF with a spherical pad on each finger, loaded into a
pybullet client, and the arm's pedestal.

The text is built once per process for each configuration that shapes it and written to a file
only for the load (:func:`load_model`); :func:`build_model` says why the pads are there.
Nothing here uses the global pybullet client.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from typing import TYPE_CHECKING
from xml.etree import ElementTree

import numpy as np
import pybullet
import pybullet_data

from common.errors import ConfigError

if TYPE_CHECKING:
    from robots.arm import ArmConfig

__all__ = ["build_model", "load_model", "lookup", "names", "pedestal"]

PEDESTAL_COLOR = (0.35, 0.35, 0.38, 1.0)


def names(client, body: int) -> tuple[dict[str, int], dict[str, int], list[tuple]]:
    info = [client.getJointInfo(body, j) for j in range(client.getNumJoints(body))]
    joints = {i[1].decode(): i[0] for i in info}
    links = {i[12].decode(): i[0] for i in info}
    return joints, links, info


def lookup(table: dict[str, int], name: str, key: str, model: str) -> int:
    if name not in table:
        raise ConfigError(f"{key}: no {name!r} in {model}; it has {sorted(table)}")
    return table[name]


def load_model(client, c: ArmConfig, **where) -> tuple[int, list[np.ndarray]]:
    """The arm's body loaded into ``client`` (``where``: ``loadURDF``'s placement keywords) from a
    model file with the pads (see :func:`build_model`), and the fingers' points. The file's text
    is built once per process for each distinct configuration (a dataset generator builds one arm
    per episode); the file lives only for the load, in a folder removed right after it, so no
    process leaves one behind however it ends."""
    key = c.model_dump_json(include={"urdf", "finger_links", "pads", "pad_radius", "pad_protrusion", "visuals"})
    if key not in _MODELS:
        _MODELS[key] = build_model(client, c)
    text, points = _MODELS[key]
    folder = tempfile.mkdtemp(prefix="celltwin-arm-")
    try:
        path = os.path.join(folder, "arm.urdf")
        with open(path, "w", encoding="utf-8") as f:
            f.write(text)
        body = client.loadURDF(path, **where)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    return body, [p.copy() for p in points]


_MODELS: dict[str, tuple[str, list[np.ndarray]]] = {}
"""Model texts and the fingers' points by the configuration fields they depend on (the mesh files
do not change while a process runs)."""


def build_model(client, c: ArmConfig) -> tuple[str, list[np.ndarray]]:
    """The arm's URDF text with a spherical pad added to each finger link's collision shapes.

    The Panda's finger mesh ends in a nearly flat face, on which pybullet's contact manifold
    keeps one to four points depending on sub-millimetre tilts, and each point carries the full
    contact stiffness: the force of a press would jump with the point count (by 50 % between
    240 Hz and 1 kHz in trials). A sphere touches a face at one point, so the force follows the
    penetration alone. Each pad is centred on the end of its finger (along the link's z axis,
    away from the hand) and reaches ``pad_protrusion`` past it. Mesh paths are made absolute so
    the text loads from anywhere. Also returns, per finger link, points (n, 3) in the link frame
    whose lowest bounds the finger from below: its mesh vertices and its pad's extremes.
    """
    path = c.urdf if os.path.isabs(c.urdf) else os.path.join(pybullet_data.getDataPath(), c.urdf)
    if not os.path.isfile(path):
        raise ValueError(f"arm.urdf: no model file {c.urdf!r}")
    root = ElementTree.parse(path).getroot()
    folder = os.path.dirname(path)
    for mesh in root.iter("mesh"):
        name = mesh.get("filename", "").removeprefix("package://")
        mesh.set("filename", name if os.path.isabs(name) else os.path.join(folder, name))
    links = {link.get("name"): link for link in root.findall("link")}
    if not c.visuals:
        for link in links.values():
            for visual in link.findall("visual"):
                link.remove(visual)
    points = []
    for name in c.finger_links:
        if name not in links:
            raise ValueError(f"arm.finger_links: no link {name!r} in {c.urdf}")
        link = links[name]
        vertices = mesh_vertices(client, link)
        tip = vertices[:, 2].max()
        end = vertices[vertices[:, 2] >= tip - 0.001]
        if not c.pads:
            points.append(vertices)
            continue
        centre = np.array([end[:, 0].mean(), end[:, 1].mean(), tip + c.pad_protrusion - c.pad_radius])
        origin = " ".join(f"{v:.6f}" for v in centre)
        for tag in ("collision", "visual") if c.visuals else ("collision",):
            element = ElementTree.SubElement(link, tag, name="pad")
            ElementTree.SubElement(element, "origin", xyz=origin, rpy="0 0 0")
            ElementTree.SubElement(ElementTree.SubElement(element, "geometry"), "sphere", radius=f"{c.pad_radius:.6f}")
        extremes = centre + c.pad_radius * np.vstack([np.eye(3), -np.eye(3)])
        points.append(np.vstack([vertices, extremes]))
    return ElementTree.tostring(root, encoding="unicode"), points


def mesh_vertices(client, link: ElementTree.Element) -> np.ndarray:
    """(n, 3) vertices of a URDF link's collision meshes (OBJ files), in the link frame (m)."""
    out = []
    for collision in link.findall("collision"):
        mesh = collision.find("geometry/mesh")
        if mesh is None:
            continue
        origin = collision.find("origin")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        scale = [float(v) for v in mesh.get("scale", "1 1 1").split()]
        with open(mesh.get("filename"), encoding="utf-8") as f:
            v = np.array([[float(x) for x in line.split()[1:4]] for line in f if line.startswith("v ")])
        rot = np.array(client.getMatrixFromQuaternion(client.getQuaternionFromEuler(rpy))).reshape(3, 3)
        out.append((v * scale) @ rot.T + xyz)
    if not out:
        raise ValueError(f"arm.finger_links: link {link.get('name')!r} has no collision mesh")
    return np.vstack(out)


def pedestal(client, c: ArmConfig) -> int:
    height = c.base_xyz[2]
    if height <= 0:
        raise ValueError(f"arm.pedestal: the base at z = {height} m leaves no room for a pedestal; set pedestal: false")
    half = [c.pedestal_size[0] / 2, c.pedestal_size[1] / 2, height / 2]
    shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
    visual = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=PEDESTAL_COLOR)
    return client.createMultiBody(
        baseMass=0.0, baseCollisionShapeIndex=shape, baseVisualShapeIndex=visual,
        basePosition=(c.base_xyz[0], c.base_xyz[1], height / 2),
    )
