"""``celltwin missions ...``: the bundled mission library."""

from __future__ import annotations

import typer
import yaml

from common.errors import ConfigError
from missions.cli_logs import with_log
from missions.files import BUNDLED, RUN_DEFAULT, mission_path
from missions.runner import load_mission
from missions.schema import Mission

__all__ = ["missions_app"]

missions_app = typer.Typer(no_args_is_help=True, rich_markup_mode=None, help="The bundled missions: list them, show one with its defaults.")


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
        mark = "*" if path.stem == RUN_DEFAULT else " "
        typer.echo(f"{mark} {path.stem:<{width}}  {about}")
    typer.echo("* the default: what `celltwin run` runs when given no mission")


@missions_app.command()
def show(name: str = typer.Argument(..., help="A bundled mission's name, or a mission file.")) -> None:
    """A mission as it runs: the file with every default filled in (YAML), its log the one
    `celltwin run` writes (runs/<mission>-<seed>.mcap unless the file names one)."""
    typer.echo(show_yaml(with_log(load_mission(mission_path(name)), None, False)), nl=False)


class _InlineLists(yaml.SafeDumper):
    """YAML with every list of plain values on one line (``xy: [-0.2, -1.2]``), as the bundled
    files write them; lists of mappings stay one item a line."""


def _represent_list(dumper: yaml.SafeDumper, data: list):
    inline = all(not isinstance(v, (dict, list)) for v in data) or all(
        isinstance(v, list) and all(not isinstance(x, (dict, list)) for x in v) for v in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=inline)


_InlineLists.add_representer(list, _represent_list)


def show_yaml(mission: Mission) -> str:
    """The mission with every default filled in, as YAML with numeric lists inline; it loads back
    to the same mission."""
    return yaml.dump(mission.model_dump(mode="json"), Dumper=_InlineLists, sort_keys=False, width=10**6)
