"""AGV datasets from the twin: the dissertation's obstacle detection (IR) and trajectory tracking
(wheel commands), with faults and their ground truth per value.

Every episode runs through :meth:`cell.twin.Twin.run` in a world of its own, seeded from the
run's seed and the episode's index alone (:func:`episode_seed`), so an episode is the same
whatever ran before it, on whatever worker, and a file is the same bytes for any number of
workers or the Ray backend (:func:`missions.parallel.run_tasks` returns results in task order).

**IR** (:func:`ir_episode`): the Khepera drives straight past one obstacle (a box face, a post
or a box corner, of white, grey or dark reflectivity), on its left or right, near or far, its
path at a drawn heading to the obstacle's faces; or past nothing (side ``none``). Faults of a
drawn kind (covered white or black, replaced by a wrong value, stuck, dead, outliers) hit 1 to 3
of the six front sensors at random times. Per IR reading (20 Hz): ``true`` and ``observed``
(8,) counts, ``failed`` (8,) bool, ``fault`` (8,) kind index into ``fault_kinds``, ``side``
(index into ``side_names``), ``distance`` (m, the gap between the robot's rim and the
obstacle; NaN with none), ``t_ns``, ``episode``.

**Wheel** (:func:`wheel_episode`): the M-shaped or labyrinth increment sequence, or a random
waypoint path, with faulted wheel commands (replaced, outliers, stuck, dead, sign flips, gain,
noise, delay) on one or both wheels at random control periods (on a waypoint path, until its
reference ends), reaching the motors through the episode's masker (the pass-through by
default). Per control period: ``desired`` and ``observed`` (2,) speed units, ``failed``,
``fault``, ``path`` (index into ``path_names``), ``pose`` (3,) the true pose (x m, y m, yaw rad)
when the command went out, ``t_ns``, ``episode``.

Both files also hold the run's ``seed``, ``episodes``, ``episode_seeds`` and the generator's
``params`` (JSON), and per episode what was drawn (``episode_params``, JSON). A value is failed
exactly where it was faulted; a faulted value can equal the healthy one (a stuck sensor that
does not move, a cover on a saturated sensor): ``unchanged_kinds`` lists the kinds that can.
Files are written by :func:`write_npz` with fixed names, order and times, so equal arrays give
equal bytes.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
import pybullet

from cell.probes import Probe
from cell.twin import Masker, Twin
from cell.robot_units import AgvSpec, AgvUnit
from cell.world import World
from common.devices import ENCODER_PULSE_M
from common.errors import UserError
from common.streams import IR, WHEEL_CMD, stream as catalogue_stream
from faults import FAULTS, FaultLayer, FaultSpec, fault_kinds
from logs.sink import NullSink, RunInfo, Sink, TeeSink
from missions.parallel import run_tasks
from predictor.maskers import PassThrough
from robots.trajectories import SEQUENCES

__all__ = [
    "IR_FAULTS",
    "PATHS",
    "SIDES",
    "WHEEL_FAULTS",
    "EpisodeTask",
    "episode_seed",
    "generate_ir",
    "generate_wheel",
    "ir_episode",
    "wheel_episode",
    "write_npz",
]

SIDES = ("none", "left", "right")
"""Where the obstacle is, relative to the robot's path (index = the ``side`` value)."""
FRONT = (0, 1, 2, 3, 4, 5)
"""The six front IR sensors, the candidates of the IR faults."""
SHAPES = ("box", "post", "corner")
"""Obstacle shapes: a box met on a face, a post (cylinder), a box met on a corner."""
REFLECTIVITY = (1.0, 0.5, 0.2)
"""White paper, mid grey, dark (the K-Team curve is for the first)."""
PATHS = ("m_shaped", "labyrinth", "waypoints")
"""Paths of the wheel dataset (index = the ``path`` value)."""

