"""The 3D view's pieces: the GLB made from an OBJ holds the OBJ's geometry the way Foxglove turns
it, the scene embeds it (or says why it cannot), and the IR rays are as long as the reading
says and coloured by flagged and faulted."""

import json
import struct

import numpy as np
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from common.events import Event
from common.streams import FAULT_EVENTS, IR
from logs.meshes import glb, mesh_file, mesh_name
from logs.scene import IR_COLORS, IR_STATES, IrRays, scene_update

RING = {
    "frame": "agv",
    "origins": [[0.03 * np.cos(a), 0.03 * np.sin(a), 0.01] for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)],
    "directions": [[np.cos(a), np.sin(a), 0.0] for a in np.linspace(0, 2 * np.pi, 8, endpoint=False)],
    "calibration": [[8.0, 1023.0], [10.0, 1000.0], [20.0, 450.0], [100.0, 80.0]],
}


def _read_glb(data: bytes):
    magic, version, total = struct.unpack_from("<4sII", data)
    assert (magic, version, total) == (b"glTF", 2, len(data))
    n, kind = struct.unpack_from("<I4s", data, 12)
    assert kind == b"JSON"
    doc = json.loads(data[20:20 + n])
    m, kind = struct.unpack_from("<I4s", data, 20 + n)
    assert kind == b"BIN\0" and m % 4 == 0 and m >= doc["buffers"][0]["byteLength"]
    return doc, data[28 + n:28 + n + m]


def _accessor(doc, binary, i, dtype, width):
    acc = doc["accessors"][i]
    view = doc["bufferViews"][acc["bufferView"]]
    out = np.frombuffer(binary, dtype=dtype, count=acc["count"] * width, offset=view["byteOffset"])
    return out.reshape(acc["count"], width) if width > 1 else out


def test_an_obj_becomes_a_glb_of_the_same_triangles_the_right_way_up(tmp_path):
    (tmp_path / "m.mtl").write_text("newmtl dark\nKd 0.25 0.25 0.25\nd 0.5\nnewmtl white\nKd 1 1 1\n")
    (tmp_path / "m.obj").write_text(
        "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 2\nvn 0 0 1\n"
        "f 1 2 3\nusemtl dark\nf 1//1 2//1 4//1\nusemtl white\nf 1/1/1 3/1/1 4/1/1 2/1/1\n")
    name = mesh_name(tmp_path / "m.obj")
    assert mesh_file(name) == (tmp_path / "m.obj").resolve()
    doc, binary = _read_glb(glb(name, (0.5, 0.6, 0.7, 1.0)))
    positions = _accessor(doc, binary, 0, "<f4", 3)
    # Foxglove turns a glTF a quarter turn about x (y-up to z-up): (x, y, z) -> (x, -z, y)
    turned = np.stack([positions[:, 0], -positions[:, 2], positions[:, 1]], axis=1)
    assert np.array_equal(turned, [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 2]])
    assert doc["accessors"][0]["min"] == positions.min(axis=0).tolist()
    prims = doc["meshes"][0]["primitives"]
    tris = [_accessor(doc, binary, p["indices"], "<u2", 1).reshape(-1, 3).tolist() for p in prims]
    assert tris == [[[0, 1, 2]], [[0, 1, 3]], [[0, 2, 3], [0, 3, 1]]], "a quad is fanned into two triangles"
    colors = [doc["materials"][p["material"]]["pbrMetallicRoughness"]["baseColorFactor"] for p in prims]
    assert colors == [[0.5, 0.6, 0.7, 1.0], [0.25, 0.25, 0.25, 0.5], [1.0, 1.0, 1.0, 1.0]]
    assert doc["materials"][prims[1]["material"]]["alphaMode"] == "BLEND"


def test_the_pandas_meshes_convert_and_a_bad_mesh_is_drawn_as_a_cube_that_says_why(tmp_path):
    doc, binary = _read_glb(glb("franka_panda/meshes/visual/link1.obj"))
    assert doc["accessors"][0]["count"] > 1000 and len(binary) > 100_000
    (tmp_path / "empty.obj").write_text("# nothing\n")
    shape = {"pose": [0, 0, 0, 0, 0, 0, 1], "color": [1, 1, 1, 1], "scale": [1, 1, 1]}
    data = {"entities": [
        {"id": "a", "frame": "world", "shapes": [{**shape, "type": "model", "mesh": "franka_panda/meshes/visual/link1.obj"}]},
        {"id": "b", "frame": "world", "shapes": [{**shape, "type": "model", "mesh": str(tmp_path / "empty.obj")}]},
    ]}
    update = SceneUpdate.FromString(scene_update(5, data).SerializeToString())
    a, b = update.entities
    assert len(a.models) == 1 and a.models[0].data[:4] == b"glTF" and a.models[0].media_type == "model/gltf-binary"
    assert not b.models and len(b.cubes) == 1 and "no vertices" in b.metadata[0].value


def test_ir_rays_are_as_long_as_the_reading_says_and_coloured_by_flags_and_faults():
    rays = IrRays(RING)
    counts = np.array([1023, 1000, 450, 80, 0, np.nan, 2000, 725.0])
    assert np.allclose(rays.distances(counts), [0.008, 0.010, 0.020, 0.100, 0.100, 0.100, 0.008, 0.015])
    assert np.allclose(rays.distances([np.inf, -np.inf, 80]), [0.008, 0.100, 0.100]), "infinities: nearest, nothing"
    rays.fault(Event(FAULT_EVENTS, 0, "fault_start", "f1", {"stream": IR.name, "indices": [2, 3]}))
    rays.fault(Event(FAULT_EVENTS, 0, "fault_start", "w", {"stream": "agv/wheel_cmd", "indices": [0, 1]}))
    rays.observed(1, counts)
    flags = np.array([False, True, True, False, False, False, False, False])
    update = SceneUpdate.FromString(rays.encode(7, flags))
    (entity,) = update.entities
    assert entity.frame_id == "agv" and entity.timestamp.nanos == 7
    states = [IR_STATES[i] for i in rays.states(flags)]
    assert states == ["ok", "flagged", "caught", "missed", "ok", "ok", "ok", "ok"]
    for line, state, origin, direction, d in zip(entity.lines, states, RING["origins"], RING["directions"],
                                                 rays.distances(counts)):
        start, end = ([p.x, p.y, p.z] for p in line.points)
        assert np.allclose(start, origin) and np.allclose(end, np.add(origin, np.multiply(direction, d)))
        assert np.allclose([line.color.r, line.color.g, line.color.b, line.color.a], IR_COLORS[state])
    rays.fault(Event(FAULT_EVENTS, 9, "fault_end", "f1", {"stream": IR.name}))
    update = SceneUpdate.FromString(rays.encode(9, flags))
    assert [IR_STATES[i] for i in rays.states(flags)][:4] == ["ok", "flagged", "flagged", "ok"]
    c = update.entities[0].lines[3].color
    assert np.allclose([c.r, c.g, c.b, c.a], IR_COLORS["ok"]), "a ray turns back when its fault ends"
