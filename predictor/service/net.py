"""A small per-value failure classifier in plain numpy: one tanh hidden layer, a sigmoid output.

The service's IR detector scores every sensor's features with it on the hot path (two small
matrix products), and trains it off the hot path: full-batch Adam on a bounded buffer, at warm
start and every K feedback steps while the cell runs. Its state is plain named arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TinyNet"]


class TinyNet:
    """``p(failed | features)`` for rows of ``n_in`` standardised features.

    Args:
        n_in: number of features per row.
        hidden: hidden units.
        seed: seed of the initial weights.
    """

    def __init__(self, n_in: int, hidden: int = 16, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        self.mean = np.zeros(n_in)
        self.inv_std = np.ones(n_in)
        self.w1 = rng.normal(0, 1 / np.sqrt(n_in), (n_in, hidden))
        self.b1 = np.zeros(hidden)
        self.w2 = rng.normal(0, 1 / np.sqrt(hidden), hidden)
        self.b2 = np.zeros(1)
        self.trained = False
        self._adam: list[np.ndarray] | None = None
        self._t = 0

    # the hot path ------------------------------------------------------------------------
    def proba(self, x: np.ndarray) -> np.ndarray:
        """(n, n_in) features -> (n,) probabilities of failed."""
        h = np.tanh(((x - self.mean) * self.inv_std) @ self.w1 + self.b1)
        return 1.0 / (1.0 + np.exp(-(h @ self.w2 + self.b2[0])))

    # learning ----------------------------------------------------------------------------
    def set_scaling(self, x: np.ndarray) -> None:
        self.mean = x.mean(axis=0)
        self.inv_std = 1.0 / np.maximum(x.std(axis=0), 1e-6)

    def train(self, x: np.ndarray, y: np.ndarray, steps: int = 300, lr: float = 0.01, pos_weight: float = 1.0) -> float:
        """``steps`` of full-batch Adam on the weighted cross-entropy; returns the last loss."""
        if self._adam is None:
            self._adam = [np.zeros_like(p) for p in self._params() for _ in (0, 1)]
        z = (x - self.mean) * self.inv_std
        w = np.where(y > 0.5, pos_weight, 1.0)
        w = w / w.sum()
        b1, b2 = 0.9, 0.999
        loss = float("nan")
        for _ in range(steps):
            h = np.tanh(z @ self.w1 + self.b1)
            logit = h @ self.w2 + self.b2[0]
            p = 1.0 / (1.0 + np.exp(-logit))
            loss = float(-(w * (y * np.log(p + 1e-12) + (1 - y) * np.log(1 - p + 1e-12))).sum())
            g = w * (p - y)
            grads = [
                z.T @ (np.outer(g, self.w2) * (1 - h * h)),
                (np.outer(g, self.w2) * (1 - h * h)).sum(axis=0),
                h.T @ g,
                np.array([g.sum()]),
            ]
            self._t += 1
            for i, (param, grad) in enumerate(zip(self._params(), grads)):
                m, v = self._adam[2 * i], self._adam[2 * i + 1]
                m *= b1
                m += (1 - b1) * grad
                v *= b2
                v += (1 - b2) * grad * grad
                mh = m / (1 - b1**self._t)
                vh = v / (1 - b2**self._t)
                param -= lr * mh / (np.sqrt(vh) + 1e-8)
        self.trained = True
        return loss

    def _params(self) -> list[np.ndarray]:
        return [self.w1, self.b1, self.w2, self.b2]

    # state -------------------------------------------------------------------------------
    def state(self, prefix: str) -> dict[str, np.ndarray]:
        names = ("mean", "inv_std", "w1", "b1", "w2", "b2")
        out = {f"{prefix}{n}": np.asarray(getattr(self, n), dtype=float) for n in names}
        out[f"{prefix}trained"] = np.array([self.trained])
        return out

    def load(self, arrays, prefix: str) -> None:
        for n in ("mean", "inv_std", "w1", "b1", "w2", "b2"):
            a = np.asarray(arrays[f"{prefix}{n}"], dtype=float)
            if a.shape != np.shape(getattr(self, n)):
                raise ValueError(f"{prefix}{n}: expected shape {np.shape(getattr(self, n))}, got {a.shape}")
            setattr(self, n, a.copy())
        self.trained = bool(np.asarray(arrays[f"{prefix}trained"]).reshape(-1)[0])
        self._adam, self._t = None, 0
