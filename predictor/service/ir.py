"""The IR ring's detector: which of the eight readings failed, and what each should read.

Evidence, per sensor and per reading (the ring's eight values at once):

* the stream's own recent history: a constant-velocity Kalman prediction (the equations of
  :class:`~predictor.service.kalman.ConstantVelocity` in their steady-state fixed-gain form, the
  deviation growing while a sensor stays flagged), the median of the last five masked values,
  the spread of the last five raw ones and the sensor's usual far level;
* the other sensors of the ring: a linear reconstruction of each sensor from the other seven
  (least squares on clean readings, refitted from running sums as feedback arrives);
* the device itself: a reading below the sensor's ambient floor (a dead sensor reads 0), at
  saturation without an approach (a white cover), the same count repeated while a healthy
  sensor's noise (``noise_std + noise_rel * counts``) would move it (stuck);
* where a pose estimate and the map are known, the predicted reading given with
  :meth:`IRWatcher.expect` (the twin computes it; the service does not know the map).

Fifteen features per sensor (:data:`FEATURES`; the last is the fixed rules' own score) go to a
small classifier (:class:`~predictor.service.net.TinyNet`), trained at warm start and every K
feedback readings; until it is trained, the rules decide. The flag threshold is set on the clean
values of the learning buffer for ``false_alarm`` per clean value. Failed readings are replaced by the map's prediction when there
is one, else by the Kalman prediction (whose velocity is zeroed while a sensor is flagged, so a
long failure holds the last healthy level instead of extrapolating).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from common.streams import Stream
from predictor.service.kalman import ConstantVelocity
from predictor.service.net import TinyNet
from predictor.service.watchers import Watcher

__all__ = ["FEATURES", "IRWatcher"]

FEATURES = (
    "counts", "previous", "previous_masked", "kalman_residual", "ring_residual", "repeat_run",
    "saturated", "above_floor", "ring_mean", "median_residual", "step", "flagged_run", "spread",
    "above_level", "rules",
)
"""The classifier's features per sensor, in order (see :meth:`IRWatcher.features`): the reading,
the previous raw and masked readings, the Kalman and ring residuals (in their deviations), the
run of equal readings, saturation, the distance above the sensor's lowest healthy reading, the
mean of the other sensors, the residual from the median of the last five, the step from the
previous reading (in noise deviations), the run of flagged readings, the spread of the last
five raw readings (in noise deviations), the distance from the sensor's usual far level (in
noise deviations), and the fixed rules' own score."""

# each feature's clip range in its raw unit, and the factor that scales it to about -3..3
_LO = np.array([0, 0, 0, -30, -30, 0, 0, -100, 0, -30, 0, 0, 0, -30])[:, None].astype(float)
_HI = np.array([1023, 1023, 1023, 30, 30, 10, 1, 1000, 1023, 30, 60, 20, 10, 30])[:, None].astype(float)
_SCALE = np.array([1 / 1023, 1 / 1023, 1 / 1023, 0.1, 0.1, 0.1, 1, 0.01, 1 / 1023, 0.1, 0.1, 0.05, 0.3, 0.1])[:, None]

FULL = 1023.0
MAP_ALPHA = 0.3
"""Weight of the newest reading in the running mean of a sensor's residual from the map."""
MAP_SIDE = 1.0
"""Deviations off the map's prediction that a reading must lie, on the offset's side, to be
failed by the running mean's test, or while it repeats the previous reading exactly."""
STUCK_REPEATS = 3
"""Repeats of a reading (five equal values in a row) after which it is held stuck, whatever the
map expects."""
MAP_MEAN_STD = math.sqrt(MAP_ALPHA / (2 - MAP_ALPHA))
"""The running mean's standard deviation when the residuals are independent unit normals."""


_ROWS = ("map_mean", "run", "flag_run", "x", "v", "level", "prev", "prev_masked")
"""The per-sensor histories, each a row of one array (:attr:`IRWatcher._rows`)."""


