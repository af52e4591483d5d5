"""What the wrench watcher learns of its cell, on Python floats (six values: cheaper than numpy
calls, and the same arithmetic on the watcher's fast path and its numpy path):

- the sensor's **offsets** against the model, a running mean (``wrench_learn_rate``) of the
  residuals of the channels judged healthy;
- the share of the servo model's **inertial load** the sensor reads, per channel, by a normalised
  least-mean-squares step (``wrench_inertia_rate``): a servo that tracks more softly than the
  model shows a smaller share;
- the cell's healthy **spread** per channel: a running quantile (``wrench_spread_quantile``) of the
  residuals' size, one multiplicative step up or down per reading, over every residual within
  ``wrench_spread_cap`` gates, flagged or not. A spread learned from accepted readings alone
  never grows past the gate; this one widens the gate of a cell whose healthy wrench moves more
  than the sensor's noise (a stiffer solver, a jerkier servo). The first readings take steps
  ``wrench_spread_fast`` times as large.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from statistics import NormalDist

import numpy as np

from predictor.service.settings import ServiceSettings

__all__ = ["WrenchLearner"]


class WrenchLearner:
    """The offsets (counts), the spread (counts² beyond the noise) and the inertial shares of one
    wrench watcher; ``base_var`` (6,) is each channel's noise variance (counts²)."""

    def __init__(self, settings: ServiceSettings, base_var: list[float]) -> None:
        s = settings
        self.base_var = base_var
        self.rate, self.gain_rate = s.wrench_learn_rate, s.wrench_inertia_rate
        q, step = s.wrench_spread_quantile, s.wrench_spread_step
        self.z = NormalDist().inv_cdf(0.5 + q / 2)
        """The quantile of a normal deviation's size the spread follows (its size over the deviation)."""
        self.steps = (math.exp(step * q), math.exp(-step * (1 - q)))
        fast = step * s.wrench_spread_fast
        self.fast_steps = (math.exp(fast * q), math.exp(-fast * (1 - q)))
        self.fast_readings = s.wrench_spread_fast_readings
        self.learned = 0
        self.floor = [self.z * math.sqrt(b) for b in base_var]
        self.offset, self.spread = [0.0] * 6, [0.0] * 6
        self.total = list(base_var)
        """The noise variance plus the spread per channel (counts²): a healthy residual's variance at rest."""
        self.scale = list(self.floor)
        """The followed quantile of the residuals' size per channel (counts)."""
        self.gain, self.power = [1.0] * 6, [0.0] * 6
        """The inertial share per channel, and the running mean of the inertial load's square."""
        self.undo_state: tuple | None = None

    def set_spread(self, spread) -> None:
        """Take a spread (6,) counts² (a model file's), and the quantile it stands for."""
        self.spread = np.asarray(spread, dtype=float).tolist()
        self.total = [b + v for b, v in zip(self.base_var, self.spread)]
        self.scale = [self.z * math.sqrt(b + v) for b, v in zip(self.base_var, self.spread)]

    def learn(self, d: list[float], inertia: list[float], teach: list[bool] | None = None,
              near: list[bool] | None = None) -> None:
        """What a judged reading out of contact teaches: its residuals ``d`` and the model's
        inertial load ``inertia`` (counts); the offsets and shares learn on the channels judged
        healthy (``teach``), the spread on those within the cap (``near``; every channel when
        None)."""
        off, sc, g, pw = self.offset, self.scale, self.gain, self.power
        self.undo_state = (off, self.spread, sc, g, pw, self.total)
        up, down = self.fast_steps if self.learned < self.fast_readings else self.steps
        self.learned += 1
        a, mu = self.rate, self.gain_rate
        off2, sc2, g2, pw2 = list(off), list(sc), list(g), list(pw)
        for i in range(6):
            di = d[i]
            if teach is None or teach[i]:
                off2[i] = off[i] + a * di
                p = pw[i] + a * (inertia[i] * inertia[i] - pw[i])
                gi = g[i] + mu * di * inertia[i] / (p + 1.0)
                g2[i], pw2[i] = (0.0 if gi < 0.0 else 1.5 if gi > 1.5 else gi), p
            if near is None or near[i]:
                s = sc[i] * (up if abs(di) > sc[i] else down)
                sc2[i] = s if s > self.floor[i] else self.floor[i]
        self.offset, self.scale, self.gain, self.power = off2, sc2, g2, pw2
        self._spread_from(sc2)

    def judge_and_learn(self, x: list[float], row: list[float], inertia: list[float], payload: list[float],
                        mass: float, dyn2: float, gates: list[float], gate: float
                        ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]] | None:
        """The watcher's fast path in one pass: the reading ``x`` (counts) against the
        expectation ``row + (gain - 1) inertia + mass payload + offset`` with variance ``total +
        dyn2``; None if a channel is beyond its gate ``gates`` (deviations; nothing learned),
        else what :meth:`learn` learns of it on every channel, and ``(expected, residuals,
        scores)``, the scores in units of ``gate`` (at most 1). What it learns, and what it
        gives, are tuples (one per channel's quantity, taken apart from the channels' rows)."""
        up, down = self.fast_steps if self.learned < self.fast_readings else self.steps
        a, mu, z = self.rate, self.gain_rate, self.z
        sqrt = math.sqrt
        channels = []
        keep = channels.append
        # min, max and abs written out as the builtins give them (the first of equals; a size of
        # +0.0 for either zero): the same numbers with fewer calls
        for xi, ri_, ii, pa, oi, gi, vi, si, pi, fi, bi, ci in zip(x, row, inertia, payload, self.offset, self.gain,
                                                                   self.total, self.scale, self.power, self.floor,
                                                                   self.base_var, gates):
            ei = ri_ + (gi - 1.0) * ii + mass * pa + oi
            di = xi - ei
            ad = di if di > 0.0 else 0.0 - di
            r = ad / sqrt(vi + dyn2)
            if not r <= ci:
                return None
            r = r / gate
            p = pi + a * (ii * ii - pi)
            gi = gi + mu * di * ii / (p + 1.0)
            s = si * (up if ad > si else down)
            s = s if s > fi else fi
            v = (s / z) ** 2 - bi
            v = 0.0 if 0.0 > v else v
            keep((ei, di, 1.0 if 1.0 < r else r, oi + a * di, 0.0 if gi < 0.0 else 1.5 if gi > 1.5 else gi, p, s, v,
                  bi + v))
        e, d, score, offset, gain, power, scale, spread, total = zip(*channels)
        self.undo_state = (self.offset, self.spread, self.scale, self.gain, self.power, self.total)
        self.learned += 1
        self.offset, self.scale, self.gain, self.power = offset, scale, gain, power
        self.spread, self.total = spread, total
        return e, d, score

    def arrays(self, prefix: str) -> dict[str, np.ndarray]:
        """The offsets, the spread and the inertial shares (6,) each, under ``prefix`` (a model file's)."""
        return {prefix + "offset": np.array(self.offset), prefix + "spread": np.array(self.spread),
                prefix + "gain": np.array(self.gain)}

    def load(self, arrays: Mapping[str, np.ndarray], prefix: str) -> bool:
        """The offsets and spread (and the inertial shares, where the file has them) of
        :meth:`arrays`; whether the file had them (False: it leaves everything as it is)."""
        if prefix + "offset" not in arrays and prefix + "spread" not in arrays:
            return False
        offset, spread = (np.asarray(arrays[prefix + k], dtype=float) for k in ("offset", "spread"))
        if offset.shape != (6,) or spread.shape != (6,):
            raise ValueError(f"{prefix}offset, {prefix}spread: expected 6 values each")
        self.offset = offset.tolist()
        self.set_spread(spread)
        if prefix + "gain" in arrays:
            gain = np.asarray(arrays[prefix + "gain"], dtype=float)
            if gain.shape != (6,):
                raise ValueError(f"{prefix}gain: expected 6 values")
            self.gain = gain.tolist()
        return True

    def _spread_from(self, scale: list[float]) -> None:
        z = self.z
        self.spread = spread = [max((s / z) ** 2 - b, 0.0) for s, b in zip(scale, self.base_var)]
        self.total = [b + v for b, v in zip(self.base_var, spread)]

    def undo(self) -> None:
        """Take back the last :meth:`learn` (the feedback says that reading was failed)."""
        if self.undo_state is not None:
            self.offset, self.spread, self.scale, self.gain, self.power, self.total = self.undo_state
        self.undo_state = None
