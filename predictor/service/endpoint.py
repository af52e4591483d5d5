"""The service behind a local endpoint: the same contract for a controller in another process.

Transport: a Unix socket (a path) or TCP on 127.0.0.1 only (never another interface). Messages
are JSON lines (UTF-8, one object per line, at most :data:`MAX_LINE` bytes); every request gets
exactly one reply line, in order. Numbers may be ``NaN``, ``Infinity`` and ``-Infinity`` (as
Python's ``json`` writes them) or ``null`` for a missing value; replies carry finite numbers
only, except in the echo of a request's own values.

Requests (``op`` and its fields)::

    {"op": "observe", "stream": "agv/ir", "t_ns": 50000000, "values": [60, 61, ...]}
    {"op": "plan",    "stream": "agv/wheel_cmd", "t_ns": 0, "values": [10.0, 10.0]}
    {"op": "expect",  "stream": "agv/ir", "t_ns": 50000000, "values": [...], "std": 5.0}  # or one std per value
    {"op": "learn",   "stream": "agv/ir", "t_ns": 50000000, "failed": [false, true, ...]}
    {"op": "events"}       # grasp verdicts since the last call
    {"op": "report"}       # prequential figures
    {"op": "streams"}      # registered streams
    {"op": "ping"}

Replies: ``{"ok": true, ...}`` — ``"verdict": {stream, t_ns, failed, masked, expected, score}``
for observe, ``"events": [{topic, t_ns, kind, source, data}]``, ``"report"``, ``"streams"`` —
or ``{"ok": false, "error": "..."}`` for a malformed message, an unknown op or stream, a value
of the wrong shape, or a full queue (``busy``). An error never closes the connection, except a
line longer than :data:`MAX_LINE` (the rest of the stream cannot be framed; the reply says so).

One worker thread owns the service; connections put their requests on one bounded queue
(``queue_size``) and wait for the reply, so the service sees one call at a time.
"""

from __future__ import annotations

import json
import os
import queue
import socket
import socketserver
import stat
import threading
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from common.events import Event
from predictor.service.core import PredictorService
from predictor.service.verdict import ServiceError, Verdict

__all__ = ["MAX_LINE", "ServiceClient", "ServiceServer"]

MAX_LINE = 1 << 16
"""Longest request line (bytes, with its newline)."""


def _clear_stale_socket(path: Path) -> None:
    """Make room for a Unix socket at ``path``: remove a socket file that no server listens on any
    more (one killed before it could remove it); refuse any other file and a live server's socket."""
    try:
        mode = path.lstat().st_mode
    except FileNotFoundError:
        return
    except OSError as exc:
        raise ServiceError(f"{path}: cannot serve on it: {exc.strerror}") from None
    if not stat.S_ISSOCK(mode):
        raise ServiceError(f"{path}: exists and is not a socket; give a new path (it is left as it is)")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        probe.connect(str(path))
    except ConnectionRefusedError:
        path.unlink()  # nobody listens: a stale socket file
        return
    except OSError as exc:
        raise ServiceError(f"{path}: cannot serve on it: {exc.strerror}") from None
    finally:
        probe.close()
    raise ServiceError(f"{path}: another server is listening on it")


def _floats(values: Any, what: str) -> np.ndarray:
    if not isinstance(values, list):
        raise ServiceError(f"{what}: expected a list of numbers, got {type(values).__name__}")
    out = []
    for v in values:
        if v is None:
            out.append(np.nan)
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append(float(v))
        else:
            raise ServiceError(f"{what}: expected numbers or null, got {v!r}")
    return np.array(out, dtype=float)


def _field(msg: dict, key: str, kind: type | tuple[type, ...]):
    if key not in msg:
        raise ServiceError(f"message: missing field {key!r}")
    value = msg[key]
    if not isinstance(value, kind) or isinstance(value, bool):
        raise ServiceError(f"message: field {key!r} must be {getattr(kind, '__name__', kind)}, got {value!r}")
    return value


