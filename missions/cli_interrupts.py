"""Ctrl-C in a command of ``celltwin`` that does not report it itself: one line, not typer's
silent exit status 130 (``run``, ``sweep`` and ``serve`` say what they left behind themselves)."""

from __future__ import annotations

import sys

import typer

__all__ = ["Commands", "Interrupted"]


class Interrupted(Exception):
    """Ctrl-C in a command that does not report it itself: what :func:`missions.cli.main` tells the user."""


class Commands(typer.core.TyperGroup):
    """The root group of commands: Ctrl-C in a command that does not report it itself comes out
    as :class:`Interrupted` (typer would turn it into exit status 130 without a word)."""

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except KeyboardInterrupt:
            sys.unraisablehook = _after_interrupt
            words = " ".join([ctx.info_name or "celltwin", *_command_words(self, sys.argv[1:])])
            raise Interrupted(f"interrupted (Ctrl-C): `{words}` stopped before it finished") from None


def _after_interrupt(report) -> None:
    """Python's report of an error in a finaliser, after Ctrl-C stopped the command: an object the
    interrupt left half-built (a pybullet client stopped in its ``__init__`` fails in its
    ``__del__``), not a word for the user, who is told of the interrupt."""


def _command_words(group, args: list[str]) -> list[str]:
    """The words of ``args`` that name a command of ``group`` and its sub-groups
    (``dataset wheel`` of ``dataset wheel --episodes 40``)."""
    words, commands = [], getattr(group, "commands", None)
    for arg in args:
        if not commands or arg not in commands:
            break
        words.append(arg)
        commands = getattr(commands[arg], "commands", None)
    return words
