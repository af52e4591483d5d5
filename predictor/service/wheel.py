"""The ``wheel_command`` watcher: the AGV's wheel commands, a :class:`~predictor.service.command.
CommandWatcher` that also hears the encoder counts.

The Khepera's position mode computes each wheel command from the encoder counts,
``command = plan term - WHEEL_FEEDBACK_GAIN * counts``. With a shared desired command the
watcher is the command watcher's exact test. Without it, where the service watches
``agv/encoders`` too, it judges each wheel's sum ``s = command + wheel_feedback_gain * counts``
(the latest masked counts), which for a healthy command is the plan term alone, whatever
catch-up the controller commands, on three pieces of evidence:

- the move's speed profile (:class:`~predictor.service.wheel_profile.MoveProfile`, setting
  ``wheel_profile``): once learned from a move's first values, it gives each wheel's plan term to
  rounding for the rest of the move, and, with the counts, the period the move ends and so the
  next move's start; it decides the verdict wherever it is known, and before that what the
  position mode allows from a known start does (:mod:`predictor.service.wheel_move`);
- the line through the wheel's last healthy sums (:class:`PlanTrack`): the plan term never
  jumps, and its rate changes by at most about 2.5 units a period at a profile's corners (but
  over a fault of a few periods the line is off by as much as the faults are: alone, it flags
  only if ``wheel_line_gap`` lets it);
- the other wheel (:class:`WheelPair`): the position mode drives both wheels on one profile,
  so within a move the two sums change in a fixed ratio, exactly; while one wheel is healthy it
  tells the other's plan term to rounding, however long the other's fault lasts.

Flagged commands are passed through unless ``wheel_blind_mask`` is set (docs/service.md,
"Without the desired command": replacing some faults and not others made the tracking worse).

With a gain of 0, or without the encoders, it gates the command alone, as any command (the
Kalman gate of :class:`~predictor.service.history.HistoryWatcher`). Everything on the blind path
runs on Python floats (two values: cheaper than numpy calls).
"""

from __future__ import annotations

import numpy as np

from common.devices import KHEPERA_SPEED_UNIT_PULSES_PER_S
from common.streams import ENCODERS, Stream
from predictor.service.command import CommandWatcher
from predictor.service.protocol import Listener, register_watcher
from predictor.service.settings import ServiceSettings
from predictor.service.wheel_profile import MoveProfile

__all__ = ["ANCHOR_ALWAYS", "ANCHOR_NEVER", "ANCHOR_SMOOTH", "PlanTrack", "WheelCommandWatcher", "WheelPair"]


ANCHOR_NEVER, ANCHOR_SMOOTH, ANCHOR_ALWAYS = 0, 1, 2
"""How a healthy value anchors its track's line: not at all (in doubt), when it is smooth with
the values before it, or always (the other wheel confirms it)."""


