"""LP1 regenerated from the twin: one episode per instance, each a staged grasp outcome.

An instance is ``(index, seed, scenario name)``; its generator is keyed by ``(seed, index)``
(:func:`instance_seed`), so an instance is the same whatever ran before it, on whatever worker:
the file is the same bytes for any number of workers and for the Ray backend. Each episode:

1. builds a world at 1 kHz (21 ms = 21 steps) with the default cell (block1 at s1) and an arm
   without visual meshes, its wrist sensor the LP1-calibrated model (:data:`robots.ft_sensor.LP1_SENSOR`);
2. draws the scenario's parameters and stages it (:mod:`faults.grasp_scenarios`);
3. puts the arm at rest where the fingertips are ``lead_s`` of approach above the contact height
   (kinematically, no travel from home), and runs a :class:`robots.grasp_skill.MonitoredApproach`
   down to the grasp depth through ``Twin.tick`` (the ArmUnit, the scenario as a hook, the arm's
   per-step target interpolator), until the skill has its window;
4. returns the window (15 x 6 counts), the LP1 label, the parameters and a few figures.

:func:`generate` runs many through :func:`missions.parallel.run_tasks`; :func:`write_dataset`
writes the UCI LP text file (:func:`predictor.datasets.write_lp`) and ``FILE.npz`` beside it
(labels, scenario names, parameters as JSON, per-instance seeds, the run's seed, mix and
corruption rate). :func:`replay` rebuilds one instance from the seed and its index alone.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

from cell.campaign import LP1_ARM, plan_classes, stage_approach
from cell.config import PhysicsConfig, WorldConfig
from cell.staging import EpisodeUnit
from cell.twin import Masker, Twin
from cell.world import World
from common.errors import UserError
from faults.grasp_scenarios import LP1_LABELS, SCENARIOS, scenario
from logs.sink import NullSink, RunInfo, Sink
from missions.parallel import run_tasks
from predictor.datasets import LP1_CLASSES, WINDOW, write_lp
from predictor.maskers import PassThrough
from robots.grasp_skill import DetectorConfig, MonitoredApproach

__all__ = [
    "DEFAULT_MIX",
    "Episode",
    "Instance",
    "Task",
    "build_episode",
    "generate",
    "instance_seed",
    "parse_mix",
    "plan_tasks",
    "replay",
    "run_episode",
    "run_instance",
    "write_dataset",
]

DEFAULT_MIX: dict[str, int] = {"normal": 21, "collision": 17, "front_collision": 16, "obstruction": 34}
"""Instances per scenario in the real lp1.data (88): the default class proportions."""

RATE_HZ = 1000
SOLVER_ITERATIONS = 10
"""Constraint solver iterations of the generator's worlds: half the cell's default (20, chosen so
that held parts do not slip); nothing is held in an LP window, the windows' statistics are the
same within their spread, and an episode costs a fifth less."""
MAX_EPISODE_S = 3.0


@dataclass(frozen=True)
class Task:
    """One instance to generate: its place in the file, the run's seed, its scenario."""

    index: int
    seed: int
    scenario: str


@dataclass(frozen=True)
class Instance:
    """One generated instance.

    Attributes:
        window: (15, 6) int64 counts Fx Fy Fz Tx Ty Tz.
        label: LP1 class name.
        scenario: scenario name.
        params: the scenario's drawn parameters.
        detected: the detection rule fired (False for a normal window).
        ticks: physics steps of the episode.
    """

    window: np.ndarray
    label: str
    scenario: str
    params: dict[str, float]
    detected: bool
    ticks: int