IR_FAULTS: dict[str, tuple[str, dict]] = {
    "covered_white": ("covered", {"cover": "white"}),
    "covered_black": ("covered", {"cover": "black"}),
    "replace": ("replace", {}),
    "stuck": ("stuck", {}),
    "dead": ("dead", {}),
    "spike": ("spike", {"magnitude": 400.0}),
}
"""The IR faults an episode draws from: name -> (fault kind, parameters). The dissertation
covered sensors and replaced values; the others are how real sensors fail too."""
WHEEL_FAULTS: dict[str, tuple[str, dict]] = {
    "replace": ("replace", {"low": -40.0, "high": 40.0}),
    "spike": ("spike", {"magnitude": 15.0}),
    "stuck": ("stuck", {}),
    "dead": ("dead", {}),
    "sign_flip": ("sign_flip", {}),
    "gain": ("gain", {"factor": 1.5}),
    "noise": ("noise", {"std": 3.0}),
    "delay": ("delay", {"samples": 2}),
}
"""The wheel-command faults an episode draws from (speed units; 40 units = 0.32 m/s)."""

IR_SCHEDULE = {"rate_per_s": 1.0, "duration_s": [0.2, 1.0]}
"""IR faults: about one occurrence a second, each 0.2 to 1 s, on 1 to 3 front sensors."""
WHEEL_SCHEDULE = {"rate_per_s": 2.0, "duration_s": [0.0, 0.1]}
"""Wheel faults: about two a second, each one to four control periods."""
IR_EPISODE_S = 6.0
WHEEL_EPISODE_S = 40.0
"""Longest episode (s): a faulted path that has not ended by then stops there."""
WAYPOINT_SETTLE_S = 3.0
"""A waypoint episode ends this long after its reference at the latest (s): a fault late on the
last leg can leave a sideways error that the tracker cannot remove at rest (``completed`` false)."""
ARENA_CENTRE = (0.0, -1.2)


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to generate: its place in the file and the run's seed."""

    index: int
    seed: int
    kind: str
    """``ir`` or ``wheel``."""


def episode_seed(seed: int, index: int, kind: str) -> int:
    """The 64-bit seed of episode ``index`` of a ``kind`` run seeded ``seed`` (SHA-256 of all three)."""
    digest = hashlib.sha256(f"celltwin/agv/{kind}/{int(seed)}/{int(index)}".encode()).digest()
    return int.from_bytes(digest[:8], "little")


class _Collect(NullSink):
    """Records one stream's true and observed values with the fault layer's truth for each."""

    def __init__(self, stream: str, faults: FaultLayer) -> None:
        s = catalogue_stream(stream)
        self.stream, self.faults, self.width = stream, faults, s.size
        self.true_topic, self.observed_topic = s.topic("true"), s.topic("observed")
        self.t_ns: list[int] = []
        self.true: list[np.ndarray] = []
        self.observed: list[np.ndarray] = []
        self.failed: list[np.ndarray] = []
        self.kind: list[np.ndarray] = []

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        if topic == self.true_topic:
            self.t_ns.append(t_ns)
            self.true.append(np.array(value, dtype=float))
        elif topic == self.observed_topic:
            failed, kind = self.faults.last_truth(self.stream)
            self.observed.append(np.array(value, dtype=float))
            self.failed.append(failed.copy())
            self.kind.append(kind.copy())

    def arrays(self) -> dict[str, np.ndarray]:
        n = self.width
        return {
            "true": np.array(self.true).reshape(-1, n),
            "observed": np.array(self.observed).reshape(-1, n),
            "failed": np.array(self.failed, dtype=bool).reshape(-1, n),
            "fault": np.array(self.kind, dtype=np.int8).reshape(-1, n),
            "t_ns": np.array(self.t_ns, dtype=np.int64),
        }


def _fault_spec(name: str, table: Mapping[str, tuple[str, dict]], stream: str, k_of, k, schedule,
                end_s: float | None = None) -> FaultSpec:
    fault, params = table[name]
    return FaultSpec(fault=fault, stream=stream, targets={"k_of": list(k_of), "k": k}, schedule=schedule,
                     params=params, name=name, end_s=end_s)


