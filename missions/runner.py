"""Running a mission: build the world, its units and its stages, tick the Twin, summarise the run."""

from __future__ import annotations

import math
import re
import time
from dataclasses import asdict, dataclass, field
from functools import cache
from importlib import metadata
from pathlib import Path
from collections.abc import Mapping
from typing import Any, Callable

import yaml
from pydantic import ValidationError

from cell.campaign import CampaignUnit
from cell.poses import PoseProbe
from cell.timeline import Timeline
from cell.twin import MissingValueError, Twin
from cell.robot_units import AgvUnit, ArmUnit
from cell.seeds import Seeds
from cell.world import World
from common.errors import ConfigError, format_validation_error
from faults import FaultLayer
from common.streams import CATALOGUE, FAULT_EVENTS, GRASP_EVENTS, PREDICTOR_EVENTS, WRENCH
from logs.detection import (NO_PREDICTOR, NOT_WATCHED, describe_detection, describe_grasps, detection, grasp_figures, grasp_problems,
                            watched_streams)
from logs.reader import describe_faults, describe_records
from logs.sink import SINKS, DigestSink, RunInfo, Sink, StageSink, TeeSink
from missions.files import load_model, with_suggestions
from missions.schema import Mission
from missions.transfer_campaign import TransferCampaignUnit
from predictor.maskers import MASKERS, FlagOnly, PassThrough

__all__ = ["NO_PREDICTOR", "RunSummary", "build_twin", "load_mission", "masker_params", "missing_value_message",
           "mission_yaml", "run_info", "run_mission", "with_changes"]

VERSIONED = ("celltwin", "pybullet", "numpy", "scipy", "pydantic", "mcap")
"""Packages whose versions are recorded with every run."""


def load_mission(path: str | Path) -> Mission:
    """A validated mission from a YAML file (ConfigError naming file and key otherwise)."""
    return load_model(path, Mission)


def with_changes(mission: Mission, seed: int | None = None, **changes: Any) -> Mission:
    """``mission`` with another ``seed`` (when given) and each dotted key of ``changes`` set
    (``**{"predictor.learn": False}``), validated again."""
    data = mission.model_dump()
    if seed is not None:
        data["seed"] = seed
    for key, value in changes.items():
        node = data
        *path, last = key.split(".")
        for p in path:
            node = node[p]
        node[last] = value
    return Mission.model_validate(data)


_FAST_DUMPER = getattr(yaml, "CSafeDumper", None)
"""libyaml's emitter with PyYAML's safe representer, where PyYAML was built with it."""
_PRINTABLE = re.compile(r"[\x20-\x7e]*")
"""Strings the two emitters write alike: printable ASCII, nothing to escape."""


def mission_yaml(mission: Mission) -> str:
    """The mission as YAML, every default filled in (what a log records and ``missions show`` prints).

    The text is PyYAML's Python emitter's. Where no string of the mission needs an escape
    (:func:`_emits_alike`), libyaml's emitter writes it, the same text four times faster; a
    string with a character to escape keeps the Python emitter, as libyaml folds long escaped
    (double-quoted) lines elsewhere."""
    data = mission.model_dump(mode="json")
    if _FAST_DUMPER is not None and _emits_alike(data):
        return yaml.dump(data, Dumper=_FAST_DUMPER, sort_keys=False)
    return yaml.safe_dump(data, sort_keys=False)


def _emits_alike(node: Any) -> bool:
    """Whether every string in ``node`` is printable ASCII (:data:`_PRINTABLE`) and every key a
    string shorter than 100 characters (a simple key): then no scalar is double-quoted, and
    PyYAML's Python emitter and libyaml's write the same text, plain and single-quoted lines
    folded alike."""
    if isinstance(node, str):
        return _PRINTABLE.fullmatch(node) is not None
    if isinstance(node, Mapping):
        return all(isinstance(k, str) and len(k) < 100 and _emits_alike(k) and _emits_alike(v) for k, v in node.items())
    if isinstance(node, (list, tuple)):
        return all(_emits_alike(v) for v in node)
    return True


@cache
def _versions() -> tuple[tuple[str, str], ...]:
    """The installed version of each of :data:`VERSIONED` (read once a process: a package's
    metadata is looked up on every path entry, about 4 ms for the six)."""
    versions = []
    for name in VERSIONED:
        try:
            versions.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            versions.append((name, "not installed"))
    return tuple(versions)


def run_info(mission: Mission, dt_ns: int) -> RunInfo:
    """The metadata a sink is opened with: mission, seed, step, the mission text, package versions."""
    return RunInfo(mission.name, mission.seed, dt_ns, mission_yaml(mission), dict(_versions()))


