"""The fingers and the part they hold, for the wrench watcher (:mod:`predictor.service.wrench`):
whether they are closed, how long a change of the payload is learned after they move, and the
payload itself, a mass at the tool point.

The fingers' opening comes with each joint command (its eighth value, m). When it changes, a part
may be taken or let go: for the next ``wrench_payload_hold`` readings a residual that a change of
the held mass explains (within 0 .. ``wrench_payload_max_kg`` in all, every channel then within
the gate) is the payload's, not a fault. The fingers are closed while commanded closer than
their widest opening so far.
"""

from __future__ import annotations

import numpy as np

from predictor.service.settings import ServiceSettings

__all__ = ["Fingers"]


class Fingers:
    """The fingers of one wrench watcher, and the payload (kg) they hold."""

    def __init__(self, settings: ServiceSettings) -> None:
        self.payload_max, self.payload_hold = settings.wrench_payload_max_kg, settings.wrench_payload_hold
        self.reset()

    def reset(self) -> None:
        """Open and empty (a new episode)."""
        self.payload_kg = 0.0
        """The part held at the tool point (kg), learned after the fingers move."""
        self.grip = 0
        """Readings left during which a change of the payload is learned."""
        self.taken = 0.0
        """The change of the payload the last reading was explained by (kg)."""
        self.opening: float | None = None
        self.widest = 0.0
        self.closed = False
        """Whether the fingers are commanded closer than their widest opening (a part may be held)."""

    @property
    def holding(self) -> bool:
        """Whether a part may be held or changing: the fingers closed, or a change still learned."""
        return self.closed or self.grip > 0

    def command(self, opening: float) -> bool:
        """The commanded opening (m); whether the fingers open wider than before (what they held goes)."""
        opens = False
        if self.opening is not None and opening != self.opening:
            self.grip = self.payload_hold  # the fingers move: a part may be taken or let go
            opens = opening > self.opening
        self.opening = opening
        self.widest = max(self.widest, opening)
        self.closed = opening < self.widest - 1e-4
        return opens

    def changes(self, d: np.ndarray, var: np.ndarray, u: np.ndarray, gate: float) -> bool:
        """After the fingers moved: whether the residual ``d`` (counts, error variances ``var``)
        is a part taken or let go at the tool point (``u``: the wrench of one kilogram there), a
        change of the held mass that leaves every channel within ``gate`` deviations; if so the
        payload takes it (:attr:`taken`: the change, kg)."""
        w = 1.0 / var
        uu = float(u * w @ u)
        if uu <= 0.0:
            return False
        taken = float(d * w @ u) / uu
        mass = self.payload_kg + taken
        if not 0.0 <= mass <= self.payload_max:
            return False
        if not (np.abs(d - taken * u) <= gate * np.sqrt(var)).all():
            return False
        self.payload_kg, self.taken = mass, taken
        return True
