"""Probes: hooks that read the world around the physics step, for experiments and datasets.

A probe records ``read(twin)`` after every ``every``-th physics step (or before it, with
``when="before"``, i.e. after the tick's commands went out); it never acts on the world.
"""

from __future__ import annotations

from typing import Any, Callable

from cell.twin import Twin

__all__ = ["Probe"]


class Probe:
    """Records ``read(twin)`` at every ``every``-th step, before or after it.

    Attributes:
        values: what ``read`` returned, in order.
        ticks: the world's tick at each record (after the step: the tick just reached).
    """

    def __init__(self, read: Callable[[Twin], Any], every: int = 1, when: str = "after") -> None:
        if when not in ("before", "after"):
            raise ValueError(f"when must be 'before' or 'after', got {when!r}")
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.read, self.every, self.when = read, every, when
        self.values: list[Any] = []
        self.ticks: list[int] = []

    def _record(self, twin: Twin) -> None:
        tick = twin.world.tick
        if tick % self.every == 0:
            self.values.append(self.read(twin))
            self.ticks.append(tick)

    def before_step(self, twin: Twin) -> None:
        if self.when == "before":
            self._record(twin)

    def after_step(self, twin: Twin) -> None:
        if self.when == "after":
            self._record(twin)
