"""The service behind its local endpoint, served by `celltwin serve` in another process: no line
a client sends harms the service, each connection has its own state, and many clients at once
are all served."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from common.streams import IR, WHEEL_CMD, WRENCH
from predictor.service import PredictorService, ServiceError, service_masker
from predictor.service.endpoint import MAX_LINE, ServiceClient, ServiceServer, Sessions

MS = 1_000_000
IR_NS = round(IR.period_ms * MS)


class Served:
    """A `celltwin serve --socket` process: its socket and what it printed."""

    def __init__(self, sock, err_path) -> None:
        self.sock, self.err_path = sock, err_path

    def stderr(self) -> str:
        return self.err_path.read_text()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """One server for the module's tests: each connection has its own session, so they do not
    see one another (named sessions get names of their own test)."""
    folder = tmp_path_factory.mktemp("served")
    sock, err_path = folder / "service.sock", folder / "stderr.txt"
    with open(err_path, "wb") as err:
        proc = subprocess.Popen([sys.executable, "-c", "from missions.cli import main; main()", "serve", "--socket", str(sock)],
                                stderr=err, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 30
    while not sock.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"celltwin serve did not start: {err_path.read_text()}")
        time.sleep(0.05)
    yield Served(sock, err_path)
    proc.terminate()  # SIGTERM: it stops serving and removes its socket file
    assert proc.wait(timeout=10) == 0
    assert not sock.exists()
    assert "Traceback" not in err_path.read_text()


@contextlib.contextmanager
def serving(tmp_path, service: PredictorService | None = None, **settings):
    """A ServiceServer in a thread of this process (for its settings, or a service of the test's own)."""
    server = ServiceServer(service_masker({}) if service is None else service, path=tmp_path / "s.sock", **settings)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        thread.join(timeout=10)
        assert not thread.is_alive()


def readings(n: int, seed: int) -> np.ndarray:
    """IR-like readings (n, 8): a floor per sensor, an obstacle passing, the device's noise, and a
    few NaN, infinite and out-of-range values."""
    rng = np.random.default_rng(seed)
    floor = rng.uniform(50, 80, 8)
    bump = 600 * np.exp(-0.5 * ((np.arange(n) - n / 2) / (n / 6)) ** 2)
    z = floor + np.outer(bump, rng.uniform(0, 1, 8))
    z = np.clip(np.round(z + rng.normal(0, 1, z.shape) * (3 + 0.02 * z)), 0, 1023)
    z[n // 3, 2], z[n // 2, 5], z[2 * n // 3, 0] = np.nan, np.inf, 5000.0
    return z


def as_json(values: np.ndarray) -> list:
    return [None if np.isnan(x) else float(x) for x in values]


def verdict_of(reply: dict) -> dict:
    assert reply["ok"], reply
    return reply["verdict"]


def in_process(z: np.ndarray, learn_every: int = 0) -> list[dict]:
    """The verdicts on ``z`` of a fresh service of this process, the one `celltwin serve` serves by
    default (the shipped warm start and grasp classifier), as the endpoint sends them."""
    service = service_masker({})
    out = []
    for i, row in enumerate(z):
        out.append(json.loads(json.dumps(service.observe(IR.name, i * IR_NS, row).as_dict())))
        if learn_every and i % learn_every == 0:
            service.learn(IR.name, i * IR_NS, row > 900)
    return out


def observe_line(t_ns: int, row: np.ndarray) -> bytes:
    return json.dumps({"op": "observe", "stream": IR.name, "t_ns": t_ns, "values": as_json(row)}).encode()


def test_the_contract_over_the_socket(served):
    with ServiceClient(path=served.sock) as client:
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
        with pytest.raises(ServiceError, match=r"agv/ir: field 'values': expected shape \(8,\), got \(2,\)"):
            client.observe(IR.name, 100_000_000, [1.0, 2.0])
        assert client.send_raw(b"{not json")["error"].startswith("message: not a JSON line")
        assert "unknown op 'fly'" in client.send_raw(b'{"op": "fly"}')["error"]
        assert "missing field 't_ns'" in client.send_raw(b'{"op": "observe", "stream": "agv/ir", "values": []}')["error"]
        assert "element 0 must be a number or null, got 'x'" in client.send_raw(
            b'{"op": "observe", "stream": "agv/ir", "t_ns": 100000000, "values": ["x", 1, 1, 1, 1, 1, 1, 1]}')["error"]
        assert client.send_raw(b"[1, 2]")["error"] == "message: expected a JSON object, got a list of 2"
        assert client.observe(IR.name, 100_000_000, [60.0] * 8).masked.shape == (8,)
        # an expected reading with one deviation per sensor: a cap on sensor 1 reads far from it
        client.expect(IR.name, 150_000_000, [60, 400, 60, 60, 60, 60, 60, 60], [0.5] * 8)
        v = client.observe(IR.name, 150_000_000, [60.0] * 8)
        assert v.failed.tolist() == [False, True] + [False] * 6 and v.masked[1] == 400
        assert "expected shape (8,), got (2,)" in client.send_raw(
            b'{"op": "expect", "stream": "agv/ir", "t_ns": 150000000, "values": [1, 1, 1, 1, 1, 1, 1, 1], "std": [1, 2]}')["error"]
        assert client.request({"op": "streams"})["streams"] == list(PredictorService().streams)
    with ServiceClient(path=served.sock) as client:  # an over-long line closes only its own connection
        assert "longer than" in client.send_raw(b"x" * (MAX_LINE + 10))["error"]
        assert not client.file.readline()  # closed
    with ServiceClient(path=served.sock) as client:
        assert client.request({"op": "ping"})["ok"]
        # a line of exactly the limit, its newline included, is read (and answered)
        assert "not a JSON line" in client.send_raw(b"x" * (MAX_LINE - 1))["error"]
        assert client.request({"op": "ping"})["ok"]


def test_a_line_nested_deeper_than_the_parser_goes_gets_an_error_reply_and_the_server_goes_on(served):
    with ServiceClient(path=served.sock) as client:
        assert client.send_raw(b"[" * 50_000)["error"] == "message: nested too deeply"
        assert client.send_raw(b'{"a": ' * 10_000)["error"] == "message: nested too deeply"
        deep = b'{"op": "observe", "stream": "agv/ir", "t_ns": 0, "values": ' + b"[" * 500 + b"]" * 500 + b"}"
        assert client.send_raw(deep)["error"] == "agv/ir: field 'values': expected shape (8,), got (1,)"
        assert client.request({"op": "ping"})["ok"]
    assert "Traceback" not in served.stderr()


@pytest.mark.parametrize("t_ns, error", [
    (-5, "field 't_ns' must lie in 0 .. 9223372036854775807 (int64 ns), got -5"),
    (99999999999999999999999999, "must lie in 0 .. 9223372036854775807 (int64 ns), got 99999999999999999999999999"),
    (2**63, "must lie in 0 .."),
    ("5", "field 't_ns' must be an integer (ns), got '5'"),
    (5.0, "must be an integer (ns), got 5.0"),
    (True, "must be an integer (ns), got true"),
    (None, "must be an integer (ns), got null"),
])
def test_t_ns_must_be_a_non_negative_int64(served, t_ns, error):
    with ServiceClient(path=served.sock) as client:
        for op, extra in (("observe", {"values": [60.0] * 8}), ("plan", {"values": [60.0] * 8}),
                          ("expect", {"values": [60.0] * 8, "std": 1.0}), ("learn", {"failed": [False] * 8})):
            reply = client.send_raw(json.dumps({"op": op, "stream": IR.name, "t_ns": t_ns, **extra}).encode())
            assert not reply["ok"] and error in reply["error"], (op, reply)
        assert client.report()[IR.name]["tp"] == 0
        assert client.observe(IR.name, 2**63 - 1, [60.0] * 8).t_ns == 2**63 - 1  # the last int64 is a time


def test_a_time_earlier_than_the_streams_last_is_an_error_naming_both_until_the_stream_is_reset(served):
    with ServiceClient(path=served.sock) as client:
        client.observe(IR.name, 500 * MS, [60.0] * 8)
        client.observe(IR.name, 500 * MS, [61.0] * 8)  # the same time again is not earlier
        for op, extra in (("observe", {"values": [60.0] * 8}), ("plan", {"values": [60.0] * 8}),
                          ("expect", {"values": [60.0] * 8, "std": 1.0}), ("learn", {"failed": [False] * 8})):
            reply = client.send_raw(json.dumps({"op": op, "stream": IR.name, "t_ns": 499 * MS, **extra}).encode())
            assert reply["error"].startswith("agv/ir: t_ns 499000000 is earlier than the stream's last observed time "
                                             "500000000"), (op, reply)
        client.observe(WHEEL_CMD.name, 0, [1.0, 1.0])  # each stream has its own clock
        client.reset(IR.name)
        assert client.observe(IR.name, 0, [60.0] * 8).t_ns == 0
        client.observe(WHEEL_CMD.name, 1000, [1.0, 1.0])
        with pytest.raises(ServiceError, match="t_ns 0 is earlier than the stream's last observed time 1000"):
            client.observe(WHEEL_CMD.name, 0, [1.0, 1.0])
        client.reset()  # every stream
        assert client.observe(WHEEL_CMD.name, 0, [1.0, 1.0]).t_ns == 0
        with pytest.raises(ServiceError, match="unknown stream 'agv/sonar'"):
            client.reset("agv/sonar")


BAD_LINES = [
    b"\xff\xfe\x00garbage",
    b"{",
    b"[]",
    b"null",
    b"",
    b'"a string"',
    b"1" * 5000,  # an integer of more digits than Python converts
    b'{"op": "fly"}',
    b'{"op": 7}',
    b'{"stream": "agv/ir"}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": "10", "values": [1, 1, 1, 1, 1, 1, 1, 1]}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": 99999999999999999999999999, "values": [1, 1, 1, 1, 1, 1, 1, 1]}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": -5, "values": [1, 1, 1, 1, 1, 1, 1, 1]}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": 0, "values": [1, 1, 1, 1, 1, 1, 1, 1]}',  # earlier than the last
    b'{"op": "observe", "stream": "agv/ir", "t_ns": 1e30, "values": [1, 1, 1, 1, 1, 1, 1, 1]}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": T, "values": [1, 1, 1, 1, 1, 1, 1]}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": T, "values": [1, 1, 1, true, 1, 1, 1, 1]}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": T, "values": [1, 1, 1, [1], 1, 1, 1, 1]}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": T, "values": {"0": 1}}',
    b'{"op": "observe", "stream": "agv/ir", "t_ns": T, "values": [1, 1, 1, 1, 1, 1, 1, 1], "speed": 1}',
    b'{"op": "observe", "stream": ["agv/ir"], "t_ns": T, "values": [1, 1, 1, 1, 1, 1, 1, 1]}',
    b'{"op": "observe", "stream": "agv/sonar", "t_ns": T, "values": [1]}',
    b'{"op": "learn", "stream": "agv/ir", "t_ns": T, "failed": [0, 1, 0, 0, 0, 0, 0, 0]}',
    b'{"op": "learn", "stream": "agv/ir", "t_ns": T, "failed": [true]}',
    b'{"op": "expect", "stream": "agv/ir", "t_ns": T, "values": [60, 60, 60, 60, 60, 60, 60, 60], "std": -1}',
    b'{"op": "expect", "stream": "agv/ir", "t_ns": T, "values": [60, 60, 60, 60, 60, 60, 60, NaN], "std": 1}',
    b'{"op": "expect", "stream": "agv/ir", "t_ns": T, "values": [60, 60, 60, 60, 60, 60, 60, 60], "std": "1"}',
    b'{"op": "plan", "stream": "agv/wheel_cmd", "t_ns": T, "values": [10]}',
    b'{"op": "reset", "stream": 5}',
    b'{"op": "session", "name": ""}',
    b'{"op": "session", "name": "' + b"x" * 100 + b'"}',
    b"[" * 50_000,
    b'{"op": "observe", "stream": "agv/ir", "t_ns": T, "values": [' + b"0, " * 21_000 + b"0]}",
]


def test_no_bad_line_changes_the_state(served):
    """The verdicts of one connection whose good lines each follow every bad line are those of a
    connection with the good lines alone (and of a service in this process)."""
    z = readings(60, seed=1)
    expected = in_process(z, learn_every=7)
    with ServiceClient(path=served.sock) as alone, ServiceClient(path=served.sock) as pestered:
        for i, row in enumerate(z):
            t = i * IR_NS
            good = observe_line(t, row)
            assert verdict_of(alone.send_raw(good)) == expected[i]
            for bad in BAD_LINES:
                bad = bad.replace(b'"t_ns": T', f'"t_ns": {t}'.encode())
                if i <= 1 and b'"t_ns": 0,' in bad:
                    continue  # not earlier than the last yet
                reply = pestered.send_raw(bad)
                assert reply["ok"] is False and reply["error"], (bad[:80], reply)
            assert verdict_of(pestered.send_raw(good)) == expected[i]
            if i % 7 == 0:
                for client in (alone, pestered):
                    client.learn(IR.name, t, (row > 900).tolist())
        assert alone.report() == pestered.report()
    assert "Traceback" not in served.stderr()


def test_nan_infinities_and_numbers_beyond_a_float_are_flagged_and_masked(served):
    with ServiceClient(path=served.sock) as client:
        line = b'{"op": "observe", "stream": "agv/ir", "t_ns": 0, "values": [NaN, Infinity, -Infinity, 1e400, ' \
               b'-1e400, ' + b"9" * 400 + b", null, 60]}"
        v = verdict_of(client.send_raw(line))
        assert v["failed"] == [True] * 7 + [False]
        assert all(0 <= x <= 1023 for x in v["masked"]) and v["masked"][7] == 60


def test_two_connections_interleaving_readings_get_the_verdicts_each_would_get_alone(served):
    a, b = readings(80, seed=2), readings(80, seed=3)
    alone_a, alone_b = in_process(a, learn_every=5), in_process(b, learn_every=5)
    with ServiceClient(path=served.sock) as ca, ServiceClient(path=served.sock) as cb:
        for i in range(80):
            t = i * IR_NS
            assert verdict_of(ca.send_raw(observe_line(t, a[i]))) == alone_a[i]
            assert verdict_of(cb.send_raw(observe_line(t, b[i]))) == alone_b[i]
            if i % 5 == 0:
                ca.learn(IR.name, t, (a[i] > 900).tolist())
                cb.learn(IR.name, t, (b[i] > 900).tolist())
        assert ca.report()[IR.name] != cb.report()[IR.name]  # (a's and b's own tallies)
        assert ca.report()[IR.name]["tp"] + ca.report()[IR.name]["fn"] == sum((a[i] > 900).sum() for i in range(0, 80, 5))


def test_a_named_session_is_shared_by_two_connections_and_outlives_them(served):
    z = readings(40, seed=4)
    expected = in_process(z)
    first = ServiceClient(path=served.sock)
    assert first.session("shared-test") == {"session": "shared-test", "created": True, "clients": 1}
    with ServiceClient(path=served.sock, session="shared-test") as second:
        for i, row in enumerate(z[:20]):  # the two take turns on one state, and one clock
            client = first if i % 2 else second
            assert verdict_of(client.send_raw(observe_line(i * IR_NS, row))) == expected[i]
        with pytest.raises(ServiceError, match="earlier than the stream's last observed time"):
            first.observe(IR.name, 0, z[0])
        assert first.session("shared-test")["clients"] == 2  # joining again changes nothing
    first.close()
    with ServiceClient(path=served.sock) as again:  # a controller reconnects to its state
        assert again.session("shared-test") == {"session": "shared-test", "created": False, "clients": 1}
        for i, row in enumerate(z[20:], start=20):
            assert verdict_of(again.send_raw(observe_line(i * IR_NS, row))) == expected[i]
    with ServiceClient(path=served.sock) as other:  # the connection's own session knows nothing of it
        assert verdict_of(other.send_raw(observe_line(0, z[0]))) == expected[0]


def test_sixty_four_clients_connecting_at_once_are_all_served(served):
    clients = []
    try:
        for _ in range(64):  # every connect made before any request: the server has not accepted them yet
            clients.append(ServiceClient(path=served.sock, timeout=30))
        for i, client in enumerate(clients):
            client.file.write(observe_line(0, np.full(8, 60.0 + i)) + b"\n")
            client.file.flush()
        for i, client in enumerate(clients):
            reply = json.loads(client.file.readline())
            assert reply["ok"] and reply["verdict"]["masked"] == [60.0 + i] * 8
    finally:
        for client in clients:
            client.close()


class Faulty(PredictorService):
    """A service with a bug: observing 666 raises."""

    def observe(self, stream, t_ns, values):
        if np.asarray(values)[0] == 666:
            raise RuntimeError("a bug\nacross lines")
        return super().observe(stream, t_ns, values)


def test_an_exception_inside_the_service_is_an_error_reply_and_one_logged_line(tmp_path, caplog):
    with serving(tmp_path, Faulty()) as server, ServiceClient(path=server.address) as client:
        with caplog.at_level(logging.ERROR, logger="predictor.service.endpoint"):
            reply = client.send_raw(observe_line(0, np.full(8, 666.0)))
        assert reply == {"ok": False, "error": "internal error: RuntimeError: a bug across lines"}
        assert [r.getMessage() for r in caplog.records] == [
            "celltwin serve: internal error in 'observe': RuntimeError: a bug across lines"]
        assert client.observe(IR.name, 0, [60.0] * 8).t_ns == 0


def test_sessions_are_bounded_and_named_ones_expire_when_unheld(tmp_path):
    now = [0.0]
    sessions = Sessions(PredictorService(), max_sessions=2, idle_timeout=10.0, clock=lambda: now[0])
    a = sessions.new_private()
    named, created = sessions.join("cell-1")
    assert created and len(sessions) == 2
    with pytest.raises(ServiceError, match="all 2 sessions are in use"):
        sessions.new_private()
    sessions.leave(named)
    now[0] = 5.0
    assert sessions.expire() == [] and sessions.join("cell-1") == (named, False)
    sessions.leave(named)
    now[0] = 16.0
    assert sessions.new_private() is not a  # the unheld named session expired to make room
    assert "cell-1" not in sessions.named and len(sessions) == 2
    assert a.service is not sessions.template and a.service.streams == sessions.template.streams


def test_a_silent_connection_is_closed_and_a_full_server_says_so(tmp_path):
    with serving(tmp_path, max_sessions=1, idle_timeout=0.3) as server:
        with ServiceClient(path=server.address) as one, ServiceClient(path=server.address) as two:
            assert one.observe(IR.name, 0, [60.0] * 8).t_ns == 0
            assert "all 1 sessions are in use" in two.send_raw(observe_line(0, np.full(8, 60.0)))["error"]
            assert two.request({"op": "ping"})["ok"]  # a request without state needs no session
            time.sleep(0.8)
            assert not one.file.readline() and not two.file.readline()  # both closed, silent too long
        with ServiceClient(path=server.address) as three:  # the closed connection's session is gone
            assert three.observe(IR.name, 0, [60.0] * 8).t_ns == 0


def test_a_client_that_pipelines_many_lines_gets_every_reply_in_order(served):
    with socket.socket(socket.AF_UNIX) as sock:
        sock.connect(str(served.sock))
        sock.settimeout(30)
        lines = b"".join(observe_line(i * IR_NS, np.full(8, 60.0 + i % 50)) + b"\n" for i in range(500))
        sender = threading.Thread(target=sock.sendall, args=(lines + b'{"op": "ping"}',))  # the last line without \n
        sender.start()
        got = b""
        while got.count(b"\n") < 500:
            got += sock.recv(1 << 16)
        sender.join()
        sock.shutdown(socket.SHUT_WR)
        while True:
            more = sock.recv(1 << 16)
            if not more:
                break
            got += more
    replies = [json.loads(r) for r in got.splitlines()]
    assert [r["verdict"]["t_ns"] for r in replies[:500]] == [i * IR_NS for i in range(500)]
    assert replies[500] == {"ok": True}


def test_a_path_or_port_it_cannot_serve_on_is_a_located_error_and_nothing_is_removed(tmp_path, celltwin):
    kept = tmp_path / "notes.txt"
    kept.write_text("not a socket")
    with pytest.raises(ServiceError, match="exists and is not a socket"):
        ServiceServer(PredictorService(), path=kept)
    done = celltwin("serve", "--socket", kept)  # (would serve, not return, had it taken the path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip() == f"error: --socket {kept}: exists and is not a socket; give a new path (it is left as it is)"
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
    server.close()
    assert not (tmp_path / "live.sock").exists()


def test_tcp_on_the_loopback(tmp_path):
    server = ServiceServer(PredictorService(), port=0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        assert server.address[0] == "127.0.0.1"
        with ServiceClient(port=server.address[1]) as client:
            assert client.observe(IR.name, 0, [60.0] * 8).t_ns == 0
    finally:
        server.shutdown()
        thread.join(timeout=10)


def test_the_arms_phase_reaches_the_service_and_a_bad_one_changes_nothing(tmp_path):
    """``{"op": "phase"}`` is the Twin's ``plan`` on ``arm/phase``: the next wrench window is
    classified for the phase's problems; a phase the service cannot read is an error naming it,
    and the window that follows is still LP1's."""
    from tests.predictor.test_service_lp_problems import PERIOD, REST, _service

    def push(client, t):  # rest, a push that stays, rest again: one window
        for k in [0] * 5 + list(range(1, 16)) + [0] * 12:
            client.observe(WRENCH.name, t, REST + [0.0, 0.0, -40.0 * k, 0.0, 0.0, 0.0])
            t += PERIOD
        return t

    service, _ = _service()
    with serving(tmp_path, service) as server, ServiceClient(path=server.address) as client:
        with pytest.raises(ServiceError, match=r"^arm/phase: phase 'lunch' is not one of approach"):
            client.phase(0, "lunch")
        with pytest.raises(ServiceError, match=r"^arm/phase: problems: 7 is not one of"):
            client.phase(0, "transfer", [2, 7])
        t = push(client, 0)
        assert client.phase(t, "transfer") == ("transfer", [2, 3, 5])
        push(client, t)
        lp1, transfer = (e.data for e in client.take_events())
    assert (lp1["phase"], [v["problem"] for v in lp1["verdicts"]]) == (None, [1])
    assert (transfer["phase"], [v["problem"] for v in transfer["verdicts"]]) == ("transfer", [2, 3, 5])
