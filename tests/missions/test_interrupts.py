"""Ctrl-C with worker processes: a sweep or a dataset stops promptly, starts nothing after it,
tells every run that finished, and says so in one line (exit status 130, no traceback); Ctrl-C
while the command line is still starting says one line too. Ctrl-C comes as a terminal, ``kill
-INT`` or ``timeout -s INT`` sends it."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from logs.reader import open_log

pytestmark = pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="polls /proc for the workers")

# a process started in the background of a shell without job control inherits SIGINT ignored
INTERACTIVE = [sys.executable, "-c", "import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
               "from missions.cli import main; main()"]
SHORT = {"name": "short", "seed": 1, "max_duration_s": 0.3, "agv": {"sequence": "labyrinth"}}
# 40 grasps and the labyrinth, minutes of wall time, where the tests stop it after seconds
LONG = {"name": "long", "seed": 1, "max_duration_s": 600,
        "world": {"layout": {"parts": [{"name": "block1", "station": "s1"}, {"name": "block2", "station": "s2"}]}},
        "arm": {"parts": ["block1", "block2"] * 20}, "agv": {"sequence": "labyrinth"}}
SCENE_CHUNK = 500_000
"""Bytes a log of LONG surely holds once its sink is open: the scene, with the arm's meshes."""


def _start(args, cwd=None) -> subprocess.Popen:
    return subprocess.Popen([*INTERACTIVE, *map(str, args)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, cwd=cwd)


def _until(ready, proc, timeout=60.0) -> None:
    end = time.monotonic() + timeout
    while not ready():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "the command did not get there in time"
        time.sleep(0.05)


SENDERS = ["terminal", "kill", "timeout"]
"""How SIGINT comes: as a terminal sends it (to the process group), to the command alone (``kill
-INT``), or as ``timeout -s INT`` sends it (to the command, then to the group: twice to it)."""


def _interrupt(proc, sender: str) -> tuple[str, float]:
    """SIGINT as ``sender`` sends it (:data:`SENDERS`); the command's stderr and how long it took to end."""
    start = time.monotonic()
    if sender in ("kill", "timeout"):
        proc.send_signal(signal.SIGINT)
    if sender in ("terminal", "timeout"):
        os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    return err, time.monotonic() - start


def _size(path: Path) -> int:
    return path.stat().st_size if path.exists() else 0


def _children(pid: int) -> list[int]:
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


@pytest.mark.parametrize("sender", SENDERS)
def test_ctrl_c_stops_a_sweep_on_two_workers_and_counts_every_run_that_finished(tmp_path, sender):
    for spec in (SHORT, LONG):
        (tmp_path / f"{spec['name']}.yaml").write_text(yaml.safe_dump(spec))
    out = tmp_path / "D"
    # runs in order: short 1, 2, 3, long 1, 2, 3; long 2 starts once the three short ones finished
    proc = _start(["sweep", tmp_path / "short.yaml", tmp_path / "long.yaml", "--seeds", "1..3", "--out", out,
                   "--workers", "2"])
    logs = out / "logs"
    running = [logs / "long-1.mcap", logs / "long-2.mcap"]
    _until(lambda: all(_size(p) >= SCENE_CHUNK for p in running), proc)
    opened = [_size(p) for p in running]
    _until(lambda: all(_size(p) > size for p, size in zip(running, opened)), proc)  # both ticking
    err, took = _interrupt(proc, sender)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and took < 20, (took, err)
    assert err.strip().splitlines()[-1].startswith("interrupted (Ctrl-C): 3 of 6 runs finished in ")
    with open(out / "runs.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["mission"], r["seed"], r["error"]) for r in rows] == [("short", str(s), "") for s in (1, 2, 3)]
    for seed in (1, 2):  # under way: stopped, their logs closed as interrupted
        assert open_log(logs / f"long-{seed}.mcap").info().metadata["result"]["status"] == "interrupted"
    assert not (logs / "long-3.mcap").exists(), "a run started after Ctrl-C"


@pytest.mark.parametrize("sender", SENDERS)
def test_ctrl_c_stops_a_dataset_on_two_workers_in_one_line_and_writes_nothing(tmp_path, sender):
    out = tmp_path / "X" / "w.npz"
    proc = _start(["dataset", "wheel", "--episodes", "200", "--seed", "1", "--out", out, "--workers", "2"])
    _until(lambda: len(_children(proc.pid)) >= 2, proc)  # the workers are generating
    err, took = _interrupt(proc, sender)
    assert proc.returncode == 130, err
    assert took < 20, (took, err)
    assert err == "interrupted (Ctrl-C): `celltwin dataset wheel` stopped before it finished\n"
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_ctrl_c_while_the_command_line_starts_is_one_line(tmp_path):
    proc = _start(["dataset", "wheel", "--episodes", "1", "--out", tmp_path / "w.npz"])
    maps = Path(f"/proc/{proc.pid}/maps")
    _until(lambda: "pydantic_core" in maps.read_text(), proc)  # importing the command line
    err, took = _interrupt(proc, "terminal")
    assert proc.returncode == 130, err
    assert err == "interrupted (Ctrl-C) while starting: nothing was done\n"
    assert not (tmp_path / "w.npz").exists()


def test_a_dataset_stopped_while_it_is_written_leaves_no_file(tmp_path, monkeypatch):
    import numpy as np

    from missions import datasets_agv

    calls = []

    def write_array(buffer, value, allow_pickle):  # Ctrl-C at the second member
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        buffer.write(b"x")

    monkeypatch.setattr(np.lib.format, "write_array", write_array)
    out = tmp_path / "w.npz"
    with pytest.raises(KeyboardInterrupt):
        datasets_agv.write_npz(out, {"a": np.zeros(3), "b": np.ones(3)})
    assert list(tmp_path.iterdir()) == []