class _Row:
    """An attribute of :class:`IRWatcher` that is a row of its history array ``_rows``: read,
    it is the row (a view); assigned, the value is copied into the row.

    The map's path (:meth:`IRWatcher._map_decides`) keeps the histories as Python floats from
    one reading to the next (``_floats``); the array is rebuilt from them when a row is next
    read or written here, so every other path sees the same values."""

    def __init__(self, i: int) -> None:
        self.i = i

    def __get__(self, obj, cls=None):
        if obj is None:
            return self
        if obj._floats is not None:
            obj._sync()
        return obj._rows[self.i]

    def __set__(self, obj, value) -> None:
        if obj._floats is not None:
            obj._sync()
        obj._rows[self.i] = value


class IRWatcher(Watcher):
    """The detector of ``agv/ir`` (any ring of ``stream.size`` sensors in counts 0..1023).

    Args:
        stream: the catalogue entry.
        noise_std, noise_rel: the healthy device's noise, ``noise_std + noise_rel * counts``.
        false_alarm: the flag threshold's target rate per clean value.
        learn_every: feedback readings between learning steps.
        buffer: rows (sensor values) kept for learning; the oldest are overwritten.
        train_steps: Adam steps per learning step (the first training takes ``8 *`` as many).
        map_gate: a reading further than this many deviations from the map's prediction is
            failed (the prediction's own deviation, the sensor's noise and one count of rounding).
        map_gate_flagged: the same gate for a sensor whose previous reading was failed.
        map_trust: where the prediction's deviation is at most this many times the sensor's
            noise, the map alone decides (the classifier's flags are not added).
        seed: the classifier's initial weights.
    """

    def __init__(self, stream: Stream, noise_std: float = 3.0, noise_rel: float = 0.02, false_alarm: float = 0.005,
                 learn_every: int = 200, buffer: int = 16384, train_steps: int = 25, map_gate: float = 3.4,
                 map_gate_flagged: float = 2.2, map_trust: float = 3.0, seed: int = 0) -> None:
        super().__init__(stream)
        n = stream.size
        self.n = n
        self.noise_std, self.noise_rel = noise_std, noise_rel
        self.false_alarm, self.learn_every, self.train_steps, self.map_gate = false_alarm, learn_every, train_steps, map_gate
        self.map_trust, self.map_gate_flagged = map_trust, map_gate_flagged
        self.dt = stream.period_ms * 1e-3
        self._steady_state(q=4e6, r=(noise_std + noise_rel * 100) ** 2)
        self.net = TinyNet(len(FEATURES), seed=seed)
        self.threshold = 0.5
        self.others = ~np.eye(n, dtype=bool)
        self.ring_coef = np.zeros((n, n + 1))  # z_i ~ c_i0 + sum_j c_ij z_j (c_ii = 0)
        self.ring_coef[:, 0] = 60.0
        self.ring_std = np.full(n, 200.0)
        self.ring_sums = np.zeros((n + 1, n + 1))
        self.ring_fitted = False
        self.floor = np.full(n, 50.0)
        self.buffer_x = np.zeros((buffer, len(FEATURES)))
        self.buffer_y = np.zeros(buffer)
        self.buffer_n = 0
        self.seen = 0
        self.batch = 2048
        self._rng = np.random.default_rng(seed)
        self.reset_history()

    map_mean, run, flag_run, x, v, level, prev, prev_masked = (_Row(i) for i in range(len(_ROWS)))
    """Per sensor: the running mean of the residuals from the map, the run of equal readings,
    the run of flagged readings, the Kalman level and rate, the usual far level, the previous raw
    and masked readings."""

    def reset_history(self) -> None:
        """Forget the recent readings (a new episode), keep what was learned."""
        n = self.n
        self._rows = np.zeros((len(_ROWS), n))
        self._floats: list | None = None
        self.prev_masked = 60.0
        self.started = False
        self.hist = np.zeros((5, n))
        self.raw = np.zeros((5, n))
        self.hist_i = 0
        self.level = self.floor + 10.0
        self.last_x: np.ndarray | None = None
        """The last reading's classifier features (None when the map alone decided it)."""
        self.last_failed = np.zeros(n, dtype=bool)
        self.last_v: np.ndarray | None = None
        self._map: tuple[int, np.ndarray, np.ndarray] | None = None

    def _sync(self) -> None:
        """The history array from the map path's Python floats."""
        self._rows = np.array(self._floats, dtype=float)
        self._floats = None

    def _steady_state(self, q: float, r: float) -> None:
        """The constant-velocity Kalman filter's steady-state gains and innovation deviation (the
        equations of :class:`ConstantVelocity`, iterated to convergence): the per-reading path
        runs the filter in this fixed-gain (alpha-beta) form, two products per update."""
        kf = ConstantVelocity(1, self.dt, q, r)
        one = np.ones(1, dtype=bool)
        for _ in range(500):
            kf.predict()
            s = kf.p00 + kf.r
            k0, k1 = kf.p00 / s, kf.p01 / s
            kf.update(np.zeros(1), one)
        self.k0, self.k1 = float(k0[0]), float(k1[0])
        self.inv_sqrt_s = float(1 / np.sqrt(s[0]))

    def expect(self, t_ns: int, expected: np.ndarray, std: np.ndarray | float) -> None:
        """The predicted reading at ``t_ns`` from a pose estimate and the map (counts), with the
        standard deviation of its error (counts); used for the next observe at ``t_ns``."""
        e = np.clip(np.asarray(expected, dtype=float).reshape(-1), 0.0, FULL)
        self._map = (t_ns, e, np.broadcast_to(np.asarray(std, dtype=float), e.shape))

    # the hot path ----------------------------------------------------------------------------
    def features(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(features (n, 15), kalman prediction)`` of reading ``z`` (invalid values already
        replaced); changes no state."""
        if not self.started:
            self._start(z)
        xp = self.x + self.dt * self.v
        med = np.sort(self.hist, axis=0)[2]
        noise = self.noise_std + self.noise_rel * med
        # a flagged sensor's prediction ages: its deviation grows as the filter's covariance
        # would without updates, so a detector that lost the signal lets it back in
        aged = 1.0 / np.sqrt(1.0 + 0.5 * self.flag_run * self.flag_run)
        prev = self.prev
        raw = self.raw
        f = np.empty((len(FEATURES), self.n))
        f[0] = z
        f[1] = prev
        f[2] = self.prev_masked
        f[3] = (z - xp) * self.inv_sqrt_s * aged
        f[4] = (z - self.ring_coef[:, 0] - self.ring_coef[:, 1:] @ z) / self.ring_std
        f[5] = self.run + (z == prev)
        f[6] = z >= 1015
        f[7] = z - self.floor
        f[8] = (z.sum() - z) / (self.n - 1)
        f[9] = (z - med) / noise * aged
        f[10] = np.abs(z - prev) / noise
        f[11] = self.flag_run
        f[12] = (raw.max(axis=0) - raw.min(axis=0)) / noise
        f[13] = (z - self.level) / noise
        g = f[:14]
        np.minimum(np.maximum(g, _LO, out=g), _HI, out=g)
        g *= _SCALE
        f[14] = self.rules(f)
        return f.T, xp

    def rules(self, f: np.ndarray) -> np.ndarray:
        """Scores in 0..1 from fixed rules on the scaled features ((15, n), rows as :data:`FEATURES`),
        what decides before the classifier is trained."""
        history = np.minimum(np.abs(f[3]), np.abs(f[9])) * 1.25  # both history views must disagree
        hard = (f[5] >= 0.4) | (f[7] < -0.15) | ((f[6] > 0) & (f[2] < 800 / FULL))  # stuck, dead, cover
        return np.minimum(np.maximum(history, hard), 1.0)

    def observe(self, t_ns, v, invalid):
        any_invalid = invalid.any()
        z = np.where(invalid, self.prev_masked, v) if any_invalid else v.copy()
        m = self._map
        self._map = None
        on_map = None
        if m is not None and m[0] == t_ns:
            if not self.started:
                self._start(z)
            if not any_invalid:
                fast = self._map_decides(z, m[1], m[2])
                if fast is not None:
                    return fast
            on_map = self._against_map(z, m[1], m[2])
        f, xp = self.features(z)
        score = self.net.proba(f) if self.net.trained else f[:, 14]
        failed = invalid | (score >= self.threshold)
        expected = np.minimum(np.maximum(xp, 0.0), FULL)
        if on_map is not None:
            # where the pose is known well enough that the map predicts the reading within the
            # sensor's own noise, the map decides; elsewhere both views may flag
            off_map, _, trusted, expected = on_map
            failed = invalid | off_map | (~trusted & failed)
        if any_invalid:
            score = np.where(invalid, 1.0, score)
        self._remember(z, failed, np.where(failed, expected, z), xp)
        self.last_x, self.last_failed, self.last_v = f, failed, z
        return failed, expected, score

    def _map_decides(self, z: np.ndarray, e: np.ndarray, std: np.ndarray):
        """The verdict on a valid reading when the map predicts every sensor within its noise:
        the map's tests of :meth:`_against_map` and the history update of :meth:`_remember`,
        element by element on Python floats (eight values: several times cheaper than the chain
        of numpy calls), without the classifier's features (the reading adds no row to its
        learning buffer). None, with no state changed, when some sensor's prediction is not good
        enough; the numpy path then decides."""
        a, b, trust = self.noise_std, self.noise_rel, self.map_trust
        gate, alpha, mean_gate, to_score = self.map_gate, MAP_ALPHA, self.map_gate * MAP_MEAN_STD, 0.5 / self.map_gate
        gate_flagged = self.map_gate_flagged
        dt, k0, k1 = self.dt, self.k0, self.k1
        zs = z.tolist()
        means, run, flag_run, xs, vs, levels, prev, _ = self._rows.tolist() if self._floats is None else self._floats
        out = []  # per sensor: its eight histories (the rows of _rows), then its flag and score
        for zi, ei, si, mean, pv, rn, fr, xi, vi, lv in zip(zs, e.tolist(), std.tolist(), means, prev, run,
                                                            flag_run, xs, vs, levels):
            ni = a + b * ei
            if si > trust * ni:
                return None  # nothing is stored before the loop ends
            r = (zi - ei) / math.sqrt(si * si + ni * ni + 1.0)
            ar = abs(r)
            gross = ar > (gate_flagged if fr else gate)
            if not gross:
                mean += alpha * (r - mean)
            repeated = zi == pv
            bad = (gross or (mean > mean_gate and r > MAP_SIDE) or (mean < -mean_gate and r < -MAP_SIDE)
                   or (repeated and (rn >= STUCK_REPEATS or (rn >= 1 and ar > MAP_SIDE)) and 0 < zi < 1015))
            xp = xi + dt * vi
            if bad:
                out.append((mean, rn + 1 if repeated else 0, fr + 1, xp, 0.0, lv, zi, ei, True,
                            min(ar * to_score, 1.0)))
            else:
                y = zi - xp
                if zi <= lv + 30:
                    lv += 0.05 * (zi - lv)
                out.append((mean, rn + 1 if repeated else 0, 0, xp + k0 * y, vi + k1 * y, lv, zi, zi, False,
                            min(ar * to_score, 1.0)))
        *rows, failed, score = zip(*out)
        self._floats = rows  # the histories, kept as floats for the next reading
        flags = np.array(failed) if True in failed else self.nothing
        i = self.hist_i
        self.hist[i] = rows[7]
        self.raw[i] = z
        self.hist_i = (i + 1) % 5
        self.last_x, self.last_failed, self.last_v = None, flags, z
        return flags, e, np.array(score)

    def _against_map(self, z: np.ndarray, e: np.ndarray, std: np.ndarray):
        """``(off_map, residual, trusted, e)`` of reading ``z`` against the map's prediction ``e``
        (deviation ``std``); updates the running mean of the residuals."""
        noise = self.noise_std + self.noise_rel * e
        r = (z - e) / np.sqrt(std * std + noise * noise + 1.0)
        gross = np.abs(r) > np.where(self.flag_run > 0, self.map_gate_flagged, self.map_gate)
        # a persistent offset from the map (a cap at a level near the far reading, a value stuck
        # while the scene changes, a slow bias): the mean residual of the last few readings
        # (gross ones left out), flagged while the reading stays on the offset's side
        self.map_mean = np.where(gross, self.map_mean, self.map_mean + MAP_ALPHA * (r - self.map_mean))
        persistent = (np.abs(self.map_mean) > self.map_gate * MAP_MEAN_STD) & (r * np.sign(self.map_mean) > MAP_SIDE)
        # a value repeated exactly while the map expects it elsewhere: three equal readings of a
        # healthy sensor (noise of several counts) are rare, and rarer still off the prediction;
        # five in a row are stuck wherever they lie (not at the device's limits, where readings
        # repeat)
        stuck = ((z == self.prev) & ((self.run >= STUCK_REPEATS) | ((self.run >= 1) & (np.abs(r) > MAP_SIDE)))
                 & (z > 0) & (z < 1015))
        return gross | persistent | stuck, r, std <= self.map_trust * noise, e

    def _start(self, z: np.ndarray) -> None:
        """The first reading of an episode fills the history."""
        self.x[:] = z
        self.prev[:] = z
        self.run[:] = -1  # the first reading is its own previous one: no repeat yet
        self.hist[:] = z
        self.raw[:] = z
        self.started = True

    def _remember(self, z: np.ndarray, failed: np.ndarray, masked: np.ndarray, xp: np.ndarray) -> None:
        """The history for the next reading."""
        self.run = np.where(z == self.prev, self.run + 1, 0)
        self.prev = z
        self.prev_masked = masked
        i = self.hist_i
        self.hist[i] = masked
        self.raw[i] = z
        self.hist_i = (i + 1) % 5
        self.flag_run = np.where(failed, self.flag_run + 1, 0)
        # the fixed-gain Kalman update on healthy values; a flagged sensor holds its level
        y = np.where(failed, 0.0, z - xp)
        self.x = xp + self.k0 * y
        self.v = np.where(failed, 0.0, self.v + self.k1 * y)
        self.level += np.where(failed | (z > self.level + 30), 0.0, 0.05 * (z - self.level))

    # learning (off the hot path) -------------------------------------------------------------
    def learn(self, t_ns: int, failed: np.ndarray, kind: np.ndarray) -> None:
        """Feedback for the last reading: ``failed`` (n,) bool per sensor."""
        if self.last_v is None:
            return
        truth = np.asarray(failed, dtype=bool).reshape(-1)
        if self.last_x is not None:
            self.add_rows(self.last_x, truth)
        clean = ~truth
        if clean.all():
            self._ring_add(self.last_v)
        self.floor = np.where(clean, np.minimum(self.floor, np.maximum(self.last_v, 30.0)), self.floor)
        self.seen += 1
        if self.seen % self.learn_every == 0:
            self.step()

    def add_rows(self, x: np.ndarray, y: np.ndarray) -> None:
        size = len(self.buffer_y)
        i = np.arange(self.buffer_n, self.buffer_n + len(y)) % size
        self.buffer_x[i] = x
        self.buffer_y[i] = y
        self.buffer_n += len(y)

    def _ring_add(self, v: np.ndarray) -> None:
        a = np.concatenate(([1.0], v))
        self.ring_sums += np.outer(a, a)

    def fit_ring(self) -> None:
        """Refit the ring reconstruction from the running sums of clean readings."""
        g = self.ring_sums
        if g[0, 0] < 4 * self.n:
            return
        n = self.n
        for i in range(n):
            keep = np.concatenate(([0], 1 + np.flatnonzero(self.others[i])))
            a = g[np.ix_(keep, keep)] + 1e-3 * g[0, 0] * np.diag(np.r_[0.0, np.ones(n - 1)])
            b = g[keep, 1 + i]
            coef = np.linalg.solve(a, b)
            row = np.zeros(n + 1)
            row[keep] = coef
            self.ring_coef[i] = row
            # residual variance from the sums: E[(z_i - a.coef)^2]
            var = (g[1 + i, 1 + i] - 2 * coef @ b + coef @ g[np.ix_(keep, keep)] @ coef) / g[0, 0]
            self.ring_std[i] = max(np.sqrt(max(var, 0.0)), 5.0)
        self.ring_fitted = True

    def step(self, steps: int | None = None) -> None:
        """One learning step: refit the ring, train the classifier on the buffer, reset the threshold."""
        self.fit_ring()
        n = min(self.buffer_n, len(self.buffer_y))
        self.train_on(self.buffer_x[:n], self.buffer_y[:n], steps)

    def train_on(self, x: np.ndarray, y: np.ndarray, steps: int | None = None, rounds: int = 1,
                 batch: int | None = None) -> None:
        """Train the classifier on rows ``x`` (features) labelled ``y`` and reset the threshold from
        the clean rows' scores. ``steps`` None: an online step, ``train_steps`` Adam steps on a
        random batch of :attr:`batch` rows (bounded time); else ``rounds`` times ``steps`` steps,
        each round on a new random batch of ``batch`` rows (None: on every row)."""
        n = len(y)
        positives = int(y.sum())
        if n < 400 or positives < 20 or positives == n:
            return
        first = not self.net.trained
        if first:
            self.net.set_scaling(x)
        weight = max(1.0, (n - positives) / positives / 4)
        if steps is None:
            steps, batch = 8 * self.train_steps if first else self.train_steps, self.batch
        for _ in range(rounds):
            if batch is not None and n > batch:
                pick = self._rng.choice(n, batch, replace=False)
                bx, by = x[pick], y[pick]
            else:
                bx, by = x, y
            self.net.train(bx, by, steps=steps, lr=0.01, pos_weight=weight)
        self.set_threshold(self.net.proba(x[y < 0.5]))

    def set_threshold(self, clean_scores: np.ndarray) -> None:
        if len(clean_scores):
            self.threshold = float(np.clip(np.quantile(clean_scores, 1 - self.false_alarm), 0.02, 0.98))

    # state -----------------------------------------------------------------------------------
    def state(self, prefix: str) -> dict[str, np.ndarray]:
        out = self.net.state(prefix + "net.")
        out.update({
            prefix + "threshold": np.array([self.threshold]),
            prefix + "ring_coef": self.ring_coef.copy(),
            prefix + "ring_std": self.ring_std.copy(),
            prefix + "ring_sums": self.ring_sums.copy(),
            prefix + "floor": self.floor.copy(),
        })
        return out

    def load(self, arrays: Mapping[str, np.ndarray], prefix: str) -> None:
        self.net.load(arrays, prefix + "net.")
        self.threshold = float(np.asarray(arrays[prefix + "threshold"]).reshape(-1)[0])
        for name in ("ring_coef", "ring_std", "ring_sums", "floor"):
            a = np.asarray(arrays[prefix + name], dtype=float)
            if a.shape != getattr(self, name).shape:
                raise ValueError(f"{prefix}{name}: expected shape {getattr(self, name).shape}, got {a.shape}")
            setattr(self, name, a.copy())
        self.ring_fitted = bool(self.ring_sums[0, 0] > 0)
