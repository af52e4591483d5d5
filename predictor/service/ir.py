"""The IR ring's watcher: which of the eight readings failed, and what each should read.

Evidence, per sensor and per reading (the ring's eight values at once):

* the stream's own recent history (:mod:`~predictor.service.ir_history`): a constant-velocity
  Kalman prediction (the equations of :class:`~predictor.service.kalman.ConstantVelocity` in
  their steady-state fixed-gain form, the deviation growing while a sensor stays flagged), the
  median of the last five masked values, the spread of the last five raw ones and the sensor's
  usual far level;
* the other sensors of the ring: a linear reconstruction of each sensor from the other seven
  (least squares on clean readings, refitted from running sums as feedback arrives);
* the device itself (:mod:`common.devices`): a reading below the sensor's ambient floor (a dead
  sensor reads 0), at saturation without an approach (a white cover), the same count repeated
  while a healthy sensor's noise would move it (stuck);
* where a pose estimate and the map are known, the predicted reading given with
  :meth:`IRWatcher.expect` (the twin computes it; the service does not know the map), tested by
  :mod:`~predictor.service.ir_map`, which also tells when the map is not to be believed at all
  (a pose estimate that lost the robot: the no-map evidence then decides alone).

The fifteen named features per sensor and the fixed rules are pure functions
(:mod:`~predictor.service.ir_features`); the classifier on them, trained at warm start and every
``learn_every`` feedback readings, and its threshold, set on the clean values of the learning
buffer for ``false_alarm`` per clean value, are the learner's (:mod:`~predictor.service.
ir_learner`); until the classifier is trained, the rules decide. Failed readings are replaced by
the map's prediction when there is one, else by the Kalman prediction (whose velocity is zeroed
while a sensor is flagged, so a long failure holds the last healthy level instead of
extrapolating).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from common.devices import IR_FULL_SCALE, IR_NOISE_REL, IR_NOISE_STD_COUNTS
from common.streams import ENCODERS, Stream
from predictor.service.ir_ambient import AmbientFloor
from predictor.service.ir_features import FEATURES, F, certain, features
from predictor.service.ir_hold import NoMapHolds
from predictor.service.ir_history import FLAG_RUN, PREV, PREV_MASKED, IRHistory, steady_state
from predictor.service.ir_learner import IRLearner
from predictor.service.ir_map import MapDoubt, MapGates, against_map, map_decides
from predictor.service.ir_surroundings import Surroundings
from predictor.service.protocol import Watcher, register_watcher
from predictor.service.settings import ServiceSettings

__all__ = ["FEATURES", "IRWatcher"]

KALMAN_Q = 4e6
"""White-noise acceleration variance of the history's Kalman filter (counts²/s³)."""
KALMAN_R = (IR_NOISE_STD_COUNTS + IR_NOISE_REL * 100) ** 2
"""Its measurement variance (counts²): the healthy noise of a reading of 100 counts."""


