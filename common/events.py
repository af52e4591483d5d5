"""Events: the records that travel beside the streams (fault starts and ends, grasp outcomes,
verdicts, mission steps).

An event is stamped with simulated time, names its topic (one of
:data:`common.streams.EVENT_TOPICS`) and the component that caused it, and carries a small
JSON-serialisable payload. Its canonical bytes (:meth:`Event.to_json`) are what sinks digest and
logs store, so the same run gives the same bytes.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

__all__ = ["Event"]


@dataclass(frozen=True)
class Event:
    """One event.

    Attributes:
        topic: event topic (``faults/events``).
        t_ns: simulated time (ns).
        kind: what happened (``fault_start``, ``fault_end``, ``grasp``, ``verdict``...).
        source: the component that caused or recorded it (a fault's name, a unit's name).
        data: payload; numbers, strings, booleans, None, and lists or dicts of them
            (numpy scalars and arrays are turned into plain numbers and lists).
    """

    topic: str
    t_ns: int
    kind: str
    source: str
    data: Mapping[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """Plain-JSON form: ``{"t_ns", "kind", "source", "data"}`` (the topic is the channel)."""
        return {"t_ns": int(self.t_ns), "kind": self.kind, "source": self.source, "data": _plain(self.data)}

    def to_json(self) -> bytes:
        """Canonical JSON bytes (keys sorted, no spaces): the same event gives the same bytes."""
        return json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _plain(value: Any) -> Any:
    kind = type(value)
    if kind is str or kind is int or kind is bool or value is None:  # the common cases first, by exact type
        return value
    if kind is float:
        return value if math.isfinite(value) else str(value)
    if kind is dict or isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if kind is list or isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # JSON has no NaN or infinity; keep it readable
    return value
