"""The ``celltwin`` command line.

Every command turns a user's mistake (a malformed mission, dataset, model or log) into a
one-paragraph message naming where it is, and exit status 2; never a bare traceback.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Optional

import typer

from cell.errors import UserError
from predictor.datasets import DatasetError

__all__ = ["app", "main"]

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="celltwin: a digital twin of a manufacturing cell.",
)

USER_ERRORS: tuple[type[Exception], ...] = (UserError, DatasetError)
"""Exception types whose message is for the user; extended by the packages that define more."""


@app.callback()
def _root() -> None:
    """celltwin: a digital twin of a manufacturing cell."""


def main() -> None:
    """Console-script entry point."""
    try:
        app()
    except USER_ERRORS as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)


@app.command()
def run(
    mission: Optional[Path] = typer.Argument(None, help="Mission file (YAML); the bundled default when omitted."),
    seed: Optional[int] = typer.Option(None, help="Override the mission's seed."),
    gui: bool = typer.Option(False, "--gui", help="Open the pybullet GUI instead of running headless."),
) -> None:
    """Run a mission in the twin and print a summary."""
    raise UserError("the mission runner is not built yet")
