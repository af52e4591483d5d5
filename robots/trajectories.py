"""The dissertation's wheel-command sequences and the kinematic model that predicts them.

A sequence is a list of rows ``(left, right)`` of position increments in encoder pulses
(1 pulse = 0.08 mm of wheel travel), executed one after the other by the Khepera's position
mode. The two sequences are read row by row from the dissertation's Tables 5 and 6, exactly:

- ``m_shaped``: turn, go, turn back, go... (opposite increments turn in place, equal ones drive
  straight);
- ``labyrinth``: go, turn, go, turn... with shrinking legs and a short straight finish.

With the Khepera II geometry (0.08 mm per pulse, 52.6 mm track width) a ±150 pulse row turns
by 2 * 12 mm / 52.6 mm = 26.1 degrees, a ±124 row by 21.6 degrees, and a 200 pulse row drives
16 mm. Read this way the M-shaped rows alternate between headings +26 and 0 degrees (a rising
staircase of four 16 mm legs, ending turned by +26 degrees) and the labyrinth turns left six times
by 21.6 degrees; the numbers are kept exactly as the dissertation gives them.

The kinematic model is the differential-drive unicycle: a row moves the left and right
wheels by ``sl`` and ``sr`` metres, the robot by ``ds = (sl + sr) / 2`` along an arc of heading
change ``dtheta = (sr - sl) / b``, integrated exactly (the position mode drives both wheels on
one profile, so a row is an arc of constant curvature).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from common.registry import Registry
from robots.khepera import PULSE_M

__all__ = [
    "LABYRINTH",
    "M_SHAPED",
    "SEQUENCES",
    "IncrementSequence",
    "arc_pose",
    "arc_step",
    "register_sequence",
    "unicycle_poses",
]


@dataclass(frozen=True)
class IncrementSequence:
    """Rows of wheel position increments.

    Attributes:
        name: stable name (``m_shaped``, ``labyrinth``).
        left: left-wheel increments (pulses), one per row.
        right: right-wheel increments (pulses), one per row.
        source: where the numbers come from.
    """

    name: str
    left: tuple[int, ...]
    right: tuple[int, ...]
    source: str = ""

    def __post_init__(self) -> None:
        if len(self.left) != len(self.right):
            raise ValueError(f"sequence {self.name!r}: {len(self.left)} left rows but {len(self.right)} right rows")

    @property
    def rows(self) -> np.ndarray:
        """(n, 2) increments in pulses, columns (left, right)."""
        return np.array([self.left, self.right], dtype=np.int64).T

    def __len__(self) -> int:
        return len(self.left)


SEQUENCES: Registry[IncrementSequence] = Registry("sequence")
"""Every known sequence by name (see :func:`register_sequence`)."""


def register_sequence(seq: IncrementSequence) -> IncrementSequence:
    """Add ``seq`` to :data:`SEQUENCES` under its name (names are unique)."""
    return SEQUENCES.add(seq.name, seq)


M_SHAPED = register_sequence(
    IncrementSequence(
        name="m_shaped",
        left=(-150, 200, 150, 200, -150, 200, 150, 200, -150),
        right=(150, 200, -150, 200, 150, 200, -150, 200, 150),
        source="dissertation, Table 5 (M-shaped trajectory), read row by row",
    )
)
LABYRINTH = register_sequence(
    IncrementSequence(
        name="labyrinth",
        left=(200, -124, 200, -124, 150, -124, 150, -124, 100, -124, 100, -124, 20, 20, 10),
        right=(200, 124, 200, 124, 150, 124, 150, 124, 100, 124, 100, 124, 20, 20, 10),
        source="dissertation, Table 6 (labyrinth trajectory), read row by row",
    )
)


def arc_pose(x: float, y: float, th: float, sl: float, sr: float, axle_width: float) -> tuple[float, float, float]:
    """The pose ``(x, y, yaw)`` (m, m, rad, world frame) after the wheels roll ``sl`` and ``sr`` (m)
    along one constant-curvature arc: plain floats, for control loops."""
    ds = (sl + sr) / 2
    dth = (sr - sl) / axle_width
    if abs(dth) < 1e-12:
        return x + ds * math.cos(th), y + ds * math.sin(th), th
    radius = ds / dth
    return x + radius * (math.sin(th + dth) - math.sin(th)), y - radius * (math.cos(th + dth) - math.cos(th)), th + dth


def arc_step(pose: np.ndarray, sl: float, sr: float, axle_width: float) -> np.ndarray:
    """The pose after the wheels roll ``sl`` and ``sr`` (m) along one constant-curvature arc.

    ``pose`` is ``(x, y, yaw)`` in the world frame (m, m, rad); so is the result.
    """
    x, y, th = (float(v) for v in pose)
    return np.array(arc_pose(x, y, th, float(sl), float(sr), axle_width))


def unicycle_poses(
    rows: np.ndarray,
    axle_width: float,
    start: tuple[float, float, float] = (0.0, 0.0, 0.0),
    pulse_m: float = PULSE_M,
    step: Callable[[np.ndarray, float, float, float], np.ndarray] = arc_step,
) -> np.ndarray:
    """Poses predicted by the kinematic model before and after each row.

    Args:
        rows: (n, 2) increments in pulses (left, right).
        axle_width: track width (m).
        start: the start pose (x, y, yaw), world frame.
        pulse_m: wheel travel per pulse (m).

    Returns:
        (n + 1, 3) poses ``(x, y, yaw)``, the start first; yaw is unwrapped (accumulates).
    """
    poses = [np.asarray(start, dtype=float)]
    for left, right in np.asarray(rows, dtype=float):
        poses.append(step(poses[-1], left * pulse_m, right * pulse_m, axle_width))
    return np.array(poses)
