"""Transfer failures staged in the physics: the registry, seeded draws rebuilt from their
parameters, each collision's sign signature on the wrist, and where a blow leaves the part."""

from __future__ import annotations

import numpy as np
import pytest

from faults.transfer_scenarios import (DIRECTIONS, LOST_MM, MOVED_MM, SLIGHT_MM, STRIKES, TARGETS, TRANSFER_SCENARIOS,
                                       outcome, strike_name, transfer_scenario)
from missions.family_transfer import run_episode


def test_every_target_and_direction_is_registered_by_a_stable_name():
    assert list(TRANSFER_SCENARIOS) == ["normal", *(f"{t}_{d}" for t in TARGETS for d in DIRECTIONS)]
    assert set(STRIKES) == set(TRANSFER_SCENARIOS) - {"normal"}
    kind = transfer_scenario("part_left")
    assert (kind.target, kind.direction) == ("part", "left")
    with pytest.raises(KeyError, match="known: normal"):
        transfer_scenario("part_up")


def test_draws_are_seeded_within_their_ranges_and_rebuild_the_scenario():
    kind = transfer_scenario("tool_back")
    a, b = kind.draw(np.random.default_rng(3)), kind.draw(np.random.default_rng(3))
    assert a == b != kind.draw(np.random.default_rng(4))
    for key, (low, high) in kind.ranges.items():
        assert low <= a[key] <= high, key
    low, high = kind.heights["tool"]
    assert low <= a["height"] <= high
    strong = kind.draw(np.random.default_rng(3), {"hit_speed": (2.0, 2.5)})
    assert 2.0 <= strong["hit_speed"] <= 2.5
    with pytest.raises(ValueError, match="no parameter"):
        kind.draw(np.random.default_rng(3), {"hit": (1.0, 2.0)})
    staged = kind(a)
    assert (staged.label, staged.lp5_label) == ("back_col", "collision_in_tool")
    with pytest.raises(ValueError, match="missing parameters"):
        kind({k: v for k, v in a.items() if k != "mass"})


def test_outcome_orders_the_shift_in_the_grip():
    shifts = [0.0, SLIGHT_MM, MOVED_MM, LOST_MM]
    assert [outcome(s, True) for s in shifts] == ["ok", "slightly_moved", "moved", "lost"]
    assert outcome(0.0, False) == "lost"


SIGNS = {"front": (0, -1), "back": (0, 1), "left": (1, 1), "right": (1, -1)}
"""Direction -> (force channel it pushes along: 0 Fx, 1 Fy; its sign in the sensor frame)."""


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_a_blow_on_the_part_reads_its_direction_as_it_strikes(direction):
    params = transfer_scenario(strike_name("part", direction)).draw(np.random.default_rng(1))
    params.update(mass=0.6, hit_speed=0.8, heading=0.0)
    staged, shift, held = run_episode(strike_name("part", direction), params, 5)
    assert staged.detected and staged.labels[2] == f"{direction}_col"
    window = staged.window.astype(float)
    rest = window[-1]
    # the blow: the largest force deviation of the window's first three samples
    first = window[np.argmax(np.linalg.norm(window[:3, :3] - rest[:3], axis=1))]
    channel, sign = SIGNS[direction]
    force = sign * (first[channel] - rest[channel])
    # the blow acts below the sensor: Ty follows +Fx, Tx follows -Fy
    torque = (first[4] - rest[4]) if channel == 0 else -(first[3] - rest[3])
    assert force > 20 and sign * torque > 20, staged.window[:3]


def test_a_harder_blow_moves_the_part_further_and_a_normal_move_leaves_it():
    kind = transfer_scenario("part_front")
    base = kind.draw(np.random.default_rng(2))
    weak, weak_shift, _ = run_episode("part_front", dict(base, mass=0.3, hit_speed=0.4), 3)
    hard, hard_shift, _ = run_episode("part_front", dict(base, mass=1.0, hit_speed=1.1), 3)
    assert hard_shift > 3 * weak_shift and hard.labels[3] in ("moved", "lost")
    normal, shift, held = run_episode("normal", transfer_scenario("normal").draw(np.random.default_rng(2)), 3)
    assert held and shift < SLIGHT_MM and not normal.detected
    assert normal.labels == {2: "normal", 3: "ok", 5: "normal"}
