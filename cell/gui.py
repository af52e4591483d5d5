"""Watching a run in pybullet's window: the camera on the cell, no debug panels, real-time pace.

:class:`GuiView` is a hook and a sink. As a hook it frames the camera on the cell (the table
and the AGV arena) and hides pybullet's side panels and synthetic-camera previews before the
first step, draws the AGV's desired path, and paces the run at ``speed`` times real time (None:
as fast as it goes). As a sink it marks, above the robot they concern, every fault that starts
and the channels the masker flags (at most every half second per stream), as the log records
them. :meth:`hold` keeps the window open after the run until it is closed.
"""

from __future__ import annotations

import time

import numpy as np

from cell.poses import desired_path
from cell.twin import Twin
from cell.world import pybullet  # imported there, its banner silenced; only its constants are used
from common.events import Event
from common.streams import FAULT_EVENTS, stream as catalogue_stream
from logs.sink import RunInfo

__all__ = ["GuiView", "camera_on_cell"]

_PATH_COLOR = (0.9, 0.3, 0.1)
_FAULT_COLOR = (0.85, 0.0, 0.0)
_FLAG_COLOR = (0.9, 0.55, 0.0)
_FLAGS = "/flags"
_FLAG_EVERY_NS = 500_000_000


def camera_on_cell(layout) -> dict:
    """``resetDebugVisualizerCamera`` arguments that frame the table and the arena."""
    t, a = layout.table, layout.arena
    xs = (t.center_xy[0] - t.size[0] / 2, t.center_xy[0] + t.size[0] / 2,
          a.center_xy[0] - a.size[0] / 2, a.center_xy[0] + a.size[0] / 2)
    ys = (t.center_xy[1] - t.size[1] / 2, t.center_xy[1] + t.size[1] / 2,
          a.center_xy[1] - a.size[1] / 2, a.center_xy[1] + a.size[1] / 2)
    cx, cy = (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2
    extent = max(max(xs) - min(xs), max(ys) - min(ys))
    return {"cameraDistance": 1.1 * extent, "cameraYaw": 60.0, "cameraPitch": -50.0,
            "cameraTargetPosition": (cx, cy, 0.1)}


class GuiView:
    """The pybullet window's camera, pace and markers.

    Args:
        speed: simulated seconds per wall second (1: real time), None for as fast as it goes.
    """

    def __init__(self, speed: float | None = 1.0) -> None:
        if speed is not None and not speed > 0:
            raise ValueError(f"speed must be > 0 or None, got {speed}")
        self.speed = speed
        self._twin: Twin | None = None
        self._start_wall = 0.0
        self._start_ns = 0
        self._flag_quiet: dict[str, int] = {}

    # hook --------------------------------------------------------------------------------------

    def before_step(self, twin: Twin) -> None:
        if self._twin is None:
            self._setup(twin)

    def after_step(self, twin: Twin) -> None:
        if self.speed is None:
            return
        due = (twin.world.t_ns - self._start_ns) * 1e-9 / self.speed
        ahead = due - (time.perf_counter() - self._start_wall)
        if ahead > 0.002:
            time.sleep(ahead)

    def _setup(self, twin: Twin) -> None:
        self._twin = twin
        c = twin.world.client
        for flag in (pybullet.COV_ENABLE_GUI, pybullet.COV_ENABLE_SHADOWS, pybullet.COV_ENABLE_RGB_BUFFER_PREVIEW,
                     pybullet.COV_ENABLE_DEPTH_BUFFER_PREVIEW, pybullet.COV_ENABLE_SEGMENTATION_MARK_PREVIEW):
            c.configureDebugVisualizer(flag, 0)
        c.resetDebugVisualizerCamera(**camera_on_cell(twin.world.config.layout))
        for unit in twin.units:
            if hasattr(unit, "runner") or hasattr(unit, "tracker"):
                path = desired_path(unit)
                for (x0, y0), (x1, y1) in zip(path, path[1:]):
                    c.addUserDebugLine((x0, y0, 0.003), (x1, y1, 0.003), _PATH_COLOR, lineWidth=2.0)
        self._start_wall = time.perf_counter()
        self._start_ns = twin.world.t_ns

    # sink --------------------------------------------------------------------------------------

    def open(self, run: RunInfo) -> None:
        pass

    def write(self, topic: str, t_ns: int, value) -> None:
        if not topic.endswith(_FLAGS) or self._twin is None or not value.any() or t_ns < self._flag_quiet.get(topic, 0):
            return
        self._flag_quiet[topic] = t_ns + _FLAG_EVERY_NS  # one marker per stream every half second
        stream = topic[: -len(_FLAGS)]
        channels = catalogue_stream(stream).channels
        flagged = [channels[i] for i in np.flatnonzero(np.asarray(value).reshape(-1))]
        self._mark(stream, f"flagged {', '.join(flagged)}", _FLAG_COLOR, 0.18, 0.5)

    def event(self, event: Event) -> None:
        if event.topic != FAULT_EVENTS or event.kind != "fault_start" or self._twin is None:
            return
        stream = str(event.data.get("stream", ""))
        self._mark(stream, f"{event.data.get('fault', 'fault')} on {stream}", _FAULT_COLOR, 0.12, 3.0)

    def _mark(self, stream: str, text: str, color, height: float, seconds: float) -> None:
        """A short-lived text above the robot whose stream it is."""
        unit = next((u for u in self._twin.units if stream.startswith(u.name + "/")), None)
        robot = getattr(unit, "robot", None) or getattr(unit, "arm", None)
        body = getattr(robot, "body", None)
        c = self._twin.world.client
        pos = c.getBasePositionAndOrientation(body)[0] if body is not None else (0.0, 0.0, 0.0)
        c.addUserDebugText(text, (pos[0], pos[1], pos[2] + height), color, textSize=1.2, lifeTime=seconds)

    def close(self, status: str) -> None:
        pass

    # after the run -----------------------------------------------------------------------------

    def hold(self, twin: Twin, poll_s: float = 0.1) -> None:
        """Keep the window open (the world alive) until the user closes it."""
        c = twin.world.client
        while c is not None and c.isConnected():
            time.sleep(poll_s)
