"""The wrench watcher's checks on one reading as pure functions of lists of Python floats (six
values: cheaper than numpy calls), each giving its array version's value in
:mod:`predictor.service.wrench_checks` to the bit: the same operations in the same order, and the
sums of products by ``np.dot`` as the array versions' ``@`` (BLAS, whose fused multiply-adds
Python's floats cannot give). The float path of :mod:`predictor.service.wrench_fast` and the
contact's :meth:`~predictor.service.wrench_contact.ContactTracker.step_floats` read them.
"""

from __future__ import annotations

import math

import numpy as np

from predictor.service.wrench_checks import GAIN_MAX, LOAD_COUNTS, RF, RT, TOOL_R, TOOL_Z, WHOLE

__all__ = ["clip_to_range", "factor_floats", "point_contact_floats", "pulls_floats", "siblings_floats",
           "torque_tol_floats"]


def factor_floats(v: list[float], e: list[float], sd: list[float], gate: float, gate_flagged: float) -> float | None:
    """:func:`~predictor.service.wrench_checks.factor` on lists of floats (its sums of products
    by ``np.dot``, as the array version's ``@``)."""
    if not any(abs(x) > LOAD_COUNTS for x in e):
        return None
    w = [1.0 / (s * s) for s in sd]
    k = float(np.dot([a * b for a, b in zip(v, w)], e)) / float(np.dot([a * b for a, b in zip(e, w)], e))
    if abs(k) > GAIN_MAX:
        return None
    bound = gate_flagged * max(1.0, abs(k))
    if not all(abs(a - k * b) <= bound * s for a, b, s in zip(v, e, sd)):
        return None
    return k if any(abs((k - 1.0) * b) > gate * s for b, s in zip(e, sd)) else None


def siblings_floats(v: list[float], e: list[float], d: list[float], r: list[float], sd: list[float],
                    gross: list[bool], gate: float, gate_flagged: float) -> list[bool]:
    """:func:`~predictor.service.wrench_checks.siblings` of a finite reading, on lists of floats."""
    n = len(v)
    others = [not g for g in gross]
    if not any(others):
        return [False] * n
    g = [i for i in range(n) if gross[i]]
    if g:
        vg, eg, dg = [v[i] for i in g], [e[i] for i in g], [d[i] for i in g]
        if len(g) >= 2 and factor_floats(vg, eg, [sd[i] for i in g], gate, gate_flagged) is not None:
            return others  # a gain or a sign flip: the amplifier scales every channel
        k = factor_floats(v, e, sd, gate, gate_flagged)
        if k is not None and not 0.0 <= k <= 1.0:
            # the expectation amplified or reversed on every channel, if it explains the others better
            better = [(a / s) * (a / s) - ((x - k * b) / s) * ((x - k * b) / s) for x, b, a, s in zip(v, e, d, sd)]
            if sum(b for b, o in zip(better, others) if o) > gate_flagged**2:
                return others
        spread = max(dg) - min(dg)
        largest = 0.1 * max(abs(x) for x in dg)
        if len(g) >= WHOLE and spread > largest:
            return others  # most channels off the model in no common offset: the whole reading is
        candidates = []
        if all(x == 0 for x in vg):
            candidates.append([0.0] * n)
        if len(g) == 1 and any(abs(x) > LOAD_COUNTS for x in eg):
            ratio = vg[0] / eg[0]
            candidates.append([ratio * b for b in e])
        if len(g) >= 2 and spread <= largest:
            offset = float(np.median(dg))
            candidates.append([b + offset for b in e])
        if candidates:
            out = [False] * n
            for h in candidates:
                out = [o or (t and abs(x - c) < 0.5 * abs(a) and ri > 1.0)
                       for o, t, x, c, a, ri in zip(out, others, v, h, d, r)]
            return out
    return [t and ri > gate_flagged for t, ri in zip(others, r)]


def clip_to_range(e: list[float], var: list[float], inertia: list[float], readings, share: list[float]) -> list[float]:
    """:meth:`~predictor.service.wrench_checks.RecentRange.clip` on lists of floats (``readings``:
    the range's last accepted readings, ``share``: its shares of the inertial load)."""
    if not readings:
        return e
    out = []
    for b, column, v, i, s in zip(e, zip(*readings), var, inertia, share):
        margin = 3.0 * math.sqrt(v) + s * abs(i)
        lo, hi = min(column) - margin, max(column) + margin
        out.append(min(max(b, lo), hi))
    return out


def point_contact_floats(d: list[float], torque_tol: float, torsion: float = 0.1) -> bool:
    """:func:`~predictor.service.wrench_checks.point_contact` of a change ``d`` (six counts)."""
    F = [a * RF for a in d[:3]]
    T = [a * RT for a in d[3:]]
    f2 = float(np.dot(F, F))
    if f2 < 1e-6:
        return False
    f = math.sqrt(f2)
    along = float(np.dot(T, F)) / f
    if abs(along) > torque_tol + torsion * math.sqrt(float(np.dot(T, T))):
        return False
    # the point nearest the sensor's origin on the line of action (np.cross's arithmetic)
    p0 = [(F[1] * T[2] - F[2] * T[1]) / f2, (F[2] * T[0] - F[0] * T[2]) / f2, (F[0] * T[1] - F[1] * T[0]) / f2]
    u = [a / f for a in F]
    if abs(u[2]) < 1e-3:
        return TOOL_Z[0] <= p0[2] <= TOOL_Z[1] and math.hypot(p0[0], p0[1]) <= TOOL_R
    lo, hi = sorted(((TOOL_Z[0] - p0[2]) / u[2], (TOOL_Z[1] - p0[2]) / u[2]))
    lam = -(p0[0] * u[0] + p0[1] * u[1]) / max(u[0] ** 2 + u[1] ** 2, 1e-12)
    lam = min(max(lam, lo), hi)
    return math.hypot(p0[0] + lam * u[0], p0[1] + lam * u[1]) <= TOOL_R


def pulls_floats(force: list[float], var: list[float]) -> bool:
    """:func:`~predictor.service.wrench_checks.pulls` of a force (three N)."""
    return force[2] > 0.3 * math.sqrt(float(np.dot(force, force))) + 3.0 * math.sqrt(var[2]) * RF


def torque_tol_floats(var: list[float]) -> float:
    """:func:`~predictor.service.wrench_checks.torque_tol` of six variances."""
    return 4.0 * math.sqrt(max(var[3:])) * RT