class _Handler:
    """Turns one request object into one reply object, on the worker thread."""

    def __init__(self, service: PredictorService) -> None:
        self.service = service

    def __call__(self, msg: Any) -> dict:
        try:
            if not isinstance(msg, dict):
                raise ServiceError(f"message: expected a JSON object, got {type(msg).__name__}")
            op = msg.get("op")
            s = self.service
            if op == "observe":
                stream, t_ns = _field(msg, "stream", str), _field(msg, "t_ns", int)
                return {"ok": True, "verdict": s.observe(stream, t_ns, _floats(msg.get("values"), "values")).as_dict()}
            if op == "plan":
                s.plan(_field(msg, "stream", str), _field(msg, "t_ns", int), _floats(msg.get("values"), "values"))
                return {"ok": True}
            if op == "expect":
                std = msg.get("std", 0.0)
                if isinstance(std, list):
                    std = _floats(std, "std")
                elif not isinstance(std, (int, float)) or isinstance(std, bool):
                    raise ServiceError(f"message: field 'std' must be a number or a list of numbers, got {std!r}")
                s.expect(_field(msg, "stream", str), _field(msg, "t_ns", int), _floats(msg.get("values"), "values"), std)
                return {"ok": True}
            if op == "learn":
                failed = msg.get("failed")
                if not isinstance(failed, list) or not all(isinstance(f, bool) for f in failed):
                    raise ServiceError("message: field 'failed' must be a list of booleans")
                s.learn(_field(msg, "stream", str), _field(msg, "t_ns", int), np.array(failed, dtype=bool))
                return {"ok": True}
            if op == "events":
                return {"ok": True, "events": [{"topic": e.topic, **e.as_dict()} for e in s.take_events()]}
            if op == "report":
                return {"ok": True, "report": s.report()}
            if op == "streams":
                return {"ok": True, "streams": list(s.streams)}
            if op == "ping":
                return {"ok": True}
            raise ServiceError(f"message: unknown op {op!r} (ops: observe, plan, expect, learn, events, report, streams, ping)")
        except ServiceError as exc:
            return {"ok": False, "error": str(exc)}


