"""User-facing errors and the formatting of configuration errors.

Anything a user can get wrong (a mission file, a dataset, a model file, a log) raises a
:class:`UserError` subclass with a message that says where; the CLI prints it and exits 2.
"""

from __future__ import annotations

import re

from pydantic import ValidationError

__all__ = ["ConfigError", "UserError", "format_validation_error"]


class UserError(Exception):
    """A problem with the user's input; the message is shown as it is, without a traceback."""


class ConfigError(UserError, ValueError):
    """A configuration that is malformed or does not fit the world it is used in."""


_KEY_FIRST = re.compile(r"([A-Za-z_]\w*(?:\.\w+)*): (.+)", re.DOTALL)
"""A check's message that names the key it is about first: ``indices: [9] outside 0..7``."""


def format_validation_error(exc: ValidationError, source: str = "config", prefix: str = "") -> str:
    """One line per problem, each naming the dotted key path: ``source: arm.ft.period_ms: ...``
    (no ``source: `` where ``source`` is empty); ``prefix``: the key path of the validated model
    inside a larger one (``predictor.params``)."""
    lines = []
    for err in exc.errors():
        parts = [str(part) for part in err["loc"]]
        key = ".".join([prefix, *parts] if prefix else parts)
        message = err["msg"].removeprefix("Value error, ")
        if err["type"] == "extra_forbidden":
            message = "unknown key"
        named = _KEY_FIRST.match(message) if err["type"] == "value_error" else None
        if named:  # a model's own check that names its key first (``indices: [9] outside ...``): one path
            if not key.endswith(named[1]):
                key = ".".join(filter(None, [key, named[1]]))
            message = named[2]
        value = err.get("input")
        shown = "" if err["type"] in ("missing", "extra_forbidden") or isinstance(value, dict) else f" (got {value!r})"
        line = f"{key}: {message}{shown}" if key else message
        lines.append(f"{source}: {line}" if source else line)
    return "\n".join(lines)
