"""The IR ring against the map: each reading tested against the reading the map predicts from a
pose estimate (:meth:`predictor.service.ir.IRWatcher.expect`).

Per sensor, the residual ``r = (z - e) / sqrt(std² + noise² + 1)`` (``noise``: the healthy
device's, at the predicted reading) is failed beyond the gate (a closer gate while the sensor's
previous reading was failed); so is a persistent offset (the running mean of the residuals
beyond its own deviations while the reading stays on the offset's side), a value repeated
while off the prediction, or repeated five times wherever it lies (inside the device's limits),
readings that replay earlier ones exactly, three in a row at one lag of two to five
readings, while off the prediction (a late stream); a small residual that keeps to one side of
the prediction, summed over the readings (a black cap a little off the far level, a drift's
onset); and a residual beyond a lower gate while the last readings' residuals spread more widely
than a healthy sensor's (a noise burst, a fault's first readings).

:func:`against_map` runs the tests on numpy arrays; :func:`map_decides` runs them, with the
history update of the healthy path, on Python floats, for the common case where the map alone
decides (eight values: several times cheaper than the chain of numpy calls). The two must agree
to the bit (tests/predictor/test_service.py runs both side by side). :class:`MapDoubt` judges
whether the map is plausible at all: a lost pose makes it disagree with many healthy sensors at
once, reading after reading, and the IR watcher then sets it aside.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from common.devices import IR_NOISE_REL, IR_NOISE_STD_COUNTS, IR_SATURATED_COUNTS
from predictor.service.ir_history import FLAG_RUN, MAP_MEAN, ONSET_HI, ONSET_LO, PREV, REPLAY, RUN, SPREAD

__all__ = ["MAP_ALPHA", "MAP_MEAN_STD", "MAP_SIDE", "MapDoubt", "MapGates", "ONSET_GATE", "ONSET_SLACK", "REPLAYS",
           "SPREAD_GATE", "SPREAD_RESIDUAL", "STUCK_REPEATS", "against_map", "map_decides"]

MAP_ALPHA = 0.3
"""Weight of the newest reading in the running mean of a sensor's residual from the map."""
MAP_SIDE = 1.0
"""Deviations off the map's prediction that a reading must lie, on the offset's side, to be
failed by the running mean's test, or while it repeats the previous reading exactly."""
STUCK_REPEATS = 3
"""Repeats of a reading (five equal values in a row) after which it is held stuck, whatever the
map expects."""
REPLAYS = 3
"""Readings in a row equal to those one lag before (one of :data:`~predictor.service.ir_history.LAGS`)
after which a reading off the prediction is failed as a replay: a healthy sensor's noise makes
two equal readings common at the far level (about one in fifteen), three in a row at one lag rare."""
MAP_MEAN_STD = math.sqrt(MAP_ALPHA / (2 - MAP_ALPHA))
"""The running mean's standard deviation when the residuals are independent unit normals."""
ONSET_SLACK = 0.75
"""Residual taken off every reading in the one-sided cumulative sums (a CUSUM) of a sensor's
residuals from the map: a healthy sensor's sums stay near 0, those of an offset beyond the slack
(a cap's level, a drift) climb, also where the offset stays inside the running mean's gate."""
ONSET_GATE = 4.0
"""Cumulative sum beyond which a reading on its side of the prediction (by :data:`MAP_SIDE`) is
failed; the sums restart at 0 after every failed reading. The slack and the gate were chosen on
the tuning seeds of ``bench/ir_detect.py`` (docs/service.md)."""
SPREAD_GATE = 23.5
"""Sum of the squared residuals of the last :data:`~predictor.service.ir_history.SPREAD_READINGS`
readings beyond which they spread more than a healthy sensor's: the chi-square's 10⁻⁴ tail with
four degrees of freedom."""
SPREAD_RESIDUAL = 2.5
"""Residual beyond which a reading is failed while the spread test holds."""


class MapGates(NamedTuple):
    """The map test's settings and constants, and the history filter's, in the order
    :func:`map_decides` unpacks them (:meth:`MapGates.of` computes the derived ones)."""

    noise_std: float
    """Constant part of the healthy reading's noise deviation (counts)."""
    noise_rel: float
    """Part of the noise deviation proportional to the reading."""
    trust: float
    """Where the prediction's deviation is at most this many times the sensor's noise, the map
    alone decides."""
    gate: float
    """Residual beyond which a reading is failed."""
    gate_flagged: float
    """The same, for a sensor whose previous reading was failed."""
    mean_gate: float
    """The running mean's gate: ``gate`` of its own deviations (:data:`MAP_MEAN_STD`)."""
    to_score: float
    """Score per unit of residual (0.5 at the gate)."""
    dt: float
    """The ring's period (s)."""
    k0: float
    """The fixed-gain Kalman filter's level gain."""
    k1: float
    """Its rate gain (1/s)."""
    lost_sensors: int
    """Sensors failed by the map in one reading from which the reading goes to the numpy path,
    where the map's plausibility is judged (:class:`MapDoubt`)."""

    @classmethod
    def of(cls, trust: float, gate: float, gate_flagged: float, dt: float, k0: float, k1: float,
           lost_sensors: int) -> MapGates:
        """The gates of the settings and the filter, the device's noise and the derived constants."""
        return cls(IR_NOISE_STD_COUNTS, IR_NOISE_REL, trust, gate, gate_flagged, gate * MAP_MEAN_STD, 0.5 / gate, dt,
                   k0, k1, lost_sensors)


