"""The wheel commands without the desired command, on a pair of wheels driven by the position
mode (no physics): gross faults are found, healthy commands (catch-ups included) are not
flagged, and masking never takes a command further from the controller's own."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import ENCODERS, WHEEL_CMD
from predictor.service import PredictorService
from robots.khepera import PULSE_M, KheperaConfig
from robots.khepera_position import PositionController
from robots.tracking import SequenceRunner

NS = round(WHEEL_CMD.period_ms * 1e6)
PULSES_PER_UNIT = WHEEL_CMD.period_ms / 10.0
"""Wheel travel of one speed unit over one period (pulses): 1 unit is 1 pulse per 10 ms."""
SPIN_UP = 10.0
"""Largest change of a wheel's speed in one period (units): the motor's torque limit."""
ROWS = np.array([(-150, 150), (200, 200), (150, -150), (200, 200)] * 30)


def drive(service: PredictorService, seed: int, faults: bool = True, flips: tuple[int, ...] = (),
          opening: tuple[str, int] | None = None, rows: np.ndarray = ROWS,
          replaced: tuple[int, ...] = ()) -> dict[str, np.ndarray]:
    """The position mode on ROWS, both wheels on one profile, closed through ``service``: each
    period the encoder counts are observed, the controller commands from the masked counts, the
    command is observed and its masked value drives the wheels (their speed follows it by at most
    SPIN_UP units a period; travel 2.5 pulses per unit).
    Every 45 periods a wheel slips back 25 pulses a period for 3 periods (the controller then
    catches up). Faults: from the fourth period of a move, on one wheel for 1-3 periods, about
    four moves in five: a replaced value (uniform in -40..40, at least 10 units off), a spike of
    ±15, the sign reversed or a dead wheel (both where the command is at least 5 units).
    ``flips``: periods whose commands are reversed on both wheels at once. ``opening``: a fault
    kind and a number of periods: every other move, both wheels fail from the move's first
    command on for that many periods (before any of its values is healthy; in the first move from
    its second command: the first command seen is what tells the service it saw the move begin);
    ``rows``: the moves;
    ``replaced``: periods whose commands are replaced on both wheels at once."""
    rng = np.random.default_rng(seed)
    runner = SequenceRunner(PositionController(KheperaConfig(), np.zeros(2)), rows)
    travel, counts, speed = np.zeros(2), np.zeros(2), np.zeros(2)
    seen = counts
    rows = {k: [] for k in ("true", "observed", "masked", "flags", "failed", "counts")}
    row, into, fault = -1, 0, None
    k = 0
    while not runner.finished and k < 5000:
        if k > 0:
            seen = service.observe(ENCODERS.name, k * NS, counts).masked
        true = runner.update(seen)
        if runner.row != row:
            row, into = runner.row, 0
        into += 1
        observed, failed = true.copy(), np.zeros(2, dtype=bool)
        if opening is not None and row % 2 == 0 and into == (2 if row == 0 else 1):
            fault = [-1, opening[0], opening[1]]
        if k in replaced:
            fault = [-1, "replace", 1]
        if faults and fault is None and into == 4 and rng.random() < 0.8:
            fault = [int(rng.integers(2)), str(rng.choice(["replace", "spike", "sign_flip", "dead"])), int(rng.integers(1, 4))]
        if fault is not None:
            wheel, kind, left = fault
            for w in (0, 1) if wheel < 0 else (wheel,):  # -1: both wheels
                u = true[w]
                if kind == "replace":
                    x = rng.uniform(-40, 40)
                    while abs(x - u) < 10:
                        x = rng.uniform(-40, 40)
                    observed[w] = x
                elif kind == "spike":
                    observed[w] = u + rng.choice([-15.0, 15.0])
                elif abs(u) >= 5:
                    observed[w] = -u if kind == "sign_flip" else 0.0
                failed[w] = observed[w] != u
            fault = None if left <= 1 else [wheel, kind, left - 1]
        if k in flips:
            observed, failed = -true, true != 0
        v = service.observe(WHEEL_CMD.name, k * NS, observed)
        slip = np.array([25.0, 0.0] if k % 90 < 45 else [0.0, 25.0]) * (k % 45 < 3)
        speed = speed + np.clip(v.masked - speed, -SPIN_UP, SPIN_UP)
        travel = travel + PULSES_PER_UNIT * speed - slip
        counts = np.floor(travel)
        for key, value in (("true", true), ("observed", observed), ("masked", v.masked), ("flags", v.failed),
                           ("failed", failed), ("counts", seen)):
            rows[key].append(np.array(value))
        k += 1
    return {key: np.array(value) for key, value in rows.items()}


def blind(**settings) -> PredictorService:
    return PredictorService({"streams": [ENCODERS.name, WHEEL_CMD.name], **settings})


@pytest.fixture(scope="module")
def runs():
    return {"flag": drive(blind(), seed=3), "mask": drive(blind(wheel_blind_mask=True), seed=3),
            "clean": drive(blind(), seed=3, faults=False)}


def test_gross_faults_are_found_and_healthy_commands_are_not_flagged(runs):
    """Masked, every fault is replaced by the controller's own command and the wheels keep to the
    plan; flagged only, the faults reach the wheels and a few later ones fall where the other
    wheel cannot tell (both wheels caught up at once): 95% there."""
    for name, recall in (("mask", 0.99), ("flag", 0.95)):
        r = runs[name]
        failed, flags = r["failed"], r["flags"]
        gross = failed & (np.abs(r["observed"] - r["true"]) >= 5.0)
        assert gross.sum() > 150, "the drive does fail commands"
        assert (flags & gross).sum() / gross.sum() >= recall, name
        assert (flags & ~failed).sum() / (~failed).sum() <= 0.005, name
    clean = runs["clean"]
    assert not clean["flags"].any(), "a fault-free drive, catch-ups and move ends included, is not flagged"
    assert np.abs(np.diff(clean["true"], axis=0)).max() > 5, "the slips make the controller catch up"


def test_blind_flags_pass_the_command_through_by_default(runs):
    r = runs["flag"]
    assert np.array_equal(r["masked"], r["observed"])


def test_masking_never_takes_a_command_further_from_the_controllers(runs):
    r = runs["mask"]
    masked_off, observed_off = np.abs(r["masked"] - r["true"]), np.abs(r["observed"] - r["true"])
    assert (masked_off <= observed_off + 1e-9).all()
    replaced = r["masked"] != r["observed"]
    assert replaced.sum() >= 0.9 * (r["flags"] & r["failed"]).sum()
    assert masked_off[replaced].max() < 0.5, "a replaced command is the controller's own, from the other wheel"


def test_without_the_profile_the_other_wheels_word_is_what_finds_them():
    """Without the move's profile, break the pair test (every difference between the wheels
    consistent) and the gross faults go unseen: the wheels' own lines do not flag alone by default."""
    r = drive(blind(wheel_profile=False), seed=3)
    gross = r["failed"] & (np.abs(r["observed"] - r["true"]) >= 5.0)
    assert (r["flags"] & gross).sum() / gross.sum() >= 0.95
    r = drive(blind(wheel_profile=False, wheel_pair_tolerance=1e6), seed=3)
    assert (r["flags"] & gross).sum() / gross.sum() < 0.5


