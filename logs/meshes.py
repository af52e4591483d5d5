"""Meshes for the log's 3D view: a Wavefront OBJ file as a binary glTF (GLB), to embed in a
``foxglove.ModelPrimitive``.

Foxglove's 3D panel loads OBJ and STL files as if they were y-up unless the panel's "mesh up
axis" setting says otherwise, while glTF is y-up by its specification and always turned to the
panel's z-up. A mesh embedded as GLB therefore shows the right way up whatever the settings:
:func:`glb` writes the OBJ's z-up vertices in glTF's frame (x, z, -y), which the panel turns
back. A GLB is also smaller than the OBJ text (float32 positions, 16-bit indices where they fit).

Each ``usemtl`` group of the OBJ becomes one primitive with the diffuse colour (``Kd``, ``d``)
of its material from the OBJ's ``mtllib``; faces before any ``usemtl``, or with a material the
library does not define, take ``color``. No normals are written: the viewer shades the faces
flat. Only triangles and polygons of positive vertex indices (fanned into triangles) are read,
which covers the meshes pybullet_data ships.

A mesh is named by its path relative to ``pybullet_data``'s folder (``franka_panda/meshes/
visual/link1.obj``), so the scene a log records does not depend on where the package sits; an
absolute path is read as it is (:func:`mesh_file`, :func:`mesh_name`).
"""

from __future__ import annotations

import json
import locale
import os
import re
import struct
from functools import lru_cache
from itertools import chain
from pathlib import Path

import numpy as np
import pybullet_data

from logs import mesh_cache

__all__ = ["GLB_MEDIA_TYPE", "glb", "mesh_file", "mesh_name"]

GLB_MEDIA_TYPE = "model/gltf-binary"
"""Media type of the embedded models."""

_ROOT = Path(pybullet_data.getDataPath())
# whole-text patterns anchored on the newline before each line (the text starts with one)
_VERTEX = re.compile(rb"\nv +(\S+) +(\S+) +(\S+)")
_TRIANGLE = re.compile(rb"\nf +(\d+)\S* +(\d+)\S* +(\d+)\S* *(?=\n|$)")
_FACE = re.compile(rb"\nf +([^\n]*)")
_USEMTL = re.compile(rb"\nusemtl +([^\n]*)")
_MTLLIB = re.compile(rb"\nmtllib +([^\n]*)")
_ANY_MTLLIB = re.compile(rb"mtllib[ \t]+([^\n]*)")
"""An ``mtllib`` anywhere in the raw text: a superset of the libraries :data:`_MTLLIB` finds."""


def mesh_name(path: str | Path) -> str:
    """The name a scene records for a mesh file: relative to pybullet_data's folder when it is
    inside it, otherwise the absolute path."""
    p = Path(path).resolve()
    try:
        return p.relative_to(_ROOT.resolve()).as_posix()
    except ValueError:
        return str(p)


def mesh_file(name: str) -> Path:
    """The file of a mesh named by :func:`mesh_name`."""
    p = Path(name)
    return p if p.is_absolute() else _ROOT / p


def _materials(obj: Path, text: bytes) -> dict[str, tuple[float, float, float, float]]:
    """Diffuse colour (r, g, b, a) of each material of the OBJ's material libraries."""
    out: dict[str, tuple[float, float, float, float]] = {}
    for lib in _MTLLIB.findall(text):
        path = obj.parent / lib.strip().decode()
        if not path.is_file():
            continue
        name, rgb, alpha = None, (1.0, 1.0, 1.0), 1.0
        for line in path.read_text(errors="replace").splitlines() + ["newmtl"]:
            words = line.split()
            if not words:
                continue
            if words[0] == "newmtl":
                if name is not None:
                    out[name] = (*rgb, alpha)
                name, rgb, alpha = (words[1] if len(words) > 1 else None), (1.0, 1.0, 1.0), 1.0
            elif words[0] == "Kd" and len(words) >= 4:
                rgb = tuple(float(v) for v in words[1:4])
            elif words[0] == "d" and len(words) >= 2:
                alpha = float(words[1])
    return out


def _triangles(block: bytes) -> np.ndarray:
    """(m, 3) zero-based vertex indices of the faces in a block of OBJ text (polygons fanned)."""
    tris = _TRIANGLE.findall(block)
    if len(tris) != block.count(b"\nf "):  # polygons among the faces: one face at a time
        fanned: list[int] = []
        for face in _FACE.findall(block):
            corners = [int(word.split(b"/", 1)[0]) for word in face.split()]
            for i in range(1, len(corners) - 1):
                fanned += (corners[0], corners[i], corners[i + 1])
        return np.array(fanned, dtype=np.int64).reshape(-1, 3) - 1
    return np.array(list(map(int, chain.from_iterable(tris))), dtype=np.int64).reshape(-1, 3) - 1


def _pad(data: bytes, fill: bytes) -> bytes:
    return data + fill * (-len(data) % 4)


