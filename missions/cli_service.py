"""``celltwin service ...`` and ``celltwin serve``: warm-starting the predictor service from
datasets, running it in the loop of a mission with its figures (scored by
:func:`missions.evaluation.evaluate`), and serving it to a controller in another process.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional

import typer
from tqdm import tqdm

from common.errors import UserError
from common.outputs import check_output
from common.streams import IR, WHEEL_CMD
from missions.evaluation import SCORED, evaluate
from missions.files import mission_path
from missions.runner import load_mission, with_changes
from predictor.datasets import LP_CLASSES, DatasetError, problem_files, read_lp, resolve_data_path
from predictor.service import PredictorService, ServiceError, load_service, save_service, service_masker
from predictor.service.fit import fit_grasp, fit_ir, fit_wheel, read_dataset

__all__ = ["fit_summary", "register", "report_lines", "serve", "service_app", "stopped_message"]

service_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Warm-start the predictor service from datasets (fit) and "
                          "score it in a mission's loop (eval); `celltwin serve` serves it to another process.")


def _load_or_new(model: Optional[Path]) -> PredictorService:
    return load_service(model) if model is not None else PredictorService()


GRASP_MODEL_HELP = (
    "Window classifier kind for grasps. Default rocket_extra_trees: the most accurate on real LP1 (97.84 % in "
    "5-fold CV, docs/window_models.md), for a file of real windows. The grasp classifier a mission loads when it "
    "names none is a features_forest fitted on twin data alone (`celltwin grasp-model`), the kind that scored best "
    "on the real file when trained on the twin's; pass --grasp-model features_forest for a twin file.")


@service_app.command("fit")
def fit(
    out: Path = typer.Option(..., "--out", help="Service model file to write (.npz arrays + JSON metadata)."),
    ir: Optional[Path] = typer.Option(None, "--ir", help="IR dataset (.npz: observed, failed, episode)."),
    wheel: Optional[Path] = typer.Option(None, "--wheel", help="Wheel-command dataset (.npz: observed, failed, episode)."),
    lp1: Optional[Path] = typer.Option(None, "--lp1", help="LP1 file of grasp windows (UCI format, real or twin), or a folder: its lp1.data."),
    grasp_model: str = typer.Option("rocket_extra_trees", "--grasp-model", help=GRASP_MODEL_HELP),
    start: Optional[Path] = typer.Option(None, "--from", help="A service model to continue from (default: cold)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the learned detectors' initial weights."),
) -> None:
    """Warm-start the predictor service from datasets and save it, with one summary line per part.

    An input it cannot use (a wheel dataset for a service that also watches the encoders, an IR
    dataset too small to train on) is said in a ``warning: OPTION: ...`` line."""
    if ir is None and wheel is None and lp1 is None:
        raise UserError("service fit: nothing to fit; give at least one dataset: --ir ir.npz (`celltwin dataset ir`), "
                        "--wheel wheel.npz (`celltwin dataset wheel`) or --lp1 FILE (UCI LP windows, real or twin)")
    check_output(out, "--out")
    service = _load_or_new(start) if start is not None else PredictorService({"seed": seed})
    parts = []  # every input read and checked before the first (slow) fit
    if ir is not None:
        d = read_dataset(ir, ("observed", "failed"), IR.size)
        parts.append(("ir", lambda d=d: fit_ir(service, d["observed"], d["failed"], d.get("episode"))))
    if wheel is not None:
        d = read_dataset(wheel, ("observed", "failed"), WHEEL_CMD.size)
        parts.append(("wheel", lambda d=d: fit_wheel(service, d["observed"], d["failed"], d.get("episode"))))
    if lp1 is not None:
        try:  # a folder: its lp1.data, as every command that reads real LP data takes it
            path = resolve_data_path(lp1, "lp1.data", option="--lp1")
            data = read_lp(path)
        except DatasetError as exc:
            raise DatasetError(f"--lp1: {exc}") from None
        theirs = problem_files(data.classes, path.name)  # its name where its classes fit it, else its classes
        if "lp1.data" not in theirs:
            named = path.name if path.name in theirs else None
            raise DatasetError(f"--lp1: {path}: its windows are {named[:-5].upper() if named else 'another problem'}'s "
                               f"(classes {', '.join(data.classes)}), not LP1's ({', '.join(LP_CLASSES['lp1.data'])}): "
                               f"the service's grasp classifier is LP1's; another problem's comes from "
                               f"`celltwin grasp-model --problem N`")
        parts.append(("grasp", lambda: fit_grasp(service, data.windows, data.y, data.classes, kind=grasp_model,
                                                 seed=seed)))
    lines, warnings = [], []
    with tqdm(total=len(parts), unit="part", desc="service fit", leave=False, disable=None,
              bar_format="{desc}: {n_fmt}/{total_fmt} parts, {elapsed}") as bar:
        for name, run in parts:
            bar.set_description_str(f"service fit {name}")
            line, warning = fit_summary(name, run())
            lines.append(line)
            if warning:
                warnings.append(warning)
            bar.update()
    path = save_service(service, out, extra={"ir": str(ir) if ir else None, "wheel": str(wheel) if wheel else None,
                                             "lp1": str(lp1) if lp1 else None})
    for warning in warnings:
        typer.echo(warning, err=True)
    typer.echo("\n".join(lines + [f"model: {path}"]))


_OPTION = {"ir": "--ir", "wheel": "--wheel", "grasp": "--lp1"}


def fit_summary(part: str, r: dict[str, Any]) -> tuple[str, str | None]:
    """One part's result of :mod:`predictor.service.fit` as ``service fit`` prints it: one line
    (what was fitted, on how many values or windows, the figure it reached), and a ``warning:
    OPTION: ...`` line when the part's input was not used (None otherwise)."""
    def pct(v: float) -> str:
        return f"{100 * v:.2f}%"

    if r.get("fitted", "").startswith("no"):
        why = r["fitted"].removeprefix("no:").strip()
        if part == "ir":
            line = f"ir: not fitted ({r['readings']} readings; the IR rules decide, threshold {r['threshold']:.3f})"
        elif part == "wheel":
            line = f"wheel: not fitted ({r['commands']} commands; the gate stays {r['gate']:.2f} deviations)"
        else:
            line = f"{part}: not fitted"
        return line, f"warning: {_OPTION[part]}: not used: {why}"
    if part == "ir":
        return (f"ir: detector trained on {r['values']} sensor values ({r['failed']} failed) of {r['readings']} "
                f"readings in {r['episodes']} episode{'s' if r['episodes'] != 1 else ''}, {r['passes']} passes; "
                f"threshold {r['threshold']:.3f}: recall {pct(r['recall'])}, false alarms {pct(r['false_alarm'])} "
                f"per clean value (on those values)"), None
    if part == "wheel":
        return (f"wheel: gate {r['gate']:.2f} deviations, set for {pct(r['false_alarm'])} false alarms on "
                f"{r['values']} clean values of {r['commands']} commands"), None
    return (f"grasp: {r['kind']} on {r['windows']} windows ({', '.join(r['classes'])}); training-set accuracy "
            f"{pct(r['train_accuracy'])}"), None