class PlanTrack:
    """One wheel's plan term ``s = command + gain * counts`` followed through its healthy values.

    The line through the last two anchored sums predicts the next (:meth:`assess`); a value
    farther from it than :meth:`tolerance` (``gate`` for the next period, growing over a gap of
    flagged or unanchored periods as a corner and the profile's curvature could take the plan)
    fails the line, and so does one farther than ``evidence`` that shows a fault's own signature:
    exactly 0 (dead), exactly a command of the last ``REPEATS`` periods (stuck, delayed), or the
    sign reversed (the reversed command fits the line four times better). A healthy value is
    anchored when it continues the last two values read smoothly (second difference within
    ``anchor``: a small fault let through bends no line), or when the other wheel confirms it.
    After ``hold`` flags in a row, or as long without an anchor, the track follows the values
    read (the plan moved on).
    """

    REPEATS = 4
    GROWTH = (2.5, 0.3)
    """The line's error over a gap of h periods: ``2.5 (h - 1) + 0.3 (h² - 1)`` units beyond the
    gate (a corner's change of rate, then the profile's curvature; the 99.5% quantile of a
    linear extrapolation of the plan term on ``service_wheel`` runs, seeds 131-140, is 2.5, 5.6,
    9.4 and 13.8 units over 1, 2, 3 and 4 periods)."""

    __slots__ = ("gate", "evidence", "hold", "anchor", "anchors", "recent", "sums", "k", "run", "smooth", "trusted")

    def __init__(self, gate: float, evidence: float, hold: int, anchor: float) -> None:
        self.gate, self.evidence, self.hold, self.anchor = gate, evidence, hold, anchor
        self.reset()

    def reset(self) -> None:
        self.anchors: list[tuple[int, float]] = []
        """The last two anchored sums (period index, s)."""
        self.recent: list[float] = []
        """The last REPEATS commands read."""
        self.sums: list[float] = []
        """The last two sums read (whatever their verdict)."""
        self.k = 0
        """The index of the next period."""
        self.run = 0
        """Flags in a row."""
        self.smooth = False
        self.trusted = [False, False]
        """Whether each anchor was confirmed by the other wheel (or known from outside)."""

    def seed(self, s: float) -> None:
        """A healthy sum known from outside (the shared desired command) for the next period."""
        self.anchors.append((self.k, s))
        del self.anchors[:-2]
        self.trusted = [self.trusted[-1], True]
        self.k += 1

    def tolerance(self, h: int) -> float:
        """How far the line may be off after ``h`` periods (h = 1: the next value)."""
        a, b = self.GROWTH
        return self.gate + a * (h - 1) + b * (h * h - 1)

    def line(self) -> float | None:
        """The line's prediction for the next period (None before two anchors)."""
        an = self.anchors
        if len(an) < 2:
            return None
        (j0, s0), (j1, s1) = an
        return s1 + (s1 - s0) * (self.k - j1) / (j1 - j0)

    def assess(self, v: float, s: float, other: float) -> tuple[float | None, float, bool]:
        """``(line, distance from it, fails the line)`` of command ``v`` whose sum is ``s``, for
        the next period (line None: too little history, or none for too long: no verdict);
        ``other``: the other wheel's command (both exactly 0 once is a move's end, not a dead wheel)."""
        an, recent, sums = self.anchors, self.recent, self.sums
        self.smooth = len(sums) == 2 and abs(s - 2.0 * sums[1] + sums[0]) <= self.anchor
        line = self.line()
        if line is None or self.k - an[-1][0] > self.hold or self.run >= self.hold:
            return None, 0.0, False
        dev = abs(s - line)
        if dev > self.tolerance(self.k - an[-1][0]):
            return line, dev, True
        if dev > self.evidence:
            zero = v == 0.0 and (other != 0.0 or (recent and recent[-1] == 0.0))
            return line, dev, (zero or (v != 0.0 and v in recent)
                               or (abs(v) > 0.5 * self.gate and abs(line - (s - 2.0 * v)) * 4.0 < dev))
        return line, dev, False

    def commit(self, v: float, s: float, failed: bool, anchor: int = 1) -> None:
        """Take the verdict on the value :meth:`assess` judged; ``anchor``: ANCHOR_ALWAYS (the
        other wheel confirms it), ANCHOR_SMOOTH (when smooth) or ANCHOR_NEVER (in doubt)."""
        recent, sums, an = self.recent, self.sums, self.anchors
        recent.append(v)
        if len(recent) > self.REPEATS:
            del recent[0]
        sums.append(s)
        if len(sums) > 2:
            del sums[0]
        if failed:
            self.run += 1
        else:
            restart = len(an) < 2 or self.run >= self.hold or self.k - an[-1][0] > self.hold
            if restart or anchor == ANCHOR_ALWAYS or (anchor == ANCHOR_SMOOTH and self.smooth):
                an.append((self.k, s))
                del an[:-2]
                self.trusted = [self.trusted[-1], anchor == ANCHOR_ALWAYS]
            self.run = 0
        self.k += 1


