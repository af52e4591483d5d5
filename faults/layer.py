"""The fault layer: the faults a mission names, applied through the Twin's one seam.

:class:`FaultSpec` is a mission's ``faults:`` entry: which fault (by registry name, with its
parameters), on which stream and elements, from when to when. :class:`FaultLayer` holds the
specs of a run and answers the Twin's ``apply(stream, t_ns, value) -> (observed, events)``:
the value with every active fault applied to its targets, and the ground truth as events
(``fault_start`` with the targets and parameters, ``fault_end`` with how many values it failed).
Each fault draws from its own generator, ``faults/<name>``, so adding a fault does not shift
another's randomness. Streams no fault targets pass through untouched (the same object).
"""

from __future__ import annotations

from typing import Any, Callable, Optional, Sequence

import numpy as np
from pydantic import Field, ValidationError, model_validator

from common.config import Strict
from common.errors import ConfigError
from common.events import Event
from common.streams import CATALOGUE, FAULT_EVENTS
from faults.registry import FAULTS, FaultModel

__all__ = ["FaultLayer", "FaultSpec"]


class FaultSpec(Strict):
    """One fault of a mission: what, where, when."""

    fault: str
    """Registry name of the fault model (``stuck``, ``bias``...)."""
    stream: str
    """The stream it acts on (``agv/ir``, ``agv/wheel_cmd``, ``arm/wrench``...)."""
    indices: Optional[tuple[int, ...]] = None
    """Elements of the stream it targets (0-based); null: every element."""
    start_s: float = Field(0.0, ge=0)
    """Simulated time it starts (s)."""
    end_s: Optional[float] = None
    """Simulated time it ends (s); null: never."""
    params: dict[str, Any] = {}
    """The fault model's parameters (checked against the model's own schema)."""
    name: Optional[str] = None
    """Name in events and of its generator; default ``<fault>:<stream>:<position in the list>``."""

    @model_validator(mode="after")
    def _check(self) -> "FaultSpec":
        if self.fault not in FAULTS:
            known = ", ".join(sorted(FAULTS)) or "none"
            raise ValueError(f"fault {self.fault!r} is not available (faults: {known})")
        if self.stream not in CATALOGUE:
            raise ValueError(f"stream {self.stream!r} is not one of {', '.join(CATALOGUE)}")
        size = CATALOGUE[self.stream].size
        if self.indices is not None:
            if not self.indices or len(set(self.indices)) != len(self.indices):
                raise ValueError("indices: give distinct element indices, at least one")
            bad = [i for i in self.indices if not 0 <= i < size]
            if bad:
                raise ValueError(f"indices: {bad} outside 0..{size - 1} of {self.stream}")
        if self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        self.parsed_params()
        return self

    def parsed_params(self) -> Strict:
        """The parameters validated by the fault model's schema (ValueError naming each key)."""
        schema, _ = FAULTS[self.fault]
        try:
            return schema.model_validate(self.params)
        except ValidationError as exc:
            problems = "; ".join(
                f"params.{'.'.join(str(p) for p in e['loc'])}: "
                + ("unknown key" if e["type"] == "extra_forbidden" else e["msg"].removeprefix("Value error, "))
                for e in exc.errors()
            )
            raise ValueError(problems) from None


class _Active:
    """One fault of a run, with its model, generator and state."""

    def __init__(self, spec: FaultSpec, name: str, dt_ns: int, rng: np.random.Generator) -> None:
        _, factory = FAULTS[spec.fault]
        self.spec, self.name, self.rng = spec, name, rng
        self.model: FaultModel = factory(spec.parsed_params(), CATALOGUE[spec.stream])
        size = CATALOGUE[spec.stream].size
        self.index = np.arange(size) if spec.indices is None else np.array(spec.indices)
        self.start_ns = round(spec.start_s * 1e9)
        self.end_ns = None if spec.end_s is None else round(spec.end_s * 1e9)
        self.started = self.ended = False
        self.failed = 0


class FaultLayer:
    """The faults of one run, applied by the Twin to every command and reading.

    Args:
        specs: the mission's fault entries.
        generator: ``generator(name)`` gives the named component generator (``world.generator``).
        dt_ns: the physics step (ns).
    """

    def __init__(self, specs: Sequence[FaultSpec], generator: Callable[[str], np.random.Generator], dt_ns: int) -> None:
        self.faults: list[_Active] = []
        self._by_stream: dict[str, list[_Active]] = {}
        names = set()
        for i, spec in enumerate(specs):
            name = spec.name or f"{spec.fault}:{spec.stream}:{i}"
            if name in names:
                raise ConfigError(f"faults.{i}.name: {name!r} is used twice")
            names.add(name)
            active = _Active(spec, name, dt_ns, generator(f"faults/{name}"))
            self.faults.append(active)
            self._by_stream.setdefault(spec.stream, []).append(active)

    def apply(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, Sequence[Event]]:
        """The observed ``value`` of ``stream`` at ``t_ns`` and the events this call caused."""
        targeting = self._by_stream.get(stream)
        if not targeting:
            return value, ()
        out: np.ndarray | None = None
        events: list[Event] = []
        for f in targeting:
            if t_ns < f.start_ns:
                continue
            if f.end_ns is not None and t_ns >= f.end_ns:
                if f.started and not f.ended:
                    f.ended = True
                    events.append(self._event(f, t_ns, "fault_end", {"failed_values": f.failed}))
                continue
            if not f.started:
                f.started = True
                events.append(self._event(f, t_ns, "fault_start", {
                    "indices": f.index.tolist(), "params": f.spec.parsed_params().model_dump(),
                }))
            if out is None:
                out = np.array(value, dtype=float, copy=True)
            observed, failed = f.model.corrupt(out[f.index].copy(), t_ns, f.rng)
            out[f.index] = observed
            f.failed += int(np.count_nonzero(failed))
        return (value if out is None else out), events

    def counts(self) -> dict[str, int]:
        """Faults that started in the run so far, by fault kind."""
        out: dict[str, int] = {}
        for f in self.faults:
            if f.started:
                out[f.spec.fault] = out.get(f.spec.fault, 0) + 1
        return out

    @staticmethod
    def _event(f: _Active, t_ns: int, kind: str, data: dict) -> Event:
        return Event(FAULT_EVENTS, t_ns, kind, f.name, {"fault": f.spec.fault, "stream": f.spec.stream, **data})
