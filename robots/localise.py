"""Where the Khepera is, from its wheel encoders and its IR ring read against the map.

Odometry alone drifts (millimetres over a metre: wheel slip, the pulse quantisation), too coarse
to predict a near IR reading, which changes by tens of counts per millimetre. Near a wall or a
post the ring itself measures the distance across to it far more finely than that, so an
extended Kalman filter on the pose (x, y, yaw):

* **predicts** from the encoders, the odometry's arc since the last update, with process noise
  a random walk in the distance driven and the angle turned, its variance growing with them
  whatever the encoders' rate (:class:`LocaliserConfig`);
* **expects** the next IR reading from the predicted pose and the map: the ring's own model
  (:meth:`robots.ir.IRRing.predict_at`, the rays cast from that pose against the world's
  bodies), with the derivative of every sensor's counts with respect to the pose, so the
  expectation comes with its standard deviation ``sqrt(J P J')`` beside the sensor's noise, or
  the spread of the readings at the pose's sigma points where that is larger (a ray that may
  leave a post's edge within the pose's uncertainty, which the derivative does not see);
* **corrects** with the reading: every sensor whose innovation stays within ``gate`` of its
  standard deviation, so a covered, dead, stuck or spiking sensor does not pull the pose. A value
  equal to the expectation is one a masker put back in a failed sensor's place; it carries no
  measurement and is left out too.

Only the directions the ring sees are corrected: along a wall the estimate is the odometry's, and
there the reading does not depend on it. The map is the world as built (walls, posts, parts):
a body that moves is a surprise the gate keeps out. Two fresh worlds with the same inputs give
the same estimates.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from common.config import Strict
from common.devices import IR_SATURATED_COUNTS
from robots.ir import IRRing
from robots.tracking import Odometry

__all__ = ["IRLocaliser", "LocaliserConfig"]


class LocaliserConfig(Strict):
    """Noise levels and the gate of :class:`IRLocaliser` (SI units)."""

    start_std_m: float = Field(0.0001, ge=0)
    """Standard deviation of the start pose's position (m): the twin builds the robot at its start
    pose; a robot placed by hand needs more."""
    start_std_rad: float = Field(0.0005, ge=0)
    """Standard deviation of the start pose's yaw (rad)."""
    position_walk: float = Field(0.0002, ge=0)
    """Position noise of the odometry, a random walk in the distance driven: the standard deviation
    along each axis after one metre (m per sqrt(m)); the variance grows with the distance, the same
    for any encoder rate (the twin's dead reckoning: 0.18 mm per sqrt(m), docs/agv.md)."""
    turn_walk: float = Field(0.001, ge=0)
    """Yaw noise of the odometry, a random walk in the angle turned (rad per sqrt(rad); the twin's
    dead reckoning: 0.9 mrad per sqrt(rad))."""
    slip_walk: float = Field(0.0002, ge=0)
    """Yaw noise of the odometry, a random walk in the distance driven: wheel slip on a straight
    line (rad per sqrt(m))."""
    model_counts: float = Field(1.0, ge=0)
    """Standard deviation of the ring model's own error (counts), beside the sensor's noise."""
    linear_m: float = Field(0.0002, ge=0)
    """Position change over which a steep sensor's counts stop being linear in the pose (m): its
    weight in the correction is capped by the counts it would change over that distance."""
    gate: float = Field(2.5, gt=0)
    """Innovations beyond this many standard deviations are not used to correct."""
    max_step_m: float = Field(0.05, gt=0)
    """A wheel's travel per encoder reading beyond which its count is a counter's fault that
    reached the localiser, not motion (m; four times the Khepera's top speed over a 25 ms period):
    the wheel's last count is kept until one within this much per reading since comes back."""
    max_held: int = Field(8, ge=1)
    """Encoder readings a wheel's count may be kept so; after them its counter is taken to have
    jumped for good, and the odometry goes on from the new count without moving."""


