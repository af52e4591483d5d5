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
    procs = [subprocess.Popen([*CELLTWIN, "run", str(mission), "--log", str(tmp_path / f"{i}.mcap")],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for i in range(2)]
    for p in procs:
        out, err = p.communicate(timeout=120)
        assert p.returncode == 0, err
        assert f"log          {tmp_path}" in out
    a, b = stream_hash(tmp_path / "0.mcap"), stream_hash(tmp_path / "1.mcap")
    assert a == b and a[1] > 1000
    assert stream_hash(small_run.path) == a, "the in-process run of the tests' fixture logs the same stream"
    other = Mission.model_validate({**SMALL, "seed": 6, "log": {"sink": "mcap", "path": str(tmp_path / "6.mcap")}})
    run_mission(other)
    assert stream_hash(tmp_path / "6.mcap")[0] != a[0]
