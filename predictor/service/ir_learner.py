"""What the IR watcher learns from feedback: each sensor's lowest healthy reading, the ring
reconstruction (each sensor from the other seven, least squares on clean readings, refitted
from running sums), and the classifier on the features with its flag threshold (set on the
clean rows' scores for ``false_alarm`` per clean value). Off the hot path but for the
classifier's forward pass (:attr:`IRLearner.net`)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from predictor.service.ir_features import FEATURES
from predictor.service.net import TinyNet
from predictor.service.settings import ServiceSettings

__all__ = ["IRLearner"]


class IRLearner:
    """The learned state of a ring of ``n`` sensors, from the settings ``false_alarm``,
    ``learn_every``, ``ir_buffer``, ``ir_train_steps``, ``ir_retrain_loaded`` and ``seed``.

    Attributes:
        loaded: whether a trained classifier came from a model file (:meth:`load`); its learning
            steps then leave it and its threshold alone unless ``ir_retrain_loaded``.
    """

    def __init__(self, n: int, settings: ServiceSettings) -> None:
        self.n = n
        self.false_alarm, self.learn_every = settings.false_alarm, settings.learn_every
        self.train_steps = settings.ir_train_steps
        self.retrain_loaded = settings.ir_retrain_loaded
        self.loaded = False
        self.net = TinyNet(len(FEATURES), seed=settings.seed)
        self.threshold = 0.5
        self.others = ~np.eye(n, dtype=bool)
        self.ring_coef = np.zeros((n, n + 1))  # z_i ~ c_i0 + sum_j c_ij z_j (c_ii = 0)
        self.ring_coef[:, 0] = 60.0
        self.ring_std = np.full(n, 200.0)
        self.ring_sums = np.zeros((n + 1, n + 1))
        self.ring_fitted = False
        self.floor = np.full(n, 50.0)
        """Each sensor's lowest healthy reading (counts, at least 30)."""
        self.buffer_x = np.zeros((settings.ir_buffer, len(FEATURES)))
        self.buffer_y = np.zeros(settings.ir_buffer)
        self.buffer_n = 0
        self.seen = 0
        self.batch = 2048
        self._rng = np.random.default_rng(settings.seed)

    def learn(self, x: np.ndarray | None, v: np.ndarray, truth: np.ndarray) -> bool:
        """Feedback ``truth`` ((n,) bool) for reading ``v`` whose features were ``x`` (None when
        the map alone decided it); True when a learning step is due."""
        if x is not None:
            self.add_rows(x, truth)
        clean = ~truth
        if clean.all():
            self._ring_add(v)
        self.floor = np.where(clean, np.minimum(self.floor, np.maximum(v, 30.0)), self.floor)
        self.seen += 1
        return self.seen % self.learn_every == 0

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
        """One learning step: refit the ring, train the classifier on the buffer, reset the
        threshold (the last two not for a loaded classifier, unless ``ir_retrain_loaded``)."""
        self.fit_ring()
        if self.loaded and not self.retrain_loaded:
            return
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
        self.loaded = self.net.trained