class IRLocaliser:
    """The pose of a Khepera from its encoders and its IR ring (an extended Kalman filter).

    Args:
        ring: the robot's IR ring (its model predicts a reading at any pose).
        axle_width: the robot's track (m).
        counts: the encoder counts at the start pose ((2,) pulses).
        pose: the start pose (x, y, yaw), world frame.
        config: noise levels and gate.
    """

    def __init__(self, ring: IRRing, axle_width: float, counts: np.ndarray, pose, config: LocaliserConfig | None = None):
        self.ring = ring
        self.config = c = config or LocaliserConfig()
        self.odometry = Odometry(axle_width, counts, pose)
        self.pose = np.array(pose, dtype=float).reshape(3)
        """The estimate (x, y, yaw), world frame (m, m, rad)."""
        self.cov = np.diag([c.start_std_m**2, c.start_std_m**2, c.start_std_rad**2])
        """Its covariance (3, 3)."""
        self._last_odometry = self.odometry.pose.copy()
        self._expected: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.corrections = 0
        """Readings that corrected the pose (at least one sensor used)."""
        self.held = np.zeros(2, dtype=int)
        """Per wheel, the encoder readings in a row whose count was kept out (:attr:`LocaliserConfig.max_step_m`)."""
        self.jumps = 0
        """Wheel counts the odometry went on from without moving (a counter that jumped for good)."""

    def advance(self, counts: np.ndarray) -> None:
        """New encoder counts: move the estimate along the odometry's arc since the last ones
        (a wheel's count beyond the wheel's reach since its last one is kept out, :meth:`_plausible`)."""
        c = self.config
        counts = self._plausible(np.asarray(counts, dtype=float))
        before = self._last_odometry
        after = self.odometry.update(counts).copy()
        self._last_odometry = after
        ch, sh = np.cos(before[2]), np.sin(before[2])
        dx, dy = after[0] - before[0], after[1] - before[1]
        forward, left = ch * dx + sh * dy, -sh * dx + ch * dy  # the step in the old robot frame
        turn = after[2] - before[2]
        yaw = self.pose[2]
        cy, sy = np.cos(yaw), np.sin(yaw)
        self.pose = self.pose + np.array([cy * forward - sy * left, sy * forward + cy * left, turn])
        f = np.array([[1.0, 0.0, -sy * forward - cy * left], [0.0, 1.0, cy * forward - sy * left], [0.0, 0.0, 1.0]])
        dist = np.hypot(forward, left)
        q_pos = c.position_walk**2 * dist
        q = np.diag([q_pos, q_pos, c.turn_walk**2 * abs(turn) + c.slip_walk**2 * dist])
        self.cov = f @ self.cov @ f.T + q
        self._expected = None

    def _plausible(self, counts: np.ndarray) -> np.ndarray:
        """The counts to move by: a wheel's count that moved further since its last one than the
        wheel can travel in the readings between is replaced by that last one (NaN too); one kept
        out ``max_held`` times becomes the odometry's new start for that wheel."""
        c, odometry = self.config, self.odometry
        last = odometry.counts
        pulse, step = odometry.pulse_m, c.max_step_m
        # per wheel, in plain floats (two of them: cheaper than numpy's calls, the same sums)
        ok = [abs(n - m) * pulse <= step * (h + 1) for n, m, h in zip(counts.tolist(), last.tolist(), self.held.tolist())]
        if all(ok) and not self.held.any():
            return counts.copy()
        ok = np.array(ok)
        self.held = np.where(ok, 0, self.held + 1)
        jumped = self.held >= c.max_held
        if jumped.any():
            start = np.where(jumped & np.isfinite(counts), counts, last)
            self.odometry = Odometry(odometry.axle_width, start, odometry.pose, odometry.pulse_m)
            self.held[jumped] = 0
            self.jumps += int(jumped.sum())
            return start
        return np.where(ok, counts, last)

    def expect(self) -> tuple[np.ndarray, np.ndarray]:
        """The IR reading expected at the estimate, and its standard deviation from the pose's
        uncertainty alone ((8,), (8,) counts): the larger of the linearised ``sqrt(J P J')`` and
        the spread over the pose's sigma points (:meth:`_sigma_poses`), the rays of the estimate
        and of every sigma point cast in one ``rayTestBatch``. The correction gates its
        innovations with the linearised one, the derivative it corrects along."""
        counts, jac, around = self.ring.predict_around(self.pose, self._sigma_poses())
        linear = np.maximum(np.einsum("ij,jk,ik->i", jac, self.cov, jac), 0.0)
        sigma = ((around - counts) ** 2).mean(axis=0) if len(around) else np.zeros_like(counts)
        spread = np.sqrt(np.maximum(linear, sigma))
        self._expected = (counts, jac, np.sqrt(linear))
        return counts, spread

    def _sigma_poses(self) -> np.ndarray:
        """The pose's sigma points ((6, 3)): the estimate plus and minus each column of
        ``sqrt(3 P)`` (the unscented transform's points for three dimensions); none ((0, 3)) when
        the covariance has no such root. The variance of each sensor's reading over them, weighted
        1/6 each, about the estimate's reading, is where the reading is linear in the pose
        ``J P J'``; where a ray may leave a post's edge within the pose's uncertainty, which the
        derivative does not see, it is that of the readings on both sides."""
        try:
            root = np.linalg.cholesky(3.0 * self.cov)
        except np.linalg.LinAlgError:
            return np.empty((0, 3))
        return self.pose + np.concatenate([root.T, -root.T])

    def correct(self, reading: np.ndarray) -> int:
        """Correct the estimate with an IR reading ((8,) counts, a masker's output); returns the
        number of sensors used."""
        if self._expected is None:
            self.expect()
        counts, jac, spread = self._expected
        self._expected = None
        c, ring = self.config, self.ring.config
        z = np.asarray(reading, dtype=float)
        noise = ring.noise_std_counts + ring.noise_rel * counts
        planar = jac[:, :2]
        lin = np.sqrt(np.add.reduce(planar * planar, axis=1)) * c.linear_m  # np.linalg.norm's own sums, its wrapper left out
        r = noise**2 + c.model_counts**2 + lin**2
        innovation = z - counts
        use = (np.abs(innovation) <= c.gate * np.sqrt(r + spread**2)) & (z != counts) & (z < IR_SATURATED_COUNTS)
        use &= np.abs(jac).sum(axis=1) > 0
        k = int(use.sum())
        if not k:
            return 0
        h = jac[use]
        s = h @ self.cov @ h.T + np.diag(r[use])
        gain = np.linalg.solve(s, h @ self.cov).T
        self.pose = self.pose + gain @ innovation[use]
        i_kh = np.eye(3) - gain @ h
        self.cov = i_kh @ self.cov @ i_kh.T + gain @ np.diag(r[use]) @ gain.T
        self.corrections += 1
        return k