def build_twin(mission: Mission, gui: bool = False, sink: Sink | None = None, world: World | None = None,
               source: str | None = None) -> Twin:
    """The world, units, fault layer and masker of ``mission``, composed into a Twin (not yet ticked).

    ``world``, if given, is a fresh world built from ``mission.world`` and ``mission.seed``
    (for callers that instrument its client); otherwise one is built here. Checks that need
    the world (sensor and control periods against the physics step, part names against the
    layout) raise ConfigError naming ``source`` (the mission file) and the key.
    """
    where = source or f"mission {mission.name!r}"
    world = world or World(mission.world, seed=mission.seed, gui=gui)
    try:
        units = []
        if mission.arm is not None:
            units.append(ArmUnit.from_spec(world, mission.arm, key="arm"))
        if mission.campaign is not None:
            units.append(CampaignUnit(world, mission.campaign, key="campaign"))
        if mission.transfer_campaign is not None:
            units.append(TransferCampaignUnit(world, mission.transfer_campaign, key="transfer_campaign"))
        if mission.agv is not None:
            units.append(AgvUnit(world, mission.agv, key="agv"))
        if not units:
            raise ConfigError("give at least one of arm, campaign, transfer_campaign and agv")
        faults = FaultLayer(mission.faults, world.generator, world.dt_ns)
        masker = _masker(mission, world)
    except ConfigError as exc:
        world.close()
        raise ConfigError("\n".join(f"{where}: {line}" for line in str(exc).split("\n"))) from exc
    except BaseException:
        world.close()
        raise
    section = mission.predictor
    twin = Twin(world, tuple(units), faults=faults, masker=masker,
                share_desired=section.share_desired and section.mode != "off",
                feedback=section.learn and section.mode != "off",
                share_expected=section.share_expected and section.mode != "off")
    if sink is not None:
        twin.sink = sink
    if mission.timeline:
        try:
            twin.hooks = (*twin.hooks, Timeline.for_twin(twin, mission.timeline))
        except ConfigError as exc:
            world.close()
            raise ConfigError(f"{where}: {exc}") from exc
    return twin


SERVICE_COMPONENT = "predictor/service"
"""The predictor service's component name: its seed is drawn from the world's generator of this
name, so it follows the mission's seed as every component's randomness does."""


def masker_params(masker: str, params: Mapping[str, Any], seed: int) -> dict[str, Any]:
    """The params a mission's masker is built with: its ``predictor.params``, and for the service
    (``masker: service``) a ``seed`` derived from the mission's ``seed`` (the generator of
    :data:`SERVICE_COMPONENT`) unless they set one. ``celltwin logs replay`` builds a log's service
    with them again."""
    out = dict(params)
    if masker == "service" and "seed" not in out:
        out["seed"] = int(Seeds(seed).generator(SERVICE_COMPONENT).integers(2**63))
    return out


def _masker(mission: Mission, world: World):
    """The masker of the mission's ``predictor:`` section (:func:`masker_params`)."""
    section = mission.predictor
    if section.mode == "off":
        return PassThrough()
    params = masker_params(section.masker, section.params, world.seeds.seed)
    try:
        masker = MASKERS[section.masker](params)
    except ValidationError as exc:  # the masker's settings: one located line per problem
        # deferred: the service's package loads only when a mission names it (it is loaded by now then)
        from predictor.service.settings import ServiceSettings
        known = ServiceSettings if exc.title == ServiceSettings.__name__ else None
        where = "predictor.params"
        raise ConfigError(with_suggestions(exc, known, "", where) if known else format_validation_error(exc, "", where)) from None
    except ValueError as exc:
        raise ConfigError(f"predictor.params: {exc}") from exc
    return FlagOnly(masker) if section.mode == "flag" else masker


