"""``celltwin service ...`` and ``celltwin serve``: warm-starting the predictor service from
datasets, running it in the loop of a mission with its figures, and serving it to a controller
in another process.

:func:`evaluate` runs a mission with the service as its masker and computes, from the Twin's
own records, what the service did: a sink keeps every stage of the IR ring and the wheel
commands, a tap on the fault layer keeps the per-value ground truth of each value
(``FaultLayer.last_truth``, which never reaches the service unless the mission's ``learn`` is
on), and a probe keeps the robot's true position for the RMS distance from the model path.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np
import typer

from cell.probes import Probe
from cell.twin import Twin
from common.events import Event
from common.streams import GRASP_EVENTS, IR, PREDICTOR_EVENTS, STAGES, WHEEL_CMD, WRENCH, stream as catalogue_stream
from faults.registry import fault_kinds
from logs.sink import RunInfo
from missions.runner import build_twin, run_info
from missions.schema import Mission
from predictor.datasets import LP1_CLASSES
from predictor.maskers import FlagOnly
from predictor.service import PredictorService
from predictor.service.scoring import against_world, confusion, detectable, detection, ir_noise, path_rms, side_accuracy
from robots.trajectories import SEQUENCES, unicycle_poses

__all__ = ["MapExpectation", "StageRecorder", "TruthTap", "evaluate", "model_path", "register", "report_lines", "serve", "service_app"]

service_app = typer.Typer(no_args_is_help=True, help="Warm-start, evaluate and inspect the predictor service.")


class TruthTap:
    """The fault layer, with the ground truth of every value it passed kept aside (for figures)."""

    def __init__(self, layer, streams: Sequence[str]) -> None:
        self.layer, self.streams = layer, set(streams)
        self.truth: dict[str, list[tuple[int, np.ndarray, np.ndarray]]] = {s: [] for s in streams}

    def apply(self, stream, t_ns, value):
        out = self.layer.apply(stream, t_ns, value)
        if stream in self.streams:
            failed, kind = self.layer.last_truth(stream)
            self.truth[stream].append((t_ns, failed.copy(), kind.copy()))
        return out

    def last_truth(self, stream):
        return self.layer.last_truth(stream)

    def counts(self):
        return self.layer.counts()


class StageRecorder:
    """A sink keeping the stages of some streams and the predictor's and grasp events."""

    def __init__(self, streams: Sequence[str]) -> None:
        self.values: dict[str, list[np.ndarray]] = {}
        self.times: dict[str, list[int]] = {}
        self.topics = {catalogue_stream(s).topic(stage) for s in streams for stage in STAGES}
        self.events: list[Event] = []

    def open(self, run: RunInfo) -> None:
        pass

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        if topic in self.topics:
            self.values.setdefault(topic, []).append(np.array(value, copy=True))
            self.times.setdefault(topic, []).append(t_ns)

    def event(self, event: Event) -> None:
        if event.topic in (PREDICTOR_EVENTS, GRASP_EVENTS):
            self.events.append(event)

    def close(self, status: str) -> None:
        pass

    def stage(self, stream: str, stage: str) -> np.ndarray:
        return np.array(self.values.get(f"{stream}/{stage}", []))


class MapExpectation:
    """A hook giving the service the IR reading the twin predicts from the robot's pose and the
    map (the ring's noise-free mean counts), just before the step after which the ring is read.

    The pose is the simulator's own, one physics step before the reading: the bound that a
    localisation good to a fraction of a millimetre would give (see docs/service.md).
    """

    def __init__(self, service: PredictorService, std: float = 0.0) -> None:
        self.service, self.std = service, std

    def before_step(self, twin: Twin) -> None:
        agv = next(u for u in twin.units if u.name == "agv")
        steps = next(slot.steps for slot in agv.sensors if slot.sensor.stream == IR.name)
        nxt = twin.world.tick + 1
        if nxt % steps == 0:
            self.service.expect(IR.name, nxt * twin.world.dt_ns, agv.ir.mean_counts(), self.std)

    def after_step(self, twin: Twin) -> None:
        pass


class NoiseFree:
    """A hook keeping the IR ring's noise-free reading at the simulator's pose after every IR
    reading (the same step's pose): the reference for recall against the expected reading
    rather than against one noisy healthy sample."""

    def __init__(self, agv) -> None:
        self.agv = agv
        self.steps = next(slot.steps for slot in agv.sensors if slot.sensor.stream == IR.name)
        self.values: list[np.ndarray] = []

    def before_step(self, twin: Twin) -> None:
        pass

    def after_step(self, twin: Twin) -> None:
        if twin.world.tick % self.steps == 0:
            self.values.append(self.agv.ir.mean_counts())


