"""Grasp failures staged in the physics: the registry, seeded parameters, the window anchor of the
failure-detection rule, and each scenario's physical signature in the wrist readings."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from cell.config import PhysicsConfig, WorldConfig
from cell.world import World
from faults.grasp_scenarios import (
    LP1_LABELS,
    SCENARIOS,
    GraspScenario,
    Tool,
    UnknownScenario,
    register_scenario,
    scenario,
)
from missions.datasets_lp1 import MAX_EPISODE_S, build_episode, episode_world, run_episode
from robots.arm import Arm, ArmConfig
from robots.grasp_skill import DetectorConfig, MonitoredApproach

REST = np.array([-1.0, -1.0, 62.0, -3.0, -1.0, 0.0])
"""The real LP1 rest reading (counts)."""


def test_registry_names_and_errors():
    assert set(SCENARIOS) == {"normal", "collision", "front_collision", "obstruction"}
    assert set(LP1_LABELS.values()) == {"normal", "collision", "fr_collision", "obstruction"}
    with pytest.raises(UnknownScenario, match="unknown grasp scenario 'colision'; known: normal"):
        scenario("colision")
    with pytest.raises(ValueError, match="registered twice"):
        register_scenario("normal")(type("Again", (GraspScenario,), {}))
    with pytest.raises(ValueError, match="missing parameters"):
        scenario("obstruction")({"speed": 0.05})


def test_the_arm_provides_the_tool_a_scenario_asks_of():
    """Every query of :class:`Tool` is a method of the arm, with the same parameters, and reads
    the hand and fingers where pybullet has them."""
    members = [n for n, v in vars(Tool).items() if callable(v) and not n.startswith("_")]
    assert sorted(members) == ["contact_force", "finger_positions", "fingertip_height", "hand_bounds"]
    for name in members:
        assert inspect.signature(getattr(Arm, name)) == inspect.signature(getattr(Tool, name)), name
    with World(WorldConfig(physics=PhysicsConfig(rate_hz=1000)), seed=0) as world:
        arm = Arm(world.client, ArmConfig(visuals=False), dt_ns=world.dt_ns)
        c = world.client
        lo, hi = arm.hand_bounds()
        fingers = arm.finger_positions()
        assert len(fingers) == 2 and all(np.all(lo <= f) and np.all(f <= hi) for f in fingers)
        tool_z = c.getLinkState(arm.body, arm.tool_link)[4][2]
        assert lo[2] < arm.fingertip_height() < tool_z  # the fingertips below the tool point, inside the box
        assert arm.fingertip_height() == pytest.approx(tool_z - arm.fingertip_depth())
        assert arm.contact_force(arm.body + 100) == 0.0  # no such body, no contact


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_parameters_are_seeded_draws_within_their_ranges(name):
    kind = scenario(name)
    a, b = kind.draw(np.random.default_rng(3)), kind.draw(np.random.default_rng(3))
    assert a == b
    assert a != kind.draw(np.random.default_rng(4))
    for key, (low, high) in (kind.ranges | kind.log_ranges).items():
        assert low <= a[key] <= high, key
    for key, (values, _) in kind.choices.items():
        assert a[key] in values, key


def test_a_log_range_spreads_its_draws_over_the_decade():
    draws = [scenario("front_collision").draw(np.random.default_rng(k))["stiffness"] for k in range(400)]
    low, high = scenario("front_collision").log_ranges["stiffness"]
    below_middle = np.mean(np.array(draws) < np.sqrt(low * high))  # the geometric middle
    assert 0.4 < below_middle < 0.6, below_middle  # a uniform draw would put 26 % below it


def test_window_anchor():
    """The window starts at the first reading whose force (or torque) deviates from the mean of
    the first three by more than the threshold; a normal window is the last 15 before the
    motion ends."""
    with World(WorldConfig(physics=PhysicsConfig(rate_hz=1000)), seed=0) as world:
        arm = Arm(world.client, ArmConfig(visuals=False), dt_ns=world.dt_ns)
        skill = MonitoredApproach(arm, (0.55, -0.15, 0.43), 0.05, 0.08, DetectorConfig(force_counts=30.0))
        skill.plan(0)
        base = np.array([-1.0, -1.0, 60.0, -7.0, -3.0, 0.0])
        first = [12.0, -12.0, 0.0, 0.0, 0.0, -29.0]  # the baseline is the mean of the first three
        for k in range(6):
            skill.observe("arm/wrench", (k + 1) * 21_000_000, base + [0, 0, first[k], 0, 0, 0])
        assert skill.detected_at is None, "29 counts is below the 30-count threshold"
        skill.observe("arm/wrench", 7 * 21_000_000, base + [0, 0, -31.0, 0, 0, 0])
        assert skill.detected_at == 6
        for k in range(13):
            skill.observe("arm/wrench", (8 + k) * 21_000_000, base + [0, 0, -40.0 - k, 0, 0, 0])
        assert not skill.done and skill.window() is None
        skill.observe("arm/wrench", 22 * 21_000_000, base)
        assert skill.done
        window = skill.window()
        assert window.shape == (15, 6) and window[0, 2] == base[2] - 31 and window[1, 2] == base[2] - 40

        normal = MonitoredApproach(arm, (0.55, -0.15, 0.43), 0.05, 0.08)
        normal.plan(0)
        motion_ns = normal.path._motion_ns
        t, k = 0, 0
        while t < motion_ns + 100_000_000:
            t += 21_000_000
            normal.observe("arm/wrench", t, base + [0, 0, k % 7, 0, 0, 0])
            k += 1
        assert normal.detected_at is None and normal.done
        last_before_end = motion_ns // 21_000_000 - 1  # the last reading while the tool still moved
        expected = base[2] + np.arange(last_before_end - 14, last_before_end + 1) % 7
        np.testing.assert_array_equal(normal.window()[:, 2], expected)


def _episode(name: str, seed: int, **fixed) -> np.ndarray:
    params = {**scenario(name).draw(np.random.default_rng(seed)), **fixed}
    instance = run_episode(name, params, world_seed=seed)
    assert instance.detected == (name != "normal"), f"{name}: detection {instance.detected}"
    return instance.window.astype(float) - REST


def test_normal_approach_stays_at_rest():
    dev = _episode("normal", 1)
    assert np.linalg.norm(dev[:, :3], axis=1).max() < 25


def test_obstruction_on_a_plate_is_a_large_push_deepening_over_the_window():
    """A plate under the fingertips (form 0): the pads' compliance makes a ramp that starts near
    rest and deepens by hundreds of counts, peaking late."""
    dev = _episode("obstruction", 5, form=0.0)
    fz = dev[:, 2]
    assert fz[0] > -150, f"Fz {fz[0]:.0f} counts below rest at sample 0"
    assert fz.min() < -400, f"deepest Fz {fz.min():.0f} counts below rest"
    assert int(fz.argmin()) >= 10 and fz[-1] < fz[0] - 300, "deepens over the window"
    assert np.abs(fz).max() > np.abs(dev[:, :2]).max(), "mostly axial"


@pytest.mark.parametrize("brittle", [False, True])
def test_obstruction_at_the_palm_is_deep_at_once(brittle):
    """A tall object reaching the palm (forms 2 and 3), a stiff contact: hundreds of counts deep
    at sample 0; held near its deepest from sample 1 to the end of the window, or, brittle,
    broken within a few samples, after which the wrist is back at rest."""
    dev = _episode("obstruction", 5, form=3.0 if brittle else 2.0, break_force=140.0)
    fz = dev[:, 2]
    assert fz[0] < -300, f"Fz {fz[0]:.0f} counts below rest at sample 0"
    assert np.abs(fz).max() > np.abs(dev[:, :2]).max(), "mostly axial"
    if brittle:
        assert int(fz.argmin()) <= 4, f"peak at sample {int(fz.argmin())}"
        assert np.abs(dev[-5:, :3]).max() < 40, "nothing left in the way"
    else:
        assert fz[1] < 0.8 * fz.min(), f"Fz {fz[1]:.0f} at sample 1, deepest {fz.min():.0f}"
        assert np.all(fz < -300), "sustained"


@pytest.mark.parametrize("form", [0.0, 1.0, 2.0, 3.0])
@pytest.mark.parametrize("tilt", [-0.15, 0.15])
def test_an_obstruction_tilted_its_most_is_met_during_the_descent_not_before(form, tilt):
    """The arm starts its shortest lead above the highest point the tool can meet: at rest when
    the motion starts, the failure detected during it."""
    params = {**scenario("obstruction").draw(np.random.default_rng(7)), "form": form, "tilt_x": tilt,
              "tilt_y": tilt, "lead_s": 0.07, "speed": 0.045}
    with episode_world(7) as world:
        episode = build_episode(world, scenario("obstruction")(params), params)
        episode.twin.run(round(MAX_EPISODE_S / world.dt_s))
        approach = episode.approach
        start = np.array(approach.readings[0])
    assert np.abs(start - REST)[:3].max() < 25, f"the motion starts under load: {start[:3].round()}"
    assert approach.detected_at is not None


def test_collision_is_a_short_lateral_transient_with_a_long_lever():
    dev = _episode("collision", 3, heading=0.1, height=0.005, side=1.0, hit_speed=0.6, mass=0.5)
    f, t = np.linalg.norm(dev[:, :3], axis=1), np.linalg.norm(dev[:, 3:], axis=1)
    peak = int(f.argmax())
    assert peak <= 2, f"peak at sample {peak}"
    assert f[-5:].max() < 25, "back to rest by the end of the window"
    assert np.abs(dev[peak, :2]).max() > abs(dev[peak, 2]), "lateral"
    assert t.max() / f.max() > 1.0, f"|T|/|F| = {t.max() / f.max():.2f}"


def test_front_collision_ramp_steepens_as_the_sprung_post_is_pushed_down():
    """The post's progressive spring: the end of the window ramps much faster than its start (a
    linear spring, ``stiffening`` far beyond the compression reached, ramps about evenly)."""
    t = np.arange(15) / 14

    def end_over_start(stiffening: float) -> float:
        dev = _episode("front_collision", 4, side=-1.0, stiffness=500.0, stiffening=stiffening, speed=0.06)
        c2, c1, _ = np.polyfit(t, dev[:, 2], 2)
        return (c1 + 2 * c2) / c1  # dFz/dt at the window's end over its start

    assert end_over_start(0.015) > 3.0
    assert end_over_start(10.0) < 2.0


def test_front_collision_post_stands_while_its_approach_waits():
    """Before the approach moves (a campaign's settle: the scenario's hooks do not run yet) the
    post's cap stays at the top of its slide, so the finger meets it where it was placed."""
    staged = scenario("front_collision")(scenario("front_collision").draw(np.random.default_rng(2)))
    with episode_world(2) as world:
        build_episode(world, staged, staged.params)
        for _ in range(500):
            world.client.stepSimulation()
        position = world.client.getJointState(staged.body, 0)[0]
    assert abs(position) < 1e-3, f"the cap moved {position * 1e3:.1f} mm"


def test_front_collision_is_an_axial_ramp_peaking_late():
    dev = _episode("front_collision", 4, side=-1.0)
    f = np.linalg.norm(dev[:, :3], axis=1)
    assert int(f.argmax()) >= 12, f"peak at sample {int(f.argmax())}"
    fz = dev[:, 2]
    assert fz[-1] < fz[0] - 40, "the push grows"
    assert np.all(np.diff(fz[::3]) < 5), "ramps down steadily"
    assert abs(fz[-1]) > np.abs(dev[-1, :2]).max(), "axial"
