"""The IR ring's recent history, per sensor, and the fixed-gain Kalman filter it runs.

The per-sensor histories are the rows of one ``(len(ROWS), n)`` array, named by :data:`ROWS` and read
by their index constants (``rows[RUN]``). The map's fast path (:func:`predictor.service.ir_map.
map_decides`) works on Python floats and keeps the histories as floats from one reading to the
next (:meth:`IRHistory.decide_on_floats`); :meth:`IRHistory.arrays` turns them back into the
array when another path needs it, so both paths see the same values.
"""

from __future__ import annotations

import numpy as np

from predictor.service.kalman import ConstantVelocity

__all__ = ["FLAG_RUN", "IRHistory", "LAGS", "LEVEL", "MAP_MEAN", "ONSET_HI", "ONSET_LO", "PREV",
           "PREV_MASKED", "REPLAY", "ROWS", "RUN", "SPREAD", "SPREAD_READINGS", "V", "X", "steady_state"]

LAGS = (2, 3, 4, 5)
"""Lags (readings) at which a raw reading is compared with an earlier one (lag 1 is a repeat,
the ``run`` row's; the raw history holds five readings)."""
SPREAD_READINGS = 4
"""Readings over which the squared residuals from the map are summed (the spread test of
:func:`predictor.service.ir_map.against_map`): the newest and the ones before it."""
ROWS = ("map_mean", "run", "flag_run", "x", "v", "level", "prev", "prev_masked", *(f"replay_{lag}" for lag in LAGS),
        "onset_hi", "onset_lo", *(f"square_{k}" for k in range(1, SPREAD_READINGS)))
"""Per sensor: the running mean of the residuals from the map, the run of equal readings, the
run of flagged readings, the Kalman level and rate, the usual far level, the previous raw and
masked readings, per lag of :data:`LAGS` the run of raw readings equal to the raw reading
that lag before, the cumulative sums of the residuals from the map above and below it, and the
squared residuals of the last readings the map judged, newest first (the running mean, the
replay runs, the sums and the squares are updated where the map judges a reading,
:func:`predictor.service.ir_map.against_map`)."""
MAP_MEAN, RUN, FLAG_RUN, X, V, LEVEL, PREV, PREV_MASKED = range(8)
REPLAY = list(range(8, 8 + len(LAGS)))
"""The rows of the replay runs, one per lag of :data:`LAGS`."""
ONSET_HI, ONSET_LO = 8 + len(LAGS), 9 + len(LAGS)
"""The rows of the one-sided cumulative sums of the residuals from the map (an onset's test)."""
SPREAD = list(range(10 + len(LAGS), len(ROWS)))
"""The rows of the squared residuals of the last readings the map judged, newest first."""


def steady_state(dt: float, q: float, r: float) -> tuple[float, float, float]:
    """``(k0, k1, 1 / innovation deviation)``: the constant-velocity Kalman filter's steady-state
    gains (the equations of :class:`ConstantVelocity`, iterated to convergence) for period ``dt``
    (s), white-noise acceleration ``q`` and measurement variance ``r``. The per-reading path runs
    the filter in this fixed-gain (alpha-beta) form, two products per update."""
    kf = ConstantVelocity(1, dt, q, r)
    one = np.ones(1, dtype=bool)
    for _ in range(500):
        kf.predict()
        s = kf.p00 + kf.r
        k0, k1 = kf.p00 / s, kf.p01 / s
        kf.update(np.zeros(1), one)
    return float(k0[0]), float(k1[0]), float(1 / np.sqrt(s[0]))


