"""The ``celltwin`` command line.

Every command turns a user's mistake (a malformed mission, dataset, model or log) into a
one-paragraph message naming where it is, and exit status 2; never a bare traceback.
"""

from __future__ import annotations

import signal
import sys
import threading


def _interrupted_while_starting(signum, frame) -> None:
    sys.stderr.write("interrupted (Ctrl-C) while starting: nothing was done\n")
    raise SystemExit(130)


def _guard_start() -> object:
    """Ctrl-C while the command line is still importing (seconds: scipy, pybullet) exits 130 with
    one line instead of a traceback of the imports; the handler it replaced, to put back once
    they are done (None where there is nothing to guard: not the main thread, SIGINT ignored)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return None
    return signal.signal(signal.SIGINT, _interrupted_while_starting)


_BEFORE_START = _guard_start()

import json  # noqa: E402  (every import below comes after the guard of Ctrl-C)
import math  # noqa: E402
import re  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Optional  # noqa: E402

import typer  # noqa: E402
from pydantic import ValidationError  # noqa: E402
from tqdm import tqdm  # noqa: E402

from common.errors import ConfigError, UserError  # noqa: E402
from common.outputs import check_output, make_output  # noqa: E402
from logs.reader import LogError, describe_messages, open_log  # noqa: E402
from missions.cli_dataset import dataset_app  # noqa: E402
from missions.cli_grasp import grasp_model  # noqa: E402
from missions.cli_interrupts import Commands, Interrupted  # noqa: E402
import missions.cli_lp1  # noqa: E402, F401  (registers `dataset lp1` and `dataset compare`)
import missions.cli_lp  # noqa: E402, F401  (registers `dataset lp`)
import missions.cli_agv  # noqa: E402, F401  (registers `dataset ir` and `dataset wheel`)
from missions.cli_logs import gui_view, logs_app, require_display, with_log  # noqa: E402
from missions.cli_missions import missions_app  # noqa: E402
from missions.cli_service import register as register_service  # noqa: E402
from missions.cli_sweep import register as register_sweep  # noqa: E402
from missions.files import mission_path  # noqa: E402
from predictor.datasets import resolve_data_path  # noqa: E402
from missions.runner import load_mission, run_mission, with_changes  # noqa: E402
from missions.schema import Mission  # noqa: E402
from missions.service_model import register as register_service_model  # noqa: E402

__all__ = ["app", "main"]

app = typer.Typer(
    cls=Commands,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,  # click's plain help: a flag shown as a flag (typer's panels give every flag a <bool>)
    help="celltwin: a digital twin of a manufacturing cell.",
)

USER_ERRORS: tuple[type[Exception], ...] = (UserError,)
"""Exception types whose message is for the user (every package's input errors derive from it)."""


@app.callback()
def _root() -> None:
    """celltwin: a digital twin of a manufacturing cell."""


app.add_typer(dataset_app, name="dataset")
app.add_typer(logs_app, name="logs")
app.add_typer(missions_app, name="missions")
register_service(app)  # celltwin service ..., celltwin serve
app.command("grasp-model")(grasp_model)
register_sweep(app)  # celltwin sweep
register_service_model(app)  # celltwin service-model


def main() -> None:
    """Console-script entry point. Every user error, whether typer found it in the command line
    (an unknown option, a value out of range) or a command found it in the input (a mission, a
    dataset, a log), is one message in one form, ``error: WHERE: WHAT``, and exit status 2;
    Ctrl-C exits 130; anything else is a bug, reported as an internal error with its traceback
    and exit 1."""
    try:
        code = app(prog_name=PROG, standalone_mode=False)
    except USER_ERRORS as exc:
        _fail(str(exc))
    except typer.TyperException as exc:  # typer's (click's) own: usage and parameter errors
        _fail(usage_message(exc))
    except typer.Abort:  # end of input at a prompt
        _fail("aborted")
    except Interrupted as exc:  # in a command that does not say what it left behind itself
        typer.echo(str(exc), err=True)
        sys.exit(130)
    except KeyboardInterrupt:  # outside a command (a run says what it left behind itself)
        typer.echo("interrupted (Ctrl-C)", err=True)
        sys.exit(130)
    except Exception:
        typer.echo("internal error (a bug in celltwin, not in your input):", err=True)
        traceback.print_exc()
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)


PROG = "celltwin"
"""The program's name in messages, however it was started."""


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    sys.exit(2)


