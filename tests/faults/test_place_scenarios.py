"""Place failures staged in the physics: the registry and its labels, determinism by seed, an
episode rebuilt from its parameters, and each scenario's physical signature in the wrist readings."""

from __future__ import annotations

import numpy as np
import pytest

from faults.place_scenarios import SCENARIOS, UnknownScenario, scenario
from missions.family_place import FAMILY, run_episode
from missions.lp_problems import PROBLEMS


def deviation(window: np.ndarray, rest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """|F - rest| and |T - rest| per sample (counts)."""
    d = np.asarray(window, dtype=float) - rest
    return np.linalg.norm(d[:, :3], axis=1), np.linalg.norm(d[:, 3:], axis=1)


def test_registry_labels_and_errors():
    assert FAMILY.name == "place" and FAMILY.problems == (4, 5)
    assert set(FAMILY.scenarios) == set(SCENARIOS)
    lp5_to_lp4: dict[str, str] = {}
    for name in SCENARIOS:
        labels = scenario(name).labels
        assert set(labels) == {4, 5}, name
        for n, label in labels.items():
            assert label in PROBLEMS[n].classes, (name, n, label)
        # one LP5 class never stands for two LP4 classes
        assert lp5_to_lp4.setdefault(labels[5], labels[4]) == labels[4], name
    assert set(lp5_to_lp4.values()) == set(PROBLEMS[4].classes)
    for n in FAMILY.problems:
        assert set(FAMILY.mix[n]) <= set(SCENARIOS) and all(v > 0 for v in FAMILY.mix[n].values())
    with pytest.raises(UnknownScenario, match="unknown place scenario 'obstuction'; known: normal"):
        scenario("obstuction")
    with pytest.raises(ValueError, match="place scenario 'obstruction': missing parameters"):
        scenario("obstruction")({"speed": 0.05})


def test_an_episode_is_determined_by_its_seed_and_rebuilt_from_its_params():
    a = FAMILY.run("part_collision", np.random.default_rng(11))
    b = FAMILY.run("part_collision", np.random.default_rng(11))
    np.testing.assert_array_equal(a.window, b.window)
    assert a.params == b.params and a.labels == {4: "collision", 5: "collision_in_part"}
    assert a.window.shape == (15, 6) and a.window.dtype == np.int64 and a.detected
    params = {k: v for k, v in a.params.items() if k not in ("attempt", "world_seed")}
    again = run_episode("part_collision", params, int(a.params["world_seed"]))
    np.testing.assert_array_equal(again.window, a.window)
    other = FAMILY.run("part_collision", np.random.default_rng(12))
    assert not np.array_equal(other.window, a.window)


def test_normal_window_is_quiet_rest_then_the_motion():
    params = scenario("normal").draw(np.random.default_rng(5))
    params["rest_samples"] = 8.0
    staged = run_episode("normal", params, 7)
    assert not staged.detected and staged.labels == {4: "normal", 5: "normal"}
    w = staged.window.astype(float)
    f, t = deviation(w, w[:3].mean(axis=0))
    assert f.max() < 20 and t.max() < 30  # the rule's thresholds: nothing happened
    rest, moving = w[:8], w[9:]
    assert rest.std(axis=0)[2] < 1.5  # quiet at rest, to a count
    assert moving.std(axis=0)[2] > 2 * rest.std(axis=0)[2]  # the arm's vibration once it moves


def test_obstruction_presses_deep_and_holds_or_gives_way():
    params = scenario("obstruction").draw(np.random.default_rng(3))
    held = run_episode("obstruction", {**params, "form": 0.0}, 5)
    assert held.detected and held.labels == {4: "obstruction", 5: "bottom_obstruction"}
    w = held.window.astype(float)
    assert w[:, 2].min() < w[0, 2] - 600  # Fz falls by hundreds of counts (1 count = 0.165 N)...
    assert w[-3:, 2].max() < w[0, 2] - 600  # ...and stays there: held, not a knock
    gave = run_episode("obstruction", {**params, "form": 1.0}, 5).window.astype(float)
    f, _ = deviation(gave, gave[0])
    assert f.max() > 300  # pressed hard (50 N past the window's start)...
    assert f[-1] < 0.3 * f.max()  # ...then it gave way, and the wrist is back near the window's start


def test_strikes_are_short_and_lateral_bottom_collisions_axial():
    ratio = {}
    for name in ("part_collision", "tool_collision"):
        staged = FAMILY.run(name, np.random.default_rng(21))
        w = staged.window.astype(float)
        rest = np.median(w[-5:], axis=0)  # the box has bounced off
        d = np.abs(w - rest).max(axis=0)
        assert max(d[0], d[1]) > d[2], name  # the blow comes from the side
        ratio[name] = d[3:5].max() / max(d[0], d[1])  # torque per force: the lever below the sensor
        f, _ = deviation(w, rest)
        assert f[-5:].max() < 20, name  # it is over within the window
    # the part hangs below the hand: a blow on it has the longer lever (10 counts per count per metre)
    assert ratio["part_collision"] > 0.6 and ratio["part_collision"] > 1.5 * ratio["tool_collision"] > 0.15
    staged = FAMILY.run("bottom_collision", np.random.default_rng(21))
    w = staged.window.astype(float)
    d = np.abs(w - w[0]).max(axis=0)
    assert d[2] > max(d[0], d[1])  # the part's bottom pushes the tool back along its axis
