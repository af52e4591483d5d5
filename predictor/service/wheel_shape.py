"""The position mode's speed profile as plain arithmetic, and the searches that find a move's
profile from a wheel's values (:class:`~predictor.service.wheel_profile.MoveProfile` holds the
state and the verdicts).

A wheel's plan term on a move is ``S + A * shape(t, T)`` (:class:`ProfileShape`; ``t`` in
seconds since the period before the move's first command, ``T`` the profile's duration, ``A``
the acceleration times the wheel's share of the move, pulses/s²). Values are ``(t_ns, s)``
pairs; ``secs`` turns a time difference (ns) into the controller's time (s, whole periods).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

__all__ = ["MOVED", "ProfileShape", "fit_free", "fit_from_start", "fit_past_apex", "next_move_start"]

MOVED = 0.1
"""The least change (speed units) of a wheel's plan term between two values that confirm a
profile (a wheel held still, or a stuck command whose wheel does not move, reads one value)."""

Points = Sequence[tuple[int, float]]
Secs = Callable[[int], float]


class ProfileShape:
    """The profile's shape in time for ``gain`` (speed units per pulse) and ``sigma`` (speed units
    per pulse/s): ``gain t² / 2 + sigma t`` up to the apex ``T / 2``, mirrored after it, flat at
    ``gain T² / 4`` from ``T`` on."""

    __slots__ = ("gain", "sigma")

    def __init__(self, gain: float, sigma: float) -> None:
        self.gain, self.sigma = gain, sigma

    def rising(self, t: float) -> float:
        return self.gain * t * t / 2 + self.sigma * t

    def shape(self, t: float, T: float) -> float:
        if t >= T:
            return self.gain * T * T / 4
        if t <= T / 2:
            return self.rising(t)
        r = T - t
        return self.gain * T * T / 4 - self.gain * r * r / 2 + self.sigma * r

    def h(self, t: float, T: float | None) -> float:
        """The shape at ``t``: the parabola while ``T`` is not known."""
        return self.rising(t) if T is None else self.shape(t, T)

    def durations(self, y: float, t: float, apex_after: float) -> list[float]:
        """The durations T for which the shape reaches ``y`` (= (s - S) / A) at ``t`` past the apex,
        T / 2 not before ``apex_after`` and not after ``t``."""
        g, lo = self.gain, 2.0 * apex_after - 1e-6
        out = []
        # past the apex, not ended: -g/4 T² + (g t + sigma) T - (g t² / 2 + sigma t + y) = 0
        a, b, c = -g / 4, g * t + self.sigma, -(g * t * t / 2 + self.sigma * t + y)
        d = b * b - 4 * a * c
        if d >= 0:
            for root in ((-b + math.sqrt(d)) / (2 * a), (-b - math.sqrt(d)) / (2 * a)):
                if max(t - 1e-6, lo) <= root <= 2 * t + 1e-6:
                    out.append(root)
        if y > 0:  # ended: y = g T² / 4
            root = math.sqrt(4 * y / g)
            if lo <= root <= t + 1e-6:
                out.append(root)
        return out

    def refine(self, F: float, a: tuple[float, float], b: tuple[float, float], T: float) -> float:
        """The duration (near ``T``) for which one profile from ``F`` passes through the values
        ``a`` and ``b`` (``(t, s)``, both past the apex): a few secant steps."""
        (ta, sa), (tb, sb) = a, b

        def f(x: float) -> float:
            return (sa - F) * self.shape(tb, x) - (sb - F) * self.shape(ta, x)

        x0, x1 = T, T * (1 + 1e-6)
        f0, f1 = f(x0), f(x1)
        for _ in range(6):
            if f1 == f0:
                break
            x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
            f1 = f(x1)
        return x1


def _fits(A: float, top: float | None) -> bool:
    return top is None or abs(A) <= top * (1 + 1e-6)


def fit_from_start(law: ProfileShape, secs: Secs, F: float, pts: Points, t_ns: int, s: float, t0: int,
                   shifts: int, period_ns: int, T: float | None, top: float | None,
                   fit: float, mirrored: bool = False) -> tuple[int, float] | None:
    """A profile from the start ``F`` through the value ``(t_ns, s)`` and an earlier one of
    ``pts``, within ``fit``, or through the value alone at the mode's acceleration ``top``
    unless it is ``mirrored`` (its command reversed lies on a profile at ``top`` too: a wheel
    on its target, or a short move's round numbers): ``(z, A)``, the move begun at ``z``
    (``t0`` or up to ``shifts`` periods before it)."""
    if abs(s - F) <= MOVED:
        return None
    for d in range(shifts + 1):
        z = t0 - d * period_ns
        h = law.h(secs(t_ns - z), T)
        if h <= 0:
            continue
        A = (s - F) / h
        if not _fits(A, top):
            continue
        if d == 0 and top is not None and abs(abs(s - F) - top * h) <= fit and not mirrored:
            return z, A
        for tj, sj in pts:
            if abs(sj - F) > MOVED and abs(s - sj) > MOVED and abs(F + A * law.h(secs(tj - z), T) - sj) <= fit:
                return z, A
    return None


def fit_past_apex(law: ProfileShape, secs: Secs, F: float, pts: Points, t_ns: int, s: float, t0: int,
                  apex_after: float, top: float, tol: float, fit: float) -> tuple[float, float] | None:
    """With the profile's duration not known: a profile of acceleration ``±top`` from ``F``
    through the value and an earlier one past the apex (within ``tol``), then both fixing ``A``
    and ``T`` (within ``fit``): ``(A, T)``."""
    if abs(s - F) <= MOVED:
        return None
    t = secs(t_ns - t0)
    for A in (top, -top):
        for T in law.durations((s - F) / A, t, apex_after):
            for tj, sj in pts:
                tj_s = secs(tj - t0)
                if abs(sj - F) > MOVED and abs(s - sj) > MOVED and tj_s > T / 2 and \
                        abs(F + A * law.shape(tj_s, T) - sj) <= tol:
                    # the acceleration learned carries its fit's rounding: the two values fix A and T
                    T = law.refine(F, (tj_s, sj), (t, s), T)
                    A = (s - F) / law.shape(t, T)
                    if abs(F + A * law.shape(tj_s, T) - sj) <= fit:
                        return A, T
    return None


def fit_free(law: ProfileShape, secs: Secs, pts: Points, t_ns: int, s: float, t0: int, T: float | None,
             top: float | None, fit: float) -> tuple[float, float] | None:
    """Without a start: three values on one profile (the value and two of ``pts``): ``(A, S)``."""
    h = law.h(secs(t_ns - t0), T)
    for j in range(len(pts)):
        hj, sj = law.h(secs(pts[j][0] - t0), T), pts[j][1]
        for k in range(j + 1, len(pts)):
            hk, sk = law.h(secs(pts[k][0] - t0), T), pts[k][1]
            if hk == hj or h == hj or abs(s - sj) <= MOVED or abs(sk - sj) <= MOVED:
                continue
            A = (sk - sj) / (hk - hj)
            if abs(sj + A * (h - hj) - s) <= fit:
                A = (s - sj) / (h - hj)
                if _fits(A, top):
                    return A, sj - A * hj
    return None


def next_move_start(law: ProfileShape, secs: Secs, F: float, pts: Points, z: int, period_ns: int,
                    top: float | None, fit: float) -> int | None:
    """The period ``z`` or later at which a move from ``F`` began whose parabola passes through
    the last value of ``pts`` at the mode's acceleration ``top``, or through its last two values
    (both after it), if any."""
    tb, sb = pts[-1]
    if abs(sb - F) <= MOVED:
        return None
    ta, sa = pts[-2] if len(pts) > 1 else (tb, sb)
    two = len(pts) > 1 and abs(sa - F) > MOVED and abs(sb - sa) > MOVED
    while z <= tb - period_ns:
        h = law.rising(secs(tb - z))
        A = (sb - F) / h
        if top is not None and abs(abs(sb - F) - top * h) <= fit:
            return z  # the longer wheel's: the mode's own acceleration
        if two and z <= ta - period_ns and _fits(A, top) and abs(F + A * law.rising(secs(ta - z)) - sa) <= fit:
            return z
        z += period_ns
    return None
