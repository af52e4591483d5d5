"""The Khepera's position mode: a position increment (pulses per wheel) turned into a
speed-limited trapezoidal move, both wheels on one profile, with speed commands every control
period (units: :mod:`robots.khepera`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from robots.khepera import PULSE_M, SPEED_UNIT_MPS, KheperaConfig

__all__ = ["PositionController"]


@dataclass
class _Move:
    start: tuple[float, float]
    """Target counts at the move's start (pulses, left and right)."""
    increment: tuple[float, float]
    """Pulses to add to each wheel (left, right)."""
    length: float
    """The larger |increment| (pulses): the profile runs along it."""
    duration: float
    """Profile duration (s)."""
    t: float = 0.0


class PositionController:
    """The Khepera's position mode: increments in pulses -> speed commands in units.

    Each move follows one trapezoidal profile (acceleration ``accel_mps2``, cruise
    ``max_speed_mps``, triangle if the move is short) along the larger of the two increments;
    the other wheel follows the same profile scaled by its own increment, so the robot drives an
    arc (a straight line or an in-place turn when the increments are equal or opposite). The
    real firmware profiles each wheel on its own; for rows of equal magnitude, as in every row of
    the dissertation's sequences, the two agree. The speed command is the profile's speed plus
    ``kp_per_s`` times the position error. Targets accumulate: a move starts from the previous
    target, not from where the wheels stopped, so residuals do not add up over a sequence.

    Args:
        config: the robot's config (profile, control period).
        counts: the encoder counts now ((2,) pulses), the first target.
    """

    def __init__(self, config: KheperaConfig, counts: np.ndarray) -> None:
        self.config = config
        left, right = (float(v) for v in counts)
        self._target = (left, right)
        self._move: _Move | None = None
        self._period_s = config.control_period_ms * 1e-3
        p = config.position
        self._vmax = p.max_speed_mps / PULSE_M
        self._accel = p.accel_mps2 / PULSE_M
        self._pulse_per_s_to_units = PULSE_M / SPEED_UNIT_MPS

    @property
    def target(self) -> np.ndarray:
        """Where the wheels are to be at the end of the current move ((2,) pulses)."""
        return np.array(self._target)

    @property
    def done(self) -> bool:
        """No move under way."""
        return self._move is None

    def start(self, increment: np.ndarray) -> None:
        """Begin a move of ``increment`` ((2,) pulses, left and right) from the current target."""
        try:
            il, ir = (float(v) for v in increment)
        except (TypeError, ValueError):
            raise ValueError(f"position increment: expected 2 pulse counts (left, right), got {increment!r}") from None
        if not (math.isfinite(il) and math.isfinite(ir)):
            raise ValueError(f"position increment: pulse counts must be finite, got {(il, ir)}")
        length = max(abs(il), abs(ir))
        t_acc = self._vmax / self._accel
        if length >= self._vmax * t_acc:
            duration = length / self._vmax + t_acc
        else:
            duration = 2 * math.sqrt(length / self._accel)
        tl, tr = self._target
        self._move = _Move((tl, tr), (il, ir), length, duration)
        self._target = (tl + il, tr + ir)

    def _profile(self, t: float, move: _Move) -> tuple[float, float]:
        """Fraction of the move done and its rate (1/s) at time t into the move."""
        if move.length == 0 or t >= move.duration:
            return 1.0, 0.0
        a, T, L = self._accel, move.duration, move.length
        v = min(self._vmax, a * T / 2)
        t_acc = v / a
        if t < t_acc:
            s, ds = 0.5 * a * t * t, a * t
        elif t > T - t_acc:
            r = T - t
            s, ds = L - 0.5 * a * r * r, a * r
        else:
            s, ds = 0.5 * a * t_acc * t_acc + v * (t - t_acc), v
        return s / L, ds / L

    def update(self, counts: np.ndarray) -> np.ndarray:
        """Advance one control period and return the speed command ((2,) units, left and right).

        ``counts`` are the encoder counts the controller sees now ((2,) pulses).
        """
        cl, cr = (float(v) for v in counts)
        tl, tr = self._target
        move = self._move
        if move is None:
            rl, rr, vl, vr = tl, tr, 0.0, 0.0
        else:
            move.t += self._period_s
            frac, dfrac = self._profile(move.t, move)
            (sl, sr), (il, ir) = move.start, move.increment
            rl, rr, vl, vr = sl + il * frac, sr + ir * frac, il * dfrac, ir * dfrac
            tol = self.config.position.tolerance_pulses
            if move.t >= move.duration and abs(tl - cl) <= tol and abs(tr - cr) <= tol:
                self._move = None
                return np.zeros(2)
        kp, scale = self.config.position.kp_per_s, self._pulse_per_s_to_units
        return np.array([(vl + kp * (rl - cl)) * scale, (vr + kp * (rr - cr)) * scale])