_PYDANTIC_BOUNDS = {"greater_than_equal": ("ge", "must be at least"), "greater_than": ("gt", "must be more than"),
                    "less_than_equal": ("le", "must be at most"), "less_than": ("lt", "must be less than")}


def _either(names: list[str]) -> str:
    return names[0] if len(names) == 1 else f"{', '.join(names[:-1])} or {names[-1]}"


def value_message(err: dict) -> str:
    """One pydantic error of an option's value in the command line's words: ``must be at least 0,
    got -1``, ``'x' is not a whole number``."""
    bound = _PYDANTIC_BOUNDS.get(err["type"])
    if bound and bound[0] in err.get("ctx", {}):
        return f"{bound[1]} {err['ctx'][bound[0]]}, got {err.get('input')}"
    if err["type"] in ("int_parsing", "int_from_float"):
        return f"{err.get('input')!r} is not a whole number"
    if err["type"] == "float_parsing":
        return f"{err.get('input')!r} is not a number"
    return err["msg"][:1].lower() + err["msg"][1:] + f", got {err.get('input')!r}"


def usage_message(exc: Exception) -> str:
    """A usage or parameter error of typer in the form of every other error: ``WHERE: WHAT``,
    WHERE the option (``--instances: must be at least 1, got -5``), or the command for an
    unknown option or command, with where to look."""
    param = getattr(exc, "param", None)
    hint = getattr(exc, "param_hint", None)
    if hint is None and param is not None:
        opts = [o for o in getattr(param, "opts", []) if o.startswith("-")]
        hint = "/".join(opts) if opts else (getattr(param, "human_readable_name", None) or param.name or "").upper()
    elif isinstance(hint, (list, tuple)):
        hint = "/".join(hint)
    ctx = getattr(exc, "ctx", None)
    command = ctx.command_path if ctx is not None else PROG
    if type(exc).__name__ == "MissingParameter" and hint:
        return f"{hint}: required, not given (see `{command} --help`)"
    if hint:
        cause = exc.__cause__
        message = getattr(exc, "message", None) or exc.format_message()
        if isinstance(cause, ValidationError) and cause.errors():
            message = value_message(cause.errors()[0])
        return f"{hint}: {message}"
    message = exc.format_message().rstrip(".")
    message = re.sub(r"\s*\(Possible options: (.*)\)$", lambda m: f"; did you mean {_either(m[1].split(', '))}?",
                     message)
    message = re.sub(r"\.?\s+Did you mean (.*)\?$", r"; did you mean \1?", message)
    return f"{command}: {message[:1].lower()}{message[1:]} (see `{command} --help`)"


@app.command()
def run(
    mission: Optional[Path] = typer.Argument(None, help="Mission file (YAML) or a bundled mission's name; the bundled shift when omitted."),
    seed: Optional[int] = typer.Option(None, help="Override the mission's seed."),
    gui: bool = typer.Option(False, "--gui", help="Watch the run in pybullet's window, camera on the cell."),
    speed: Optional[str] = typer.Option(
        None, "--speed", help="With --gui: simulated seconds per wall second (default 1, real time; max: unpaced)."),
    hold: Optional[bool] = typer.Option(None, "--hold/--no-hold",
                                        help="With --gui: keep the window open after the run until closed (the default)."),
    log: Optional[Path] = typer.Option(None, "--log", help="MCAP log to write (default runs/<mission>-<seed>.mcap)."),
    no_log: bool = typer.Option(False, "--no-log", help="Write no log."),
    json_out: Optional[Path] = typer.Option(None, "--json", help="Also write the run summary, every figure, to this JSON file."),
) -> None:
    """Run a mission in the twin, write its MCAP log and print a summary."""
    view = gui_view(gui, speed)
    if hold is not None and not gui:
        raise typer.BadParameter("only with --gui (a headless run has no window to keep open)",
                                 param_hint="--hold" if hold else "--no-hold")
    hold = True if hold is None else hold
    if gui:
        require_display()  # pybullet's C library would end the process without one
    path = mission_path(mission)
    spec = load_mission(path)
    if seed is not None:
        try:  # validated like the file's own seed
            spec = with_changes(spec, seed)
        except ValidationError as exc:
            raise ConfigError(f"--seed: {value_message(exc.errors()[0])}") from None
    spec = with_log(spec, log, no_log)
    if spec.log.path:  # said now, not after the run
        check_output(spec.log.path, "--log")
    if json_out is not None:
        check_output(json_out, "--json")
    total = math.ceil(spec.max_duration_s * spec.world.physics.rate_hz)

    def lines(summary) -> str:
        return "\n".join(summary_lines(spec, summary))

    finished = []

    def before_close(twin, summary) -> None:  # the GUI's window stays open on the finished cell
        typer.echo(lines(summary))
        finished.append(True)
        if hold:
            typer.echo("close the window (or Ctrl-C) to end", err=True)
            view.hold(twin)

    try:
        with tqdm(total=total, unit="tick", desc=spec.name, leave=False, disable=None) as bar:
            summary = run_mission(spec, gui=gui, progress=bar.update, source=str(path), sink=view,
                                  hooks=(view,) if view else (), before_close=before_close if view else None)
    except KeyboardInterrupt:
        if finished:  # Ctrl-C on the finished cell's window: the run and its log were complete
            raise typer.Exit(0) from None
        typer.echo(interrupted_message(spec.log.path), err=True)
        raise typer.Exit(130) from None
    if view is None:
        typer.echo(lines(summary))
    if json_out is not None:
        write_summary_json(summary, json_out)


