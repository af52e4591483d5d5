"""The endpoint's requests: one JSON line in, one reply object out, every check made before the
service is called, so a line that cannot be used changes nothing (the protocol is described in
:mod:`predictor.service.endpoint`)."""

from __future__ import annotations

import json
import logging
import math
import re
from typing import Any, Callable

import numpy as np

from common.streams import PHASE_EVENTS
from common.streams import stream as catalogue_stream
from predictor.service.endpoint_sessions import Session, Sessions
from predictor.service.grasp_problems import read_phase
from predictor.service.verdict import ServiceError

__all__ = ["MAX_LINE", "OPS", "SESSION_NAME", "T_MAX", "Link", "Requests", "one_line", "reply_line"]

MAX_LINE = 1 << 16
"""Longest request line (bytes, with its newline)."""

T_MAX = 2**63 - 1
"""Largest ``t_ns`` (int64)."""

OPS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "observe": (("stream", "t_ns", "values"), ()),
    "plan": (("stream", "t_ns", "values"), ()),
    "phase": (("t_ns", "phase"), ("problems",)),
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


"""Lines of one connection answered in a row before the others get a turn."""

log = logging.getLogger("predictor.service.endpoint")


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


def one_line(text: str, limit: int = 300) -> str:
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
        raise ServiceError(f"message: not a JSON line ({one_line(str(exc), 120)})") from None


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


# requests --------------------------------------------------------------------------------------
class Link:
    """What a connection holds: its session (None until a request needs one)."""

    __slots__ = ("session",)

    def __init__(self) -> None:
        self.session: Session | None = None


class Requests:
    """Turns one request line into one reply object, for a connection's :class:`Link`.

    Every check on a request is made before the service is called, so a line that cannot be used
    changes nothing; an exception the service was not expected to raise becomes an
    ``internal error`` reply and one logged line.
    """

    def __init__(self, sessions: Sessions) -> None:
        self.sessions = sessions
        self.shapes = {name: catalogue_stream(name).shape for name in sessions.streams}
        self.ops: dict[str, Callable[[Link, dict], dict]] = {
            "observe": self._observe, "plan": self._plan, "phase": self._phase, "expect": self._expect, "learn": self._learn,
            "reset": self._reset, "session": self._session, "events": self._events, "report": self._report,
            "streams": self._streams, "ping": self._ping}
        assert self.ops.keys() == OPS.keys()

    def answer(self, link: Link, line: bytes) -> dict:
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
            log.error("celltwin serve: internal error in %s: %s", _describe(op), one_line(f"{type(exc).__name__}: {exc}"))
            return {"ok": False, "error": one_line(f"internal error: {type(exc).__name__}: {exc}")}

    # helpers -----------------------------------------------------------------------------------
    def _state(self, link: Link) -> Session:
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

    def _timed(self, link: Link, msg: dict) -> tuple[Session, str, tuple[int, ...], int]:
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
    def _observe(self, link: Link, msg: dict) -> dict:
        session, stream, shape, t_ns = self._timed(link, msg)
        values = _numbers(msg["values"], stream, shape, "values")
        verdict = session.service.observe(stream, t_ns, values)
        session.clock[stream] = t_ns
        return {"ok": True, "verdict": verdict.as_dict()}

    def _plan(self, link: Link, msg: dict) -> dict:
        session, stream, shape, t_ns = self._timed(link, msg)
        session.service.plan(stream, t_ns, _numbers(msg["values"], stream, shape, "values"))
        return {"ok": True}

    def _phase(self, link: Link, msg: dict) -> dict:
        """The arm's skill phase from ``t_ns`` on (``problems``: the UCI problems it serves, its
        own by default), checked before the service hears of it."""
        t_ns = _time(msg)
        data = {"phase": msg["phase"], **({"problems": msg["problems"]} if "problems" in msg else {})}
        phase, problems = read_phase(data)
        self._state(link).service.plan(PHASE_EVENTS, t_ns, {"phase": phase, "problems": list(problems)})
        return {"ok": True, "phase": phase, "problems": list(problems)}

    def _expect(self, link: Link, msg: dict) -> dict:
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

    def _learn(self, link: Link, msg: dict) -> dict:
        session, stream, shape, t_ns = self._timed(link, msg)
        failed = msg["failed"]
        size = math.prod(shape)
        if type(failed) is not list or len(failed) != size or not all(type(f) is bool for f in failed):
            raise ServiceError(f"{stream}: field 'failed' must be a list of {size} booleans, got {_describe(failed)}")
        session.service.learn(stream, t_ns, np.array(failed, dtype=bool).reshape(shape))
        return {"ok": True}

    def _reset(self, link: Link, msg: dict) -> dict:
        if "stream" in msg:
            stream, _ = self._stream(msg)
            self._state(link).clock.pop(stream, None)
            return {"ok": True, "reset": [stream]}
        session = self._state(link)
        session.service.reset_history()
        session.clock.clear()
        return {"ok": True, "reset": list(self.shapes)}

    def _session(self, link: Link, msg: dict) -> dict:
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

    def _events(self, link: Link, msg: dict) -> dict:
        events = self._state(link).service.take_events()
        return {"ok": True, "events": [{"topic": e.topic, **e.as_dict()} for e in events]}

    def _report(self, link: Link, msg: dict) -> dict:
        return {"ok": True, "report": self._state(link).service.report()}

    def _streams(self, link: Link, msg: dict) -> dict:
        return {"ok": True, "streams": list(self.sessions.streams)}

    def _ping(self, link: Link, msg: dict) -> dict:
        return {"ok": True}

    def release(self, link: Link) -> None:
        """The connection closed: let go of its session."""
        if link.session is not None:
            self.sessions.leave(link.session)
            link.session = None


def reply_line(reply: dict) -> bytes:
    return json.dumps(reply, allow_nan=True).encode() + b"\n"
