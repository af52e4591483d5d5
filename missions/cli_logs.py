"""``celltwin logs ...``: post-mortem on a run's MCAP log, and the log and GUI options of ``celltwin run``.

Every bad input (a missing file, a file that is not MCAP, a truncated or corrupt log, a log
without the topics a command needs) is a :class:`logs.reader.LogError`, and a service model
file ``logs replay`` cannot use a :class:`predictor.service.ServiceModelError`: one line naming
the file, exit status 2.
"""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path
from typing import Optional

import typer
from tqdm import tqdm

from cell.gui import GuiView
from common.errors import UserError
from common.outputs import check_output, make_output, output_for
from logs.export import export_lp
from logs.mcap_sink import default_path
from logs.reader import LogFile, open_log
from logs.recover import recover as recover_log
from logs.replay import recorded_predictor
from logs.replay import replay as replay_log
from missions.runner import masker_params
from missions.schema import LogSection, Mission
from predictor.maskers import MASKERS
from predictor.service import PredictorService, ServiceModelError, load_service

__all__ = ["display_problem", "gui_view", "logs_app", "require_display", "with_log"]

logs_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="Inspect, recover, report on and export run logs (MCAP).")


def with_log(spec: Mission, log: Optional[Path], no_log: bool) -> Mission:
    """The mission with the log ``celltwin run`` writes: none with ``--no-log``; an MCAP file at
    ``--log PATH``; otherwise the mission's own ``log:`` section if it names a sink, or an MCAP
    file at ``runs/<mission>-<seed>.mcap``. Both ``--log`` and ``--no-log`` are a UserError."""
    if no_log and log is not None:
        raise UserError(f"--log {log} and --no-log: give one of them")
    if no_log:
        section = LogSection(sink="none")
    elif log is not None:
        section = LogSection(sink="mcap", path=str(log))
    elif spec.log.sink != "none":
        path = spec.log.path if spec.log.path is not None else str(default_path(spec.name, spec.seed))
        section = LogSection(sink=spec.log.sink, path=path)
    else:
        section = LogSection(sink="mcap", path=str(default_path(spec.name, spec.seed)))
    return spec.model_copy(update={"log": section})


def gui_view(gui: bool, speed: Optional[str]) -> GuiView | None:
    """The GUI's view for ``celltwin run --gui [--speed S|max]``, or None without ``--gui``."""
    if not gui:
        if speed is not None:
            raise typer.BadParameter("only with --gui (a headless run is never paced)", param_hint="--speed")
        return None
    if speed is None or speed == "max":
        return GuiView(None if speed == "max" else 1.0)
    try:
        value = float(speed)
    except ValueError:
        value = float("nan")
    if not (value > 0 and value != float("inf")):
        raise typer.BadParameter(f"{speed!r} is not a positive number or max", param_hint="--speed")
    return GuiView(value)


def require_display() -> None:
    """A located error (``--gui: no display ...``) unless pybullet's window can open here."""
    problem = display_problem()
    if problem is not None:
        raise typer.BadParameter(f"no display for pybullet's window: {problem}; leave out --gui to run headless "
                                 f"(the run is the same, its log opens in Foxglove), or run under a virtual "
                                 f"display (xvfb-run celltwin run ... --gui)", param_hint="--gui")


def display_problem(env: Optional[dict] = None) -> str | None:
    """Why pybullet's window could not open here, or None if it can. On Linux the GUI needs an
    X server: without one, pybullet's C library ends the process (exit 1, "cannot connect to X
    server") before Python can catch anything, so the display is checked first: ``DISPLAY`` set,
    and its server's socket accepting a connection. Other systems are not checked."""
    if not sys.platform.startswith("linux"):
        return None
    display = (os.environ if env is None else env).get("DISPLAY", "")
    if not display:
        return "DISPLAY is not set"
    host, _, rest = display.rpartition(":")
    number = rest.split(".")[0]
    if not number.isdigit():
        return f"DISPLAY={display} is not a display name (host:number)"
    try:
        if host in ("", "unix"):
            with socket.socket(socket.AF_UNIX) as s:
                s.settimeout(1.0)
                try:
                    s.connect(f"\0/tmp/.X11-unix/X{number}")  # the abstract socket, then the file
                except OSError:
                    s.connect(f"/tmp/.X11-unix/X{number}")
        else:
            socket.create_connection((host, 6000 + int(number)), timeout=1.0).close()
    except OSError as exc:
        return f"no X server answers on DISPLAY={display} ({exc.strerror or exc})"
    return None


@logs_app.command()
def info(file: Path = typer.Argument(..., help="A log written by `celltwin run`.")) -> None:
    """Topics, message counts, time range, mission, seed and digest of a log."""
    typer.echo("\n".join(open_log(file).info().lines()))


@logs_app.command()
def recover(
    bad: Path = typer.Argument(..., help="A truncated log (a run that was killed)."),
    good: Path = typer.Argument(..., help="The readable copy to write."),
) -> None:
    """Write a valid log from a truncated one: every record up to the damage (completed chunks)."""
    result = recover_log(bad, make_output(good, "GOOD"))
    typer.echo("\n".join([*result.lines(), f"written      {good}"]))


@logs_app.command()
def report(
    file: Path = typer.Argument(..., help="A log written by `celltwin run`."),
    out: Path = typer.Option(..., "--out", help="Folder for report.md and the PNG plots."),
) -> None:
    """The run's metrics and plots: IR traces with flags and masked values, F/T per grasp,
    desired against actual AGV path, fault timeline (each where the log has its topics)."""
    from logs.report import SECTIONS, write_report  # deferred: matplotlib, which the other commands do not need

    check_output(out, "--out", folder=True)
    log = open_log(file)
    with tqdm(total=len(SECTIONS), unit="section", desc="logs report", leave=False, disable=None) as bar:
        result = write_report(log, out, progress=lambda title: bar.update())
    typer.echo("\n".join(result.lines()))


