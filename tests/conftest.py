"""Fixtures for every test directory."""

from __future__ import annotations

import sys
from typing import Any, Mapping, NamedTuple

import numpy as np
import pytest

from logs.mesh_cache import CACHE_ENV
from predictor.maskers import PassThrough


@pytest.fixture(autouse=True, scope="session")
def _mesh_cache_of_the_session(tmp_path_factory):
    """Meshes converted for the tests' logs are kept in a folder of the session's own, not in
    the user's cache (:mod:`logs.mesh_cache`)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv(CACHE_ENV, str(tmp_path_factory.mktemp("mesh_cache")))
        yield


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


class RecordingSink:
    """A sink that keeps what a run sends it, as the MCAP sink receives it: every value
    ``(topic, t_ns, copy of the value)``, every event, the run it was opened with, how it was
    closed, and its lifecycle calls in order (``("open", mission)``, ``("close", status)``)."""

    def __init__(self) -> None:
        self.values: list[tuple[str, int, np.ndarray]] = []
        self.events: list = []
        self.calls: list[tuple[str, str]] = []
        self.run = None
        self.status: str | None = None

    def open(self, run) -> None:
        self.run = run
        self.calls.append(("open", run.mission))

    def write(self, topic: str, t_ns: int, value) -> None:
        self.values.append((topic, t_ns, np.array(value, copy=True)))

    def event(self, event) -> None:
        self.events.append(event)

    def close(self, status: str) -> None:
        self.status = status
        self.calls.append(("close", status))


class RecordingMasker:
    """A masker that records, in order, what the Twin (or a replay) hands it, and masks through
    ``inner`` (a pass-through when None): ``("mask" | "plan" | "expect", stream, t_ns)`` and
    ``("feedback", topic, t_ns, failed flags as a list, or the truth as a dict)``."""

    def __init__(self, inner=None) -> None:
        self.inner = inner if inner is not None else PassThrough()
        self.calls: list[tuple] = []

    def mask(self, stream: str, t_ns: int, value: np.ndarray):
        self.calls.append(("mask", stream, t_ns))
        return self.inner.mask(stream, t_ns, value)

    def take_events(self):
        return self.inner.take_events()

    def plan(self, stream: str, t_ns: int, desired: np.ndarray) -> None:
        self.calls.append(("plan", stream, t_ns))

    def expect(self, stream: str, t_ns: int, expected: np.ndarray, std: np.ndarray) -> None:
        self.calls.append(("expect", stream, t_ns))

    def feedback(self, topic: str, t_ns: int, truth: Mapping[str, Any]) -> None:
        self.calls.append(("feedback", topic, t_ns, truth["failed"].tolist() if "failed" in truth else dict(truth)))


@pytest.fixture(scope="session")
def recording_sink() -> type[RecordingSink]:
    """The recording sink (:class:`RecordingSink`): call it for a fresh one."""
    return RecordingSink


@pytest.fixture(scope="session")
def recording_masker() -> type[RecordingMasker]:
    """The recording masker (:class:`RecordingMasker`): call it, with the masker to mask through
    or none, for a fresh one."""
    return RecordingMasker