@dataclass
class RunSummary:
    """What a run did, in figures."""

    mission: str
    seed: int
    ticks: int
    sim_time_s: float
    wall_time_s: float
    status: str
    """How the run ended: ``completed`` (every unit done) or ``stopped`` at max_duration_s."""
    units: dict[str, dict] = field(default_factory=dict)
    faults: dict[str, int] = field(default_factory=dict)
    """Fault occurrences that started, by kind."""
    fault_specs: int = 0
    """The mission's fault specs (``faults:`` entries); a recurring one has several occurrences."""
    records: int = 0
    """Values and events the sink received."""
    digest: str = ""
    """SHA-256 over every record of the run (see ``logs.sink.DigestSink``)."""
    detection: dict[str, dict] = field(default_factory=dict)
    """Per watched stream, how the masker did against the fault events (:func:`logs.detection.stream_detection`):
    ``{"detectable", "flagged", "recall", "clean", "false_alarms", "false_alarm", "median_ms_to_detect",
    "occurrences", "missed_occurrences", "per_kind": {kind: {"detectable", "flagged", "recall"}}}``; empty
    without faults or a masker (:attr:`watch` says why)."""
    grasps: dict = field(default_factory=dict)
    """The service's grasp verdicts against the staged outcomes (:func:`logs.detection.grasp_figures`):
    ``{"verdicts", "per_class", "staged", "judged", "accuracy", "confusion"}``; empty in mode off or
    when the run had neither."""
    grasps_by_problem: dict[int, dict] = field(default_factory=dict)
    """The same for each other UCI problem the staged outcomes name (LP2..LP5 of a transfer
    campaign), by problem number (:func:`logs.detection.grasp_problems`)."""
    watch: str = ""
    """Why :attr:`detection` is empty: ``not watched`` (mode off), :data:`NO_PREDICTOR` (the
    ``passthrough`` masker); "" when it has figures (a run without faults has them too: every value
    is clean, and its flags are false alarms)."""

    @property
    def completed(self) -> bool:
        return self.status == "completed"

    @property
    def real_time_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def as_dict(self) -> dict:
        """Every figure of the summary as plain JSON values (what ``celltwin run --json`` writes),
        the real-time factor included (None for a run of no wall time)."""
        out = asdict(self)
        rtf = self.real_time_factor
        out["real_time_factor"] = rtf if math.isfinite(rtf) else None
        return out

    def lines(self) -> list[str]:
        """The summary as text lines for a terminal."""
        out = [
            f"mission      {self.mission} (seed {self.seed})" + ("" if self.completed else "  [stopped at max_duration_s]"),
            f"ticks        {self.ticks}",
            f"sim time     {self.sim_time_s:.3f} s",
            f"wall time    {self.wall_time_s:.3f} s",
            f"real-time    x{self.real_time_factor:.1f}",
        ]
        arm = self.units.get("arm")
        if arm:
            n = arm["approaches"]
            out.append(f"grasps       {arm['grasps_made']} made of {n} approach{'es' * (n != 1)}")
        campaign = self.units.get("campaign")
        if campaign:
            labels = ", ".join(f"{label} {n}" for label, n in sorted(campaign["labels"].items()))
            out.append(f"campaign     {campaign['approaches']} of {campaign['planned']} approaches ({labels}); the "
                       f"robot's detection rule agreed with the staged outcome on {campaign['as_staged']} of "
                       f"{campaign['approaches']} (a failure detected where one was staged, none on a normal "
                       f"approach); {campaign['windows']} gave an F/T window")
        cycle = self.units.get("transfer_campaign")
        if cycle:
            out += transfer_campaign_lines(cycle)
        agv = self.units.get("agv")
        if agv:
            x, y, yaw = agv["end_pose"]
            mx, my, myaw = agv["model_end_pose"]
            out.append(f"agv path     {agv['path']}")
            out.append(f"agv end      x {x:+.4f} m  y {y:+.4f} m  yaw {math.degrees(yaw):+.2f} deg")
            out.append(f"model end    x {mx:+.4f} m  y {my:+.4f} m  yaw {math.degrees(myaw):+.2f} deg")
            short = "" if agv.get("finished", True) else " (the path not finished: from the path's end)"
            out.append(f"difference   {agv['position_error_m'] * 1e3:.2f} mm, "
                       f"{math.degrees(agv['yaw_error_rad']):+.2f} deg{short}")
            loc = agv.get("localisation_error_m")
            if loc:
                dead = agv["dead_reckoning_error_m"]
                out.append(f"localised    median {loc['median'] * 1e3:.2f} mm, p90 {loc['p90'] * 1e3:.2f} mm, "
                           f"max {loc['max'] * 1e3:.2f} mm from the true pose (dead reckoning: median "
                           f"{dead['median'] * 1e3:.2f} mm, max {dead['max'] * 1e3:.2f} mm)")
        if self.faults or self.fault_specs:
            out.append(f"faults       {describe_faults(sum(self.faults.values()), self.fault_specs, self.faults)}")
        out += self.detection_lines()
        out.append(f"records      {describe_records(self.records)}")
        out.append(f"digest       {self.digest[:16]}")
        return out

    def detection_lines(self) -> list[str]:
        """One line per watched stream (recall, false alarms, time to detect), then the grasp verdicts."""
        if self.watch == NOT_WATCHED:
            return [f"detection    {NOT_WATCHED} (predictor mode off)"]
        if self.watch == NO_PREDICTOR:
            return [f"detection    {NO_PREDICTOR} (predictor: passthrough)"]
        out = [f"detection {stream:<14}{describe_detection(d)}" for stream, d in self.detection.items()]
        if self.grasps:
            out.append(f"verdicts     {describe_grasps(self.grasps)}")
        out += [f"verdicts LP{n} {describe_grasps(g)}" for n, g in self.grasps_by_problem.items()]
        return out