@service_app.command("eval")
def eval_command(
    mission: Optional[Path] = typer.Argument(None, help="Mission file or a bundled mission's name; the bundled service_ir when omitted."),
    mode: list[str] = typer.Option([], "--mode", help="off, flag or mask (repeatable; default all three)."),
    model: Optional[Path] = typer.Option(None, "--model", help="Service model to warm-start from (default: the mission's)."),
    seed: Optional[int] = typer.Option(None, "--seed", help="Override the mission's seed."),
    use_map: bool = typer.Option(False, "--map", help="Give the service the twin's predicted IR reading (pose and map)."),
) -> None:
    """Run a mission with the predictor service in each mode and print its figures."""
    spec = load_mission(mission_path(mission, "service_ir"))
    if seed is not None:
        spec = with_changes(spec, seed)
    modes = mode or ["off", "flag", "mask"]
    for m in modes:
        if m not in ("off", "flag", "mask"):
            raise typer.BadParameter(f"{m!r} is not one of off, flag, mask", param_hint="--mode")
    lines = []
    with tqdm(total=len(modes), unit="run", desc="service eval", leave=False, disable=None,
              bar_format="{desc}: {n_fmt}/{total_fmt} runs, {elapsed}") as bar:
        for m in modes:
            bar.set_description_str(f"service eval {spec.name} {m}")
            service = _load_or_new(model) if model is not None else None
            lines += report_lines(evaluate(spec, mode=m, map_expectation=use_map, service=service))
            bar.update()
    typer.echo("\n".join(lines))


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
    model: Optional[Path] = typer.Option(None, "--model", help="Service model to serve (default: the shipped warm start every mission gets)."),
    sessions: int = typer.Option(128, "--sessions", min=1, help="Sessions alive at once at most (one per connection, and named ones)."),
    idle_timeout: float = typer.Option(600.0, "--idle-timeout", min=0.001, help="Seconds before a silent connection is closed and an unheld named session dropped."),
) -> None:
    """Serve the predictor service to a controller in another process (JSON lines; docs/service.md)."""
    from predictor.service.endpoint import ServiceServer

    if (socket_path is None) == (port is None):
        raise typer.BadParameter("give exactly one of --socket and --port", param_hint="--socket/--port")
    # the service a mission gets: the shipped warm start (or --model) and the default grasp classifier
    service = service_masker({} if model is None else {"model": str(model)})
    try:
        server = ServiceServer(service, path=socket_path, port=port, max_sessions=sessions, idle_timeout=idle_timeout)
    except ServiceError as exc:  # the address: a missing folder, a file there, a port in use
        raise ServiceError(f"{'--socket' if socket_path is not None else '--port'} {exc}") from None
    where = server.address if socket_path is not None else f"127.0.0.1:{server.address[1]}"
    typer.echo(f"serving {', '.join(server.streams)} on {where}", err=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        typer.echo(stopped_message(server, where), err=True)
        raise typer.Exit(130) from None


def stopped_message(server: Any, where: str) -> str:
    """What ``celltwin serve`` says when Ctrl-C stops it: where it served, that every connection
    was closed (and a Unix socket's file removed), and the named sessions dropped with it. (The
    endpoint keeps no count of the sessions served over its life: only those alive.)"""
    named = sorted(server.sessions.named)
    kept = (f"{len(named)} named session{'s' if len(named) != 1 else ''} dropped ({', '.join(named)})" if named
            else "no named session held")
    socket_file = "; its socket file is removed" if isinstance(server.address, str) else ""
    return f"interrupted (Ctrl-C): stopped serving on {where}{socket_file}; connections closed, {kept}"


def register(app: typer.Typer) -> None:
    """Add ``celltwin service ...`` and ``celltwin serve`` to the command line."""
    app.add_typer(service_app, name="service")
    app.command("serve")(serve)
