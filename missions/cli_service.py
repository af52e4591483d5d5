"""``celltwin service ...`` and ``celltwin serve``: warm-starting the predictor service from
datasets, running it in the loop of a mission with its figures (scored by
:func:`missions.evaluation.evaluate`), and serving it to a controller in another process.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer

from common.streams import IR, WHEEL_CMD
from missions.evaluation import SCORED, evaluate
from missions.schema import Mission
from predictor.service import PredictorService

__all__ = ["register", "report_lines", "serve", "service_app"]

service_app = typer.Typer(no_args_is_help=True, help="Warm-start, evaluate and inspect the predictor service.")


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
    for name, key in SCORED.items():
        d = r.get(key)
        if d:
            out.append(f"  {key:<8} {name}: recall {pct(d['recall'])} of {d['detectable']} detectable, precision "
                       f"{pct(d['precision'])}, false alarms {pct(d['false_alarm'])} per clean value / "
                       f"{pct(d['false_alarm_per_reading'])} per reading; undetectable {d['undetectable']} "
                       f"({d['undetectable_flagged']} flagged)")
            for kind, f in sorted(d.get("per_fault", {}).items()):
                out.append(f"           {kind:<10} recall {pct(f['recall'])} of {f['detectable']}")
    if any(r.get(key) for key in SCORED.values()):
        out.append("  (failed values: those a fault changed, the fault layer's per-value truth; `celltwin run` and "
                   "`logs report` count every value of an occurrence's span on its targets, so their clean values "
                   "and per-kind counts differ)")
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
    from predictor.service import with_grasp_classifier
    from predictor.service.endpoint import ServiceServer

    if (socket_path is None) == (port is None):
        raise typer.BadParameter("give exactly one of --socket and --port", param_hint="--socket/--port")
    server = ServiceServer(with_grasp_classifier(_load_or_new(model)), path=socket_path, port=port, max_sessions=sessions, idle_timeout=idle_timeout)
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
