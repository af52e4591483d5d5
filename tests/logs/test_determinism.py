"""The same mission and seed give the same message stream (topic, log time, payload of every
message, in order), in two processes and in this one; another seed gives another."""

import subprocess

import yaml

from missions.runner import run_mission
from missions.schema import Mission

from conftest import CELLTWIN, SMALL, stream_hash


def test_same_mission_and_seed_same_message_stream_across_processes(tmp_path, small_run):
    mission = tmp_path / "small.yaml"
    mission.write_text(yaml.safe_dump(SMALL))
    paths = [tmp_path / "0.mcap", tmp_path / "elsewhere" / "another name.mcap"]
    procs = [subprocess.Popen([*CELLTWIN, "run", str(mission), "--log", str(path)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for path in paths]
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        assert f"log          {tmp_path}" in out
    a, b = stream_hash(paths[0]), stream_hash(paths[1])
    assert a == b and a[1] > 1000
    assert paths[0].read_bytes() == paths[1].read_bytes(), "the same bytes wherever the log is written"
    assert stream_hash(small_run.path) == a, "the in-process run of the tests' fixture logs the same stream"
    other = Mission.model_validate({**SMALL, "seed": 6, "log": {"sink": "mcap", "path": str(tmp_path / "6.mcap")}})
    run_mission(other)
    assert stream_hash(tmp_path / "6.mcap")[0] != a[0]