class WheelPair:
    """The two wheels' plan terms against each other: within a move of the position mode they
    change in one ratio (the increments'), so while both are healthy
    ``s_left - s_left0 = ratio * (s_right - s_right0)`` to rounding, from the last pair both
    wheels had healthy (:meth:`residual`), however long ago. The ratio is known once two steps in a
    row between healthy pairs, each moving both sums by at least ``MOVED``, give it alike; a step
    that gives another forgets it (a new move, or a fault too small to be seen), and so does a
    command of exactly 0 on either wheel (a move's end, or a dead wheel).
    """

    MOVED = 0.5
    SAME = 1e-6
    """Relative difference of two ratios that are the same (the position mode's is exact: a
    ratio that drifts, as two independent plans give, is not one)."""

    __slots__ = ("base", "ratio", "eps", "candidate", "last", "since")

    def __init__(self, eps: float) -> None:
        self.eps = eps
        self.reset()

    def reset(self) -> None:
        self.base: tuple[float, float] | None = None
        """The pair of sums the residual is taken from."""
        self.ratio: float | None = None
        self.candidate: float | None = None
        """The ratio of the last step, not yet confirmed."""
        self.last: tuple[float, float] | None = None
        """The last pair both wheels had healthy."""
        self.since = 0
        """Periods since the wheels last agreed."""

    def residual(self, s0: float, s1: float) -> float | None:
        """How far the left sum is from what the right one says (left units); None: no ratio."""
        if self.ratio is None or self.base is None:
            return None
        b0, b1 = self.base
        return s0 - b0 - self.ratio * (s1 - b1)

    def judged(self, s0: float, s1: float, failed: bool, lost: bool, agree: bool, hold: int) -> None:
        """The verdict on the pair ``(s0, s1)``: a wheel ``failed``; ``lost``: a move's end may
        have passed (both commands exactly 0, or one while the other wheel is failed): the ratio
        is found again; ``agree``: the residual was within ``eps``. Without agreement for ``hold``
        periods (a move ended unseen), the ratio is found again too."""
        if lost:
            self.reset()
            return
        self.since += 1
        if agree:
            self.since = 0
            self.base = self.last = (s0, s1)
            return
        if self.ratio is not None:
            if not failed or self.since > hold:  # both look healthy but disagree: a move ended unseen
                self.reset()
            return
        if failed:
            return
        last = self.last
        self.last = (s0, s1)
        if last is None:
            return
        d0, d1 = s0 - last[0], s1 - last[1]
        if abs(d0) < self.MOVED or abs(d1) < self.MOVED:
            return
        r = d0 / d1
        cand = self.candidate
        self.candidate = r
        if cand is not None and abs(r - cand) <= self.SAME * max(1.0, abs(r)):
            self.ratio, self.base, self.since = r, (s0, s1), 0


