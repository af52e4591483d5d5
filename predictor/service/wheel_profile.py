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
long a fault lasts on one wheel or both. Before that, what the device allows decides where it
can: no wheel accelerates faster than the mode, a move is a whole number of pulses long, a move
under way has no held, repeated or zero command, a move ends with each wheel near its target
(docs/service.md, "Without the desired command"). A triangle move only: a move that reaches
cruise speed (longer than the dissertation's rows) confirms no ``T``, and the watcher's other
evidence judges it.
"""

from __future__ import annotations

import math

from predictor.service.wheel_shape import ProfileShape, fit_free, fit_from_start, fit_past_apex, next_move_start

__all__ = ["MoveProfile", "MoveState"]


class MoveState:
    """What :class:`MoveProfile` knows of the move under way: its start, each wheel's profile
    where confirmed, the duration, and the bookkeeping of ends seen and not seen."""

    FIT = 1e-7
    """Largest distance (speed units) of a value from a profile it confirms: the plan terms are
    exact to rounding, and a looser fit lets a fault confirm a wrong profile, or a slightly wrong
    one whose error grows over the moves it starts."""
    WHOLE = 1e-3
    """Largest distance (pulses) of a move's length from a whole number."""
    END_GAP = 1.0
    """Largest distance (speed units) of a wheel's plan term from the profile's final one at the
    move's end: the command is 0 there, and the plan term the feedback gain times the counts,
    within the position mode's few pulses of tolerance of the target (2 pulses: 0.4 units)."""
    MAX_POINTS = 12
    """Values of a wheel kept for finding its parabola (a move's accelerating half is 3-8 periods)."""
    REPEATS = 4
    SHIFTS = 4
    """Periods by which a move may have begun before the both-zero period it was seen to begin
    at (a delayed or stuck pair of zeros): its first confirmed wheel tells."""

    __slots__ = ("law", "gain", "sigma", "tol", "n", "period_ns", "period_s", "started", "top", "recent", "off_run",
                 "t0", "start", "base", "accel", "points", "duration", "candidate", "candidate_t", "apex_after",
                 "moved", "after", "stray", "lost", "shifts", "ended", "ends", "prior", "rise", "end_tol", "exact",
                 "options")

    def __init__(self, gain: float, sigma: float, tolerance: float, n: int = 2, accel: float | None = None,
                 speed: float | None = None, end_tolerance: float | None = None) -> None:
        self.gain, self.sigma, self.tol, self.n = gain, sigma, tolerance, n
        self.law = ProfileShape(gain, sigma)
        self.period_ns, self.period_s = 1, 0.0
        self.top: float | None = None
        """The position mode's acceleration (pulses/s²): the largest abs(A) of a confirmed wheel
        (a move's longer wheel has it), the same for every move: no wheel's abs(A) exceeds it."""
        self.prior = accel
        """The mode's acceleration as the device gives it (pulses/s²), until a move confirms one."""
        self.rise = 0.0 if accel is None or speed is None else speed / accel
        """The longest time (s) a move accelerates (cruise speed over acceleration): until then
        every move's longer wheel is on a triangle profile at the mode's acceleration."""
        self.end_tol = end_tolerance
        """How close to its target (pulses) each wheel is when the mode ends a move (None: ends
        are only seen, not predicted)."""
        self.reset()

    def reset(self) -> None:
        """Forget the move and its start (the next call to :meth:`begin` starts again)."""
        self.started = False
        self.off_run = 0
        """Periods in a row with a value failed or not judged: a move's end seen after them may
        have come up to that many periods earlier (at most :attr:`SHIFTS`)."""
        self.recent: list[list[float]] = [[] for _ in range(self.n)]
        self._new_move(None, [None] * self.n)

    def _new_move(self, t0: int | None, start: list[float | None], ended: bool = False, exact: bool = False) -> None:
        self.ended = ended
        """The move began at a move's end seen (not at the first command)."""
        self.options: list[list[float]] = []
        """Where the start is not known: the starts the last move may have ended at (its length
        told by the counts, :meth:`_end_lengths`); the first confirmed wheel tells which."""
        self.exact = exact and self.rise > 0 and None not in start
        """The move's start and its time are known exactly (the first move, or an end the counts
        told): each healthy value of its longer wheel then lies on a triangle at the mode's
        acceleration from the start, until the longest acceleration is over."""
        self.shifts = min(self.off_run, self.SHIFTS) if ended and not exact else 0
        """Periods by which the move may have begun before ``t0``."""
        self.t0 = t0
        """Time (ns) of the period before the move's first command."""
        self.start = start
        """Per wheel, the last move's final plan term, where known."""
        self.base: list[float | None] = [None] * self.n
        """Per wheel, S (the plan term at the move's start) once its profile is confirmed."""
        self.accel: list[float | None] = [None] * self.n
        """Per wheel, A (pulses/s²) once its profile is confirmed."""
        self.points: list[list[tuple[int, float]]] = [[] for _ in range(self.n)]
        """Per wheel, ``(t_ns, s)`` of its values while its profile is not known."""
        self.duration: float | None = None
        """T (s), confirmed by two values of two periods."""
        self.candidate: float | None = None
        """T from one value past the apex, awaiting a second of another period (a fault on both
        wheels at once can mirror one wheel's values in the other's)."""
        self.candidate_t = -1.0
        self.apex_after = 0.0
        """The latest time (s) a value lay on its parabola: T / 2 is not before it."""
        self.moved = False
        """A command other than 0 was seen in this move (a move that has not begun does not end)."""
        self.ends: list[float | None] = [None] * self.n
        """Per wheel, the last plan term read on the profile once it has ended: the next move's
        start, exactly (the profile's own final term carries the rounding of its fit)."""
        self.after: list[list[tuple[int, float]]] = [[] for _ in range(self.n)]
        """Per wheel, ``(t_ns, s)`` of its values off the profile once it has ended: the next
        move's, if its end was not seen (a fault on the period of both zeros)."""
        self.stray = 0
        """Periods in a row, once the profile has ended, with every wheel off it."""
        self.lost = False
        """The move ended unseen and the next one was not found: no verdict until a move's end."""

    def begin(self, t_ns: int, period_ns: int, start: list[float]) -> None:
        """The first command seen: follow the move it belongs to as if it started one period
        before it, from the plan terms ``start`` (the robot at rest at its first target: the
        feedback gain times the counts); if it did not, its values fit no profile, and the move's
        end starts the next one."""
        if not self.started:
            self.started, self.period_ns, self.period_s = True, period_ns, period_ns * 1e-9
            self._new_move(t_ns - period_ns, list(start), exact=True)

    def _secs(self, dt_ns: int) -> float:
        """A time difference in whole control periods (s): the controller counts its move's time
        in periods of its nominal length, whatever the clock's rounding of them (at 240 Hz six
        physics steps last 25.000002 ms)."""
        return round(dt_ns / self.period_ns) * self.period_s

    def final(self, i: int) -> float | None:
        """Wheel ``i``'s plan term at the end of the move, where the profile is known."""
        if self.ends[i] is not None:
            return self.ends[i]
        if self.duration is None or self.accel[i] is None:
            return None
        return self.base[i] + self.accel[i] * self.gain * self.duration ** 2 / 4

    def plans(self, t: float) -> list[float | None]:
        """Each wheel's plan term at ``t`` where the whole profile is known."""
        T = self.duration
        return [None if T is None or A is None else S + A * self.law.shape(t, T) for S, A in zip(self.base, self.accel)]

    # -- verdicts -----------------------------------------------------------------------------
    def may_end(self, t: float) -> bool:
        """Whether the move may have ended at ``t`` (s): its profile has run its course, or is not known."""
        if self.duration is not None:
            return t >= self.duration - 1e-9
        if any(a is not None for a in self.accel):
            return t >= 2.0 * self.apex_after - 1e-9
        return self.moved

    def _confirm(self, i: int, A: float, S: float, t: float) -> None:
        self.accel[i], self.base[i] = A, S
        if self.duration is None:
            self.apex_after = max(self.apex_after, t)
        self.points[i].clear()
        if abs(A) > (self.top or 0.0):
            self.top = abs(A)

    def _whole(self, T: float) -> bool:
        """Whether a move of duration ``T`` at the mode's acceleration is a whole number of pulses
        long (the position mode moves by whole encoder pulses: L = a T² / 4)."""
        top = self.top or self.prior
        if top is None:
            return True
        L = top * T * T / 4
        return abs(L - round(L)) <= self.WHOLE

    def _fits(self, A: float) -> bool:
        return self.top is None or abs(A) <= self.top * (1 + 1e-6)


class MoveProfile(MoveState):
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
                v != 0.0 or self._near_end(i, t, s) for i, (v, s) in enumerate(zip(values, sums))) and self._may_stop(t, counts):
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

    def _end_told(self, t: float, counts: list[float] | None) -> bool | None:
        """Whether the controller ends the move at ``t`` by the ``counts``: the profile has run and
        each wheel is within the mode's tolerance of its target. None: not known (the profile
        not known, or no counts)."""
        T = self.duration
        if counts is None or self.end_tol is None or T is None or None in self.accel:
            return None
        return t >= T - 1e-9 and all(abs(self.final(i) / self.gain - c) <= self.end_tol + 1e-6
                                     for i, c in enumerate(counts))

    def _plausible(self, t: float, sums: list[float], valid: list[bool], plain: list[bool],
                   counts: list[float] | None) -> bool:
        """Whether the plan terms ``sums`` at ``t`` may be healthy in a move whose start is known
        exactly: every wheel at rest on its start, away from its target (a move of 0 that has not
        ended), or one whose command is plain
        (not held, repeated or 0: a moving plan changes every period) on a triangle profile
        of a whole number of pulses at the mode's acceleration (the longer wheel's); on one that
        has ended only while the wheel is farther than the mode's tolerance from that profile's
        target (else the move would have ended: a held or dead command reads as a short move's
        end, its plan term the feedback gain times the counts)."""
        if all(valid) and all(abs(s - S) <= self.tol for s, S in zip(sums, self.start)) and (
                counts is None or self.end_tol is None
                or any(abs(S / self.gain - c) > self.end_tol + 1e-6 for S, c in zip(self.start, counts))):
            return True  # at rest, held away from the targets (else a move of 0 ends at once)
        return any(ok and self._on_top(i, t, s, counts) for i, (s, ok) in enumerate(zip(sums, plain)))

    def _on_top(self, i: int, t: float, s: float, counts: list[float] | None) -> bool:
        """Whether wheel ``i``'s plan term ``s`` at ``t`` lies on a triangle profile of a whole
        number of pulses at the mode's acceleration from its start (:meth:`_plausible`)."""
        y, top = s - self.start[i], self.top or self.prior
        if top is None or abs(y) <= self.tol:
            return False
        if abs(abs(y) - top * self.law.rising(t)) <= self.tol:
            return True
        ended_far = counts is None or self.end_tol is None or abs(s / self.gain - counts[i]) > self.end_tol + 1e-6
        return any(self._whole(T) and (T > t + 1e-9 or ended_far)
                   for A in (top, -top) for T in self.law.durations(y / A, t, 0.0))

    def _may_stop(self, t: float, counts: list[float] | None) -> bool:
        """Whether the counts let the controller end a move begun at its known start by ``t`` (the
        start up to :attr:`shifts` periods earlier): the longer wheel is within the mode's
        tolerance of its target, no other wheel farther from its start, and a move that long
        lasts no longer than ``t``. True where the start or the counts are not known."""
        top = self.top or self.prior
        if counts is None or self.end_tol is None or top is None or None in self.start:
            return True
        travel = max(abs(c - S / self.gain) for c, S in zip(counts, self.start))
        L = max(travel - self.end_tol - 1e-6, 0.0)
        return 2.0 * math.sqrt(L / top) <= t + self._secs(self.shifts * self.period_ns) + 1e-9

    def _on_move(self, i: int, t: float, s: float) -> bool:
        """Whether wheel ``i``'s plan term ``s`` at ``t`` lies on its confirmed parabola, or past
        its apex on a profile of a whole number of pulses (the duration not known)."""
        S, A = self.base[i], self.accel[i]
        if abs(s - S - A * self.law.rising(t)) <= self.tol:
            return True
        return A != 0.0 and any(self._whole(T) for T in self._durations_at((s - S) / A, t))

    def _end_lengths(self, t: float, counts: list[float] | None) -> list[int]:
        """The move lengths (pulses) for which the controller may end the move at ``t`` by the
        ``counts``: the profile run by ``t``, its apex not before the parabola's last value, each
        wheel within the mode's tolerance of its target; [] where the counts are not known."""
        if counts is None or self.end_tol is None:
            return []
        top, g, tol = max(abs(a) for a in self.accel), self.gain, self.end_tol + 1e-6
        j = max(range(self.n), key=lambda i: abs(self.accel[i]))
        travel = abs(counts[j] - self.base[j] / g)
        out = []
        for L in range(max(1, math.floor(travel - tol)), math.ceil(travel + tol) + 1):
            T = 2.0 * math.sqrt(L / top)
            if T <= t + 1e-9 and T / 2 >= self.apex_after - 1e-9 and all(
                    abs((S + A * g * L / top) / g - c) <= tol for S, A, c in zip(self.base, self.accel, counts)):
                out.append(L)
        return out

    def _share(self, i: int, t: float, s: float) -> bool:
        """Whether wheel ``i``'s plan term ``s`` at ``t`` lies on a profile of the move's known
        duration for a whole increment ``k`` of at most the move's length ``L`` (A = a k / L: the
        position mode moves each wheel by whole pulses); True where the duration or the start is
        not known exactly."""
        S, T, top = self.start[i], self.duration, self.top or self.prior
        if S is None or T is None or top is None or self.shifts:
            return True
        L, h = round(top * T * T / 4), self.law.shape(t, T)
        if L < 1 or h <= 0:
            return True
        x, unit = (s - S) / h / top * L, top * h / L
        return abs(x) <= L + 0.5 and abs(x - round(x)) * unit <= self.tol

    def _near_end(self, i: int, t: float, s: float) -> bool:
        """Whether wheel ``i``'s plan term ``s`` at ``t`` lies within :attr:`END_GAP` of where its
        profile may have ended by then (the duration known, or any duration from twice the
        parabola's last point to ``t``); True where ``A`` is not known."""
        S, A = self.base[i], self.accel[i]
        if A is None:
            return True
        g = self.gain * A / 4
        T = self.duration
        if T is not None:
            return abs(s - S - g * T * T) <= self.END_GAP
        lo, hi = sorted((S + g * (2 * self.apex_after) ** 2, S + g * t * t))
        return lo - self.END_GAP <= s <= hi + self.END_GAP

    def _beyond(self, i: int, t: float, s: float) -> bool:
        """Whether wheel ``i``'s value ``s`` at ``t`` lies beyond every profile from its known start
        at the position mode's acceleration (the move begun as early as it may have)."""
        F, top = self.start[i], self.top
        if F is None or top is None:
            return False
        return abs(s - F) > top * self.law.rising(t + self._secs(self.shifts * self.period_ns)) * (1 + 1e-6) + self.tol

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
