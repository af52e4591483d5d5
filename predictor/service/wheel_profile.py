"""The position mode's move profile, followed from the wheels' plan terms without the desired command.

The Khepera's position mode drives both wheels of a move on one trapezoidal speed profile of
the move's acceleration (a triangle when the move is too short to reach cruise speed): a wheel
of increment ``i`` on a move of length ``L`` (the larger increment) has the reference position
``r = start + i * frac(t)`` and speed ``i * dfrac(t)``, and the command's plan term is
``s = sigma * speed + gain * r`` (``sigma``: speed units per pulse/s,
:data:`common.devices.KHEPERA_SPEED_UNIT_PULSES_PER_S`; ``gain``: the feedback gain). Written
with ``A = a * i / L`` (pulses/s², one number per wheel and move) and the profile's duration
``T`` (shared by both wheels)::

    s(t) = S + A * (gain t² / 2 + sigma t)                                 t <= T / 2
    s(t) = S + A * (gain T² / 4 - gain (T - t)² / 2 + sigma (T - t))       T / 2 < t < T
    s(t) = S + A * gain T² / 4                                             t >= T

with ``t`` the time, in whole control periods, since the period before the move's first command
(the period whose commands were both exactly 0: the last move's end), and ``S`` the last plan
term read on the last move's ended profile. :class:`MoveProfile` learns ``A`` of each wheel from
two values on one parabola beside ``S`` (three without it), or from two past the apex at the
mode's acceleration (the largest ``A`` learned), and ``T`` from values past the apex of two
periods; from then on a healthy plan term is known to rounding for the rest of the move, however
long a fault lasts on one wheel or both, and the encoder counts tell the period the controller
ends the move (each wheel within the mode's tolerance of its target, the profile run), so the
next move's start and its time are known exactly whatever its commands read. Before that, what
the device allows decides where it can (:class:`~predictor.service.wheel_move.MoveLimits`): in a
move begun exactly, the longer wheel's healthy values lie on a triangle of a whole number of
pulses at the mode's acceleration (the device's, until a move confirms its own) until the
longest acceleration is over, so values of no wheel on one are failed; no wheel accelerates
faster than the mode; on a move of known duration each wheel moves by a whole number of
pulses; a move under way has no held, repeated or zero command (unless the wheel rests beside
one that moves: a pivot); a move ends only where the counts let it (docs/service.md, "Without
the desired command"). A triangle move only: a move that reaches cruise speed (longer than the
dissertation's rows) confirms no ``T``, and the watcher's other evidence judges it.
"""

from __future__ import annotations

import math

from predictor.service.wheel_move import MoveLimits, MoveState
from predictor.service.wheel_shape import fit_free, fit_from_start, fit_past_apex, next_move_start

__all__ = ["MoveProfile", "MoveState"]


