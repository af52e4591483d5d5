"""Fixtures for every test directory."""

from __future__ import annotations

import sys
from typing import NamedTuple

import pytest


class Ran(NamedTuple):
    """What a command did: its exit status and what it printed (unpacks as a triple)."""

    returncode: int
    stdout: str
    stderr: str


@pytest.fixture()
def celltwin(capsys, monkeypatch):
    """Run the console script's ``main()`` in this process with the given arguments: its exit
    status and what it printed (:class:`Ran`). The same code as the script, its handling of user
    errors and of bugs included, without a new interpreter's start-up and imports (torch's alone
    takes seconds). What only a process of its own shows (signals, a kill, the entry point's
    wiring) is tested with a subprocess."""
    from missions.cli import main

    def run(*args, cwd=None) -> Ran:
        argv = ["celltwin", *map(str, args)]
        if cwd is not None:
            monkeypatch.chdir(cwd)
        monkeypatch.setattr(sys, "argv", argv)
        capsys.readouterr()
        try:
            main()
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        out, err = capsys.readouterr()
        return Ran(code, out, err)

    return run