@register_watcher("ir")
class IRWatcher(Watcher):
    listens = (ENCODERS.name,)
    """The watcher of ``agv/ir`` (any ring of ``stream.size`` sensors in counts 0..1023).

    From the settings: ``map_gate``, ``map_gate_flagged`` and ``map_trust`` (the map's test,
    :class:`~predictor.service.ir_map.MapGates`), and the learner's (:class:`IRLearner`).

    Attributes:
        learner: what it learned (classifier, threshold, ring reconstruction, floors).
        history: the episode's recent readings.
        doubt: whether the map is plausible at all (:class:`~predictor.service.ir_map.MapDoubt`).
        fast_path: the map's test on Python floats (:func:`~predictor.service.ir_map.map_decides`),
            tried first on a valid reading with an expectation; None: always the numpy path.
        last_x: the last reading's features ((n, 15); None when the map alone decided it).
    """

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self.n = stream.size
        self.dt = stream.period_ms * 1e-3
        self.k0, self.k1, self.inv_sqrt_s = steady_state(self.dt, KALMAN_Q, KALMAN_R)
        self.gates = MapGates.of(settings.map_trust, settings.map_gate, settings.map_gate_flagged, self.dt, self.k0,
                                 self.k1, settings.map_lost_sensors)
        self.doubt = MapDoubt(settings.map_lost_sensors, settings.map_lost_readings)
        self.learner = IRLearner(self.n, settings)
        self.ambient = AmbientFloor(self.n, settings.ir_ambient_gate, settings.ir_ambient_mean_gate)
        self.clear_gate = settings.ir_clear_gate
        self.floor_veto = settings.ir_floor_veto
        self.holds = NoMapHolds(self.n, settings.ir_settle, settings.ir_hold_gate, settings.ir_hold_readings,
                                settings.ir_clear_gate_flagged, settings.ir_ambient_gate_flagged)
        self.fast_path = map_decides
        self.reset_history()

    def reset_history(self) -> None:
        """Forget the recent readings (a new episode), keep what was learned."""
        self.history = IRHistory(self.n, self.learner.floor + 10.0)
        self.last_x: np.ndarray | None = None
        self.last_failed = np.zeros(self.n, dtype=bool)
        self.last_v: np.ndarray | None = None
        self._map: tuple[int, np.ndarray, np.ndarray] | None = None
        self.doubt.reset()
        self.ambient.reset()
        self.surroundings = Surroundings(gate=self.clear_gate) if self.clear_gate is not None else None
        self._heard = False
        self.holds.reset()

    def connect(self, stream: str):
        """The encoder counts are registered: dead reckoning places the learned surroundings."""
        return self._odometry

    def _odometry(self, t_ns: int, counts: np.ndarray) -> None:
        if self.surroundings is not None:
            self.surroundings.odometry(counts)
            self._heard = True

    def expect(self, t_ns: int, expected: np.ndarray, std: np.ndarray | float) -> None:
        """The predicted reading at ``t_ns`` from a pose estimate and the map (counts), with the
        standard deviation of its error (counts); used for the next observe at ``t_ns``."""
        e = np.clip(np.asarray(expected, dtype=float).reshape(-1), 0.0, IR_FULL_SCALE)
        self._map = (t_ns, e, np.broadcast_to(np.asarray(std, dtype=float), e.shape))

    # the hot path ----------------------------------------------------------------------------
    def observe(self, t_ns, v, invalid):
        any_invalid = invalid is not self.nothing and invalid.any()  # the shared mask of a valid value: no numpy call
        h = self.history
        z = np.where(invalid, h.arrays()[PREV_MASKED], v) if any_invalid else v.copy()
        if not h.started:
            h.start(z)
        m = self._map
        self._map = None
        on_map = None
        if m is not None and m[0] == t_ns:
            fast = self.fast_path
            if fast is not None and not any_invalid:
                decided = h.decide_on_floats(fast, z, m[1], m[2], self.gates)
                if decided is not None:
                    failed, score = decided
                    self.doubt.clear_reading()
                    flags = np.array(failed) if True in failed else self.nothing
                    self.last_x, self.last_failed, self.last_v = None, flags, z
                    return flags, m[1], np.array(score)
            on_map = against_map(z, m[1], m[2], h.arrays(), self.gates, h.lagged())
        learner = self.learner
        f, xp = features(z, h.arrays(), h.hist, h.raw, learner.floor, learner.ring_coef, learner.ring_std, self.dt,
                         self.inv_sqrt_s)
        net = learner.net
        score = net.proba(f) if net.trained else f[:, F.rules]
        classified, sure = score >= learner.threshold, certain(f)
        failed = invalid | classified | sure
        expected = np.minimum(np.maximum(xp, 0.0), IR_FULL_SCALE)
        if on_map is None or self.doubt.judge(on_map[0] & ~failed):
            failed = self._without_map(z, classified, sure | invalid, xp)
        else:
            # where the pose is known well enough that the map predicts the reading within the
            # sensor's own noise, the map decides; elsewhere both views may flag (and where the
            # map disagrees with many sensors the ring's history finds healthy, reading after
            # reading, the pose is lost: the no-map path decides alone)
            off_map, _, trusted = on_map
            expected = m[1]
            failed = invalid | off_map | (~trusted & failed)
        if any_invalid:
            score = np.where(invalid, 1.0, score)
        h.remember(z, failed, np.where(failed, expected, z), xp, self.k0, self.k1)
        self.last_x, self.last_failed, self.last_v = f, failed, z
        return failed, expected, score

    def _without_map(self, z: np.ndarray, classified: np.ndarray, sure: np.ndarray, xp: np.ndarray) -> np.ndarray:
        """The verdict of the no-map path on reading ``z`` (the classifier's flags ``classified``;
        ``sure``: the values invalid or failed by the certain rules; ``xp``: the Kalman
        prediction): the classifier, except on the episode's first readings and on a reading at
        the sensor's learned ambient floor (where a healthy sensor reads with nothing in view),
        the sure values, a reading below the floor (:mod:`~predictor.service.ir_ambient`), the
        holds of a sensor failed at the previous reading (:mod:`~predictor.service.ir_hold`) and,
        where the encoder counts place the robot, a reading above what the learned surroundings
        allow (:mod:`~predictor.service.ir_surroundings`). The floors and the surroundings then
        learn from the accepted values."""
        ambient, holds = self.ambient, self.holds
        floor = ambient.trusted()
        if holds.settling():
            classified = self.nothing
        elif self.floor_veto is not None:
            with np.errstate(invalid="ignore"):
                classified = classified & ~(np.abs(z - floor) < self.floor_veto * (IR_NOISE_STD_COUNTS
                                                                                    + IR_NOISE_REL * floor))
        below = ambient.below(z)
        rows = self.history.arrays()
        failed = sure | classified | below | holds.level_kept(z, xp, rows[PREV], rows[FLAG_RUN])
        if self._heard:
            around = self.surroundings
            early = ambient.estimate()  # the surroundings use the floor from its first readings on
            bound, cells = around.bound(np.where(early == early, early, IR_FULL_SCALE))  # NaN: no floor yet
            above = around.above(z, bound)
            failed |= above | holds.followed(z, bound, early, above, below)
            around.see(z, ~failed, early, cells)
        ambient.learn(z, ~failed, np.sort(self.history.hist, axis=0)[2])
        return failed

    # learning (off the hot path) -------------------------------------------------------------
    def learn(self, t_ns: int, failed: np.ndarray, kind: np.ndarray) -> None:
        """Feedback for the last reading: ``failed`` (n,) bool per sensor."""
        if self.last_v is None:
            return
        truth = np.asarray(failed, dtype=bool).reshape(-1)
        if self.learner.learn(self.last_x, self.last_v, truth):
            self.step()

    def step(self, steps: int | None = None) -> None:
        """One learning step (:meth:`IRLearner.step`)."""
        self.learner.step(steps)

    # state -----------------------------------------------------------------------------------
    def state(self, prefix: str) -> dict[str, np.ndarray]:
        return self.learner.state(prefix)

    def load(self, arrays: Mapping[str, np.ndarray], prefix: str) -> None:
        self.learner.load(arrays, prefix)