class MapDoubt:
    """Whether the map's predictions are plausible at all: a pose estimate that lost the robot
    makes the map disagree with many sensors at once, reading after reading, where the ring's
    own history finds nothing wrong with them; single faults, even several at once, do not
    last so on so many sensors.

    A reading counts against the map when at least ``sensors`` of its sensors are failed by the
    map and not by the no-map path; the map is set aside (the no-map path decides, its
    prediction the expected value) while at least ``readings`` of the last :attr:`WINDOW` did.

    Attributes:
        doubted: readings the map was set aside for (since the watcher was built).
    """

    WINDOW = 10
    """Readings over which the disagreements are counted."""

    def __init__(self, sensors: int, readings: int) -> None:
        self.sensors, self.readings = sensors, readings
        self.doubted = 0
        self.reset()

    def reset(self) -> None:
        """A new episode: nothing against the map."""
        self._bits = 0

    def clear_reading(self) -> None:
        """A reading with too few sensors failed by the map to count (the fast path's)."""
        self._bits = (self._bits << 1) & ((1 << self.WINDOW) - 1)

    def judge(self, map_only: np.ndarray) -> bool:
        """Whether the map is set aside for this reading, given the sensors the map alone failed."""
        self._bits = ((self._bits << 1) | int(int(map_only.sum()) >= self.sensors)) & ((1 << self.WINDOW) - 1)
        lost = self._bits.bit_count() >= self.readings
        self.doubted += lost
        return lost


def against_map(z: np.ndarray, e: np.ndarray, std: np.ndarray, rows: np.ndarray, g: MapGates, lagged: np.ndarray):
    """``(off_map, residual, trusted)`` of reading ``z`` against the map's prediction ``e``
    (deviation ``std``), given the histories ``rows`` and the raw readings
    :data:`~predictor.service.ir_history.LAGS` before ``lagged`` ((len(LAGS), n)); the rows the
    map's tests keep (the running mean, the replay runs, the onset's sums, the squared residuals)
    are updated in ``rows`` for the next reading, the others only read."""
    noise = g.noise_std + g.noise_rel * e
    r = (z - e) / np.sqrt(std * std + noise * noise + 1.0)
    ar = np.abs(r)
    gross = ar > np.where(rows[FLAG_RUN] > 0, g.gate_flagged, g.gate)
    # a persistent offset from the map (a cap at a level near the far reading, a value stuck
    # while the scene changes, a slow bias): the mean residual of the last few readings
    # (gross ones left out), flagged while the reading stays on the offset's side
    mean = rows[MAP_MEAN]
    mean = np.where(gross, mean, mean + MAP_ALPHA * (r - mean))
    persistent = (np.abs(mean) > g.mean_gate) & (r * np.sign(mean) > MAP_SIDE)
    # a value repeated exactly while the map expects it elsewhere: three equal readings of a
    # healthy sensor (noise of several counts) are rare, and rarer still off the prediction;
    # five in a row are stuck wherever they lie (not at the device's limits, where readings
    # repeat)
    side = ar > MAP_SIDE
    inside = (z > 0) & (z < IR_SATURATED_COUNTS)
    run = rows[RUN]
    stuck = (z == rows[PREV]) & ((run >= STUCK_REPEATS) | ((run >= 1) & side)) & inside
    # readings replaying earlier ones exactly at one lag, three in a row (a late stream)
    runs = np.where(z == lagged, rows[REPLAY] + 1, 0.0)
    replayed = (runs.max(axis=0) >= REPLAYS) & side & inside
    # a small offset kept on one side (a cap, a drift's onset): the one-sided cumulative sums of
    # the residuals, each tested while the reading lies on its side
    hi = np.maximum(rows[ONSET_HI] + (r - ONSET_SLACK), 0.0)
    lo = np.maximum(rows[ONSET_LO] - (r + ONSET_SLACK), 0.0)
    onset = (np.where(r > 0, hi, lo) > ONSET_GATE) & side
    # residuals spread beyond a healthy sensor's over the last readings, this one beyond a lower gate
    first, second, third = SPREAD
    square = r * r
    spread = (rows[first] + rows[second] + rows[third] + square > SPREAD_GATE) & (ar > SPREAD_RESIDUAL)
    off_map = gross | persistent | stuck | replayed | onset | spread
    hi[off_map] = 0.0  # the sums restart after a failed reading
    lo[off_map] = 0.0
    rows[MAP_MEAN], rows[REPLAY], rows[ONSET_HI], rows[ONSET_LO] = mean, runs, hi, lo
    rows[third], rows[second], rows[first] = rows[second], rows[first], square
    return off_map, r, std <= g.trust * noise


