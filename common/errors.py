"""User-facing errors and the formatting of configuration errors.

Anything a user can get wrong (a mission file, a dataset, a model file, a log) raises a
:class:`UserError` subclass with a message that says where; the CLI prints it and exits 2.
"""

from __future__ import annotations

from pydantic import ValidationError

__all__ = ["ConfigError", "UserError", "format_validation_error"]


class UserError(Exception):
    """A problem with the user's input; the message is shown as it is, without a traceback."""


class ConfigError(UserError, ValueError):
    """A configuration that is malformed or does not fit the world it is used in."""


def format_validation_error(exc: ValidationError, source: str = "config") -> str:
    """One line per problem, each naming the dotted key path: ``source: arm.ft.period_ms: ...``."""
    lines = []
    for err in exc.errors():
        key = ".".join(str(part) for part in err["loc"])
        message = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            message = "unknown key"
        value = err.get("input")
        shown = "" if err["type"] in ("missing", "extra_forbidden") or isinstance(value, dict) else f" (got {value!r})"
        lines.append(f"{source}: {key}: {message}{shown}" if key else f"{source}: {message}")
    return "\n".join(lines)