def write_summary_json(summary, path: Path) -> None:
    """The run summary (:meth:`missions.runner.RunSummary.as_dict`) as JSON in ``path``."""
    make_output(path, "--json")
    try:
        path.write_text(json.dumps(summary.as_dict(), indent=2) + "\n", encoding="utf-8")
    except OSError as exc:
        raise UserError(f"--json: cannot write {path}: {exc.strerror or exc}") from None


def interrupted_message(log_path: Optional[str]) -> str:
    """What ``celltwin run`` says when Ctrl-C stops it: the run's log was closed on the way out,
    complete up to the stop, with status ``interrupted``."""
    if not log_path:
        return "interrupted (Ctrl-C): the run stopped; it wrote no log"
    try:
        info = open_log(log_path).info()
    except LogError as exc:
        return f"interrupted (Ctrl-C): the run stopped; its log could not be read back: {exc}"
    status = info.metadata.get("result", {}).get("status", "unknown")
    return (f"interrupted (Ctrl-C) at {info.end_ns * 1e-9:.3f} s simulated: the run stopped; its log {log_path} is "
            f"complete up to there, status {status}, {info.messages} messages (`celltwin logs info {log_path}`)")


def summary_lines(spec: Mission, summary) -> list[str]:
    """The run summary as ``celltwin run`` prints it: the runner's lines and where the log is, with
    its messages in the words ``logs info`` uses."""
    out = summary.lines()
    if spec.log.path:
        where = spec.log.path
        try:
            where = f"{spec.log.path}, {describe_messages(open_log(spec.log.path).info().messages, summary.records)}"
        except LogError:  # a sink that wrote no MCAP file: the path alone
            pass
        out.append(f"log          {where}")
    return out


DATA_HELP = ("default: lp1.data in $CELLTWIN_UCI_DATA (a folder takes its lp1.data): the UCI \"Robot Execution "
             "Failures\" files, or a twin-generated LP file (`celltwin dataset lp1`).")
"""The one rule of every command that reads real LP data: ``--data FILE``, else ``$CELLTWIN_UCI_DATA``."""