class ServiceServer:
    """Serves ``service`` on a Unix socket (``path``) or on 127.0.0.1:``port`` (0: any free port).

    Args:
        service: the service to serve (one worker thread calls it).
        path: Unix socket path; or
        port: TCP port on 127.0.0.1.
        queue_size: requests waiting for the worker at most; beyond, a ``busy`` error reply.

    A path where a socket file was left behind by a server that is gone is reused; any other
    file there, a live server's socket, a missing folder or a port in use is a ServiceError.
    """

    def __init__(self, service: PredictorService, path: str | os.PathLike | None = None, port: int | None = None,
                 queue_size: int = 64) -> None:
        if (path is None) == (port is None):
            raise ValueError("give exactly one of path (a Unix socket) and port (TCP on 127.0.0.1)")
        self.handler = _Handler(service)
        self.requests: queue.Queue = queue.Queue(maxsize=queue_size)
        self._worker = threading.Thread(target=self._work, name="service-worker", daemon=True)
        server = self

        class Connection(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                while True:
                    line = self.rfile.readline(MAX_LINE + 1)
                    if not line:
                        return
                    if len(line) > MAX_LINE:
                        self._send({"ok": False, "error": f"message: longer than {MAX_LINE} bytes; closing"})
                        return
                    reply = server._submit(line)
                    self._send(reply)

            def _send(self, reply: dict) -> None:
                self.wfile.write(json.dumps(reply, allow_nan=True).encode() + b"\n")
                self.wfile.flush()

        if path is not None:
            self.address: Any = str(path)
            _clear_stale_socket(Path(self.address))

            class Server(socketserver.ThreadingMixIn, socketserver.UnixStreamServer):
                daemon_threads = True

            where, make = self.address, lambda: Server(self.address, Connection)
        else:
            class TCPServer(socketserver.ThreadingMixIn, socketserver.TCPServer):
                daemon_threads = True
                allow_reuse_address = True

            where, make = f"127.0.0.1:{port}", lambda: TCPServer(("127.0.0.1", port), Connection)
        try:
            self.server = make()
        except OSError as exc:  # a missing folder, no permission, a port in use
            raise ServiceError(f"{where}: cannot serve on it: {exc.strerror or exc}") from None
        if port is not None:
            self.address = self.server.server_address

    def _submit(self, line: bytes) -> dict:
        try:
            msg = json.loads(line)
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            return {"ok": False, "error": f"message: not a JSON line ({exc})"}
        slot: dict = {"done": threading.Event()}
        try:
            self.requests.put((msg, slot), timeout=1.0)
        except queue.Full:
            return {"ok": False, "error": f"busy: {self.requests.maxsize} requests queued; retry"}
        slot["done"].wait()
        return slot["reply"]

    def _work(self) -> None:
        while True:
            item = self.requests.get()
            if item is None:
                return
            msg, slot = item
            try:
                slot["reply"] = self.handler(msg)
            except Exception as exc:  # a bug in the service must not take the endpoint down
                slot["reply"] = {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
            slot["done"].set()

    def serve_forever(self) -> None:
        """Serve until :meth:`shutdown` (from another thread) or Ctrl-C."""
        self._worker.start()
        try:
            self.server.serve_forever(poll_interval=0.2)
        finally:
            self.requests.put(None)
            self.server.server_close()
            if isinstance(self.address, str) and Path(self.address).exists():
                Path(self.address).unlink()

    def shutdown(self) -> None:
        self.server.shutdown()


class ServiceClient:
    """A connection to a served service, with the service's own methods.

    Args:
        path: the server's Unix socket; or
        port: its TCP port on 127.0.0.1.
        timeout: seconds to wait for a reply.
    """

    def __init__(self, path: str | os.PathLike | None = None, port: int | None = None, timeout: float = 10.0) -> None:
        if (path is None) == (port is None):
            raise ValueError("give exactly one of path and port")
        if path is not None:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self.sock.settimeout(timeout)
            self.sock.connect(str(path))
        else:
            self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        self.file = self.sock.makefile("rwb")

    def request(self, msg: dict) -> dict:
        """Send one message, return the reply (ServiceError with the server's message if not ok)."""
        self.file.write(json.dumps(msg, allow_nan=True).encode() + b"\n")
        self.file.flush()
        return self._reply()

    def send_raw(self, line: bytes) -> dict:
        """Send raw bytes as one line (for tests of malformed messages); returns the reply object."""
        self.file.write(line.rstrip(b"\n") + b"\n")
        self.file.flush()
        line = self.file.readline()
        if not line:
            raise ServiceError("service endpoint closed the connection")
        return json.loads(line)

    def _reply(self) -> dict:
        line = self.file.readline()
        if not line:
            raise ServiceError("service endpoint closed the connection")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise ServiceError(reply.get("error", "error"))
        return reply

    def observe(self, stream: str, t_ns: int, values: Sequence[float]) -> Verdict:
        v = self.request({"op": "observe", "stream": stream, "t_ns": int(t_ns), "values": [float(x) for x in values]})["verdict"]
        return Verdict(v["stream"], v["t_ns"], np.array(v["failed"], dtype=bool), np.array(v["masked"]),
                       np.array(v["expected"]), np.array(v["score"]))

    def plan(self, stream: str, t_ns: int, desired: Sequence[float]) -> None:
        self.request({"op": "plan", "stream": stream, "t_ns": int(t_ns), "values": [float(x) for x in desired]})

    def expect(self, stream: str, t_ns: int, expected: Sequence[float], std: float | Sequence[float] = 0.0) -> None:
        spread = float(std) if np.ndim(std) == 0 else [float(x) for x in std]
        self.request({"op": "expect", "stream": stream, "t_ns": int(t_ns), "values": [float(x) for x in expected],
                      "std": spread})

    def learn(self, stream: str, t_ns: int, failed: Sequence[bool]) -> None:
        self.request({"op": "learn", "stream": stream, "t_ns": int(t_ns), "failed": [bool(f) for f in failed]})

    def take_events(self) -> list[Event]:
        return [Event(e["topic"], e["t_ns"], e["kind"], e["source"], e["data"]) for e in self.request({"op": "events"})["events"]]

    def report(self) -> dict:
        return self.request({"op": "report"})["report"]

    def close(self) -> None:
        self.file.close()
        self.sock.close()

    def __enter__(self) -> "ServiceClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
