"""The service behind its local endpoint, served by `celltwin serve` in another process."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from common.streams import IR, WHEEL_CMD
from predictor.service import ServiceError
from predictor.service.endpoint import MAX_LINE, ServiceClient


@pytest.fixture
def served(tmp_path):
    sock = tmp_path / "service.sock"
    proc = subprocess.Popen([sys.executable, "-c", "from missions.cli import main; main()", "serve", "--socket", str(sock)],
                            stderr=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 30
    while not sock.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"celltwin serve did not start: {proc.stderr.read().decode()}")
        time.sleep(0.05)
    yield sock
    proc.terminate()
    proc.wait(timeout=10)


def test_the_contract_over_the_socket(served):
    with ServiceClient(path=served) as client:
        v = client.observe(IR.name, 0, [60.0] * 8)
        assert v.failed.shape == (8,) and not v.failed.any()
        v = client.observe(IR.name, 50_000_000, [float("nan"), 60, 60, 2000, 60, 60, 60, 60])
        assert v.failed[0] and v.failed[3] and np.isfinite(v.masked).all()
        client.plan(WHEEL_CMD.name, 0, [10.0, 10.0])
        v = client.observe(WHEEL_CMD.name, 0, [10.0, -50.0])
        assert v.failed.tolist() == [False, True] and v.masked.tolist() == [10.0, 10.0]
        client.learn(IR.name, 50_000_000, [True, False, False, True, False, False, False, False])
        assert client.report()[IR.name]["tp"] == 2
        assert client.take_events() == []
        # errors are replies, and the connection carries on
        with pytest.raises(ServiceError, match="unknown stream 'agv/sonar'"):
            client.observe("agv/sonar", 0, [1.0])
        with pytest.raises(ServiceError, match="agv/ir: expected shape"):
            client.observe(IR.name, 0, [1.0, 2.0])
        assert client.send_raw(b"{not json")["error"].startswith("message: not a JSON line")
        assert "unknown op 'fly'" in client.send_raw(b'{"op": "fly"}')["error"]
        assert "missing field 't_ns'" in client.send_raw(b'{"op": "observe", "stream": "agv/ir", "values": []}')["error"]
        assert "expected numbers or null" in client.send_raw(
            b'{"op": "observe", "stream": "agv/ir", "t_ns": 0, "values": ["x", 1, 1, 1, 1, 1, 1, 1]}')["error"]
        assert client.send_raw(b"[1, 2]")["error"].startswith("message: expected a JSON object")
        assert client.observe(IR.name, 100_000_000, [60.0] * 8).masked.shape == (8,)
        # an expected reading with one deviation per sensor: a cap on sensor 1 reads far from it
        client.expect(IR.name, 150_000_000, [60, 400, 60, 60, 60, 60, 60, 60], [0.5] * 8)
        v = client.observe(IR.name, 150_000_000, [60.0] * 8)
        assert v.failed.tolist() == [False, True] + [False] * 6 and v.masked[1] == 400
        assert "one std or 8" in client.send_raw(
            b'{"op": "expect", "stream": "agv/ir", "t_ns": 0, "values": [1, 1, 1, 1, 1, 1, 1, 1], "std": [1, 2]}')["error"]
    with ServiceClient(path=served) as client:  # an over-long line closes only its own connection
        assert "longer than" in client.send_raw(b"x" * (MAX_LINE + 10))["error"]
    with ServiceClient(path=served) as client:
        assert client.request({"op": "ping"})["ok"]


def test_a_path_or_port_it_cannot_serve_on_is_a_located_error_and_nothing_is_removed(tmp_path, celltwin):
    from predictor.service import PredictorService
    from predictor.service.endpoint import ServiceServer

    kept = tmp_path / "notes.txt"
    kept.write_text("not a socket")
    with pytest.raises(ServiceError, match="exists and is not a socket"):
        ServiceServer(PredictorService(), path=kept)
    done = celltwin("serve", "--socket", kept)  # (would serve, not return, had it taken the path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == f"error: {kept}: exists and is not a socket; give a new path (it is left as it is)"
    assert kept.read_text() == "not a socket"
    with pytest.raises(ServiceError, match="cannot serve on it: No such file or directory"):
        ServiceServer(PredictorService(), path=tmp_path / "missing" / "s.sock")
    live = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    live.bind(str(tmp_path / "live.sock"))
    live.listen()
    tcp = socket.socket()
    tcp.bind(("127.0.0.1", 0))
    tcp.listen()
    try:
        with pytest.raises(ServiceError, match="another server is listening on it"):
            ServiceServer(PredictorService(), path=tmp_path / "live.sock")
        with pytest.raises(ServiceError, match=f"127.0.0.1:{tcp.getsockname()[1]}: cannot serve on it"):
            ServiceServer(PredictorService(), port=tcp.getsockname()[1])
    finally:
        live.close()
        tcp.close()
    # the socket file a server left behind when it went away is reused
    server = ServiceServer(PredictorService(), path=tmp_path / "live.sock")
    server.server.server_close()