@app.command()
def reproduce(
    data: Optional[Path] = typer.Option(None, "--data", help=DATA_HELP),
    repeats: int = typer.Option(10, "--repeats", min=1, help="Repeats R of every cell."),
    out: Path = typer.Option(Path("out/reproduction"), "--out",
                             help="Folder for report.md, CSVs and the plot (the repository's own report is docs/reproduction)."),
    jobs: int = typer.Option(1, "--jobs", min=1, help="Parallel worker processes."),
    seed: int = typer.Option(2015, "--seed", help="Study seed."),
    second_order_repeats: Optional[int] = typer.Option(
        None, "--second-order-repeats", min=1, help="Fewer repeats for LM and BR, the expensive cells (default: R)."
    ),
    arch: list[str] = typer.Option([], "--arch", help="Only this hidden-layer list, e.g. 10-8-5-4 (repeatable); the "
                                   "Elman network, one hidden layer, trains on the single-layer lists among them."),
    max_iter: int = typer.Option(1000, "--max-iter", min=1, help="Iteration limit of every trainer."),
    slow_repeats: Optional[int] = typer.Option(
        None, "--slow-repeats", min=1, help="Fewer repeats for BPnet's per-sample training (default: R)."
    ),
    resume: bool = typer.Option(False, "--resume", help="Journal runs to OUT/runs.jsonl and reuse those already there."),
) -> None:
    """Reproduce the dissertation's neural-network study (Tables 7-11) and write a report."""
    from predictor import study  # deferred: it imports torch (about 2 s), which `run` does not need
    config = study.StudyConfig(
        repeats=repeats,
        seed=seed,
        max_iter=max_iter,
        repeats_by_method={
            **({m: second_order_repeats for m in ("lm", "br")} if second_order_repeats else {}),
            **({"bpnet": slow_repeats} if slow_repeats else {}),
        },
        **(_architectures([_architecture(a) for a in arch]) if arch else {}),
    )
    check_output(out, "--out", folder=True)
    command = " ".join(["celltwin reproduce", *sys.argv[2:]])
    _, paths = study.reproduce(resolve_data_path(data, "lp1.data", option="--data"), out, config, jobs=jobs,
                               command=command, resume=resume)
    one = ["one repeat: its figures have no spread, so none is shown (the spread is over repeats; give --repeats 2 or more)"]
    typer.echo("\n".join([*paths.headline, *(one if repeats == 1 else []), f"report: {paths.markdown}", f"runs: {paths.runs_csv}",
                          f"summary: {paths.summary_csv}", f"plot: {paths.plot}"]))


def _architectures(hidden: list[tuple[int, ...]]) -> dict[str, tuple]:
    """The study's settings for ``--arch``: those hidden-layer lists and no other, for the MLP
    methods and for the Elman network (its single-layer ones: none is no Elman run)."""
    return {"architectures": tuple(hidden), "elman_architectures": tuple(h for h in hidden if len(h) == 1)}


def _architecture(text: str) -> tuple[int, ...]:
    from predictor import study  # deferred: torch

    try:
        return study.parse_architecture(text)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--arch") from None


@app.command()
def train(
    data: Optional[Path] = typer.Option(None, "--data", help="LP file to train on (real UCI or twin-generated); " + DATA_HELP),
    out: Path = typer.Option(..., "--out", help="Model file to write (.npz archive of arrays + JSON metadata)."),
    model: str = typer.Option(
        "features_mlp", "--model",
        help="Model kind; an unknown name lists every kind. Default features_mlp: its fused numpy path meets the "
             "per-window latency target of a model beside a robot. rocket_extra_trees is the most accurate on real "
             "LP1 (97.84 %, the default of `service fit --lp1`); `dataset compare` scores with features_extra_trees, "
             "the best single model when its figures were first taken; the grasp classifier a mission loads when it "
             "names none is a features_forest fitted on twin data alone (`celltwin grasp-model`)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the initial weights."),
) -> None:
    """Train the grasp classifier on every instance of an LP file and save it."""
    from predictor import classifier_files as grasp  # deferred: it imports torch, which `run` does not need
    if model not in grasp.MODEL_KINDS:
        raise typer.BadParameter(f"{model!r} is not one of {', '.join(grasp.MODEL_KINDS)}", param_hint="--model")
    data = resolve_data_path(data, "lp1.data", option="--data")
    check_output(out, "--out")
    with tqdm(total=1, desc=f"train {model}", unit="model", leave=False, disable=None,
              bar_format="{desc}: {elapsed}") as bar:  # no steps to count: the time it has taken
        summary = grasp.train_file(data, out, kind=model, seed=seed)
        bar.update()
    typer.echo(
        f"trained {summary.kind} on {summary.n_instances} instances of {data} "
        f"({', '.join(summary.classes)}); training-set accuracy {100 * summary.train_accuracy:.2f}%\nmodel: {summary.out}"
    )


@app.command()
def predict(
    model: Path = typer.Option(..., "--model", help="Model file written by `celltwin train`."),
    data: Optional[Path] = typer.Option(None, "--data", help="LP file whose instances to classify; default: in $CELLTWIN_UCI_DATA (a folder: in it) the UCI file of "
                                             "the model's problem (lp1.data for an LP1 model), or a twin-generated LP file."),
) -> None:
    """Print the predicted class of every instance of an LP file, and the accuracy."""
    from predictor import classifier_files as grasp  # deferred: torch
    typer.echo("\n".join(grasp.predict_file(model, data).lines()))


if _BEFORE_START is not None:  # imported: Ctrl-C is the caller's again
    signal.signal(signal.SIGINT, _BEFORE_START)