class MoveProfile(MoveLimits):
    """Both wheels' plan terms through one move of the position mode (module docstring).

    :meth:`judge` returns, per wheel, ``(plan, failed, exact)``: the plan term the profile expects
    (None: not known yet), whether the value is off it by more than ``tolerance`` (None: no
    verdict), and whether that plan term is exact (the value is on the profile's known part).

    A value that repeats one of the wheel's last :attr:`REPEATS` commands, or reads exactly 0
    (the signatures of stuck, delayed and dead commands, which can fall on a parabola by the
    round numbers they are made of), is judged but never used to learn a profile.
    """

    __slots__ = ()

    def judge(self, t_ns: int, values: list[float], sums: list[float], valid: list[bool],
              counts: list[float] | None = None) -> list[tuple[float | None, bool | None, bool]]:
        """The verdict on one set of commands ``values`` whose plan terms are ``sums`` (``valid``:
        finite and in range; ``counts``: the encoder counts the controller computed them from),
        then the profile updated with it. Where the whole profile is known and the counts are
        within the mode's tolerance of the targets, the move ends now: the commands are exactly
        0 (:meth:`_end_told`). Elsewhere, where the move may have ended, commands exactly 0 on
        every wheel (or on some, the others off the profile) are its end (healthy), and the next
        move's profile starts."""
        n = self.n
        if self.t0 is None:
            return [(None, None, False)] * n
        if self.lost:
            if all(v == 0.0 for v in values):
                self._new_move(t_ns, [None] * n, ended=True)
            return [(None, None, False)] * n
        plain = [ok and v != 0.0 and v not in r for v, ok, r in zip(values, valid, self.recent)]
        for v, r in zip(values, self.recent):
            r.append(v)
            del r[:-self.REPEATS]
        out = self._judge(t_ns, values, sums, valid, plain, counts)
        self.off_run = self.off_run + 1 if any(f is not False for _, f, _ in out) else 0
        return out

    def _judge(self, t_ns, values, sums, valid, plain, counts):
        n = self.n
        t = self._secs(t_ns - self.t0)
        plans = self.plans(t)
        told = self._end_told(t, counts)
        # a move begun exactly, no wheel confirmed: does any value lie on a triangle at the
        # mode's acceleration (or both at rest)?
        blind = self.exact and t <= self.rise + 1e-9 and all(a is None for a in self.accel)
        plausible = blind and self._plausible(t, sums, valid, plain, counts)
        if self.tentative:  # the first command seen: a move's first, or one of a move under way?
            self.tentative = False
            if blind and not plausible:
                self.exact = blind = False
        if told and (all(v == 0.0 for v in values)
                     or not all(ok and abs(s - p) <= self.tol for s, ok, p in zip(sums, valid, plans))):
            # the counts say the controller ends the move now: commands of exactly 0 (values on
            # the ended profile that are not: its clock read a hair before the profile's end)
            self._new_move(t_ns, [self.final(i) for i in range(n)], ended=True, exact=True)
            return [(s - v if ok else None, not (ok and v == 0.0), ok) for v, s, ok in zip(values, sums, valid)]
        if told is None and self.duration is None and None not in self.accel and all(plain) and not any(
                self._on_move(i, t, s) for i, s in enumerate(sums)):
            lengths = self._end_lengths(t, counts)
            if lengths:  # off the move, where its counts say it may have ended: it ended now
                top = max(abs(a) for a in self.accel)
                options = [[S + A * self.gain * L / top for S, A in zip(self.base, self.accel)] for L in lengths]
                self._new_move(t_ns, [None] * n, ended=True)
                self.options = options
                return [(None, True, False)] * n
        if told is None and self.may_end(t) and any(v == 0.0 for v in values) and all(
                v == 0.0 or not ok or (p is not None and abs(s - p) > self.tol)
                for v, s, ok, p in zip(values, sums, valid, plans)) and (all(v == 0.0 for v in values) or any(
                v == 0.0 and (p is None or abs(s - p) > self.tol) for v, s, p in zip(values, sums, plans))) and all(
                v != 0.0 or self._near_end(i, t, s) for i, (v, s) in enumerate(zip(values, sums))) and self._may_stop(
                t, counts):
            # the move's end: every command exactly 0, or some (not where the profile's catch-up
            # reads 0 too) while the others are off the profile; each wheel near its target
            self._new_move(t_ns, [self.final(i) for i in range(n)], ended=True)
            return [(None, v != 0.0 or None, False) for v in values]
        if any(v != 0.0 for v in values) and (plausible or not blind):
            self.moved = True  # (a move begun exactly has begun when its values say so)
        out: list[tuple[float | None, bool | None, bool]] = []
        pending: list[tuple[int, float]] = []
        if self.duration is None:  # a wheel still on its parabola puts the apex after now for both
            for S, A, s, ok in zip(self.base, self.accel, sums, valid):
                if A is not None and ok and abs(s - S - A * self.law.rising(t)) <= self.tol:
                    self.apex_after = max(self.apex_after, t)
        for i in range(n):
            s, ok = sums[i], valid[i]
            A = self.accel[i]
            if A is None:
                if plain[i] and self._learn(i, t_ns, s, self.start[i] is not None and self._on_top(
                        i, t, s - 2.0 * values[i], counts)):
                    return self._judge(t_ns, values, sums, valid, plain, counts)  # the move's start moved
                if self.accel[i] is not None:  # confirmed by this value
                    out.append((s, False, True))
                elif not plain[i] and ok and self.ended and not self.may_end(t) and not (
                        self.start[i] is not None and abs(s - self.start[i]) <= self.tol
                        and any(a is not None for a in self.accel)):
                    # held, late or 0 in a move under way (not a wheel at rest beside one that moves)
                    out.append((None, True, False))
                elif ok and not self._share(i, t, s):
                    out.append((None, True, False))  # no whole increment of the move puts it there
                else:
                    out.append((None, self._beyond(i, t, s) or None, False))
                continue
            S = self.base[i]
            T = self.duration
            if T is not None:
                plan = S + A * self.law.shape(t, T)
                off = not (ok and abs(s - plan) <= self.tol)
                if not off and t >= T:
                    self.ends[i] = s
                # off an ended profile: a fault, or the next move, its end not seen
                out.append((plan, None if off and plain[i] and t >= T else off, True))
                continue
            plan = S + A * self.law.rising(t)
            if ok and abs(s - plan) <= self.tol:
                out.append((plan, False, True))
                self.apex_after = max(self.apex_after, t)
                continue
            found = self._durations_at((s - S) / A, t) if ok and A != 0.0 else []
            found = [T for T in found if self._whole(T)]
            if not found:
                out.append((plan, True, False))
                continue
            if plain[i]:
                pending.append((i, found[0]))
            # a repeated command past the apex is a held or late one (a healthy one changes)
            out.append((S + A * self.law.shape(t, found[0]), None if plain[i] else True, False))
        if told is False:  # the counts say the move goes on: off its ended profile is failed
            out = [(p, True if f is None else f, e) for p, f, e in out]
        elif self.duration is not None and t >= self.duration:
            strays = [f is None for _, f, _ in out]
            if any(strays) and self._resync(t_ns, sums, strays):
                return self._judge(t_ns, values, sums, valid, plain, counts)
            if not all(strays):  # a wheel on the profile, or failed whatever move it is: the move goes on
                out = [(p, True if f is None and e else f, e) for p, f, e in out]
                self.stray = 0
            else:
                # the next move, begun after the profile's end, is still within the mode's
                # acceleration of its start
                reach = self.top * self.law.rising(t - self.duration) * (1 + 1e-6) + self.tol
                finals = [self.final(i) for i in range(n)]
                out = [(p, True if f is None and F is not None and abs(s - F) > reach else f, e)
                       for (p, f, e), s, F in zip(out, sums, finals)]
                self.stray += 1
                if self.stray >= 2:
                    self.lost = True
        if blind and not plausible and all(a is None for a in self.accel):
            # no wheel on a profile at the mode's acceleration from the known start: the longer
            # wheel is failed, and which one that is the commands do not tell
            out = [(p, True, e) for p, f, e in out]
        for i, T in pending:  # a value past the apex: its T, confirmed by a second period's
            if self.duration is not None:
                break
            if self.candidate is not None and self.candidate_t != t and abs(T - self.candidate) <= 1e-9:
                self.duration = T
            elif self.candidate is None or self.candidate_t != t:
                self.candidate, self.candidate_t = T, t
        if pending and self.duration is not None:  # confirmed now: judge this period's other values by it
            plans = self.plans(t)
            out = [(q, not (ok and abs(s - q) <= self.tol), True) if f is None and q is not None else (p, f, e)
                   for (p, f, e), q, s, ok in zip(out, plans, sums, valid)]
        return out

    def _durations_at(self, y: float, t: float) -> list[float]:
        return self.law.durations(y, t, self.apex_after)

    def _learn(self, i: int, t_ns: int, s: float, mirrored: bool = False) -> bool:
        """Wheel ``i``'s value ``s`` at ``t_ns`` while its profile is not known. From the known
        start, two values on its profile confirm it (the move's start shifted by up to
        :attr:`shifts` periods earlier while no wheel is confirmed), or two past the apex at the
        mode's acceleration; without a start, three. Returns whether the move's start moved."""
        pts, F, law, secs = self.points[i], self.start[i], self.law, self._secs
        if F is not None:
            alone = all(a is None for a in self.accel) and self.duration is None
            found = fit_from_start(law, secs, F, pts, t_ns, s, self.t0, self.shifts if alone else 0,
                                   self.period_ns, self.duration, self.top, self.FIT, mirrored)
            if found is not None:
                z, A = found
                moved, self.t0 = z != self.t0, z
                self._confirm(i, A, F, secs(t_ns - z))
                return moved
            if self.duration is None and self.top is not None:
                found = fit_past_apex(law, secs, F, pts, t_ns, s, self.t0, self.apex_after, self.top, self.tol,
                                      self.FIT)
                if found is not None:
                    self.duration = found[1]
                    self._confirm(i, found[0], F, secs(t_ns - self.t0))
                    return False
        elif self.options:  # the last move's length not known: its first wheel confirmed tells
            for option in self.options:
                found = fit_from_start(law, secs, option[i], pts, t_ns, s, self.t0, self.shifts, self.period_ns,
                                       self.duration, self.top, self.FIT, mirrored)
                if found is not None:
                    z, A = found
                    moved, self.t0 = z != self.t0, z
                    self.start, self.options = option, []
                    self._confirm(i, A, option[i], secs(t_ns - z))
                    return moved
        else:
            found = fit_free(law, secs, pts, t_ns, s, self.t0, self.duration, self.top, self.FIT)
            if found is not None:
                self._confirm(i, found[0], found[1], secs(t_ns - self.t0))
                return False
        pts.append((t_ns, s))
        del pts[:-self.MAX_POINTS]
        return False

    def _resync(self, t_ns: int, sums: list[float], off: list[bool]) -> bool:
        """Values off an ended profile: do a wheel's last two follow a next move that began at a
        period from the profile's end on (its end not seen)? Then follow that move."""
        finals = [self.final(i) for i in range(self.n)]
        p = self.period_ns
        first = self.t0 + p * math.ceil((self.duration - 1e-9) / self._secs(p)) - p
        found = None
        for i in range(self.n):
            pts = self.after[i]
            if not off[i] or finals[i] is None:
                continue
            pts.append((t_ns, sums[i]))
            del pts[:-4]
            if found is None:
                found = next_move_start(self.law, self._secs, finals[i], pts, first, p, self.top, self.FIT)
        if found is None:
            return False
        seen = self.after
        self._new_move(found, finals)
        for i in range(self.n):  # learn the new move from its values before this one
            for tp, sp in seen[i]:
                if found < tp < t_ns:
                    self._learn(i, tp, sp)
        return True
