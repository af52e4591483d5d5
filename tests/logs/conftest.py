"""A small logged run, written once for the log tests, and helpers to read logs plainly."""

import hashlib
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader

from missions.runner import run_mission
from missions.schema import Mission

CELLTWIN = [sys.executable, "-c", "from missions.cli import main; main()"]

SMALL = {
    "name": "small",
    "seed": 5,
    "max_duration_s": 2.5,
    "arm": {"parts": ["block1"], "robot": {"ft": {"period_ms": 20.833333}}},
    "agv": {"sequence": "m_shaped"},
    "faults": [{"fault": "bias", "stream": "agv/ir", "indices": [2], "start_s": 0.5, "end_s": 1.5,
                "params": {"offset": 300}}],
}


class SmallRun:
    def __init__(self, path, summary, recording, mission):
        self.path, self.summary, self.recording, self.mission = path, summary, recording, mission


@pytest.fixture(scope="session")
def small_run(tmp_path_factory, recording_sink) -> SmallRun:
    path = tmp_path_factory.mktemp("logs") / "small.mcap"
    mission = Mission.model_validate({**SMALL, "log": {"sink": "mcap", "path": str(path)}})
    recording = recording_sink()
    summary = run_mission(mission, sink=recording)
    return SmallRun(path, summary, recording, mission)


def stream_hash(path: Path, until_ns: int | None = None) -> tuple[str, int]:
    """(SHA-256 over topic, log time and payload of every message, in file order; messages),
    read with mcap's plain reader; only messages up to ``until_ns`` when given."""
    h = hashlib.sha256()
    n = 0
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if until_ns is not None and message.log_time > until_ns:
                continue
            h.update(channel.topic.encode() + b"\0")
            h.update(message.log_time.to_bytes(8, "little"))
            h.update(message.data)
            n += 1
    return h.hexdigest(), n
