"""What :class:`~predictor.service.wheel_profile.MoveProfile` knows of the move under way
(:class:`MoveState`: its start, each wheel's profile where confirmed, the duration, the ends seen
and not seen) and what the position mode and the encoder counts allow of it (:class:`MoveLimits`):
the period the controller ends a move (each wheel within the mode's tolerance of its target, the
profile run), which values the longer wheel of a move begun exactly can take (a triangle of a
whole number of pulses at the mode's acceleration), which a wheel can take on a move of known
duration (a whole increment), and how far from its start a value can lie.
"""

from __future__ import annotations

import math

from predictor.service.wheel_shape import ProfileShape

__all__ = ["MoveLimits", "MoveState"]


class MoveState:
    """What :class:`~predictor.service.wheel_profile.MoveProfile` knows of the move under way: its
    start, each wheel's profile where confirmed, the duration, and the bookkeeping of ends seen
    and not seen."""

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
                 "options", "tentative")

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
        self.tentative = False
        """The first move is taken as begun at the first command seen only if that command may be
        a move's first (else the service started in a move under way)."""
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
            self.tentative = self.exact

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


class MoveLimits(MoveState):
    """The tests of what the position mode and the counts allow, on a :class:`MoveState`."""

    __slots__ = ()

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