def _service_of(twin: Twin) -> PredictorService | None:
    m = twin.masker
    m = m.masker if isinstance(m, FlagOnly) else m
    return m if isinstance(m, PredictorService) else None


def model_path(agv, rows_per_row: int = 40) -> np.ndarray:
    """The kinematic model's path of an AGV unit on its sequence, densely sampled ((m, 2) m)."""
    spec = agv.spec
    rows = np.asarray(SEQUENCES[spec.sequence].rows, dtype=float)
    dense = np.repeat(rows / rows_per_row, rows_per_row, axis=0)
    return unicycle_poses(dense, spec.robot.axle_width, spec.start)[:, :2]


def evaluate(mission: Mission, mode: Optional[str] = None, map_expectation: bool = False,
             service: PredictorService | None = None, source: str | None = None, arrays: bool = False) -> dict[str, Any]:
    """Run ``mission`` (``mode`` overrides its ``predictor.mode``) and return its figures: IR and
    wheel detection, obstacle side, RMS distance from the model path, grasp verdicts. With
    ``arrays``, also the stages and ground truth of the IR ring and the wheel commands under
    ``arrays[stream]`` (``true``, ``observed``, ``masked``, ``flags``, ``failed``, ``fault``: one
    row per value; in mode off the flags are the pass-through's; for the IR ring of an AGV also
    ``world``, its noise-free reading), a dataset of the run."""
    if mode is not None:
        mission = Mission.model_validate({**mission.model_dump(), "predictor": {**mission.predictor.model_dump(), "mode": mode}})
    streams = (IR.name, WHEEL_CMD.name)
    recorder = StageRecorder(streams)
    twin = build_twin(mission, sink=recorder, source=source)
    if service is not None and mission.predictor.mode != "off":
        twin.masker = FlagOnly(service) if mission.predictor.mode == "flag" else service
    tap = TruthTap(twin.faults, streams)
    twin.faults = tap
    world = twin.world
    agv = next((u for u in twin.units if u.name == "agv"), None)
    hooks = []
    probe = noise_free = None
    if agv is not None:
        probe = Probe(lambda t: agv.robot.pose()[:2].copy(), every=max(1, round(0.05 / world.dt_s)))
        hooks.append(probe)
        svc = _service_of(twin)
        if map_expectation and svc is not None:
            hooks.insert(0, MapExpectation(svc))
        noise_free = NoiseFree(agv)
        hooks.append(noise_free)
    twin.hooks = (*twin.hooks, *hooks)
    try:
        start = time.perf_counter()
        ticks = twin.run_episode(run_info(mission, world.dt_ns), math.ceil(mission.max_duration_s / world.dt_s))
        wall = time.perf_counter() - start
        out: dict[str, Any] = {"mission": mission.name, "seed": mission.seed, "mode": mission.predictor.mode,
                               "ticks": ticks, "wall_s": wall, "status": twin.status}
        kinds = fault_kinds()
        for name, key, noise, span in ((IR.name, "ir", None, 1023.0), (WHEEL_CMD.name, "wheel", 0.0, 254.0)):
            true = recorder.stage(name, "true")
            if not len(true):
                continue
            observed, masked, flags = (recorder.stage(name, s) for s in ("observed", "masked", "flags"))
            failed = np.array([f for _, f, _ in tap.truth[name]])
            kind = np.array([k for _, _, k in tap.truth[name]])
            found = detectable(true, observed, failed, ir_noise(true) if noise is None else noise, span)
            if mission.predictor.mode == "off":
                flags = np.zeros_like(failed)
            out[key] = detection(flags, failed, found, kind, kinds)
            if arrays:
                out.setdefault("arrays", {})[name] = {"true": true, "observed": observed, "masked": masked,
                                                      "flags": flags, "failed": failed, "fault": kind}
            if key == "ir" and noise_free is not None:
                # the misses against the noise-free reading (the scene without the sensor's noise)
                mean = np.array(noise_free.values)[: len(true)]
                split = out[key]["world"] = against_world(flags, found, failed, observed, true, mean)
                out[key]["noise_free_detectable"] = split["noise_free_detectable"]
                out[key]["noise_free_recall"] = split["noise_free_recall"]
                if arrays:
                    out["arrays"][name]["world"] = mean
            if key == "ir":
                out["side_masked"] = side_accuracy(true, masked, failed)
                out["side_observed"] = side_accuracy(true, observed, failed)
        if agv is not None and "localisation_error_m" in (summary := agv.summary()):
            out["localisation_error_mm"] = {k: 1e3 * v for k, v in summary["localisation_error_m"].items()}
            out["dead_reckoning_error_mm"] = {k: 1e3 * v for k, v in summary["dead_reckoning_error_m"].items()}
        if probe is not None and agv.spec.sequence is not None:
            out["rms_m"] = path_rms(np.array(probe.values), model_path(agv))
        verdicts = [e for e in recorder.events if e.topic == PREDICTOR_EVENTS and e.kind == "grasp_verdict"]
        staged = [e for e in recorder.events if e.topic == GRASP_EVENTS]
        out["grasp"] = {"verdicts": len(verdicts), "staged": len(staged)}
        svc = _service_of(twin)
        if svc is not None:
            out["prequential"] = svc.report()
            monitor = svc.watcher(WRENCH.name) if staged and WRENCH.name in svc.streams else None
            if monitor is not None and monitor.classifier is None:
                out["grasp"]["unclassified"] = True
            elif monitor is not None and svc.grasp_outcomes:  # the service's own pairing of verdicts with outcomes
                pred = [p or "normal" for p, _ in svc.grasp_outcomes]
                true = [t for _, t in svc.grasp_outcomes]
                classes = [*LP1_CLASSES, *sorted(set(true + pred) - set(LP1_CLASSES))]
                out["grasp"].update({"accuracy": float(np.mean([t == p for t, p in zip(true, pred)])),
                                     "judged": len(true), "classes": classes,
                                     "confusion": confusion(true, pred, classes)})
        return out
    finally:
        world.close()


