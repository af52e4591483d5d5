"""The arm's contact and cost figures, from one run of each.

1. Press: the closed gripper presses 3 mm into block1's top at 10 mm/s and holds, at 240 Hz
   (twice, fresh worlds) and at 1 kHz; with the compliant pads, then, as the baseline, with the
   model's own flat finger ends and contact parameters (same arm servo). Prints the peak
   contact force (N, the block's push on the tool: Fz at rest minus Fz, from the wrist sensor's
   wrench in N), the largest change in one physics step, whether the two 240 Hz runs are
   bit-identical, and the largest difference between the 240 Hz and 1 kHz curves at the same
   time since the press began (N and % of peak).
2. Cost: one grasp approach at each station at 240 Hz; microseconds per call of the skill's
   ``plan``, the arm's ``apply`` and the F/T sensor's ``sample``, and what they add per
   physics step at their periods, against a bare physics step of the same scene measured in
   the same process.

    python bench/arm_contact.py [--seed N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cell.config import LayoutConfig, PartConfig, WorldConfig
from cell.twin import Twin
from cell.robot_units import ArmUnit
from cell.world import World
from experiments import press_curve
from robots.arm import ArmConfig
from robots.ft_sensor import FTSensorConfig
from robots.grasp_skill import GraspApproach, GraspTarget

DEPTH, SPEED = 0.003, 0.01


def press(rate_hz: int, seed: int, config: ArmConfig | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(t s since the press began, contact force N) at every physics step of press and hold."""
    curve = press_curve(rate_hz, seed, config, DEPTH, SPEED, hold_s=0.5)
    return curve["t"], curve["force"]


def _timed(spent: dict, calls: dict, key: str, fn):
    """``fn`` wrapped to add its wall time to ``spent[key]`` and count its calls."""
    clock = time.perf_counter

    def timed(*args):
        t0 = clock()
        out = fn(*args)
        spent[key] += clock() - t0
        calls[key] += 1
        return out

    return timed


def costs(seed: int) -> dict[str, float]:
    """One grasp approach at each station through the Twin, its skill, arm, sensor and physics
    calls timed where the Twin makes them."""
    layout = LayoutConfig(parts=(PartConfig(name="block1", station="s1"), PartConfig(name="block2", station="s2")))
    spent = {"plan": 0.0, "apply": 0.0, "sample": 0.0, "step": 0.0}
    calls = dict.fromkeys(spent, 0)
    with World(WorldConfig(layout=layout), seed=seed) as world:
        config = ArmConfig(ft=FTSensorConfig(period_ms=20.833333))
        targets = [GraspTarget(n, (*world.layout.stations[s][:2], world.layout.stations[s][2] + 0.05), 0.05)
                   for n, s in (("block1", "s1"), ("block2", "s2"))]
        unit = ArmUnit(world, config, lambda arm: GraspApproach(arm, targets))
        unit.skill.plan = _timed(spent, calls, "plan", unit.skill.plan)
        unit.arm.apply = _timed(spent, calls, "apply", unit.arm.apply)
        unit.wrench.sample = _timed(spent, calls, "sample", unit.wrench.sample)
        world.step = _timed(spent, calls, "step", world.step)
        Twin(world, (unit,)).run(round(120 / world.dt_s))
        made = unit.skill.grasps
    us = {key: spent[key] / calls[key] * 1e6 for key in spent}
    control, ft = unit.control_steps, unit.sensors[0].steps
    us["per_step"] = (us["plan"] + us["apply"]) / control + us["sample"] / ft
    us["control_steps"], us["ft_steps"], us["grasps"] = control, ft, float(sum(made))
    return us


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    seed = parser.parse_args().seed

    shipped = ArmConfig(pads=False, pad_stiffness=None)
    cases = (("compliant pads (the default)", None), ("baseline: the model's flat finger ends, its own contact", shipped))
    for title, config in cases:
        t240, f240 = press(240, seed, config)
        _, f240b = press(240, seed, config)
        t1k, f1k = press(1000, seed, config)
        grid = np.arange(0.0, min(t240[-1], t1k[-1]), 0.001)
        diff = np.abs(np.interp(grid, t240, f240) - np.interp(grid, t1k, f1k))
        print(f"press {DEPTH * 1e3:g} mm at {SPEED * 1e3:g} mm/s into block1 (seed {seed}), {title}")
        for name, t, f in (("240 Hz", t240, f240), ("1 kHz", t1k, f1k)):
            print(f"  {name:>6}: peak {f.max():7.2f} N, held {f[-1]:7.2f} N, largest one-step change "
                  f"{np.abs(np.diff(f)).max():6.3f} N")
        print(f"  240 Hz twice, fresh worlds: {'bit-identical' if np.array_equal(f240, f240b) else 'DIFFERENT'}")
        print(f"  240 Hz vs 1 kHz at the same time: largest difference {diff.max():.3f} N "
              f"({100 * diff.max() / f1k.max():.1f} % of the 1 kHz peak) at t = {grid[diff.argmax()]:.3f} s")

    us = costs(seed)
    print(f"grasp approaches at s1 and s2, 240 Hz: {us['grasps']:.0f} of 2 grasps made")
    print(f"  skill.plan {us['plan']:6.1f} us/call, arm.apply {us['apply']:6.1f} us/call "
          f"(every {us['control_steps']:.0f} steps), ft.sample {us['sample']:5.1f} us/call "
          f"(every {us['ft_steps']:.0f} steps)")
    print(f"  arm control + F/T: {us['per_step']:.1f} us per physics step; bare physics step of this scene "
          f"{us['step']:.1f} us; ratio {us['per_step'] / us['step']:.3f}")


if __name__ == "__main__":
    main()
