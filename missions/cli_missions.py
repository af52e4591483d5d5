"""``celltwin missions ...``: the bundled mission library."""

from __future__ import annotations

import typer

from common.errors import ConfigError
from missions.files import BUNDLED, mission_path
from missions.runner import load_mission, mission_yaml

__all__ = ["missions_app"]

missions_app = typer.Typer(no_args_is_help=True, help="The bundled missions: list them, show one with its defaults.")


@missions_app.command("list")
def list_() -> None:
    """Every bundled mission, with its description."""
    paths = sorted(BUNDLED.glob("*.yaml"))
    width = max((len(p.stem) for p in paths), default=4)
    for path in paths:
        try:
            about = load_mission(path).description or "-"
        except ConfigError as exc:  # one broken file does not hide the others
            about = f"(invalid: {str(exc).splitlines()[0]})"
        typer.echo(f"{path.stem:<{width}}  {about}")


@missions_app.command()
def show(name: str = typer.Argument(..., help="A bundled mission's name, or a mission file.")) -> None:
    """A mission as it runs: the file with every default filled in (YAML)."""
    typer.echo(mission_yaml(load_mission(mission_path(name))), nl=False)
