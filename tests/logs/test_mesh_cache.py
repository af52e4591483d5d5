"""The converted meshes kept between processes: a later process reads the very bytes the
conversion made, a changed mesh or material library is converted again, and a broken entry or a
folder that cannot be written costs only the conversion."""

import pytest

from logs import mesh_cache, meshes
from logs.meshes import glb, mesh_name

OBJ = "mtllib m.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 2\nf 1 2 3\nusemtl dark\nf 1 2 4\n"


@pytest.fixture()
def mesh(tmp_path, monkeypatch):
    """An OBJ with its material library, and the cache in a folder of the test's own."""
    folder = tmp_path / "mesh"
    folder.mkdir()
    (folder / "m.mtl").write_text("newmtl dark\nKd 0.25 0.25 0.25\n")
    (folder / "m.obj").write_text(OBJ)
    monkeypatch.setenv(mesh_cache.CACHE_ENV, str(tmp_path / "cache"))
    glb.cache_clear()
    yield folder
    glb.cache_clear()


def _uncached(name, monkeypatch) -> bytes:
    monkeypatch.setenv(mesh_cache.CACHE_ENV, "")
    glb.cache_clear()
    data = glb(name)
    glb.cache_clear()
    return data


def _entries(tmp_path):
    return sorted((tmp_path / "cache" / "meshes").iterdir())


def test_a_later_process_reads_the_bytes_the_conversion_made(mesh, tmp_path, monkeypatch):
    name = mesh_name(mesh / "m.obj")
    first = glb(name)
    assert [p.suffix for p in _entries(tmp_path)] == [".glb"], "one entry, no temporary file left"
    glb.cache_clear()  # as in a new process

    def no_conversion(*args):
        raise AssertionError("converted again")

    monkeypatch.setattr(meshes, "_convert", no_conversion)
    assert glb(name) == first
    monkeypatch.undo()
    assert first == _uncached(name, monkeypatch)


def test_a_changed_mesh_or_material_library_is_converted_again(mesh, tmp_path, monkeypatch):
    name = mesh_name(mesh / "m.obj")
    before = glb(name)
    (mesh / "m.mtl").write_text("newmtl dark\nKd 0.75 0.25 0.25\n")
    glb.cache_clear()
    recoloured = glb(name)
    assert recoloured != before and b"0.75" in recoloured
    (mesh / "m.obj").write_text(OBJ + "f 2 3 4\n")
    glb.cache_clear()
    grown = glb(name)
    assert grown != recoloured and len(_entries(tmp_path)) == 3
    glb.cache_clear()
    assert glb(name, (0.5, 0.5, 0.5, 1.0)) != grown, "another colour is another entry"
    assert grown == _uncached(name, monkeypatch)


def test_a_broken_entry_or_a_folder_that_cannot_be_written_costs_only_the_conversion(mesh, tmp_path, monkeypatch):
    name = mesh_name(mesh / "m.obj")
    whole = glb(name)
    [entry] = _entries(tmp_path)
    entry.write_bytes(whole[:-8])  # a file cut short
    glb.cache_clear()
    assert glb(name) == whole
    assert entry.read_bytes() == whole, "the entry is written again"
    blocked = tmp_path / "a_file"
    blocked.write_text("")
    monkeypatch.setenv(mesh_cache.CACHE_ENV, str(blocked))  # its meshes/ cannot be made
    glb.cache_clear()
    assert glb(name) == whole
