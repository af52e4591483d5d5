"""The service behind a local endpoint: the same contract for a controller in another process.

Transport: a Unix socket (a path) or TCP on 127.0.0.1 only (never another interface). Messages
are JSON lines (UTF-8, one object per line, at most :data:`MAX_LINE` bytes with its newline);
every line gets exactly one reply line, in order. Numbers may be ``NaN``, ``Infinity`` and
``-Infinity`` (as Python's ``json`` writes them) or ``null`` for a missing value; replies carry
finite numbers only.

Requests (``op`` and its fields; any other field is an error)::

    {"op": "observe", "stream": "agv/ir", "t_ns": 50000000, "values": [60, 61, ...]}
    {"op": "plan",    "stream": "agv/wheel_cmd", "t_ns": 0, "values": [10.0, 10.0]}
    {"op": "phase",   "t_ns": 0, "phase": "transfer", "problems": [2, 3, 5]}  # the arm's skill phase;
                                          # problems: the phase's own (predictor.service.grasp_problems.PHASES) if left out
    {"op": "expect",  "stream": "agv/ir", "t_ns": 50000000, "values": [...], "std": 5.0}  # or one std per value
    {"op": "learn",   "stream": "agv/ir", "t_ns": 50000000, "failed": [false, true, ...]}
    {"op": "reset", "stream": "agv/ir"}   # the stream's time may start again; without stream: every
                                          # stream, and the service forgets recent values (a new episode)
    {"op": "session", "name": "cell-1"}   # join (or create) a named session
    {"op": "events"}       # grasp verdicts since the last call (this session's)
    {"op": "report"}       # prequential figures (this session's)
    {"op": "streams"}      # registered streams
    {"op": "ping"}

Replies: ``{"ok": true, ...}`` — ``"verdict": {stream, t_ns, failed, masked, expected, score}``
for observe, ``"events": [{topic, t_ns, kind, source, data}]``, ``"report"``, ``"streams"``,
``"session"``/``"created"``/``"clients"`` — or ``{"ok": false, "error": "..."}`` naming what was
wrong, for any line that cannot be used. Such a line leaves every session's state as it was. An
error never closes the connection, except a line longer than :data:`MAX_LINE` (the rest of the
stream cannot be framed; the reply says so).

``t_ns`` is an integer in 0 .. 2**63 - 1 and, for observe, plan, expect and learn, not earlier
than the stream's last observed time in the session (a stream that starts again says so with
``reset``).

Sessions: each connection gets its own service state, a copy of one template service (the
model is loaded once; :class:`Sessions`), made at its first request that needs one and dropped when the
connection closes. A named session outlives its connections: a controller reconnects to it, or
several processes share it on purpose; it is dropped once no connection has held it for
``idle_timeout`` seconds. A connection silent for ``idle_timeout`` seconds is closed. At most
``max_sessions`` sessions live at once; beyond, a request that needs a new one gets an error.

One thread runs an asyncio event loop that reads every connection and answers each line as it
is framed, so the service sees one call at a time, and a session's calls keep their order.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import signal
import socket
import stat
import threading
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from common.events import Event
from predictor.service.core import PredictorService
from predictor.service.endpoint_requests import MAX_LINE, OPS, Link, Requests, one_line, reply_line
from predictor.service.endpoint_sessions import Session, Sessions
from predictor.service.verdict import ServiceError, Verdict

__all__ = ["MAX_LINE", "OPS", "Requests", "ServiceClient", "ServiceServer", "Session", "Sessions"]

BURST = 32
"""Lines of one connection answered in a row before the others get a turn."""

log = logging.getLogger(__name__)


# the server ------------------------------------------------------------------------------------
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


class _Connection(asyncio.Protocol):
    """One client: frames its lines, answers each in order, at most :data:`BURST` in a row."""

    def __init__(self, server: "ServiceServer") -> None:
        self.server = server
        self.link = Link()
        self.buffer = bytearray()
        self.scanned = 0
        """Bytes of the buffer known to hold no newline."""
        self.heard = time.monotonic()
        self.transport: asyncio.Transport | None = None
        self.write_paused = self.read_paused = self.eof = self.closing = False
        self.scheduled = False

    def connection_made(self, transport) -> None:
        self.transport = transport
        self.server._connections.add(self)

    def connection_lost(self, exc) -> None:
        self.closing = True
        self.server._connections.discard(self)
        self.server.requests.release(self.link)

    def data_received(self, data: bytes) -> None:
        self.heard = time.monotonic()
        self.buffer += data
        self.drain()

    def eof_received(self) -> bool:
        self.eof = True
        self.drain()
        return True  # the transport stays open for the replies; drain closes it

    def pause_writing(self) -> None:
        self.write_paused = True
        self._reading(False)

    def resume_writing(self) -> None:
        self.write_paused = False
        self.drain()

    def _reading(self, on: bool) -> None:
        if self.closing or self.eof or on != self.read_paused:
            return
        self.read_paused = not on
        if on:
            self.transport.resume_reading()
        else:
            self.transport.pause_reading()

    def _send(self, reply: dict) -> None:
        self.transport.write(reply_line(reply))

    def _close(self) -> None:
        self.closing = True
        self.buffer.clear()
        self.transport.close()  # what was written is still sent

    def _again(self) -> None:
        self.scheduled = False
        self.drain()

    def drain(self) -> None:
        """Answer the complete lines waiting, up to :data:`BURST`; the rest on the loop's next turn."""
        answered = 0
        buffer = self.buffer
        while not self.closing and not self.write_paused:
            end = buffer.find(b"\n", self.scanned)
            if end < 0:
                self.scanned = len(buffer)
                if len(buffer) >= MAX_LINE or (self.eof and buffer):
                    if len(buffer) >= MAX_LINE:
                        self._send({"ok": False, "error": f"message: longer than {MAX_LINE} bytes; closing the connection"})
                    else:  # the last line, without its newline
                        self._send(self.server.requests.answer(self.link, bytes(buffer)))
                    self._close()
                elif self.eof:
                    self._close()
                else:
                    self._reading(True)
                return
            if end + 1 > MAX_LINE:
                self._send({"ok": False, "error": f"message: longer than {MAX_LINE} bytes; closing the connection"})
                self._close()
                return
            if answered >= BURST:
                self._reading(False)
                if not self.scheduled:
                    self.scheduled = True
                    asyncio.get_running_loop().call_soon(self._again)
                return
            line = bytes(buffer[:end + 1])
            del buffer[:end + 1]
            self.scanned = 0
            self._send(self.server.requests.answer(self.link, line))
            answered += 1
        if self.write_paused:
            self._reading(False)


