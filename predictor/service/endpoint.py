"""The service behind a local endpoint: the same contract for a controller in another process.

Transport: a Unix socket (a path) or TCP on 127.0.0.1 only (never another interface). Messages
are JSON lines (UTF-8, one object per line, at most :data:`MAX_LINE` bytes with its newline);
every line gets exactly one reply line, in order. Numbers may be ``NaN``, ``Infinity`` and
``-Infinity`` (as Python's ``json`` writes them) or ``null`` for a missing value; replies carry
finite numbers only.

Requests (``op`` and its fields; any other field is an error)::

    {"op": "observe", "stream": "agv/ir", "t_ns": 50000000, "values": [60, 61, ...]}
    {"op": "plan",    "stream": "agv/wheel_cmd", "t_ns": 0, "values": [10.0, 10.0]}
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
import copy
import json
import logging
import math
import os
import pickle
import re
import signal
import socket
import stat
import threading
import time
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from common.events import Event
from common.streams import stream as catalogue_stream
from predictor.service.core import PredictorService
from predictor.service.verdict import ServiceError, Verdict

__all__ = ["MAX_LINE", "OPS", "Requests", "ServiceClient", "ServiceServer", "Session", "Sessions"]

MAX_LINE = 1 << 16
"""Longest request line (bytes, with its newline)."""

T_MAX = 2**63 - 1
"""Largest ``t_ns`` (int64)."""

OPS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "observe": (("stream", "t_ns", "values"), ()),
    "plan": (("stream", "t_ns", "values"), ()),
    "expect": (("stream", "t_ns", "values"), ("std",)),
    "learn": (("stream", "t_ns", "failed"), ()),
    "reset": ((), ("stream",)),
    "session": (("name",), ()),
    "events": ((), ()),
    "report": ((), ()),
    "streams": ((), ()),
    "ping": ((), ()),
}
"""Each op's required and optional fields (besides ``op``)."""

SESSION_NAME = re.compile(r"[A-Za-z0-9._:/-]{1,64}")
"""A session's name: 1 to 64 letters, digits and ``._:/-``."""

BURST = 32
"""Lines of one connection answered in a row before the others get a turn."""

log = logging.getLogger(__name__)


# messages --------------------------------------------------------------------------------------
def _describe(value: Any) -> str:
    """A short account of a JSON value for an error message (never its whole text)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value) if value.bit_length() <= 128 else f"an integer of about {int(value.bit_length() * 0.30103)} digits"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return repr(value) if len(value) <= 40 else repr(value[:40]) + f"... ({len(value)} characters)"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return f"an object of {len(value)} fields"
    return type(value).__name__


def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit] + "..."


def _decode(line: bytes) -> Any:
    """The JSON value of one line; ServiceError for anything that is not one."""
    try:
        text = line.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ServiceError(f"message: not UTF-8 (byte {exc.start})") from None
    if not text.strip():
        raise ServiceError("message: an empty line; expected a JSON object")
    try:
        return json.loads(text)
    except RecursionError:
        raise ServiceError("message: nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, and an integer of too many digits
        raise ServiceError(f"message: not a JSON line ({_one_line(str(exc), 120)})") from None


def _time(msg: dict) -> int:
    t = msg["t_ns"]
    if type(t) is not int:
        raise ServiceError(f"message: field 't_ns' must be an integer (ns), got {_describe(t)}")
    if not 0 <= t <= T_MAX:
        raise ServiceError(f"message: field 't_ns' must lie in 0 .. {T_MAX} (int64 ns), got {_describe(t)}")
    return t


def _numbers(values: Any, stream: str, shape: tuple[int, ...], field: str, null: bool = True) -> np.ndarray:
    """A value of ``shape`` from a flat JSON list of numbers (``null``: NaN, when allowed); an
    integer too large for a float is an infinity of its sign."""
    size = math.prod(shape)
    if type(values) is not list:
        raise ServiceError(f"{stream}: field {field!r} must be a list of {size} numbers, got {_describe(values)}")
    if len(values) != size:
        raise ServiceError(f"{stream}: field {field!r}: expected shape {shape}, got ({len(values)},)")
    out = values.copy()
    for i, v in enumerate(values):
        kind = type(v)
        if kind is float:
            continue
        if kind is int:
            try:
                out[i] = float(v)
            except OverflowError:
                out[i] = math.inf if v > 0 else -math.inf
        elif v is None and null:
            out[i] = math.nan
        else:
            raise ServiceError(f"{stream}: field {field!r}: element {i} must be a number{' or null' if null else ''}, "
                               f"got {_describe(v)}")
    return np.array(out, dtype=float).reshape(shape)


# sessions --------------------------------------------------------------------------------------
class Session:
    """One client's service state: its service, and each stream's last observed time."""

    __slots__ = ("name", "service", "clock", "clients", "last_used")

    def __init__(self, name: str | None, service: PredictorService, now: float) -> None:
        self.name = name
        """None for a connection's own session."""
        self.service = service
        self.clock: dict[str, int] = {}
        """Per stream, the ``t_ns`` of its last observed value."""
        self.clients = 0
        """Connections holding it."""
        self.last_used = now


