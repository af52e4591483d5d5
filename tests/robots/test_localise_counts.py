"""The localiser's odometry step on encoder counts no wheel can produce."""

from __future__ import annotations

import numpy as np
import pytest

from robots.localise import IRLocaliser, LocaliserConfig

AXLE = 0.053


def driven(counts: np.ndarray, config: LocaliserConfig | None = None) -> IRLocaliser:
    """A localiser (no ring: only its prediction step) advanced by each row of ``counts``."""
    localiser = IRLocaliser(None, AXLE, counts[0], (0.0, 0.0, 0.0), config)
    for c in counts[1:]:
        localiser.advance(c)
    return localiser


def turning(n: int = 60) -> np.ndarray:
    """Counts of a gentle left turn: 30 and 40 pulses a period."""
    return np.arange(n)[:, None] * np.array([30.0, 40.0])


def test_a_wrong_count_that_comes_back_moves_the_estimate_as_if_it_had_never_been_there():
    clean = turning()
    faulted = clean.copy()
    faulted[20:23, 0] = -1.4e9  # a replaced left count, held for three readings by a masker
    a, b = driven(clean), driven(faulted)
    # the left wheel's travel of those readings arrives in one step: the same yaw, the arc
    # a fraction of a millimetre off; no step of kilometres in the process noise
    assert abs(a.pose[2] - b.pose[2]) < 1e-9
    assert np.hypot(*(a.pose[:2] - b.pose[:2])) < 0.001
    assert np.sqrt(b.cov[0, 0] + b.cov[1, 1]) < 1.5 * np.sqrt(a.cov[0, 0] + a.cov[1, 1])
    assert b.held.tolist() == [0, 0] and b.jumps == 0


def test_a_counter_that_jumped_for_good_is_followed_from_its_new_count():
    clean = turning()
    jumped = clean.copy()
    jumped[20:, 0] += 5e6
    config = LocaliserConfig(max_held=3)
    a, b = driven(clean, config), driven(jumped, config)
    assert b.jumps == 1 and b.held.tolist() == [0, 0]
    # what is lost is the left wheel's travel over the three readings it was kept out (90 pulses):
    # the estimate turns by that much more, and goes on at the wheels' rates
    lost = 3 * 30 * b.odometry.pulse_m
    assert b.pose[2] - a.pose[2] == pytest.approx(lost / AXLE, rel=1e-6)
    assert np.sqrt(b.cov[0, 0]) < 0.01


@pytest.mark.parametrize("wheels", [(1.0, 1.0), (-1.0, 1.0)], ids=["straight", "in place"])
def test_the_process_noise_grows_with_the_motion_not_with_the_encoder_rate(wheels):
    # the same 2,400 pulses a wheel read 40 or 160 times: the same covariance, the odometry's random
    # walk in the distance driven and the angle turned
    config = LocaliserConfig()
    total = 2400.0 * np.array(wheels)
    coarse = driven(np.linspace(0.0, 1.0, 41)[:, None] * total, config)
    fine = driven(np.linspace(0.0, 1.0, 161)[:, None] * total, config)
    assert fine.cov == pytest.approx(coarse.cov, rel=1e-3, abs=1e-15)  # the yaw-to-y coupling is summed per step
    travel = 2400.0 * coarse.odometry.pulse_m
    if wheels[0] == wheels[1]:  # along x from yaw 0: x is the start's doubt plus the walk over the distance
        assert coarse.cov[0, 0] == pytest.approx(config.start_std_m**2 + config.position_walk**2 * travel)
    else:
        turned = 2 * travel / AXLE
        assert coarse.cov[2, 2] == pytest.approx(config.start_std_rad**2 + config.turn_walk**2 * turned)
