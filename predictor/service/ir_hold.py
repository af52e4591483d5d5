"""What the no-map IR path carries from one reading to the next: the readings an episode has had
(the classifier is set aside while the history settles) and the holds of a sensor failed at the
previous reading.

A fault tends to last, so a sensor failed at one reading is watched closer at the next, in two
ways:

* **a gross level kept**: a sensor failed at the previous reading (for fewer than ``hold_readings``
  readings in a row) whose reading lies more than ``hold_gate`` noise deviations from the Kalman
  level it holds, and nearer its previous raw reading than that level (a gain, a wrong value or a
  cover that stays where the fault took it), stays failed; a reading back near the held level, or
  a fault held ``hold_readings`` readings, releases it;
* **the learned surroundings and floor with a lower gate**: a sensor failed for reading above
  what its cleared view allows (:mod:`~predictor.service.ir_surroundings`) stays failed while it
  reads more than ``clear_gate_flagged`` noise deviations above that bound (instead of
  ``ir_clear_gate``), and one failed for reading below its ambient floor (:mod:`~predictor.
  service.ir_ambient`) while it reads more than ``floor_gate_flagged`` deviations below the
  floor: a drift or a cap that crossed the gate once is followed until it comes back.

Flags inside a fault's span cost nothing (a failed value that is not detectable is no false
alarm); what a hold costs is the readings after a fault's end that it keeps failed, which the
release rules keep few.
"""

from __future__ import annotations

import numpy as np

from common.devices import ir_noise_std as noise

__all__ = ["NoMapHolds"]


class NoMapHolds:
    """The per-episode state of the no-map path's holds of a ring of ``n`` sensors.

    Args:
        n: sensors.
        settle: first readings of an episode on which the classifier's flags are set aside.
        hold_gate: deviations from the held Kalman level that keep a failed sensor failed;
            None: no such hold.
        hold_readings: readings in a row after which that hold no longer applies.
        clear_gate_flagged: deviations above the surroundings' bound that keep a sensor failed
            by it failed; None: no such hold.
        floor_gate_flagged: deviations below the ambient floor that keep a sensor failed by it failed.

    Attributes:
        readings: readings of the episode so far.
        side: per sensor, +1 while failed by (or held above) the surroundings' bound, -1 below the
            floor, 0 otherwise.
    """

    def __init__(self, n: int, settle: int, hold_gate: float | None, hold_readings: int,
                 clear_gate_flagged: float | None, floor_gate_flagged: float) -> None:
        self.n, self.settle = n, settle
        self.hold_gate, self.hold_readings = hold_gate, hold_readings
        self.clear_gate_flagged, self.floor_gate_flagged = clear_gate_flagged, floor_gate_flagged
        self.reset()

    def reset(self) -> None:
        """A new episode."""
        self.readings = 0
        self.side = np.zeros(self.n)

    def settling(self) -> bool:
        """Counts one more reading; True while it is one of the episode's first ``settle`` (the
        history and the learned level still hold the warm start's values, not this robot's)."""
        self.readings += 1
        return self.readings <= self.settle

    def level_kept(self, z: np.ndarray, xp: np.ndarray, previous: np.ndarray, flag_run: np.ndarray) -> np.ndarray:
        """Per sensor, whether reading ``z`` ((n,) counts) stays failed: its sensor was failed for
        1 to ``hold_readings - 1`` readings in a row (``flag_run``), ``z`` lies more than
        ``hold_gate`` deviations from the Kalman level ``xp`` and nearer the previous raw reading
        ``previous`` than that level."""
        if self.hold_gate is None:
            return np.zeros(self.n, dtype=bool)
        off = np.abs(z - xp)
        return ((flag_run > 0) & (flag_run < self.hold_readings) & (off > self.hold_gate * noise(xp))
                & (np.abs(z - previous) < 0.5 * off))

    def followed(self, z: np.ndarray, bound: np.ndarray, floor: np.ndarray, above: np.ndarray,
                 below: np.ndarray) -> np.ndarray:
        """Per sensor, whether reading ``z`` ((n,) counts) stays failed for lying beyond the lower
        gates on the side its sensor was failed on (``bound``: the surroundings' bound; ``floor``:
        the ambient floor, NaN where none yet), then the sides for the next reading from this
        reading's ``above`` (the surroundings' test) and ``below`` (the floor's)."""
        side = self.side
        held = np.zeros(self.n, dtype=bool)
        if self.clear_gate_flagged is not None:
            with np.errstate(invalid="ignore"):  # NaN floor: no deviation below it
                held = (((side > 0) & (z > bound + self.clear_gate_flagged * noise(bound)))
                        | ((side < 0) & (z < floor - self.floor_gate_flagged * noise(floor))))
        self.side = np.where(above, 1.0, np.where(below, -1.0, np.where(held, side, 0.0)))
        return held
