"""Drive the dissertation's AGV paths in the twin's world and compare them with the kinematic model.

For each increment sequence (M-shaped, labyrinth) the Khepera II starts at the arena centre and
plays the rows through its position mode, in the Twin's order (command, physics step, encoders);
a third run follows a 0.3 m square of waypoints with the Kanayama tracker on odometry. The
script prints, per path, the end-pose error of the simulated robot against the unicycle model
(mm, degrees) and the largest error at any row end, and writes the plot of desired vs simulated
paths to ``docs/agv_paths.png``.

    python bench/agv_paths.py [--out docs/agv_paths.png] [--seed 0]
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from cell.probes import Probe  # noqa: E402
from cell.twin import Twin  # noqa: E402
from cell.robot_units import AgvSpec, AgvUnit  # noqa: E402
from cell.world import World  # noqa: E402
from experiments import drive_sequence  # noqa: E402
from robots.khepera import KheperaConfig  # noqa: E402
from robots.tracking import WaypointReference  # noqa: E402
from robots.trajectories import LABYRINTH, M_SHAPED, IncrementSequence, unicycle_poses  # noqa: E402

START = (0.0, -1.2, 0.0)
SQUARE_START = (-0.15, -1.35, 0.0)
SQUARE = np.array([[0.15, -1.35], [0.15, -1.05], [-0.15, -1.05], [-0.15, -1.35]])
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "docs" / "agv_paths.png"


@dataclass
class Run:
    name: str
    desired: np.ndarray
    """(m, 3) poses of the desired path (model row ends, or the reference)."""
    simulated: np.ndarray
    """(k, 3) true poses, one per control period."""
    checkpoints: np.ndarray
    """(m, 3) true poses where the desired poses are defined."""
    ticks: int
    wall_s: float


def angle_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))


def run_sequence(sequence: IncrementSequence, config: KheperaConfig, seed: int) -> Run:
    """Play ``sequence`` from START; true poses every control period and at each row start/end."""
    t0 = time.perf_counter()
    drive = drive_sequence(sequence.rows, config, START, seed=seed)
    wall = time.perf_counter() - t0
    desired = unicycle_poses(sequence.rows, config.axle_width, START)
    return Run(sequence.name, desired, drive.path, drive.checkpoints, drive.ticks, wall)


def run_square(config: KheperaConfig, seed: int) -> Run:
    """Track the waypoint square with the Kanayama law on encoder odometry, through the Twin."""
    with World(seed=seed) as world:
        reference = WaypointReference(SQUARE_START, SQUARE, speed=0.1, turn_rate=2.0, final_yaw=0.0)
        spec = AgvSpec(robot=config, start=SQUARE_START, sequence=None, waypoints=tuple(map(tuple, SQUARE)))
        unit = AgvUnit(world, spec, reference=reference)
        start = unit.robot.pose()
        path = Probe(lambda twin: unit.robot.pose(), every=unit.control_steps)
        t0 = time.perf_counter()
        Twin(world, (unit,), hooks=(path,)).run(round(60 / world.dt_s))
        wall = time.perf_counter() - t0
        desired = np.array([reference.sample(t)[0] for t in np.linspace(0, reference.duration, 400)])
        simulated = np.array([start] + path.values)
        checkpoints = simulated[[0, -1]]
        return Run("waypoint square", desired, simulated, checkpoints, world.tick, wall)


def report(run: Run, desired_end: np.ndarray, desired_checkpoints: np.ndarray) -> str:
    end = run.simulated[-1]
    pos_end = 1e3 * math.hypot(*(end[:2] - desired_end[:2]))
    yaw_end = math.degrees(angle_error(end[2], desired_end[2]))
    pos = 1e3 * np.hypot(*(run.checkpoints[:, :2] - desired_checkpoints[:, :2]).T)
    yaw = np.degrees([angle_error(a, b) for a, b in zip(run.checkpoints[:, 2], desired_checkpoints[:, 2])])
    sim_s = run.ticks / 240
    return (
        f"{run.name:16s} end error {pos_end:5.2f} mm {yaw_end:5.2f} deg | worst checkpoint {pos.max():5.2f} mm "
        f"{yaw.max():5.2f} deg | {run.ticks} ticks, {sim_s:.2f} s simulated, real-time x{sim_s / run.wall_s:.0f}"
    )


def plot(runs: list[Run], out: Path) -> None:
    fig, axes = plt.subplots(1, len(runs), figsize=(4.2 * len(runs), 4.2))
    for ax, run in zip(axes, runs):
        origin = run.desired[0, :2]
        d = (run.desired[:, :2] - origin) * 1e3
        s = (run.simulated[:, :2] - origin) * 1e3
        ax.plot(d[:, 0], d[:, 1], "o--" if len(d) < 50 else "--", color="0.35", ms=3, lw=1.2, label="desired (model)")
        ax.plot(s[:, 0], s[:, 1], "-", color="tab:red", lw=1.2, label="simulated")
        ends = run.desired[-1]
        ax.annotate("", xytext=d[-1], xy=d[-1] + 6 * np.array([math.cos(ends[2]), math.sin(ends[2])]),
                    arrowprops=dict(arrowstyle="->", color="0.35"))
        ax.set_title(run.name)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3)
    axes[0].legend(loc="best", fontsize=8)
    fig.suptitle("Khepera II in the twin: desired vs simulated paths (start at the origin)", fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="where to write the plot (PNG)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = KheperaConfig()
    runs = []
    for sequence in (M_SHAPED, LABYRINTH):
        run = run_sequence(sequence, config, args.seed)
        print(report(run, run.desired[-1], run.desired))
        runs.append(run)
    square = run_square(config, args.seed)
    goal = np.array([*SQUARE_START[:2], 0.0])
    print(report(square, goal, np.array([SQUARE_START, goal])))
    runs.append(square)
    plot(runs, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