def _loop_error(loop, context: dict) -> None:
    exc = context.get("exception")
    what = context.get("message", "error")
    log.error("celltwin serve: %s", one_line(what + (f": {type(exc).__name__}: {exc}" if exc is not None else "")))


class ServiceServer:
    """Serves ``service`` on a Unix socket (``path``) or on 127.0.0.1:``port`` (0: any free port).

    Args:
        service: the template every session copies (never itself called by a client).
        path: Unix socket path; or
        port: TCP port on 127.0.0.1.
        max_sessions: sessions alive at once at most.
        idle_timeout: seconds a connection may stay silent, and a named session unheld, before
            it is closed or dropped.
        backlog: connections waiting to be accepted at most (the kernel caps it at somaxconn).

    A path where a socket file was left behind by a server that is gone is reused; any other
    file there, a live server's socket, a missing folder or a port in use is a ServiceError.
    """

    def __init__(self, service: PredictorService, path: str | os.PathLike | None = None, port: int | None = None,
                 max_sessions: int = 128, idle_timeout: float = 600.0, backlog: int = 1024) -> None:
        if (path is None) == (port is None):
            raise ValueError("give exactly one of path (a Unix socket) and port (TCP on 127.0.0.1)")
        self.sessions = Sessions(service, max_sessions=max_sessions, idle_timeout=idle_timeout)
        self.requests = Requests(self.sessions)
        self.streams = service.streams
        self.backlog = backlog
        self._connections: set[_Connection] = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._stopping = threading.Event()
        if path is not None:
            self.address: Any = str(path)
            _clear_stale_socket(Path(self.address))
            where, family, bind_to = self.address, socket.AF_UNIX, self.address
        else:
            where, family, bind_to = f"127.0.0.1:{port}", socket.AF_INET, ("127.0.0.1", port)
        sock = socket.socket(family, socket.SOCK_STREAM)
        try:
            if family == socket.AF_INET:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind(bind_to)
            sock.listen(backlog)
        except OSError as exc:  # a missing folder, no permission, a port in use
            sock.close()
            raise ServiceError(f"{where}: cannot serve on it: {exc.strerror or exc}") from None
        self.sock = sock
        if port is not None:
            self.address = sock.getsockname()
        self._inode = os.stat(self.address).st_ino if path is not None else None

    def serve_forever(self) -> None:
        """Serve until :meth:`shutdown` (from another thread), SIGTERM (in the main thread) or Ctrl-C."""
        try:
            asyncio.run(self._serve())
        finally:
            self.close()

    async def _serve(self) -> None:
        loop = asyncio.get_running_loop()
        loop.set_exception_handler(_loop_error)
        self._loop, self._stop = loop, asyncio.Event()
        if threading.current_thread() is threading.main_thread():
            loop.add_signal_handler(signal.SIGTERM, self._stop.set)
        if self._stopping.is_set():
            return
        serve = loop.create_unix_server if isinstance(self.address, str) else loop.create_server
        server = await serve(lambda: _Connection(self), sock=self.sock, backlog=self.backlog)
        sweeper = loop.create_task(self._sweep())
        try:
            await self._stop.wait()
        finally:
            sweeper.cancel()
            server.close()
            for connection in list(self._connections):
                connection._close()
            await server.wait_closed()

    async def _sweep(self) -> None:
        """Close connections silent for ``idle_timeout``; drop the named sessions that expired."""
        timeout = self.sessions.idle_timeout
        while True:
            await asyncio.sleep(min(1.0, timeout / 4))
            now = time.monotonic()
            for connection in list(self._connections):
                if now - connection.heard > timeout and not connection.closing:
                    connection._close()
            self.sessions.expire()

    def shutdown(self) -> None:
        """Stop :meth:`serve_forever` (thread-safe)."""
        self._stopping.set()
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None:
            try:
                loop.call_soon_threadsafe(stop.set)
            except RuntimeError:  # the loop is already closed
                pass

    def close(self) -> None:
        """Release the socket (and remove the socket file, if it is still this server's)."""
        self.sock.close()
        if isinstance(self.address, str):
            try:
                if os.stat(self.address).st_ino == self._inode:
                    os.unlink(self.address)
            except FileNotFoundError:
                pass


