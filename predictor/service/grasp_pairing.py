"""Grasp verdicts paired with the staged outcomes that a supervisor confirms (learning feedback).

The grasp monitor (:mod:`predictor.service.grasp_monitor`) decides verdicts; the cell reports
each approach's staged outcome on ``arm/grasp``. :class:`GraspPairing` keeps both until it can
pair them, bounded, and hands each verdict out once (:meth:`GraspPairing.take`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Optional

from common.events import Event

__all__ = ["GraspPairing"]


class GraspPairing:
    """Verdicts and staged outcomes, paired in order: :attr:`outcomes` holds ``(predicted,
    staged)`` class of every outcome, the predicted None where no verdict was of its approach."""

    def __init__(self) -> None:
        self.outcomes: list[tuple[Optional[str], str]] = []
        """(predicted, staged) class of every grasp window with feedback, in order."""
        self._pending: list[Event] = []
        """Grasp verdicts decided and not yet paired with a staged outcome (feedback)."""
        self._awaiting: list[tuple[int, int, str]] = []
        """Staged outcomes (approach start, outcome time, class) not yet paired with a verdict."""
        self._undelivered: list[Event] = []
        """Grasp verdicts decided and not yet handed out by :meth:`take`."""

    def collect(self, verdicts: Iterable[Event]) -> None:
        """Verdicts just decided: to be handed out, and to be paired."""
        verdicts = list(verdicts)
        self._undelivered.extend(verdicts)
        self._pending.extend(verdicts)
        del self._pending[:-16]  # bounded: verdicts never confirmed are dropped

    def staged(self, start_ns: int, t_ns: int, staged: str) -> None:
        """A staged outcome ``staged`` at ``t_ns`` of the approach that started at ``start_ns``
        (-1: unknown)."""
        self._awaiting.append((start_ns, t_ns, staged))

    def take(self) -> list[Event]:
        """The verdicts collected since the last call."""
        events, self._undelivered = self._undelivered, []
        return events

    def pair(self, since: int | None) -> None:
        """Pair each staged outcome, oldest first, with the verdict whose window started during
        its approach (from the approach's start to the outcome): the service's own onset may
        come a few samples after the robot's, so its verdict may be decided after the outcome
        arrives, and the outcome waits for it while the monitor is collecting a window that
        started at ``since`` (ns; None: none is). An outcome without a verdict of its approach
        is paired with none (read as normal); verdicts whose window started before the approach
        are left unpaired."""
        while self._awaiting:
            start, end, staged = self._awaiting[0]
            pending = self._pending
            while pending and pending[0].data.get("window_start_ns", end) < start:
                pending.pop(0)  # from before this approach: no outcome claims it
            if pending and pending[0].data.get("window_start_ns", end) <= end:
                predicted = pending.pop(0).data.get("class")
            elif since is not None and start <= since <= end:
                return  # its verdict is on the way
            else:
                predicted = None
            self._awaiting.pop(0)
            self.outcomes.append((predicted, staged))