def map_decides(zs: list, es: list, stds: list, floats, g: MapGates, lagged: list):
    """The verdict on a valid reading when the map predicts every sensor within its noise, on
    Python floats (``zs``, ``es``, ``stds``: the reading, the prediction and its deviation;
    ``floats``: the histories as :meth:`~predictor.service.ir_history.IRHistory.floats`;
    ``lagged``: per sensor, its raw readings :data:`~predictor.service.ir_history.LAGS` before).

    Returns ``(rows, failed, score)``: the histories after this reading (rows as
    :data:`~predictor.service.ir_history.ROWS`), and per sensor its flag and score; or None when
    some sensor's prediction is not good enough, or when ``g.lost_sensors`` or more are failed
    (the numpy path then decides, and judges whether the map is plausible)."""
    a, b, trust, gate, gate_flagged, mean_gate, to_score, dt, k0, k1, lost_sensors = g
    alpha, saturated = MAP_ALPHA, IR_SATURATED_COUNTS
    # the replay runs at LAGS 2..5, the onset's sums, the last three squared residuals (SPREAD_READINGS 4)
    means, run, flag_run, xs, vs, levels, prev, _, r2s, r3s, r4s, r5s, his, los, q1s, q2s, q3s = floats
    slack, onset_gate, spread_gate, spread_residual = ONSET_SLACK, ONSET_GATE, SPREAD_GATE, SPREAD_RESIDUAL
    out = []  # per sensor: its histories, then its flag and score
    for zi, ei, si, mean, pv, rn, fr, xi, vi, lv, c2, c3, c4, c5, hi, lo, q1, q2, q3, (b2, b3, b4, b5) in zip(
            zs, es, stds, means, prev, run, flag_run, xs, vs, levels, r2s, r3s, r4s, r5s, his, los, q1s, q2s, q3s,
            lagged):
        ni = a + b * ei
        if si > trust * ni:
            return None
        r = (zi - ei) / math.sqrt(si * si + ni * ni + 1.0)
        ar = abs(r)
        gross = ar > (gate_flagged if fr else gate)
        if not gross:
            mean += alpha * (r - mean)
        repeated = zi == pv
        c2 = c2 + 1.0 if zi == b2 else 0.0
        c3 = c3 + 1.0 if zi == b3 else 0.0
        c4 = c4 + 1.0 if zi == b4 else 0.0
        c5 = c5 + 1.0 if zi == b5 else 0.0
        hi += r - slack
        if hi < 0.0:
            hi = 0.0
        lo -= r + slack
        if lo < 0.0:
            lo = 0.0
        square = r * r
        bad = (gross or (mean > mean_gate and r > MAP_SIDE) or (mean < -mean_gate and r < -MAP_SIDE)
               or ((repeated and (rn >= STUCK_REPEATS or (rn >= 1 and ar > MAP_SIDE))
                    or (ar > MAP_SIDE and (c2 >= REPLAYS or c3 >= REPLAYS or c4 >= REPLAYS or c5 >= REPLAYS)))
                   and 0 < zi < saturated)
               or (hi > onset_gate and r > MAP_SIDE) or (lo > onset_gate and r < -MAP_SIDE)
               or (ar > spread_residual and q1 + q2 + q3 + square > spread_gate))
        xp = xi + dt * vi
        if bad:
            out.append((mean, rn + 1 if repeated else 0, fr + 1, xp, 0.0, lv, zi, ei, c2, c3, c4, c5, 0.0, 0.0,
                        square, q1, q2, True, min(ar * to_score, 1.0)))
        else:
            y = zi - xp
            if zi <= lv + 30:
                lv += 0.05 * (zi - lv)
            out.append((mean, rn + 1 if repeated else 0, 0, xp + k0 * y, vi + k1 * y, lv, zi, zi, c2, c3, c4, c5, hi,
                        lo, square, q1, q2, False, min(ar * to_score, 1.0)))
    *rows, failed, score = zip(*out)
    if failed.count(True) >= lost_sensors:
        return None
    return rows, failed, score