@lru_cache(maxsize=64)
def glb(name: str, color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)) -> bytes:
    """The GLB of the OBJ mesh ``name`` (see :func:`mesh_name`), built once per process and
    kept on disk for the next ones (:mod:`logs.mesh_cache`: the same bytes, keyed by the OBJ's
    and its material libraries' bytes, the arguments and this converter's source).

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file has no vertices or no faces, or a face names a vertex it lacks.
    """
    path = mesh_file(name)
    raw = path.read_bytes()
    parts = [_converter_source(), name.encode(), repr(tuple(color)).encode(),
             locale.getpreferredencoding(False).encode(), raw]
    for lib in _ANY_MTLLIB.findall(raw):  # every library the conversion may read, and more
        parts += [lib, _library_bytes(path.parent, lib.replace(b"\t", b" ").strip())]
    return mesh_cache.fetch(mesh_cache.entry_key(parts), lambda: _convert(path, raw, name, color), _whole_glb, ".glb")


def _library_bytes(folder: Path, lib: bytes) -> bytes:
    """The bytes of material library ``lib`` beside the OBJ, empty when it cannot be read."""
    try:
        return (folder / os.fsdecode(lib)).read_bytes()
    except (OSError, ValueError):
        return b""


@lru_cache(maxsize=1)
def _converter_source() -> bytes:
    """This module's source: a change of the converter names other cache entries."""
    return Path(__file__).read_bytes()


def _whole_glb(data: bytes) -> bool:
    """Whether ``data`` is a whole GLB file: its header's magic and total length."""
    return len(data) >= 12 and data[:4] == b"glTF" and struct.unpack_from("<I", data, 8)[0] == len(data)


def _convert(path: Path, raw: bytes, name: str, color: tuple[float, float, float, float]) -> bytes:
    """The GLB of the OBJ text ``raw`` read from ``path`` (:func:`glb`)."""
    text = b"\n" + raw.replace(b"\r\n", b"\n").replace(b"\t", b" ")
    vertices = np.array(list(map(float, chain.from_iterable(_VERTEX.findall(text))))).reshape(-1, 3)
    if not len(vertices):
        raise ValueError(f"{path}: no vertices")
    materials = _materials(path, text)
    groups: list[tuple[tuple[float, float, float, float], np.ndarray]] = []
    cuts = [(m.start(), m.group(1).strip().decode()) for m in _USEMTL.finditer(text)]
    starts = [(0, None)] + cuts
    for (start, material), end in zip(starts, [c[0] for c in cuts] + [len(text)]):
        tris = _triangles(text[start:end])
        if len(tris):
            groups.append((materials.get(material, tuple(color)) if material else tuple(color), tris))
    if not groups:
        raise ValueError(f"{path}: no faces")
    top = max(int(t.max()) for _, t in groups)
    if top >= len(vertices) or min(int(t.min()) for _, t in groups) < 0:
        raise ValueError(f"{path}: a face names a vertex the file does not have")
    # z-up (x, y, z) -> glTF's y-up (x, z, -y); the viewer turns glTF back to z-up
    positions = np.ascontiguousarray(np.stack([vertices[:, 0], vertices[:, 2], -vertices[:, 1]], axis=1),
                                     dtype="<f4")
    index_type, index_code = ("<u2", 5123) if len(vertices) <= 0xFFFF else ("<u4", 5125)
    chunks = [positions.tobytes()]
    views = [{"buffer": 0, "byteOffset": 0, "byteLength": len(chunks[0]), "target": 34962}]
    accessors = [{"bufferView": 0, "componentType": 5126, "count": len(positions), "type": "VEC3",
                  "min": positions.min(axis=0).astype(float).tolist(), "max": positions.max(axis=0).astype(float).tolist()}]
    primitives, gltf_materials = [], []
    offset = len(chunks[0])
    for rgba, tris in groups:
        data = _pad(np.ascontiguousarray(tris, dtype=index_type).tobytes(), b"\0")
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": tris.size * np.dtype(index_type).itemsize,
                      "target": 34963})
        accessors.append({"bufferView": len(views) - 1, "componentType": index_code, "count": int(tris.size),
                          "type": "SCALAR"})
        chunks.append(data)
        offset += len(data)
        material = {"pbrMetallicRoughness": {"baseColorFactor": [float(v) for v in rgba], "metallicFactor": 0.0,
                                             "roughnessFactor": 0.8}}
        if rgba[3] < 1.0:
            material["alphaMode"] = "BLEND"
        if material not in gltf_materials:
            gltf_materials.append(material)
        primitives.append({"attributes": {"POSITION": 0}, "indices": len(accessors) - 1,
                           "material": gltf_materials.index(material)})
    binary = b"".join(chunks)
    doc = {
        "asset": {"version": "2.0", "generator": "celltwin"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0, "name": Path(name).stem}],
        "meshes": [{"primitives": primitives}],
        "materials": gltf_materials,
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": views,
        "accessors": accessors,
    }
    head = _pad(json.dumps(doc, separators=(",", ":")).encode(), b" ")
    body = _pad(binary, b"\0")
    total = 12 + 8 + len(head) + 8 + len(body)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(head), b"JSON") + head
            + struct.pack("<I4s", len(body), b"BIN\0") + body)