def instance_seed(seed: int, index: int) -> int:
    """The 64-bit seed of instance ``index`` of a run seeded ``seed`` (SHA-256 of both)."""
    digest = hashlib.sha256(f"celltwin/lp1/{int(seed)}/{int(index)}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


def parse_mix(text: str | None) -> dict[str, int]:
    """``normal=21,collision=17,...`` -> weights per scenario (the instances' proportions,
    :func:`plan_tasks`); LP1 spellings (``fr_collision``) are accepted. None or empty:
    :data:`DEFAULT_MIX`. UserError naming the bad entry."""
    if not text:
        return dict(DEFAULT_MIX)
    by_label = {label: name for name, label in LP1_LABELS.items()}
    out: dict[str, int] = {}
    for entry in text.split(","):
        key, sep, value = entry.partition("=")
        key = key.strip()
        name = by_label.get(key, key)
        if not sep or name not in SCENARIOS:
            raise UserError(f"--mix: {entry!r} is not NAME=WEIGHT with NAME one of {', '.join(SCENARIOS)} "
                            f"(or its LP1 label: {', '.join(sorted(set(by_label) - set(SCENARIOS)))})")
        try:
            count = int(value)
        except ValueError:
            raise UserError(f"--mix: {entry!r}: the weight {value.strip()!r} is not an integer") from None
        if count < 0:
            raise UserError(f"--mix: {entry!r}: the weight must be >= 0")
        if name in out:
            raise UserError(f"--mix: {name!r} is given twice")
        out[name] = count
    if sum(out.values()) == 0:
        raise UserError("--mix: every weight is 0")
    return out


def plan_tasks(instances: int, seed: int, mix: Mapping[str, int] | None = None) -> list[Task]:
    """``instances`` tasks whose scenarios follow ``mix``'s proportions (largest remainders), in
    a seeded random order (so the file does not list classes in blocks)."""
    if instances < 1:
        raise UserError(f"--instances: must be at least 1, got {instances}")
    order = plan_classes(instances, dict(mix or DEFAULT_MIX), np.random.default_rng(instance_seed(seed, -1)))
    return [Task(i, int(seed), name) for i, name in enumerate(order)]


ATTEMPTS = 8
"""Draws tried per instance: a staged failure that the detection rule does not notice (a strike
too weak, a box that glances off), or a normal approach that trips it, is drawn again."""


def run_instance(task: Task, masker: Callable[[], Masker] | None = None,
                 sink: Callable[[], Sink] | None = None) -> Instance:
    """Generate one instance (see the module docstring). A module-level function of one task,
    as :func:`missions.parallel.run_tasks` needs.

    The instance's generator draws the parameters and the world's seed; if the outcome does not
    match the scenario (a failure not detected, a normal approach detected), it draws again, up
    to :data:`ATTEMPTS` times; ``params["attempt"]`` says which draw was kept. ``masker`` and
    ``sink``, when given, make the masker and the sink of each draw's episode (a fresh one per
    draw: a draw that is tried again leaves nothing behind); the last ones made are the kept
    draw's."""
    rng = np.random.default_rng(instance_seed(task.seed, task.index))
    kind = scenario(task.scenario)
    for attempt in range(ATTEMPTS):
        params = kind.draw(rng)
        world_seed = int(rng.integers(2**31))
        instance = run_episode(task.scenario, params, world_seed, None if masker is None else masker(),
                               None if sink is None else sink())
        if instance.detected == (task.scenario != "normal"):
            instance.params["attempt"] = float(attempt)
            return instance
    raise RuntimeError(f"instance {task.index} ({task.scenario}): no draw in {ATTEMPTS} gave the staged outcome")


def episode_world(world_seed: int) -> World:
    """The world of one instance: the default cell at RATE_HZ with SOLVER_ITERATIONS."""
    return World(WorldConfig(physics=PhysicsConfig(rate_hz=RATE_HZ, solver_iterations=SOLVER_ITERATIONS)), seed=world_seed)


def part_top(world: World, name: str = "block1") -> tuple[int, tuple[float, float, float], tuple[float, float, float]]:
    """The part's body id, its extent (m) and the centre of its top face where it rests (m)."""
    part = world.layout.parts[name]
    size = next(p.size for p in world.config.layout.parts if p.name == name)
    centre = world.client.getBasePositionAndOrientation(part)[0]
    return part, size, (centre[0], centre[1], centre[2] + size[2] / 2)


@dataclass
class Episode:
    """One instance's episode built in its world: the arm unit running the staged approach, the
    part, and the Twin that runs it."""

    twin: Twin
    unit: EpisodeUnit
    part: int

    @property
    def approach(self) -> MonitoredApproach:
        """The monitored approach."""
        return self.unit.episode.skill


def build_episode(world: World, staged, params: Mapping[str, float], masker: Masker | None = None,
                  sink: Sink | None = None) -> Episode:
    """The arm, the staged scene and the Twin of one episode in ``world`` (an
    :func:`episode_world`), built through ``world.client``: the approach family's episode
    (:func:`cell.campaign.stage_approach`) from the world's start, without a rest before the
    motion, and ``params`` the scenario's (``staged.params``). ``masker``: the Twin's masker
    (default the pass-through, the robot's own monitor alone deciding the window); ``sink``: the
    Twin's sink (default one that records nothing)."""
    part, size, top = part_top(world)

    def stage(arm, sensor):
        return stage_approach(world, arm, part, size, top, staged, world.t_ns, 0.0, DetectorConfig(), sensor)

    unit = EpisodeUnit(world, LP1_ARM, stage)
    twin = Twin(world, (unit,), masker=PassThrough() if masker is None else masker,
                sink=NullSink() if sink is None else sink)
    return Episode(twin, unit, part)


def run_episode(name: str, params: dict[str, float], world_seed: int, masker: Masker | None = None,
                sink: Sink | None = None) -> Instance:
    """One episode of scenario ``name`` with ``params`` in a world seeded ``world_seed`` (the
    whole of an instance but the draws; ``detected`` says whether the rule fired), with
    ``masker`` and ``sink`` as in :func:`build_episode`; the sink is opened and closed around it."""
    staged = scenario(name)(params)
    with episode_world(world_seed) as world:
        episode = build_episode(world, staged, params, masker, sink)
        run = RunInfo(f"lp1/{name}", world_seed, world.dt_ns, extra={"params": dict(params)})
        ticks = episode.twin.run_episode(run, round(MAX_EPISODE_S / world.dt_s))
        approach = episode.approach
        window = approach.window()
    if window is None:
        raise RuntimeError(f"scenario {name}: the episode gave no window in {MAX_EPISODE_S} s")
    return Instance(window.astype(np.int64), staged.label, name, dict(params), approach.detected_at is not None, ticks)


def replay(seed: int, index: int, instances: int, mix: Mapping[str, int] | None = None) -> Instance:
    """Instance ``index`` of the run ``(instances, seed, mix)``, regenerated alone."""
    tasks = plan_tasks(instances, seed, mix)
    if not 0 <= index < len(tasks):
        raise UserError(f"--only: index {index} is outside 0..{len(tasks) - 1}")
    return run_instance(tasks[index])


def generate(instances: int, seed: int, mix: Mapping[str, int] | None = None, workers: int = 1,
             backend: str = "local", progress: Callable[[int], None] | None = None,
             address: str | None = None) -> list[Instance]:
    """Every instance of the run, in order, over ``workers`` processes or a Ray cluster."""
    tasks = plan_tasks(instances, seed, mix)
    return run_tasks(run_instance, tasks, workers=workers, backend=backend, progress=progress, address=address)


@dataclass(frozen=True)
class Written:
    """What :func:`write_dataset` wrote."""

    data: Path
    arrays: Path
    counts: dict[str, int] = field(default_factory=dict)
    corrupted: int = 0


def write_dataset(out: str | Path, results: list[Instance], seed: int, mix: Mapping[str, int] | None = None,
                  error_rate: float = 0.0) -> Written:
    """Write the LP file ``out`` and ``out.npz``.

    ``error_rate`` (0..0.03) replaces that fraction of the file's values with erroneous ones, by
    the dissertation's corruption (:func:`predictor.study.data.corrupt`, each a value drawn from
    its channel's range), drawn from a generator keyed by the seed; the npz keeps the clean
    windows and the mask of the corrupted entries.
    """
    if not 0.0 <= error_rate <= 0.03:
        raise UserError(f"--errors: {error_rate} is outside 0..0.03 (the dissertation's 0-3% of values)")
    out = Path(out)
    windows = np.stack([r.window for r in results]).astype(np.int64)
    labels = [r.label for r in results]
    written = windows
    mask = np.zeros(windows.shape, dtype=bool)
    if error_rate > 0:
        from predictor.study.data import corrupt  # deferred: predictor.study imports torch

        flat, m = corrupt(windows.reshape(-1, 6), error_rate, np.random.default_rng(instance_seed(seed, -2)))
        written = np.rint(flat).astype(np.int64).reshape(windows.shape)
        mask = m.reshape(windows.shape)
    write_lp(out, written, labels)
    arrays = out.with_name(out.name + ".npz")
    mix = dict(mix or DEFAULT_MIX)
    with open(arrays, "wb") as f:
        np.savez(
            f,
            labels=np.array(labels),
            scenarios=np.array([r.scenario for r in results]),
            params=np.array([json.dumps(r.params, sort_keys=True) for r in results]),
            instance_seeds=np.array([instance_seed(seed, i) for i in range(len(results))], dtype=np.uint64),
            detected=np.array([r.detected for r in results]),
            clean_windows=windows,
            corrupted=mask,
            seed=np.int64(seed),
            mix=np.array(json.dumps(mix, sort_keys=True)),
            error_rate=np.float64(error_rate),
            classes=np.array(LP1_CLASSES),
            window=np.int64(WINDOW),
        )
    counts = {label: labels.count(label) for label in LP1_CLASSES}
    return Written(out, arrays, counts, int(mask.sum()))