FLIPS = (89, 90, 97, 98, 99)
"""Periods of the fifth move (periods 86-102 of the fault-free drive) before and after its
apex, where the commands of both wheels are reversed at once: no wheel tells the other's plan."""


@pytest.mark.parametrize("profile", [True, False])
def test_a_sign_flip_on_both_wheels_is_found_by_the_moves_profile(profile):
    r = drive(blind(wheel_profile=profile), seed=3, faults=False, flips=FLIPS)
    flipped = r["failed"][list(FLIPS)]
    assert flipped.all(), "the flips do change the commands"
    found = r["flags"][list(FLIPS)][flipped].mean()
    if profile:
        assert found == 1.0
        assert not r["flags"][~r["failed"]].any(), "and nothing else, catch-ups and move ends included"
    else:
        assert found < 0.5, "the other wheel's word and the lines alone do not find them"


def test_masked_the_flips_past_the_apex_are_the_controllers_commands():
    """Masked, each flip after the move's duration is known is replaced by the command the
    controller gave: every command the motors get is the controller's own. (Before it, past the
    parabola's last point, the profile's plan term is not exact, and a flip is flagged but passed
    through.)"""
    flips = FLIPS[2:]
    r = drive(blind(wheel_blind_mask=True), seed=3, faults=False, flips=flips)
    assert r["flags"][list(flips)].all()
    assert (r["observed"] != r["true"]).sum() == 2 * len(flips)
    assert np.abs(r["masked"] - r["true"]).max() < 1e-6


