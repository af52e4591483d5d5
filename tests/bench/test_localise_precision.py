"""bench/localise_precision.py: dead reckoning's random walks fitted from poses written here, the
share of predictions beyond their deviations, and the figures of one short run, the methods it
wraps given back afterwards."""

from __future__ import annotations

import math

import numpy as np
import pytest

import localise_precision as lp
from cell.robot_units import AgvUnit
from cell.world import World
from robots.localise import IRLocaliser


def walked(rng: np.random.Generator, steps: int, step_m: float, turn_rad: float, position: float, yaw: float) -> dict:
    """One run's true and dead-reckoned poses: a robot moving ``step_m`` and turning ``turn_rad``
    per reading, its dead reckoning off by random walks of ``position`` (m per sqrt(m), per axis)
    and ``yaw`` (rad per sqrt(rad) turned)."""
    heading = np.arange(steps) * turn_rad
    true = np.stack([np.cumsum(step_m * np.cos(heading)), np.cumsum(step_m * np.sin(heading)), heading], axis=1)
    off = np.cumsum(rng.normal(0.0, position * math.sqrt(step_m), size=(steps, 2)), axis=0)
    off_yaw = np.cumsum(rng.normal(0.0, yaw * math.sqrt(turn_rad), size=steps))
    return {"true_pose": true, "dead_pose": true + np.column_stack([off, off_yaw])}


def test_walks_recovers_the_random_walks_the_poses_were_drawn_with():
    rng = np.random.default_rng(3)
    runs = [walked(rng, 400, 0.005, 0.02, 0.0002, 0.001) for _ in range(40)]
    w = lp.walks(runs)
    assert w["position_m_per_sqrt_m"] == pytest.approx(0.0002, rel=0.15)
    assert w["yaw_rad_per_sqrt_rad"] == pytest.approx(0.001, rel=0.25)


def test_honesty_counts_the_values_beyond_two_and_three_deviations():
    err = np.array([0.0, 1.0, 2.5, 3.5, 0.5])
    std = np.array([0.0, 1.0, 1.0, 1.0, 1.0])
    h = lp.honesty(err, std)
    assert h["values"] == 4  # the value with no error and no deviation is left out
    assert h["beyond_2"] == pytest.approx(2 / 4) and h["beyond_3"] == pytest.approx(1 / 4)


def test_one_run_gives_its_figures_and_leaves_the_wrapped_methods_as_they_were():
    saved = AgvUnit.observe, AgvUnit.__init__, IRLocaliser.expect, IRLocaliser.correct, World.step
    run = lp.run_one("shift", 17, {"max_duration_s": 3.0}, oracle=False)
    assert (AgvUnit.observe, AgvUnit.__init__, IRLocaliser.expect, IRLocaliser.correct, World.step) == saved
    readings = len(run["pose"])
    assert readings > 20 and len(run["expected"]) == len(run["noise_free"]) == readings
    assert np.isfinite(run["nees"]).all() and (run["pose"] < 0.01).all()
    # the ring reads the map at the simulator's pose of its own physics step, not of the step before
    assert np.abs(run["noise_free"] - run["at_pose"]).mean() < np.abs(run["noise_free"] - run["at_before"]).mean()


def test_a_set_without_a_value_is_refused_naming_it(capsys):
    parser = lp.argparse.ArgumentParser()
    with pytest.raises(SystemExit):
        lp.parse_set(["agv.localiser.start_std_m"], parser)
    assert "--set 'agv.localiser.start_std_m': give KEY=VALUE" in capsys.readouterr().err