@register_watcher("wheel_command")
class WheelCommandWatcher(CommandWatcher):
    """Wheel commands, their fallback on the plan term through the encoder counts when those are
    watched (the move's profile, :class:`~predictor.service.wheel_profile.MoveProfile`, where
    known; else :class:`PlanTrack` per wheel, :class:`WheelPair` across the two).

    Where the other wheel tells the plan (:class:`WheelPair`), the two wheels consistent with
    each other clear a wheel whose line alone failed it (unless both lines fail: a fault on both
    wheels at once can keep them consistent); inconsistent, the wheel whose line fails, or else
    the one whose fault began right after the wheels last agreed, is failed, and the other
    wheel's word is its expected plan term. Where the other wheel cannot tell, a wheel's line
    flags alone only within ``wheel_line_gap`` periods of its last point (0 by default: not at
    all). Flagged commands are passed through (their expected value is then the value read)
    unless ``wheel_blind_mask`` is set; then one whose plan term is more than ``wheel_mask_gate``
    from a sure expectation (the other wheel's word, when the wheels agreed right before the
    fault and its own line does not say otherwise, or a line the other wheel confirmed, at most
    :attr:`MASK_GAP` periods old) is replaced by it, less the counts term. NaN and out-of-range
    values are always failed and replaced. Where the profile knows a wheel's plan term exactly,
    its verdict stands, and with ``wheel_blind_mask`` a flagged command is replaced by that plan
    term (less the counts term) whatever its distance.

    Reads the settings ``wheel_feedback_gain``, ``wheel_gate``, ``wheel_evidence_gate``,
    ``wheel_anchor``, ``wheel_hold``, ``wheel_pair_tolerance``, ``wheel_line_gap``,
    ``wheel_blind_mask``, ``wheel_mask_gate``, ``wheel_profile``, ``wheel_profile_tolerance``,
    ``wheel_accel``, ``wheel_cruise_speed`` and ``wheel_end_tolerance``.
    """

    MASK_GAP = 2
    """Periods after its last point within which a wheel's own line is sure enough to replace a value."""

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self._loop = (settings.wheel_feedback_gain, settings.wheel_gate)
        self.listens = (ENCODERS.name,) if settings.wheel_feedback_gain > 0 else ()
        self._track_args = (settings.wheel_gate, settings.wheel_evidence_gate, settings.wheel_hold,
                            settings.wheel_anchor)
        self.evidence = settings.wheel_evidence_gate
        self.mask_gate, self.blind_mask = settings.wheel_mask_gate, settings.wheel_blind_mask
        self.line_gap = settings.wheel_line_gap
        self.tracks: tuple[PlanTrack, ...] = ()
        """Per wheel, once the loop is closed on the counts."""
        self.pair = WheelPair(settings.wheel_pair_tolerance)
        self._profile_tolerance = settings.wheel_profile_tolerance if settings.wheel_profile else None
        self._device = (settings.wheel_accel, settings.wheel_cruise_speed, settings.wheel_end_tolerance)
        self.profile: MoveProfile | None = None
        """The position mode's move profile, once the loop is closed on the counts (``wheel_profile``)."""
        self._period_ns = round(stream.period_ms * 1e6)
        self._counts: list[float] = [0.0] * stream.size

    def connect(self, stream: str) -> Listener | None:
        """The encoder counts are registered: judge the plan term through them."""
        self.feedback_gain, self.gate = self._loop
        self.tracks = tuple(PlanTrack(*self._track_args) for _ in range(self.stream.size))
        if self._profile_tolerance is not None:
            self.profile = MoveProfile(self.feedback_gain, 1.0 / KHEPERA_SPEED_UNIT_PULSES_PER_S,
                                       self._profile_tolerance, self.stream.size, *self._device)
        return self.feedback_value

    def feedback_value(self, t_ns: int, value: np.ndarray) -> None:
        """The masked encoder counts the controller's next command is computed from."""
        self._counts = value.tolist()

    def reset_history(self) -> None:
        super().reset_history()
        self._counts = [0.0] * self.stream.size
        for track in self.tracks:
            track.reset()
        self.pair.reset()
        if self.profile is not None:
            self.profile.reset()

    def observe(self, t_ns, v, invalid):
        tracks = self.tracks
        if not tracks or (self._desired is not None and self._desired_t == t_ns):
            return super().observe(t_ns, v, invalid)
        gain = self.feedback_gain
        counts = self._counts
        if self._stale:  # the last value was judged against the desired command: start from it
            for track, e, c in zip(tracks, self._last.tolist(), counts):
                track.seed(e + gain * c)
            self.pair.reset()
            if self.profile is not None:
                self.profile.reset()
            self._stale = False
        values = v.tolist()
        n = len(values)
        sums = [x + gain * c for x, c in zip(values, counts)]
        bad = invalid.tolist() if invalid is not self.nothing else None
        judged = [track.assess(x, s, values[n - 1 - i]) if bad is None or not bad[i]
                  else (track.line(), float("inf"), True)
                  for i, (track, x, s) in enumerate(zip(tracks, values, sums))]
        failed = [j[2] for j in judged]
        wanted = [j[0] for j in judged]  # the expected plan term of each wheel
        # a wheel's own line is sure shortly after its last point, where the other wheel
        # confirmed both its points or the line may flag alone
        sure = [bool(track.anchors) and (gap := track.k - track.anchors[-1][0]) <= self.MASK_GAP
                and ((track.trusted[0] and track.trusted[1]) or gap <= self.line_gap) for track in tracks]
        anchor = ANCHOR_SMOOTH
        pair = self.pair
        e = pair.residual(sums[0], sums[1]) if n == 2 and bad is None else None
        agree = False
        if e is None:
            # the line alone flags only within line_gap periods of its last point (invalid values
            # are failed whatever it says)
            for i in range(n):
                track = tracks[i]
                if failed[i] and not (bad is not None and bad[i]) and track.k - track.anchors[-1][0] > self.line_gap:
                    failed[i] = False
                    anchor = ANCHOR_NEVER
        elif abs(e) <= pair.eps:  # the wheels agree: healthy, unless both lines fail them
            if not (failed[0] and failed[1]):
                failed = [False, False]
                anchor, agree = ANCHOR_ALWAYS, True
        else:
            if not failed[0] and not failed[1]:  # a fault, but whose? the wheel already in one,
                # if the wheels agreed right before its fault began
                held = [track.run > 0 and pair.since <= track.run + 1 for track in tracks]
                if held[0] != held[1]:
                    failed = held
                else:
                    anchor = ANCHOR_NEVER
            ratio, (b0, b1) = pair.ratio, pair.base
            told = None
            if failed[0] and not failed[1]:  # the other wheel tells its plan, exactly
                told = 0, b0 + ratio * (sums[1] - b1)
            elif failed[1] and not failed[0] and ratio != 0.0:
                told = 1, b1 + (sums[0] - b0) / ratio
            if told is not None:
                i, w = told
                track = tracks[i]
                # sure if the wheels agreed right before this wheel's fault began, and its own
                # line does not say otherwise (a move may have ended unseen)
                sure[i] = pair.since <= track.run + 1 and (
                    wanted[i] is None or abs(w - wanted[i]) <= track.tolerance(track.k - track.anchors[-1][0]))
                wanted[i] = w
        profile = self.profile
        exact = [False] * n
        if profile is not None:  # the move's profile, where known, decides
            if not profile.started:
                profile.begin(t_ns, self._period_ns, [gain * c for c in counts])
            verdicts = profile.judge(t_ns, values, sums, [bad is None or not bad[i] for i in range(n)], counts)
            for i, (plan, f, e) in enumerate(verdicts):
                if f is not None:
                    failed[i] = f
                    if e:  # else the other wheel's word or the line, as above
                        wanted[i], sure[i], exact[i] = plan, True, True
        for i in range(n):
            tracks[i].commit(values[i], sums[i], failed[i], anchor)
        if n == 2:
            v0, v1 = values
            pair.judged(sums[0], sums[1], failed[0] or failed[1],
                        (failed[0] and failed[1]) or (v0 == 0.0 and (v1 == 0.0 or failed[1]))
                        or (v1 == 0.0 and failed[0]),
                        agree, tracks[0].hold)
        if not any(failed):
            return self.nothing, v, self._zeros
        expected, score = list(values), [0.0] * n
        for i in range(n):
            if failed[i]:
                w = wanted[i]
                invalid_i = bad is not None and bad[i]
                dev = float("inf") if w is None else abs(sums[i] - w)
                score[i] = 1.0 if w is None or invalid_i else min(1.0, 0.5 * dev / self.gate)
                if w is None:  # no expectation at all: an invalid value gets the range's middle
                    expected[i] = 0.5 * (self.low[i] + self.high[i]) if invalid_i else values[i]
                elif invalid_i or (self.blind_mask and sure[i] and (exact[i] or dev > self.mask_gate)):
                    expected[i] = w - gain * counts[i]
        return np.array(failed), np.clip(np.array(expected), self.low, self.high), np.array(score)
