"""Each IR sensor's ambient floor, learned over the whole episode from the readings accepted as
healthy, and the test of a reading that stays below it.

A healthy sensor never reads below its ambient floor but for its noise: the light it receives
only adds to the floor (``robots.ir``: the calibration curve decays to the floor beyond about
100 mm). The floor differs per sensor (48-100 counts on the dissertation's robot) and is not known
in advance, so it is learned: the mean of the readings within :data:`BAND` noise deviations of
the current estimate, each sensor's estimate restarted lower while it has little support and a
median of five readings lies :data:`RESTART` deviations below it. A black cap, a sensor blinded at a level drawn near
the ambient, reads a steady level that may lie a few deviations below the sensor's own floor:
one reading there is noise, several in a row are not. Once a sensor's floor has
:data:`SUPPORT` readings behind it, a reading is failed when it lies more than ``gate``
deviations below the floor, or when the running mean of its deviations from the floor (weight
:data:`ALPHA`) lies beyond ``mean_gate`` below while the reading is more than :data:`SIDE`
below too.
"""

from __future__ import annotations

import numpy as np

from common.devices import IR_NOISE_REL, IR_NOISE_STD_COUNTS

__all__ = ["ALPHA", "AmbientFloor", "BAND", "EARLY", "SIDE", "SUPPORT"]

BAND = 2.5
"""Noise deviations around the estimated floor within which an accepted reading refines it."""
SUPPORT = 40
"""Readings within the band after which a sensor's floor is trusted (and no longer restarted)."""
RESTART = 2.0
"""Noise deviations below the estimate a median of five readings must lie to restart it."""
EARLY = 5
"""Readings within the band after which a sensor's floor is used by the learned surroundings
(:meth:`AmbientFloor.estimate`): they need a floor from the episode's first readings on, and a
floor a few counts off moves their bound by as much, where the test below it needs one it can trust."""
MEMORY = 400
"""Readings after which the floor's mean weighs each new reading the same (1 / MEMORY)."""
ALPHA = 0.3
"""Weight of the newest reading in the running mean of its deviations from the floor."""
SIDE = 2.0
"""Deviations below the floor a reading must lie to be failed by the running mean's test."""


class AmbientFloor:
    """The ambient floors of a ring of ``n`` sensors and the test of readings below them.

    Args:
        n: sensors.
        gate: deviations below the floor that fail a single reading; None: no reading is failed.
        mean_gate: deviations below the floor of the running mean that fail a reading.

    Attributes:
        level: each sensor's floor (counts); NaN before its first reading.
        support: readings within the band behind each estimate.
        mean: running mean of each sensor's deviations from its floor.
    """

    def __init__(self, n: int, gate: float | None, mean_gate: float) -> None:
        self.gate, self.mean_gate = gate, mean_gate
        self.level = np.full(n, np.nan)
        self.support = np.zeros(n)
        self.mean = np.zeros(n)

    def reset(self) -> None:
        """A new episode, which may be another robot's (a dataset's episodes): learn the floors anew."""
        self.level[:] = np.nan
        self.support[:] = 0.0
        self.mean[:] = 0.0

    def trusted(self) -> np.ndarray:
        """Each sensor's floor where it has :data:`SUPPORT` readings behind it, else NaN ((n,) counts)."""
        return self.estimate(SUPPORT)

    def estimate(self, support: float = EARLY) -> np.ndarray:
        """Each sensor's floor where it has ``support`` readings behind it, else NaN ((n,) counts)."""
        return np.where(self.support >= support, self.level, np.nan)

    def below(self, z: np.ndarray) -> np.ndarray:
        """Per sensor, whether reading ``z`` ((n,) counts) is failed for lying below its floor;
        updates the running mean. (On Python floats, sensor by sensor: eight values cost less so
        than a chain of numpy calls, and the arithmetic is the same.)"""
        a, b, gate, mean_gate = IR_NOISE_STD_COUNTS, IR_NOISE_REL, self.gate, self.mean_gate
        means, flags = [], []
        for zi, lv, m, sp in zip(z.tolist(), self.level.tolist(), self.mean.tolist(), self.support.tolist()):
            d = (zi - lv) / (a + b * lv)
            if d != d:  # a sensor without a floor yet (NaN): no deviation
                d = 0.0
            m += ALPHA * ((-6.0 if d < -6.0 else 3.0 if d > 3.0 else d) - m)
            means.append(m)
            flags.append(gate is not None and sp >= SUPPORT and (d < -gate or (m < -mean_gate and d < -SIDE)))
        self.mean[:] = means
        return np.array(flags)

    def learn(self, z: np.ndarray, accepted: np.ndarray, median: np.ndarray) -> None:
        """Refine the floors with reading ``z`` ((n,) counts) where ``accepted`` ((n,) bool, the
        watcher's verdict: not failed); ``median`` ((n,)): the median of the sensor's last five
        raw readings, which restarts an estimate it lies below while it has little support."""
        a, b = IR_NOISE_STD_COUNTS, IR_NOISE_REL
        levels, supports = [], []
        for zi, ok, md, lv, sp in zip(z.tolist(), accepted.tolist(), median.tolist(), self.level.tolist(),
                                      self.support.tolist()):
            step = 0.0
            if ok:
                noise = a + b * (lv if lv == lv else md)  # NaN: the median
                if sp < SUPPORT and not md >= lv - RESTART * noise:  # NaN level: the first reading
                    lv, sp = md, 0.0
                elif abs(zi - lv) <= BAND * noise:
                    sp += 1.0
                    step = (zi - lv) / min(max(sp, 1.0), MEMORY)
            levels.append(lv + step)
            supports.append(sp)
        self.level[:] = levels
        self.support[:] = supports