def _load_or_new(model: Optional[Path]) -> PredictorService:
    from predictor.service import load_service

    return load_service(model) if model is not None else PredictorService()


@service_app.command("fit")
def fit(
    out: Path = typer.Option(..., "--out", help="Service model file to write (.npz arrays + JSON metadata)."),
    ir: Optional[Path] = typer.Option(None, "--ir", help="IR dataset (.npz: observed, failed, episode)."),
    wheel: Optional[Path] = typer.Option(None, "--wheel", help="Wheel-command dataset (.npz: observed, failed, episode)."),
    lp1: Optional[Path] = typer.Option(None, "--lp1", help="LP file of grasp windows (UCI format, real or twin)."),
    grasp_model: str = typer.Option("rocket_extra_trees", "--grasp-model", help="Window classifier kind for grasps."),
    start: Optional[Path] = typer.Option(None, "--from", help="A service model to continue from (default: cold)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the learned detectors' initial weights."),
) -> None:
    """Warm-start the predictor service from datasets and save it."""
    from predictor.service import save_service
    from predictor.service.fit import fit_grasp, fit_ir, fit_wheel, read_dataset

    service = _load_or_new(start) if start is not None else PredictorService({"seed": seed})
    lines = []
    if ir is not None:
        d = read_dataset(ir, ("observed", "failed"), IR.size)
        lines.append(f"ir: {fit_ir(service, d['observed'], d['failed'], d.get('episode'))}")
    if wheel is not None:
        d = read_dataset(wheel, ("observed", "failed"), WHEEL_CMD.size)
        lines.append(f"wheel: {fit_wheel(service, d['observed'], d['failed'], d.get('episode'))}")
    if lp1 is not None:
        from predictor.datasets import read_lp  # deferred with the classifier below (torch)

        data = read_lp(lp1)
        lines.append(f"grasp: {fit_grasp(service, data.windows, data.y, data.classes, kind=grasp_model, seed=seed)}")
    path = save_service(service, out, extra={"ir": str(ir) if ir else None, "wheel": str(wheel) if wheel else None,
                                             "lp1": str(lp1) if lp1 else None})
    typer.echo("\n".join(lines + [f"model: {path}"]))


@service_app.command("eval")
def eval_command(
    mission: Optional[Path] = typer.Argument(None, help="Mission file or a bundled mission's name; the bundled service_ir when omitted."),
    mode: list[str] = typer.Option([], "--mode", help="off, flag or mask (repeatable; default all three)."),
    model: Optional[Path] = typer.Option(None, "--model", help="Service model to warm-start from (default: the mission's)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override the mission's seed."),
    use_map: bool = typer.Option(False, "--map", help="Give the service the twin's predicted IR reading (pose and map)."),
) -> None:
    """Run a mission with the predictor service in each mode and print its figures."""
    from missions.files import mission_path
    from missions.runner import load_mission

    spec = load_mission(mission_path(mission, "service_ir"))
    if seed is not None:
        spec = Mission.model_validate({**spec.model_dump(), "seed": seed})
    for m in mode or ["off", "flag", "mask"]:
        if m not in ("off", "flag", "mask"):
            raise typer.BadParameter(f"{m!r} is not one of off, flag, mask", param_hint="--mode")
        service = _load_or_new(model) if model is not None else None
        typer.echo("\n".join(report_lines(evaluate(spec, mode=m, map_expectation=use_map, service=service))))


