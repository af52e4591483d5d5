"""celltwin run --gui: the view paces the run, frames the camera on the cell and holds the window;
opened for real under Xvfb where it is installed (skipped otherwise)."""

import os
import shutil
import subprocess
import sys
import time

import pytest

from cell.gui import GuiView
from missions.cli_logs import gui_view
from missions.runner import run_mission
from missions.schema import Mission

QUICK = {"name": "quick", "max_duration_s": 0.4, "agv": {"sequence": "m_shaped"}}


@pytest.mark.parametrize(("speed", "low", "high"), [(1.0, 0.4, 0.9), (2.0, 0.2, 0.6)])
def test_the_view_paces_the_run(speed, low, high):
    view = GuiView(speed)
    start = time.perf_counter()
    summary = run_mission(Mission.model_validate(QUICK), hooks=(view,), sink=view)
    wall = time.perf_counter() - start
    assert summary.completed or summary.status == "stopped"
    assert low <= summary.wall_time_s <= high + (wall - summary.wall_time_s), summary.wall_time_s


def test_speed_option():
    assert gui_view(False, None) is None
    assert gui_view(True, None).speed == 1.0 and gui_view(True, "max").speed is None
    assert gui_view(True, "2").speed == 2.0
    for bad in ("0", "-1", "fast", "inf", "nan"):
        with pytest.raises(Exception, match="positive number or max"):
            gui_view(True, bad)
    with pytest.raises(Exception, match="only with --gui"):
        gui_view(False, "2")


class _Client:
    def __init__(self, polls):
        self.polls = polls

    def isConnected(self):
        self.polls -= 1
        return self.polls > 0


def test_hold_waits_until_the_window_is_closed():
    client = _Client(polls=4)
    twin = type("T", (), {"world": type("W", (), {"client": client})()})()
    GuiView().hold(twin, poll_s=0.01)
    assert client.polls == 0


GUI_RUN = """
from cell.gui import GuiView, camera_on_cell
from missions.runner import run_mission
from missions.schema import Mission
view = GuiView(None)
seen = {}
def check(twin, summary):
    cam = twin.world.client.getDebugVisualizerCamera()
    seen.update(dist=cam[10], target=cam[11])
mission = Mission.model_validate({"name": "quick", "max_duration_s": 0.02, "agv": {"sequence": "m_shaped"}})
summary = run_mission(mission, gui=True, hooks=(view,), sink=view, before_close=check)
want = camera_on_cell(mission.world.layout)
assert abs(seen["dist"] - want["cameraDistance"]) < 1e-3, seen
assert all(abs(a - b) < 1e-3 for a, b in zip(seen["target"], want["cameraTargetPosition"])), seen
print("gui ok", summary.ticks)
"""


@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="Xvfb is not installed")
def test_the_window_opens_under_xvfb_with_the_camera_on_the_cell():
    display = ":%d" % (90 + os.getpid() % 500)
    xvfb = subprocess.Popen(["Xvfb", display, "-screen", "0", "800x600x24"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        done = subprocess.run([sys.executable, "-c", GUI_RUN], capture_output=True, text=True, timeout=180,
                              env={**os.environ, "DISPLAY": display})
        assert done.returncode == 0, done.stderr[-2000:]
        assert "gui ok 5" in done.stdout
    finally:
        xvfb.terminate()
        xvfb.wait(timeout=10)


class _Marks:
    def __init__(self):
        self.texts = []

    def getBasePositionAndOrientation(self, body):
        return (1.0, 2.0, 0.0), (0.0, 0.0, 0.0, 1.0)

    def addUserDebugText(self, text, pos, color, textSize, lifeTime):
        self.texts.append((text, pos, lifeTime))


def test_faults_and_flags_are_marked_above_their_robot():
    import numpy as np

    from common.events import Event
    from common.streams import FAULT_EVENTS

    client = _Marks()
    robot = type("R", (), {"body": 7})()
    agv = type("U", (), {"name": "agv", "robot": robot})()
    view = GuiView()
    view._twin = type("T", (), {"units": (agv,), "world": type("W", (), {"client": client})()})()
    view.event(Event(FAULT_EVENTS, 0, "fault_start", "f", {"fault": "stuck", "stream": "agv/ir"}))
    flags = np.zeros(8, dtype=bool)
    view.write("agv/ir/flags", 0, flags)  # nothing flagged: no mark
    flags[[2, 3]] = True
    for t in (0, 100_000_000, 600_000_000):  # at most one mark per half second
        view.write("agv/ir/flags", t, flags)
    assert [t for t, _, _ in client.texts] == ["stuck on agv/ir", "flagged ir2, ir3", "flagged ir2, ir3"]
    assert client.texts[0][1][:2] == (1.0, 2.0)
