"""The common shape of a sensor: read truth, apply the device model, corrupt, hand out both.

Every sensor in celltwin is sampled on its own period (a whole number of physics steps) and
returns a :class:`Reading` that carries the clean device value (``true``: what a healthy
device would report, its noise and quantisation included) beside what the rest of the cell
sees (``observed``: after the corrupt slot, where the fault layer plugs in). The fault layer
never imports a robot: it is handed arrays through :data:`Corrupter`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

__all__ = ["Corrupter", "Reading", "identity"]

Corrupter = Callable[[np.ndarray, int], np.ndarray]
"""``corrupt(value, t_ns) -> observed``: the fault layer's slot. Must not modify ``value`` in place."""


def identity(value: np.ndarray, t_ns: int) -> np.ndarray:
    """The corrupt slot when no fault is configured."""
    return value


@dataclass(frozen=True)
class Reading:
    """One sample of one stream.

    Attributes:
        stream: stream name, also its log topic (``agv/ir``, ``arm/wrench``...).
        t_ns: simulated time of the sample (ns).
        true: the healthy device's value, fixed shape, device units.
        observed: what the cell sees after the corrupt slot; same shape and units.
    """

    stream: str
    t_ns: int
    true: np.ndarray
    observed: np.ndarray