def report_lines(r: dict[str, Any]) -> list[str]:
    """An :func:`evaluate` result as text lines."""
    def pct(v):
        return "n/a" if v is None else f"{100 * v:.2f}%"

    out = [f"mission {r['mission']} seed {r['seed']} mode {r['mode']}: {r['status']} after {r['ticks']} ticks"]
    for key in ("ir", "wheel"):
        d = r.get(key)
        if d:
            out.append(f"  {key:<5} recall {pct(d['recall'])} of {d['detectable']} detectable, precision "
                       f"{pct(d['precision'])}, false alarms {pct(d['false_alarm'])} per clean value / "
                       f"{pct(d['false_alarm_per_reading'])} per reading; undetectable {d['undetectable']} "
                       f"({d['undetectable_flagged']} flagged)")
            for kind, f in sorted(d.get("per_fault", {}).items()):
                out.append(f"        {kind:<10} recall {pct(f['recall'])} of {f['detectable']}")
    for key in ("side_masked", "side_observed"):
        d = r.get(key)
        if d:
            out.append(f"  obstacle side ({key.split('_')[1]}): {pct(d['accuracy'])} of {d['readings']} readings, "
                       f"{pct(d['faulted_accuracy'])} of {d['faulted_readings']} faulted")
    if "localisation_error_mm" in r:
        e = r["localisation_error_mm"]
        d = r["dead_reckoning_error_mm"]
        out.append(f"  localisation error (against the simulator's pose): median {e['median']:.2f} mm, p90 "
                   f"{e['p90']:.2f} mm, max {e['max']:.2f} mm; dead reckoning median {d['median']:.2f} mm, "
                   f"max {d['max']:.2f} mm")
    if "rms_m" in r:
        out.append(f"  RMS distance from the model path: {1e3 * r['rms_m']:.3f} mm")
    g = r.get("grasp", {})
    out.append(f"  grasp verdicts {g.get('verdicts', 0)}, staged grasps {g.get('staged', 0)}")
    if "accuracy" in g:
        out.append(f"  grasp accuracy {pct(g['accuracy'])} of {g['judged']} staged outcomes (no verdict: normal); "
                   f"confusion, rows staged, columns verdict ({', '.join(g['classes'])}): {g['confusion']}")
    elif g.get("unclassified"):
        out.append("  grasp accuracy n/a: the service has no grasp classifier (celltwin service fit --lp1 FILE, then --model)")
    elif g.get("staged") and r["mode"] != "off":
        out.append("  grasp accuracy n/a: the staged outcomes reach the service as feedback only with predictor.learn on")
    return out


def serve(
    socket_path: Optional[Path] = typer.Option(None, "--socket", help="Unix socket path to serve on."),
    port: Optional[int] = typer.Option(None, "--port", min=0, max=65535, help="TCP port on 127.0.0.1 (never another address)."),
    model: Optional[Path] = typer.Option(None, "--model", help="Service model to serve (default: a cold start)."),
    sessions: int = typer.Option(128, "--sessions", min=1, help="Sessions alive at once at most (one per connection, and named ones)."),
    idle_timeout: float = typer.Option(600.0, "--idle-timeout", min=0.001, help="Seconds before a silent connection is closed and an unheld named session dropped."),
) -> None:
    """Serve the predictor service to a controller in another process (JSON lines; docs/service.md)."""
    from predictor.service.endpoint import ServiceServer

    if (socket_path is None) == (port is None):
        raise typer.BadParameter("give exactly one of --socket and --port", param_hint="--socket/--port")
    server = ServiceServer(_load_or_new(model), path=socket_path, port=port, max_sessions=sessions, idle_timeout=idle_timeout)
    where = server.address if socket_path is not None else f"127.0.0.1:{server.address[1]}"
    typer.echo(f"serving {', '.join(server.streams)} on {where}", err=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass


def register(app: typer.Typer) -> None:
    """Add ``celltwin service ...`` and ``celltwin serve`` to the command line."""
    app.add_typer(service_app, name="service")
    app.command("serve")(serve)