class ServiceClient:
    """A connection to a served service, with the service's own methods.

    Args:
        path: the server's Unix socket; or
        port: its TCP port on 127.0.0.1.
        timeout: seconds to wait for a reply.
        session: a named session to join at once (default: the connection's own).
    """

    def __init__(self, path: str | os.PathLike | None = None, port: int | None = None, timeout: float = 10.0,
                 session: str | None = None) -> None:
        if (path is None) == (port is None):
            raise ValueError("give exactly one of path and port")
        if path is not None:
            self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self.sock.settimeout(timeout)
            self.sock.connect(str(path))
        else:
            self.sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
        self.file = self.sock.makefile("rwb")
        if session is not None:
            self.session(session)

    def request(self, msg: dict) -> dict:
        """Send one message, return the reply (ServiceError with the server's message if not ok)."""
        reply = self.send_raw(json.dumps(msg, allow_nan=True).encode())
        if not reply.get("ok"):
            raise ServiceError(reply.get("error", "error"))
        return reply

    def send_raw(self, line: bytes) -> dict:
        """Send raw bytes as one line (for tests of malformed messages); returns the reply object."""
        self.file.write(line.rstrip(b"\n") + b"\n")
        self.file.flush()
        reply = self.file.readline()
        if not reply:
            raise ServiceError("service endpoint closed the connection")
        return json.loads(reply)

    def observe(self, stream: str, t_ns: int, values: Sequence[float]) -> Verdict:
        v = self.request({"op": "observe", "stream": stream, "t_ns": int(t_ns), "values": [float(x) for x in values]})["verdict"]
        return Verdict(v["stream"], v["t_ns"], np.array(v["failed"], dtype=bool), np.array(v["masked"]),
                       np.array(v["expected"]), np.array(v["score"]))

    def plan(self, stream: str, t_ns: int, desired: Sequence[float]) -> None:
        self.request({"op": "plan", "stream": stream, "t_ns": int(t_ns), "values": [float(x) for x in desired]})

    def phase(self, t_ns: int, phase: str, problems: Sequence[int] | None = None) -> tuple[str, list[int]]:
        """The arm's skill phase from ``t_ns`` on (the Twin's ``plan`` on ``arm/phase``): the phase and
        the problems its windows are classified for, as the service read them."""
        msg = {"op": "phase", "t_ns": int(t_ns), "phase": phase}
        if problems is not None:
            msg["problems"] = [int(p) for p in problems]
        reply = self.request(msg)
        return reply["phase"], reply["problems"]

    def expect(self, stream: str, t_ns: int, expected: Sequence[float], std: float | Sequence[float] = 0.0) -> None:
        spread = float(std) if np.ndim(std) == 0 else [float(x) for x in std]
        self.request({"op": "expect", "stream": stream, "t_ns": int(t_ns), "values": [float(x) for x in expected],
                      "std": spread})

    def learn(self, stream: str, t_ns: int, failed: Sequence[bool]) -> None:
        self.request({"op": "learn", "stream": stream, "t_ns": int(t_ns), "failed": [bool(f) for f in failed]})

    def reset(self, stream: str | None = None) -> None:
        """Let ``stream``'s time start again; None: every stream's, and forget recent values."""
        self.request({"op": "reset"} if stream is None else {"op": "reset", "stream": stream})

    def session(self, name: str) -> dict:
        """Join the named session (created if there is none): ``{"session", "created", "clients"}``."""
        reply = self.request({"op": "session", "name": name})
        return {k: reply[k] for k in ("session", "created", "clients")}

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