def _obstacle(world: World, shape: str, centre: tuple[float, float], yaw: float, size: float) -> int:
    """A static obstacle standing on the floor, 60 mm tall: a box ``size`` square, or a post of diameter ``size``."""
    c = world.client
    height = 0.06
    if shape == "post":
        col = c.createCollisionShape(pybullet.GEOM_CYLINDER, radius=size / 2, height=height)
    else:
        col = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=(size / 2, size / 2, height / 2))
    orn = c.getQuaternionFromEuler((0.0, 0.0, yaw))
    return c.createMultiBody(baseMass=0.0, baseCollisionShapeIndex=col, basePosition=(*centre, height / 2),
                             baseOrientation=orn)


def _twin(world: World, unit: AgvUnit, faults: FaultLayer, collect: _Collect, probe: Probe, masker: Masker | None,
          sink: Sink | None) -> Twin:
    """The Twin of one episode: its records to ``collect`` (and ``sink``), through ``masker``."""
    return Twin(world, (unit,), faults=faults, masker=PassThrough() if masker is None else masker,
                sink=collect if sink is None else TeeSink(collect, sink), hooks=(probe,))


def ir_episode(task: EpisodeTask, masker: Masker | None = None, sink: Sink | None = None) -> dict[str, np.ndarray]:
    """One obstacle-detection episode (see the module docstring): its arrays and what it drew.
    ``masker``: the Twin's masker (default the pass-through); ``sink``: a sink given every record
    and event beside the episode's own, opened and closed around it (default none)."""
    rng = np.random.default_rng(episode_seed(task.seed, task.index, "ir"))
    side = int(rng.integers(len(SIDES)))
    shape = SHAPES[int(rng.integers(len(SHAPES)))]
    reflectivity = REFLECTIVITY[int(rng.integers(len(REFLECTIVITY)))]
    near = bool(rng.integers(2))
    gap = float(rng.uniform(0.005, 0.025) if near else rng.uniform(0.035, 0.07))
    """Clearance between the robot's rim and the obstacle when it passes abeam (m)."""
    heading = float(rng.uniform(-30.0, 30.0))
    """Angle between the path and the obstacle's faces (deg)."""
    size = float(rng.uniform(0.02, 0.05))
    ahead = float(rng.uniform(0.10, 0.16))
    fault_name = list(IR_FAULTS)[int(rng.integers(len(IR_FAULTS)))]
    world_seed = int(rng.integers(2**62))
    yaw0 = float(rng.uniform(-math.pi, math.pi))
    spec = AgvSpec(start=(*ARENA_CENTRE, yaw0), sequence="m_shaped")
    drive = ahead + 0.08
    pulses = round(drive / ENCODER_PULSE_M)
    params = {"side": SIDES[side], "shape": shape, "reflectivity": reflectivity, "near": near, "gap_m": gap,
              "heading_deg": heading, "size_m": size, "ahead_m": ahead, "fault": fault_name, "world_seed": world_seed}
    with World(seed=world_seed) as world:
        unit = AgvUnit(world, spec, rows=np.array([[pulses, pulses]]))
        obstacle = None
        if side:
            sign = 1.0 if SIDES[side] == "left" else -1.0
            turn = math.radians(heading) + (math.pi / 4 if shape == "corner" else 0.0)
            half = size / 2 if shape == "post" else size / 2 * (abs(math.cos(turn)) + abs(math.sin(turn)))
            lateral = sign * (unit.robot.config.body_diameter / 2 + gap + half)
            c, s = math.cos(yaw0), math.sin(yaw0)
            centre = (ARENA_CENTRE[0] + c * ahead - s * lateral, ARENA_CENTRE[1] + s * ahead + c * lateral)
            obstacle = _obstacle(world, shape, centre, yaw0 + turn, size)
            unit.ir.set_reflectivity(obstacle, reflectivity)
        faults = FaultLayer([_fault_spec(fault_name, IR_FAULTS, IR.name, FRONT, [1, 3], IR_SCHEDULE)],
                            world.generator, world.dt_ns)
        collect = _Collect(IR.name, faults)
        ir_steps = unit.sensors[1].steps
        client, body = world.client, unit.robot.body

        def gap_now(twin: Twin) -> float:
            if obstacle is None:
                return math.nan
            points = client.getClosestPoints(body, obstacle, 1.0)
            return min((p[8] for p in points), default=math.nan)

        probe = Probe(gap_now, every=ir_steps)
        twin = _twin(world, unit, faults, collect, probe, masker, sink)
        twin.run_episode(RunInfo("dataset/ir", task.seed, world.dt_ns, extra={"episode": task.index}),
                         round(IR_EPISODE_S / world.dt_s))
        dt_ns = world.dt_ns
    out = collect.arrays()
    n = len(out["t_ns"])
    distance = dict(zip(probe.ticks, probe.values))
    out["distance"] = np.array([distance[t // dt_ns] for t in out["t_ns"].tolist()], dtype=float)
    out["side"] = np.full(n, side, dtype=np.int8)
    out["params"] = params
    return out


def wheel_episode(task: EpisodeTask, masker: Masker | None = None, sink: Sink | None = None) -> dict[str, np.ndarray]:
    """One trajectory-tracking episode with faulted wheel commands (see the module docstring),
    with ``masker`` and ``sink`` as in :func:`ir_episode`."""
    rng = np.random.default_rng(episode_seed(task.seed, task.index, "wheel"))
    path = int(rng.integers(len(PATHS)))
    fault_name = list(WHEEL_FAULTS)[int(rng.integers(len(WHEEL_FAULTS)))]
    world_seed = int(rng.integers(2**62))
    start = (-0.15, -1.2, float(rng.uniform(-math.pi, math.pi)))
    params: dict = {"path": PATHS[path], "fault": fault_name, "world_seed": world_seed}
    if PATHS[path] == "waypoints":
        n = int(rng.integers(2, 5))
        points = np.round(rng.uniform([-0.35, -1.5], [0.35, -0.9], size=(n, 2)), 4)
        spec = AgvSpec(start=start, sequence=None, waypoints=tuple(map(tuple, points.tolist())))
        params["waypoints"] = points.tolist()
    else:
        spec = AgvSpec(start=start, sequence=PATHS[path])
    params["start"] = list(start)
    with World(seed=world_seed) as world:
        unit = AgvUnit(world, spec)
        # On a waypoint path, faults stop when the reference ends: at rest on the goal the
        # tracking law cannot correct a sideways error (the reference speed is zero), so a late
        # fault would keep the robot from ever reaching its tolerance.
        end_s = unit.tracker.reference.duration if unit.tracker is not None else None
        faults = FaultLayer([_fault_spec(fault_name, WHEEL_FAULTS, WHEEL_CMD.name, (0, 1), [1, 2], WHEEL_SCHEDULE,
                                         end_s)], world.generator, world.dt_ns)
        collect = _Collect(WHEEL_CMD.name, faults)
        robot = unit.robot
        probe = Probe(lambda twin: robot.pose(), every=unit.control_steps, when="before")
        twin = _twin(world, unit, faults, collect, probe, masker, sink)
        limit_s = WHEEL_EPISODE_S if end_s is None else min(WHEEL_EPISODE_S, end_s + WAYPOINT_SETTLE_S)
        twin.run_episode(RunInfo("dataset/wheel", task.seed, world.dt_ns, extra={"episode": task.index}),
                         round(limit_s / world.dt_s))
        params["completed"] = twin.done
        dt_ns = world.dt_ns
    out = collect.arrays()
    out["desired"] = out.pop("true")
    poses = dict(zip(probe.ticks, probe.values))
    out["pose"] = np.array([poses[t // dt_ns] for t in out["t_ns"].tolist()], dtype=float).reshape(-1, 3)
    out["path"] = np.full(len(out["t_ns"]), path, dtype=np.int8)
    out["params"] = params
    return out


def _generate(fn: Callable[[EpisodeTask], dict], kind: str, episodes: int, seed: int, workers: int, backend: str,
              progress: Callable[[int], None] | None, address: str | None) -> list[dict]:
    if episodes < 1:
        raise UserError(f"--episodes: must be at least 1, got {episodes}")
    if not 0 <= seed < 2**63:
        raise UserError(f"--seed: must be in 0..2**63-1, got {seed}")
    tasks = [EpisodeTask(i, int(seed), kind) for i in range(episodes)]
    return run_tasks(fn, tasks, workers=workers, backend=backend, progress=progress, address=address)


def _stack(results: list[dict], per_value: tuple[str, ...], kind: str, seed: int, extra: dict) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    for key in per_value:
        arrays[key] = np.concatenate([r[key] for r in results])
    arrays["episode"] = np.concatenate([np.full(len(r["t_ns"]), i, dtype=np.int32) for i, r in enumerate(results)])
    kinds = fault_kinds()
    arrays["fault_kinds"] = np.array(kinds)
    arrays["unchanged_kinds"] = np.array([k for k in kinds[1:] if FAULTS[k][1].may_leave_unchanged])
    arrays["seed"] = np.int64(seed)
    arrays["episodes"] = np.int64(len(results))
    arrays["episode_seeds"] = np.array([episode_seed(seed, i, kind) for i in range(len(results))], dtype=np.uint64)
    arrays["episode_params"] = np.array([json.dumps(r["params"], sort_keys=True) for r in results])
    arrays.update(extra)
    return arrays


def generate_ir(episodes: int, seed: int, workers: int = 1, backend: str = "local",
                progress: Callable[[int], None] | None = None, address: str | None = None) -> dict[str, np.ndarray]:
    """The IR dataset's arrays, episode after episode (see the module docstring)."""
    results = _generate(ir_episode, "ir", episodes, seed, workers, backend, progress, address)
    params = {"faults": {k: [f, p] for k, (f, p) in IR_FAULTS.items()}, "schedule": IR_SCHEDULE, "k_of": list(FRONT),
              "k": [1, 3], "shapes": list(SHAPES), "reflectivity": list(REFLECTIVITY), "episode_s": IR_EPISODE_S}
    return _stack(results, ("true", "observed", "failed", "fault", "side", "distance", "t_ns"), "ir", seed, {
        "side_names": np.array(SIDES), "params": np.array(json.dumps(params, sort_keys=True)),
    })


def generate_wheel(episodes: int, seed: int, workers: int = 1, backend: str = "local",
                   progress: Callable[[int], None] | None = None, address: str | None = None) -> dict[str, np.ndarray]:
    """The wheel dataset's arrays, episode after episode (see the module docstring)."""
    results = _generate(wheel_episode, "wheel", episodes, seed, workers, backend, progress, address)
    params = {"faults": {k: [f, p] for k, (f, p) in WHEEL_FAULTS.items()}, "schedule": WHEEL_SCHEDULE,
              "k_of": [0, 1], "k": [1, 2], "paths": list(PATHS), "episode_s": WHEEL_EPISODE_S,
              "sequences": {name: SEQUENCES[name].rows.tolist() for name in PATHS if name in SEQUENCES}}
    return _stack(results, ("desired", "observed", "failed", "fault", "path", "pose", "t_ns"), "wheel", seed, {
        "path_names": np.array(PATHS), "params": np.array(json.dumps(params, sort_keys=True)),
    })


def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray]) -> Path:
    """Write ``arrays`` as an ``.npz`` archive (``numpy.load`` reads it) in the given key order,
    every member stamped 1980-01-01 and stored uncompressed: the same arrays, the same bytes.
    The archive is written beside ``path`` and renamed onto it: stopped on the way (Ctrl-C, a full
    disk), it leaves no half-written file."""
    path = Path(path)
    part = path.with_name(f".{path.name}.part")
    try:
        with zipfile.ZipFile(part, "w", compression=zipfile.ZIP_STORED) as archive:
            for key, value in arrays.items():
                buffer = io.BytesIO()
                np.lib.format.write_array(buffer, np.asanyarray(value), allow_pickle=False)
                info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.external_attr = 0o644 << 16
                archive.writestr(info, buffer.getvalue())
        os.replace(part, path)
    except OSError as exc:
        part.unlink(missing_ok=True)
        raise UserError(f"--out: cannot write {path}: {exc}") from exc
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    return path
