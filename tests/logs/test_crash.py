"""Crash safety: a run killed with SIGKILL leaves a file whose completed chunks `logs recover`
turns into a valid log, the same messages a whole run has up to that time; Ctrl-C closes the log."""

import signal
import subprocess
import time

import yaml

from logs.reader import open_log
from missions.runner import run_mission
from missions.schema import Mission

from conftest import CELLTWIN, stream_hash

# long enough that no test outlives it: 60 grasps, about 390 s of simulated time (20 s or more
# of wall time), where the tests stop it after 2 to 4 s
LONG = {
    "name": "long",
    "seed": 1,
    "max_duration_s": 600,
    "world": {"layout": {"parts": [{"name": "block1", "station": "s1"}, {"name": "block2", "station": "s2"}]}},
    "arm": {"parts": ["block1", "block2"] * 30, "robot": {"ft": {"period_ms": 20.833333}}},
    "agv": {"sequence": "labyrinth"},
}


# Ctrl-C as a terminal's foreground process gets it: a process started in the background of a
# shell without job control inherits SIGINT ignored, and Python then leaves it ignored
INTERACTIVE = [CELLTWIN[0], "-c", "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
               + CELLTWIN[2]]


def _start(tmp_path, name):
    mission = tmp_path / "long.yaml"
    mission.write_text(yaml.safe_dump(LONG))
    log = tmp_path / name
    proc = subprocess.Popen([*INTERACTIVE, "run", str(mission), "--log", str(log)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    return proc, log


SCENE_CHUNK = 500_000
"""Bytes the first chunk surely holds: the scene, with the arm's meshes (about 1 MB)."""


def _wait_for(log, size, proc, timeout=60.0):
    """Until the log holds ``size`` bytes (some chunks) beyond its first chunk, while the run goes on."""
    end = time.monotonic() + timeout
    base = None
    while time.monotonic() < end:
        now = log.stat().st_size if log.exists() else 0
        if base is None and now >= SCENE_CHUNK:
            base = now
        if base is not None and now >= base + size:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError(f"the log did not reach {size} bytes beyond its first chunk in {timeout} s")


def test_a_killed_run_is_recovered_up_to_its_last_completed_chunk(tmp_path):
    proc, bad = _start(tmp_path, "killed.mcap")
    try:
        _wait_for(bad, 100_000, proc)  # about 4 s of simulated time
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    good = tmp_path / "good.mcap"
    out = subprocess.run([*CELLTWIN, "logs", "recover", str(bad), str(good)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    log = open_log(good)
    info = log.info()
    assert "result" not in info.metadata, "a killed run never wrote its result"
    assert info.metadata["run"]["mission"] == "long" and "mission.yaml" in info.attachments
    rec = info.metadata["recovered"]
    assert rec["complete"] == "false" and int(rec["chunks"]) >= 3
    last = int(rec["last_ns"])
    assert info.messages == int(rec["messages"]) > 1500 and last >= 3 * 10**9
    # what was kept is exactly what a whole run of the same mission and seed logs up to then
    ref = Mission.model_validate({**LONG, "max_duration_s": last * 1e-9 + 1.5,
                                  "log": {"sink": "mcap", "path": str(tmp_path / "ref.mcap")}})
    run_mission(ref)
    assert stream_hash(good) == stream_hash(tmp_path / "ref.mcap", until_ns=last)
    # and it reads like any log: streams, poses, the scene
    t, ir = log.stream("agv/ir/true")
    assert len(t) > 50 and t[-1] <= last
    assert log.scene() is not None


def test_ctrl_c_closes_the_log_as_interrupted(tmp_path):
    proc, log = _start(tmp_path, "interrupted.mcap")
    try:
        _wait_for(log, 60_000, proc)
        assert proc.poll() is None, "the run ended before it could be interrupted"
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    info = open_log(log).info()
    assert info.metadata["result"]["status"] == "interrupted"
    assert info.end_ns > 2 * 10**9
    # and it says so: where it stopped, and that the log is complete up to there
    assert err.strip().splitlines()[-1] == (
        f"interrupted (Ctrl-C) at {info.end_ns * 1e-9:.3f} s simulated: the run stopped; its log {log} is complete "
        f"up to there, status interrupted, {info.messages} messages (`celltwin logs info {log}`)")
