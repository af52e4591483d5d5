"""The endpoint's sessions: each client's own copy of one template service, named sessions that
outlive their connections, a bound on how many live at once and the expiry of idle ones
(:mod:`predictor.service.endpoint` serves them)."""

from __future__ import annotations

import copy
import pickle
import time
from typing import Callable

from predictor.service.core import PredictorService
from predictor.service.verdict import ServiceError

__all__ = ["Session", "Sessions"]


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
