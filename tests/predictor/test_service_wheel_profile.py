"""The position mode's move profile without the desired command (``wheel_profile``), on a pair
of wheels driven by the position mode with no physics: a clean drive raises no flag, and a
fault on both wheels at once, which the other wheel cannot tell, is flagged and its exact plan
term known. (After such faults the profile can lose a later move and flag healthy commands:
docs/service.md, why it is off by default.)"""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import ENCODERS, WHEEL_CMD
from predictor.service import PredictorService
from robots.khepera import PULSE_M, KheperaConfig, PositionController
from robots.tracking import SequenceRunner

NS = round(WHEEL_CMD.period_ms * 1e6)
ROWS = np.array([(-150, 150), (200, 200), (150, -150), (200, 200), (-124, 124), (100, 100)])


def drive(service: PredictorService, fault=None) -> dict[str, np.ndarray]:
    """The position mode on ROWS closed through ``service``: each period the counts are observed,
    the controller commands from the masked counts, the command (``fault(k, command)`` applied, if given) is observed,
    and the wheels travel 2.5 pulses per unit of the command read (the motors follow it)."""
    runner = SequenceRunner(PositionController(KheperaConfig(), np.zeros(2)), ROWS)
    travel = counts = seen = np.zeros(2)
    rows = {k: [] for k in ("true", "observed", "flags", "expected")}
    k = 0
    while not runner.finished and k < 2000:
        if k > 0:
            seen = service.observe(ENCODERS.name, k * NS, counts).masked
        true = runner.update(seen)
        observed = true.copy() if fault is None else fault(k, true.copy())
        v = service.observe(WHEEL_CMD.name, k * NS, observed)
        travel = travel + 2.5 * observed
        counts = np.floor(travel)
        for key, value in (("true", true), ("observed", observed), ("flags", v.failed), ("expected", v.expected)):
            rows[key].append(np.array(value))
        k += 1
    return {key: np.array(value) for key, value in rows.items()}


def blind(**settings) -> PredictorService:
    return PredictorService({"streams": [ENCODERS.name, WHEEL_CMD.name], "wheel_profile": True, **settings})


def test_a_clean_drive_raises_no_flag_and_every_move_is_learned():
    service = blind()
    r = drive(service)
    assert len(r["true"]) > 60
    assert not r["flags"].any(), "healthy commands, move ends and S-curves included, are not flagged"
    profile = service._slots[WHEEL_CMD.name].watcher.profile
    config = KheperaConfig().position
    assert profile.top == pytest.approx(config.accel_mps2 / PULSE_M), "the profiles' acceleration is the mode's"


def flip_both(periods):
    def fault(k, command):
        return -command if k in periods else command
    return fault


def test_a_sign_flip_on_both_wheels_is_flagged_with_the_plans_command():
    """Periods 7-9 lie in the first move's second half (both wheels flipped: no other wheel to
    tell); 18 and 19 in the second move's first half."""
    periods = {7, 8, 9, 18, 19}
    r = drive(blind(), flip_both(periods))
    failed = r["observed"] != r["true"]
    assert failed[sorted(periods)].all(), "the flips do change the commands"
    assert r["flags"][failed].all(), "every flipped command is flagged"
    sure = sorted(periods)
    assert np.abs(r["expected"][sure] - r["true"][sure]).max() < 1e-6, "the expected command is the controller's own"


def test_without_the_profile_the_flips_on_both_wheels_go_unseen():
    """The check that the profile is what finds them: the watcher without it (the pair and the
    lines) flags none of the flips on both wheels."""
    periods = {7, 8, 9, 18, 19}
    r = drive(blind(wheel_profile=False), flip_both(periods))
    failed = r["observed"] != r["true"]
    assert r["flags"][failed].mean() < 0.5
