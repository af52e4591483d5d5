"""A mission's timeline: scripted events at given simulated times.

Each entry happens once, before the physics step of the first tick at or after its time, and
is recorded as a mission event of kind ``timeline`` (so it shows in the log's Log panel):

- ``note``: only the event, with its ``text`` (a marker in the log: "operator enters", ...);
- ``place``: move an obstacle of the layout to ``xy`` (m, world frame) with ``yaw`` (rad), at
  rest on the floor: an obstacle appearing in the AGV's way.

Faults have their own start and end times in the mission's ``faults`` section.
"""

from __future__ import annotations

import math
from typing import Literal, Optional

from pydantic import Field, model_validator

from cell.twin import Twin
from common.config import Strict
from common.errors import ConfigError
from common.events import Event
from common.streams import MISSION_EVENTS

__all__ = ["Timeline", "TimelineEntry"]

KIND = "timeline"
"""Kind of the mission event each entry is recorded as."""


class TimelineEntry(Strict):
    """One scripted event."""

    at_s: float = Field(ge=0)
    """Simulated time of the event (s)."""
    do: Literal["note", "place"]
    """What happens: ``note`` (an event in the log only) or ``place`` (move an obstacle)."""
    text: str = ""
    """The note, or a comment recorded with a placement."""
    body: Optional[str] = None
    """The obstacle to place (a name from ``world.layout.arena.obstacles``)."""
    xy: Optional[tuple[float, float]] = None
    """Where to place it (m, world frame)."""
    yaw: float = 0.0
    """Its heading there (rad)."""

    @model_validator(mode="after")
    def _complete(self) -> "TimelineEntry":
        if self.do == "note" and not self.text:
            raise ValueError("a note needs a text")
        if self.do == "place" and (self.body is None or self.xy is None):
            raise ValueError("place needs a body (an obstacle's name) and xy")
        return self


class Timeline:
    """The hook that carries out a mission's timeline.

    Args:
        entries: the mission's ``timeline``.
        obstacles: obstacle name -> (body id, height (m)) in the world.
        dt_ns: the physics step (ns).
        key: the section's key path, for errors.

    Raises ConfigError naming ``timeline.<i>.body`` for an obstacle the layout does not have.
    """

    def __init__(self, entries, obstacles: dict[str, tuple[int, float]], dt_ns: int, key: str = "timeline") -> None:
        for i, e in enumerate(entries):
            if e.do == "place" and e.body not in obstacles:
                raise ConfigError(f"{key}.{i}.body: no obstacle {e.body!r} in the layout "
                                  f"(obstacles: {sorted(obstacles) or 'none'})")
        order = sorted(range(len(entries)), key=lambda i: (entries[i].at_s, i))
        self._due = [(math.ceil(round(entries[i].at_s * 1e9) / dt_ns), entries[i]) for i in order]
        self._obstacles = obstacles
        self._next = 0

    @classmethod
    def for_twin(cls, twin: Twin, entries, key: str = "timeline") -> "Timeline":
        world = twin.world
        heights = {o.name: o.size[2] for o in world.config.layout.arena.obstacles}
        obstacles = {name: (body, heights[name]) for name, body in world.layout.obstacles.items()}
        return cls(entries, obstacles, world.dt_ns, key)

    def before_step(self, twin: Twin) -> None:
        tick = twin.world.tick
        while self._next < len(self._due) and self._due[self._next][0] <= tick:
            _, entry = self._due[self._next]
            self._next += 1
            self._do(twin, entry)

    def after_step(self, twin: Twin) -> None:
        pass

    def _do(self, twin: Twin, entry: TimelineEntry) -> None:
        data = {"do": entry.do, "at_s": entry.at_s, "text": entry.text}
        if entry.do == "place":
            body, height = self._obstacles[entry.body]
            c = twin.world.client
            orn = c.getQuaternionFromEuler((0.0, 0.0, entry.yaw))
            c.resetBasePositionAndOrientation(body, (entry.xy[0], entry.xy[1], height / 2), orn)
            c.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
            data |= {"body": entry.body, "xy": list(entry.xy), "yaw": entry.yaw}
        twin.emit(Event(MISSION_EVENTS, twin.world.t_ns, KIND, entry.body or "timeline", data))