@logs_app.command()
def export(
    file: Path = typer.Argument(..., help="A log written by `celltwin run`."),
    lp1: Optional[Path] = typer.Option(None, "--lp1", help="LP text file to write the grasp windows (problem 1) "
                                       "to (UCI Robot Execution Failures format)."),
    lp: Optional[int] = typer.Option(None, "--lp", help="The UCI problem (1 to 5) whose windows to write, "
                                     "with --out."),
    out: Optional[Path] = typer.Option(None, "--out", help="LP text file to write the windows of --lp N to."),
) -> None:
    """Write a log's windows of one UCI problem in the UCI LP format: the grasp windows with
    ``--lp1 FILE``, those of problem N (events labelled for it) with ``--lp N --out FILE``."""
    if lp1 is not None:
        if lp is not None or out is not None:
            raise typer.BadParameter("give --lp1 FILE, or --lp N with --out FILE, not both", param_hint="--lp1")
        problem, target = 1, lp1
    elif lp is None:
        raise typer.BadParameter("give --lp1 FILE, or --lp N with --out FILE", param_hint="--lp")
    elif out is None:
        raise typer.BadParameter(f"--lp {lp}: give the file to write with --out FILE", param_hint="--out")
    elif not 1 <= lp <= 5:
        raise typer.BadParameter(f"the UCI problems are 1 to 5, got {lp}", param_hint="--lp")
    else:
        problem, target = lp, out
    log = open_log(file)
    with output_for(target, "--lp1" if lp1 is not None else "--out") as path:
        n, labels = export_lp(log, path, problem)
    what = "grasp windows" if problem == 1 else f"windows of problem {problem}"
    typer.echo(f"exported {n} {what} ({', '.join(f'{k} {v}' for k, v in sorted(labels.items()))})\nwritten: {target}")


COLD_START = "service"
"""``--model`` word for a cold-start predictor service with default settings."""
RECORDED = "recorded"
"""``--model`` word (the default) for the masker the log's run started with."""


def replay_service(model: str, log: LogFile) -> tuple[object, str]:
    """The masker ``celltwin logs replay --model`` names, and how to describe it: the run's own
    for the word ``recorded`` (its mission's ``predictor`` masker and params, the service's seed
    derived from the mission's seed as the run derived it: the shipped default model unless the
    params name another), a cold start with default settings for ``service``, else the state of a
    service model file."""
    if model == RECORDED:
        mission = log.mission()
        section = mission.get("predictor") if isinstance(mission, dict) else None
        if not isinstance(section, dict) or not isinstance(mission.get("seed"), int):
            raise ServiceModelError(f"{log.path}: the log holds no mission.yaml with a predictor section and a seed, "
                                    f"so the run's masker cannot be built again: give --model {COLD_START} or a "
                                    "service model file")
        masker = section.get("masker", "service")
        if masker not in MASKERS:
            raise ServiceModelError(f"{log.path}: the run's masker {masker!r} is not one of {', '.join(MASKERS)}")
        params = masker_params(masker, section.get("params") or {}, mission["seed"])
        try:
            built = MASKERS[masker](params)
        except ValueError as exc:
            raise ServiceModelError(f"{log.path}: the run's predictor.params: {exc}") from None
        return built, f"the run's own: masker {masker}, params {params}"
    if model == COLD_START:
        return PredictorService(), "service, cold start, default settings"
    if not Path(model).exists():
        raise ServiceModelError(f"{model}: no such file (--model takes a service model file from "
                                f"`celltwin service fit`, or the words {RECORDED} or {COLD_START})")
    return load_service(model), f"service model {model}"


@logs_app.command()
def replay(
    file: Path = typer.Argument(..., help="A log written by `celltwin run`."),
    model: str = typer.Option(RECORDED, "--model", help="`recorded`: the masker the run started with (its mission's "
                              "predictor params and service seed); `service`: a cold-start service with default "
                              "settings; or a service model file (`celltwin service fit`)."),
    out: Optional[Path] = typer.Option(None, "--out",
                                       help="CSV file to write every difference to (flags and predictor events)."),
) -> None:
    """Re-run a predictor service over a log's observed values (and desired commands and the arm's
    skill phases) and list where its flags and predictor events differ from the recorded ones."""
    if out is not None:
        check_output(out, "--out")
    log = open_log(file)
    section = recorded_predictor(log)
    service, label = replay_service(model, log)
    mode = section.get("mode", "mask")
    share = bool(section.get("share_desired", True)) and mode != "off"
    result = replay_log(log, service, share_desired=share)
    if section.get("learn") and mode != "off":
        result.notes.insert(0, "the run gave its masker learning feedback (predictor.learn); the replay gives none, "
                               "so flags after its first learning step may differ")
    if section and mode == "off":
        result.notes.insert(0, "the run called no masker (predictor.mode: off): its recorded flags are all false")
    recorded = "unknown (the log has no mission.yaml)"
    if section:
        recorded = (f"masker {section.get('masker', '?')}, mode {mode}, desired commands "
                    f"{'shared' if share else 'not shared'}, {'learning' if section.get('learn') else 'no learning'}, "
                    f"params {section.get('params') or {}}")
    lines = [f"file         {log.path}", f"recorded     {recorded}", f"replayed     {label}", *result.lines()]
    if out is not None:
        n = len(result.differences) + len(result.event_differences)
        lines.append(f"written      {result.write_csv(make_output(out, '--out'))} ({n} differences)")
    typer.echo("\n".join(lines))