class Sessions:
    """The sessions of one server, each a copy of ``template`` (never itself used).

    Args:
        template: the service every session starts from (a warm start, or a cold one).
        max_sessions: sessions alive at once at most (private and named).
        idle_timeout: seconds after which a named session no connection holds is dropped.
        clock: seconds, monotonic (tests give their own).

    A copy is the template's pickle, taken once here and read back per session (made in this
    process, never read from outside): 0.5-0.7 ms for a cold start, 13-17 ms with a grasp
    classifier, where ``copy.deepcopy`` took 0.9-1.4 ms and 13-23 ms, and the model file read
    again into a new service 26 ms. A template that cannot be pickled is deep-copied instead.
    A session holds 2 MB (cold) to 5 MB.
    """

    def __init__(self, template: PredictorService, max_sessions: int = 128, idle_timeout: float = 600.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if max_sessions < 1:
            raise ValueError("max_sessions must be at least 1")
        if not idle_timeout > 0:
            raise ValueError("idle_timeout must be positive (s)")
        self.template, self.max_sessions, self.idle_timeout, self.clock = template, max_sessions, idle_timeout, clock
        self.streams = template.streams
        try:
            self._snapshot: bytes | None = pickle.dumps(template, protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, TypeError, AttributeError):
            self._snapshot = None
        self.named: dict[str, Session] = {}
        self.private = 0
        """Sessions of one connection each, alive."""

    def __len__(self) -> int:
        return self.private + len(self.named)

    def _room(self) -> None:
        if len(self) >= self.max_sessions:
            self.expire()
        if len(self) >= self.max_sessions:
            raise ServiceError(f"session: all {self.max_sessions} sessions are in use (the server's limit); "
                               "retry later, or join a named session")

    def _copy(self) -> PredictorService:
        return copy.deepcopy(self.template) if self._snapshot is None else pickle.loads(self._snapshot)

    def new_private(self) -> Session:
        """A session for one connection (ServiceError when the limit is reached)."""
        self._room()
        session = Session(None, self._copy(), self.clock())
        session.clients = 1
        self.private += 1
        return session

    def join(self, name: str) -> tuple[Session, bool]:
        """The named session (created if there is none): ``(session, created)``."""
        session = self.named.get(name)
        created = session is None
        if created:
            self._room()
            session = self.named[name] = Session(name, self._copy(), self.clock())
        session.clients += 1
        session.last_used = self.clock()
        return session, created

    def leave(self, session: Session) -> None:
        """A connection lets go of ``session`` (a private one ends with it)."""
        session.clients -= 1
        session.last_used = self.clock()
        if session.name is None:
            self.private -= 1

    def expire(self) -> list[str]:
        """Drop the named sessions no connection holds that were last used ``idle_timeout`` ago."""
        now = self.clock()
        gone = [name for name, s in self.named.items() if s.clients <= 0 and now - s.last_used > self.idle_timeout]
        for name in gone:
            del self.named[name]
        return gone


# requests --------------------------------------------------------------------------------------
class _Link:
    """What a connection holds: its session (None until a request needs one)."""

    __slots__ = ("session",)

    def __init__(self) -> None:
        self.session: Session | None = None


class Requests:
    """Turns one request line into one reply object, for a connection's :class:`_Link`.

    Every check on a request is made before the service is called, so a line that cannot be used
    changes nothing; an exception the service was not expected to raise becomes an
    ``internal error`` reply and one logged line.
    """

    def __init__(self, sessions: Sessions) -> None:
        self.sessions = sessions
        self.shapes = {name: catalogue_stream(name).shape for name in sessions.streams}
        self.ops: dict[str, Callable[[_Link, dict], dict]] = {
            "observe": self._observe, "plan": self._plan, "expect": self._expect, "learn": self._learn,
            "reset": self._reset, "session": self._session, "events": self._events, "report": self._report,
            "streams": self._streams, "ping": self._ping}
        assert self.ops.keys() == OPS.keys()

    def answer(self, link: _Link, line: bytes) -> dict:
        op = None
        try:
            msg = _decode(line)
            if type(msg) is not dict:
                raise ServiceError(f"message: expected a JSON object, got {_describe(msg)}")
            op = msg.get("op")
            fields = OPS.get(op) if type(op) is str else None
            if fields is None:
                if "op" not in msg:
                    raise ServiceError(f"message: missing field 'op' (ops: {', '.join(OPS)})")
                raise ServiceError(f"message: unknown op {_describe(op)} (ops: {', '.join(OPS)})")
            required, optional = fields
            for key in required:
                if key not in msg:
                    raise ServiceError(f"message: {op}: missing field {key!r}")
            for key in msg:
                if key != "op" and key not in required and key not in optional:
                    raise ServiceError(f"message: {op}: unknown field {_describe(key)} "
                                       f"(fields: {', '.join(required + optional) or 'none'})")
            return self.ops[op](link, msg)
        except ServiceError as exc:
            return {"ok": False, "error": str(exc)}
        except Exception as exc:  # a bug behind the endpoint: one reply and one logged line, and it goes on
            log.error("celltwin serve: internal error in %s: %s", _describe(op), _one_line(f"{type(exc).__name__}: {exc}"))
            return {"ok": False, "error": _one_line(f"internal error: {type(exc).__name__}: {exc}")}

    # helpers -----------------------------------------------------------------------------------
    def _state(self, link: _Link) -> Session:
        """The connection's session, made at its first request that needs one."""
        session = link.session
        if session is None:
            session = link.session = self.sessions.new_private()
        session.last_used = self.sessions.clock()
        return session

    def _stream(self, msg: dict) -> tuple[str, tuple[int, ...]]:
        name = msg["stream"]
        shape = self.shapes.get(name) if type(name) is str else None
        if shape is None:
            if type(name) is not str:
                raise ServiceError(f"message: field 'stream' must be a stream name, got {_describe(name)}")
            raise ServiceError(f"unknown stream {_describe(name)}; streams: {', '.join(self.shapes)}")
        return name, shape

    def _timed(self, link: _Link, msg: dict) -> tuple[Session, str, tuple[int, ...], int]:
        """The session, stream, shape and time of a request on one stream's value, checked."""
        stream, shape = self._stream(msg)
        t_ns = _time(msg)
        session = self._state(link)
        last = session.clock.get(stream)
        if last is not None and t_ns < last:
            raise ServiceError(f"{stream}: t_ns {t_ns} is earlier than the stream's last observed time {last}; "
                               f'to start the stream again, send {{"op": "reset", "stream": "{stream}"}} first')
        return session, stream, shape, t_ns

    # ops ---------------------------------------------------------------------------------------
    def _observe(self, link: _Link, msg: dict) -> dict:
        session, stream, shape, t_ns = self._timed(link, msg)
        values = _numbers(msg["values"], stream, shape, "values")
        verdict = session.service.observe(stream, t_ns, values)
        session.clock[stream] = t_ns
        return {"ok": True, "verdict": verdict.as_dict()}

    def _plan(self, link: _Link, msg: dict) -> dict:
        session, stream, shape, t_ns = self._timed(link, msg)
        session.service.plan(stream, t_ns, _numbers(msg["values"], stream, shape, "values"))
        return {"ok": True}

    def _expect(self, link: _Link, msg: dict) -> dict:
        session, stream, shape, t_ns = self._timed(link, msg)
        values = _numbers(msg["values"], stream, shape, "values", null=False)
        std = msg.get("std", 0.0)
        if type(std) is list:
            std = _numbers(std, stream, shape, "std", null=False).reshape(-1)
        elif type(std) is int or type(std) is float:
            std = _numbers([std], stream, (1,), "std", null=False)[0]
        else:
            raise ServiceError(f"{stream}: field 'std' must be a number or a list of {math.prod(shape)}, "
                               f"got {_describe(std)}")
        if not (np.isfinite(values).all() and np.isfinite(std).all() and (np.asarray(std) >= 0).all()):
            raise ServiceError(f"{stream}: expectation: values must be finite and std finite and non-negative")
        session.service.expect(stream, t_ns, values, std)
        return {"ok": True}

    def _learn(self, link: _Link, msg: dict) -> dict:
        session, stream, shape, t_ns = self._timed(link, msg)
        failed = msg["failed"]
        size = math.prod(shape)
        if type(failed) is not list or len(failed) != size or not all(type(f) is bool for f in failed):
            raise ServiceError(f"{stream}: field 'failed' must be a list of {size} booleans, got {_describe(failed)}")
        session.service.learn(stream, t_ns, np.array(failed, dtype=bool).reshape(shape))
        return {"ok": True}

    def _reset(self, link: _Link, msg: dict) -> dict:
        if "stream" in msg:
            stream, _ = self._stream(msg)
            self._state(link).clock.pop(stream, None)
            return {"ok": True, "reset": [stream]}
        session = self._state(link)
        session.service.reset_history()
        session.clock.clear()
        return {"ok": True, "reset": list(self.shapes)}

    def _session(self, link: _Link, msg: dict) -> dict:
        name = msg["name"]
        if type(name) is not str or SESSION_NAME.fullmatch(name) is None:
            raise ServiceError(f"message: session: field 'name' must be 1 to 64 letters, digits or ._:/-, got {_describe(name)}")
        old = link.session
        if old is not None and old.name == name:
            return {"ok": True, "session": name, "created": False, "clients": old.clients}
        session, created = self.sessions.join(name)
        if old is not None:
            self.sessions.leave(old)
        link.session = session
        return {"ok": True, "session": name, "created": created, "clients": session.clients}

    def _events(self, link: _Link, msg: dict) -> dict:
        events = self._state(link).service.take_events()
        return {"ok": True, "events": [{"topic": e.topic, **e.as_dict()} for e in events]}

    def _report(self, link: _Link, msg: dict) -> dict:
        return {"ok": True, "report": self._state(link).service.report()}

    def _streams(self, link: _Link, msg: dict) -> dict:
        return {"ok": True, "streams": list(self.sessions.streams)}

    def _ping(self, link: _Link, msg: dict) -> dict:
        return {"ok": True}

    def release(self, link: _Link) -> None:
        """The connection closed: let go of its session."""
        if link.session is not None:
            self.sessions.leave(link.session)
            link.session = None


def _reply_line(reply: dict) -> bytes:
    return json.dumps(reply, allow_nan=True).encode() + b"\n"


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
        self.link = _Link()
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
        self.transport.write(_reply_line(reply))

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
    log.error("celltwin serve: %s", _one_line(what + (f": {type(exc).__name__}: {exc}" if exc is not None else "")))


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
