"""The localiser's odometry steps on their lean path: the counts it moves by, the wheels it holds
and the estimate's covariance, bit for bit those of the plain numpy formulas."""

from __future__ import annotations

import numpy as np
import pytest

from cell.world import World
from robots.ir import IRRing
from robots.khepera import Khepera
from robots.localise import IRLocaliser
from robots.tracking import Odometry


@pytest.fixture
def world():
    with World(seed=2) as w:
        yield w


class PlainSteps:
    """The plain formulas of a step: the plausible counts, with numpy on the two wheels, and the
    covariance through the motion's Jacobian built from the identity."""

    def __init__(self, localiser: IRLocaliser, counts) -> None:
        self.c = localiser.config
        self.odometry = Odometry(localiser.odometry.axle_width, np.asarray(counts, dtype=float), localiser.pose)
        self.held = np.zeros(2, dtype=int)
        self.pose, self.cov = localiser.pose.copy(), localiser.cov.copy()
        self.last = self.odometry.pose.copy()

    def advance(self, counts: np.ndarray) -> None:
        c, odometry = self.c, self.odometry
        last = odometry.counts
        ok = np.abs(counts - last) * odometry.pulse_m <= c.max_step_m * (self.held + 1)
        self.held = np.where(ok, 0, self.held + 1)
        jumped = self.held >= c.max_held
        if jumped.any():
            counts = np.where(jumped & np.isfinite(counts), counts, last)
            self.odometry = Odometry(odometry.axle_width, counts, odometry.pose, odometry.pulse_m)
            self.held[jumped] = 0
        else:
            counts = np.where(ok, counts, last)
        before, after = self.last, self.odometry.update(counts).copy()
        self.last = after
        ch, sh = np.cos(before[2]), np.sin(before[2])
        dx, dy = after[0] - before[0], after[1] - before[1]
        forward, left = ch * dx + sh * dy, -sh * dx + ch * dy
        turn = after[2] - before[2]
        cy, sy = np.cos(self.pose[2]), np.sin(self.pose[2])
        self.pose = self.pose + np.array([cy * forward - sy * left, sy * forward + cy * left, turn])
        f = np.eye(3)
        f[0, 2] = -sy * forward - cy * left
        f[1, 2] = cy * forward - sy * left
        dist = np.hypot(forward, left)
        q_pos = c.position_walk**2 * dist
        q = np.diag([q_pos, q_pos, c.turn_walk**2 * abs(turn) + c.slip_walk**2 * dist])
        self.cov = f @ self.cov @ f.T + q


def test_the_steps_over_slips_jumps_and_missing_counts_are_the_plain_formulas(world):
    robot = Khepera(world.client)
    ring = IRRing(robot, rng=world.generator("agv/ir"))
    start = np.array([100.0, -40.0])
    localiser = IRLocaliser(ring, robot.config.axle_width, start, robot.pose())
    plain = PlainSteps(localiser, start)
    rng = np.random.default_rng(6)
    counts, held = start.copy(), 0
    for i in range(400):
        counts = counts + rng.normal([120.0, 110.0], 30.0)
        if i == 200:
            counts[0] += 8e4  # a counter that jumped for good
        fed = counts.copy()
        if i % 37 == 5:
            fed[i % 2] += 5e4  # a counter's jump, held until it comes back or for good
        if i % 53 == 7:
            fed[1] = np.nan
        localiser.advance(fed)
        plain.advance(fed)
        held += int(localiser.held.any())
        assert localiser.pose.tobytes() == plain.pose.tobytes()
        assert localiser.cov.tobytes() == plain.cov.tobytes()
        assert localiser.held.tobytes() == plain.held.tobytes()
    assert held >= 10 and localiser.jumps >= 1