class IRHistory:
    """The recent readings of a ring of ``n`` sensors (a new one per episode).

    Attributes:
        hist, raw: the last five masked and raw readings ((5, n) counts), ``hist_i`` the next row.
        started: whether the episode's first reading was seen (:meth:`start`).
    """

    __slots__ = ("_rows", "_floats", "_raw_lists", "hist", "raw", "hist_i", "started")

    def __init__(self, n: int, level: np.ndarray) -> None:
        self._rows = np.zeros((len(ROWS), n))
        self._floats: tuple | list | None = None
        self._rows[PREV_MASKED] = 60.0
        self._rows[LEVEL] = level
        self.started = False
        self.hist = np.zeros((5, n))
        self.raw = np.zeros((5, n))
        self._raw_lists = [[0.0] * n for _ in range(5)]  # the rows of ``raw`` as Python floats, for the float path
        self.hist_i = 0

    def arrays(self) -> np.ndarray:
        """The histories as the ``(len(ROWS), n)`` array (rows as :data:`ROWS`), to read and write."""
        if self._floats is not None:
            self._rows = np.array(self._floats, dtype=float)
            self._floats = None
        return self._rows

    def decide_on_floats(self, decide, z: np.ndarray, e: np.ndarray, std: np.ndarray, gates):
        """``(failed, score)`` per sensor of reading ``z`` decided by ``decide`` (:func:`predictor.
        service.ir_map.map_decides`) on Python floats, against the prediction ``e`` (deviation
        ``std``), the histories kept as floats for the next reading; None, with nothing changed,
        when ``decide`` leaves the reading to the numpy path."""
        floats = self._floats
        zs, raw_lists, i = z.tolist(), self._raw_lists, self.hist_i
        lagged = zip(*(raw_lists[(i - lag) % 5] for lag in LAGS))
        decided = decide(zs, e.tolist(), std.tolist(), self._rows.tolist() if floats is None else floats, gates, lagged)
        if decided is None:
            return None
        rows, failed, score = decided
        self._floats = rows
        i = self.hist_i
        self.hist[i] = rows[PREV_MASKED]  # the masked readings
        self.raw[i] = z
        raw_lists[i] = zs
        self.hist_i = (i + 1) % 5
        return failed, score

    def lagged(self) -> np.ndarray:
        """The raw readings :data:`LAGS` readings before the next one ((len(LAGS), n) counts)."""
        i = self.hist_i
        return self.raw[[(i - lag) % 5 for lag in LAGS]]

    def named(self) -> dict[str, np.ndarray]:
        """Every history by name (copies: for inspection, off the hot path)."""
        rows = self.arrays()
        out = {name: rows[i].copy() for i, name in enumerate(ROWS)}
        out.update(hist=self.hist.copy(), raw=self.raw.copy())
        return out

    def start(self, z: np.ndarray) -> None:
        """The first reading of an episode fills the history."""
        rows = self.arrays()
        rows[X] = z
        rows[PREV] = z
        rows[RUN] = -1  # the first reading is its own previous one: no repeat yet
        self.hist[:] = z
        self.raw[:] = z
        self._raw_lists = [z.tolist() for _ in range(5)]
        self.started = True

    def remember(self, z: np.ndarray, failed: np.ndarray, masked: np.ndarray, xp: np.ndarray, k0: float,
                 k1: float) -> None:
        """The history for the next reading, after reading ``z`` was judged ``failed`` and masked
        (``xp``: the Kalman prediction it was judged against; ``k0``, ``k1``: the filter's gains)."""
        rows = self.arrays()
        rows[RUN] = np.where(z == rows[PREV], rows[RUN] + 1, 0)
        rows[PREV] = z
        rows[PREV_MASKED] = masked
        i = self.hist_i
        self.hist[i] = masked
        self.raw[i] = z
        self._raw_lists[i] = z.tolist()
        self.hist_i = (i + 1) % 5
        rows[FLAG_RUN] = np.where(failed, rows[FLAG_RUN] + 1, 0)
        # the fixed-gain Kalman update on healthy values; a flagged sensor holds its level
        y = np.where(failed, 0.0, z - xp)
        rows[X] = xp + k0 * y
        rows[V] = np.where(failed, 0.0, rows[V] + k1 * y)
        level = rows[LEVEL]
        rows[LEVEL] = level + np.where(failed | (z > level + 30), 0.0, 0.05 * (z - level))