def test_the_profile_learns_the_modes_acceleration():
    service = blind()
    drive(service, seed=3, faults=False)
    profile = service._slots[WHEEL_CMD.name].watcher.profile
    assert profile.top == pytest.approx(KheperaConfig().position.accel_mps2 / PULSE_M)


@pytest.mark.parametrize("kind", ["replace", "spike"])
def test_both_wheels_failed_from_a_moves_start_are_flagged(kind):
    """Every other move, both wheels fail from its first command for 6 periods, before the move
    shows one healthy value (the first move from its second, before any acceleration is learned):
    its start is known exactly (the last move's end, told by the counts) and its longer wheel
    keeps to a triangle at the mode's acceleration, so values off every such triangle are failed."""
    r = drive(blind(), seed=5, faults=False, opening=(kind, 6))
    failed, flags = r["failed"], r["flags"]
    assert failed[1:7].all() and not failed[0].any(), "the first move's opening is failed too"
    gross = failed & (np.abs(r["observed"] - r["true"]) >= 10.0)
    assert gross.sum() > 300
    assert (flags & gross).sum() / gross.sum() >= 0.99
    assert flags[1:7][gross[1:7]].all(), "before the mode's acceleration is learned from a move"
    assert (flags & ~failed).sum() / (~failed).sum() <= 0.005


def test_a_moves_end_hidden_by_faults_on_both_wheels_is_told_by_the_counts():
    """The period of zeros between two moves is replaced on both wheels, with the next move's
    first periods: the counts say the controller ended the move there, so the next move's start
    is known and its failed values are found."""
    ends = drive(blind(), seed=5, faults=False)
    zeros = np.flatnonzero((ends["true"] == 0).all(axis=1))
    assert len(zeros) > 50
    hidden = tuple(int(k + d) for k in zeros[1::4] for d in (0, 1, 2))
    r = drive(blind(), seed=5, faults=False, replaced=hidden)
    failed = r["failed"]
    assert failed[list(hidden)].all()
    assert failed.sum() > 60
    assert r["flags"][failed].mean() >= 0.99
    assert not r["flags"][~failed].any()


def test_a_clean_drive_on_arcs_raises_no_alarm():
    """Moves whose wheels have different increments (the shorter wheel's acceleration a whole
    fraction of the mode's), slips and catch-ups included: nothing is flagged."""
    rows = np.array([(200, 100), (-60, 150), (120, 120), (0, 80), (-150, 150)] * 20)
    r = drive(blind(), seed=3, faults=False, rows=rows)
    assert len(r["true"]) > 1000
    assert not r["flags"].any()


def test_a_first_command_that_no_move_begins_with_is_taken_as_read():
    """The service may start in a move under way: a first command off every move's first period
    is not flagged, nor are the healthy ones after it."""
    r = drive(blind(), seed=3, faults=False)
    service = blind()
    for k in range(40, 80):  # the drive's commands and counts from a period inside its third move
        service.observe(ENCODERS.name, k * NS, r["counts"][k])
        assert not service.observe(WHEEL_CMD.name, k * NS, r["true"][k]).failed.any(), k