def transfer_campaign_lines(figures: dict) -> list[str]:
    """The summary's lines of a transfer campaign: its episodes, the outcomes per problem and
    class, and per family how often the robot's rule agreed with the staged outcome."""
    out = [f"campaign     {figures['episodes']} of {figures['planned']} episodes, {figures['windows']} gave an F/T "
           f"window; the robot's detection rule agreed with the staged outcome on {figures['as_staged']} of "
           f"{figures['episodes']} (a failure detected where one was staged, none on a normal episode)"]
    for family, f in figures["families"].items():
        out.append(f"  {family:<11}{f['episodes']} episodes, {f['as_staged']} as staged, {f['windows']} windows")
    for problem, classes in figures["problems"].items():
        out.append(f"  LP{problem:<9}" + ", ".join(f"{label} {n}" for label, n in classes.items()))
    return out


def run_mission(mission: Mission, gui: bool = False, sink: Sink | None = None,
                progress: Callable[[int], None] | None = None, source: str | None = None,
                hooks: tuple = (), before_close: Callable[[Twin, "RunSummary"], None] | None = None) -> RunSummary:
    """Run ``mission`` to completion (or max_duration_s) and summarise it.

    Every record goes to a digest (the summary's fingerprint), to the mission's ``log`` sink and
    to ``sink`` if given; all are opened with the run's metadata and closed however the run ends
    (an error, Ctrl-C), before the world is closed. ``hooks`` are added to the Twin's;
    ``before_close(twin, summary)``, if given, is called after a run that ended without an
    exception, while the world is still open (the GUI keeps its window there).
    """
    digest = DigestSink()
    sinks: list[Sink] = [digest, SINKS[mission.log.sink](mission.log.path)]
    if sink is not None:
        sinks.append(sink)
    stages = None
    watching = mission.predictor.mode != "off" and mission.predictor.masker != "passthrough"
    if watching:  # what the detection figures are computed from
        watched = watched_streams(mission.model_dump(mode="json"), CATALOGUE)
        stages = StageSink(watched)
        sinks.append(stages)
    twin = build_twin(mission, gui=gui, sink=TeeSink(*sinks), source=source)
    world = twin.world
    if mission.log.sink != "none":  # the log's 3D view: the cell's bodies and their poses
        twin.hooks = (*twin.hooks, PoseProbe.at_rate(world.dt_ns))
    twin.hooks = (*twin.hooks, *hooks)
    max_ticks = math.ceil(mission.max_duration_s / world.dt_s)
    try:
        start = time.perf_counter()
        ticks = twin.run_episode(run_info(mission, world.dt_ns), max_ticks, progress=progress)
        wall = time.perf_counter() - start
        summary = RunSummary(
            mission=mission.name,
            seed=mission.seed,
            ticks=ticks,
            sim_time_s=world.t_ns * 1e-9,
            wall_time_s=wall,
            status=twin.status,
            units={unit.name: unit.summary() for unit in twin.units},
            faults=twin.faults.counts(),
            fault_specs=len(mission.faults),
            records=digest.records,
            digest=digest.hexdigest(),
        )
        if stages is None:
            summary.watch = NOT_WATCHED if mission.predictor.mode == "off" else NO_PREDICTOR
        else:
            # without faults every value is clean: the figures are the masker's false alarms
            summary.detection = detection(stages.stages(), stages.events[FAULT_EVENTS], watched)
            verdicts = [e for e in stages.events[PREDICTOR_EVENTS] if e["kind"] == "grasp_verdict"]
            if verdicts or stages.events[GRASP_EVENTS] or (WRENCH.name in watched and "arm" in summary.units):
                summary.grasps = grasp_figures(verdicts, stages.events[GRASP_EVENTS])
                summary.grasps_by_problem = grasp_problems(verdicts, stages.events[GRASP_EVENTS])
        if before_close is not None:
            before_close(twin, summary)
        return summary
    except MissingValueError as exc:  # the mission's file and the fault entries that made it
        raise MissingValueError(missing_value_message(exc, mission, twin.faults, source), exc.stream) from None
    finally:
        world.close()


def missing_value_message(exc: MissingValueError, mission: Mission, faults: FaultLayer, source: str | None) -> str:
    """The Twin's missing-value error located as a mission's errors are: the mission file, then the
    fault entries under way on its stream, ``shift.yaml: faults.3 (dropout on agv/wheel_cmd):
    agv/wheel_cmd at t = 0.000 s: ...``."""
    entries = [f"faults.{i} ({mission.faults[i].fault} on {exc.stream})" for i in faults.under_way(exc.stream)]
    return ": ".join([source or f"mission {mission.name!r}", *entries, str(exc)])
