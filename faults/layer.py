"""The fault layer: the faults a mission names, applied through the Twin's one seam.

:class:`FaultSpec` is a mission's ``faults:`` entry: which fault (by registry name, with its
parameters), on which stream and elements, and when. Elements are fixed (``indices``, or every
element) or drawn at random, ``k`` of a list (``targets: {k_of: [0, 1, 2, 3, 4, 5], k: [1, 3]}``),
once per run or for every occurrence. Time is one window (``start_s`` .. ``end_s``), or a random
schedule inside it (``schedule: {rate_per_s: 0.5, duration_s: [0.2, 1.0]}``): occurrences
arrive as a Poisson process of ``rate_per_s`` while none is under way, each lasting a drawn
duration counted from its first sample (so a zero duration fails exactly one sample).

:class:`FaultLayer` holds the specs of a run and answers the Twin's
``apply(stream, t_ns, value) -> (observed, events)``: the value with every active fault applied to
its targets, and the ground truth as events (``fault_start`` with the occurrence, the targets and
the parameters; ``fault_end`` with how many values it failed). Every fault fails every targeted
value on every sample of an occurrence, so the events determine which values were failed; for a
dataset, :meth:`FaultLayer.last_truth` gives the same per value for the last reading of a stream
(the failed mask and the fault kind), without touching what the masker sees.

Each fault draws from its own generator, ``faults/<name>``, split in two: one for its schedule
and targets, one for its values, so a model's parameters do not move its schedule, and adding a
fault does not shift another's randomness. Streams no fault targets pass through untouched (the
same object), and so does a targeted stream while no fault on it is active.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, Callable, Literal, Optional, Sequence, Union

import numpy as np
from pydantic import Field, PrivateAttr, field_validator, model_validator

from common.config import Strict
from common.errors import ConfigError
from common.events import Event
from common.streams import CATALOGUE, FAULT_EVENTS
from faults.registry import FAULTS, FaultModel, fault_kinds

__all__ = ["FaultLayer", "FaultSpec", "KOfN", "RandomSchedule"]


class KOfN(Strict):
    """Targets drawn at random: ``k`` distinct elements of ``k_of``."""

    k_of: tuple[int, ...] = Field(..., min_length=1)
    """The candidate elements (0-based indices of the stream)."""
    k: Union[int, tuple[int, int]] = (1, 3)
    """How many to fail: a number, or an inclusive range [min, max] drawn uniformly."""
    redraw: Literal["occurrence", "run"] = "occurrence"
    """Draw new targets for every occurrence, or once for the whole run."""

    @model_validator(mode="after")
    def _check(self) -> "KOfN":
        if len(set(self.k_of)) != len(self.k_of):
            raise ValueError("k_of: give distinct element indices")
        lo, hi = self.k_range
        if not 1 <= lo <= hi <= len(self.k_of):
            raise ValueError(f"k: must satisfy 1 <= min <= max <= {len(self.k_of)} (the number of k_of), got {self.k}")
        return self

    @property
    def k_range(self) -> tuple[int, int]:
        return (self.k, self.k) if isinstance(self.k, int) else self.k

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """Sorted element indices, k of them."""
        lo, hi = self.k_range
        k = int(rng.integers(lo, hi + 1))
        return np.sort(rng.choice(np.array(self.k_of), size=k, replace=False))


class RandomSchedule(Strict):
    """Occurrences at random times inside the fault's window."""

    rate_per_s: float = Field(..., gt=0)
    """Mean occurrences per second of fault-free time (a Poisson process: exponential gaps)."""
    duration_s: Union[float, tuple[float, float]] = 0.0
    """Duration of an occurrence (s): a number (fixed, or the mean with ``exponential``), or a
    range [min, max] drawn uniformly. Counted from the occurrence's first sample; 0 fails one sample."""
    distribution: Optional[Literal["fixed", "uniform", "exponential"]] = None
    """How durations are drawn; default: fixed for a number, uniform for a range."""
    max_occurrences: Optional[int] = Field(None, ge=1)
    """Stop after this many occurrences; null: no limit."""

    @model_validator(mode="after")
    def _check(self) -> "RandomSchedule":
        values = self.duration_s if isinstance(self.duration_s, tuple) else (self.duration_s,)
        if any(v < 0 for v in values):
            raise ValueError(f"duration_s: must be >= 0, got {self.duration_s}")
        ranged = isinstance(self.duration_s, tuple)
        if ranged and self.duration_s[1] < self.duration_s[0]:
            raise ValueError(f"duration_s: [min, max] with max >= min, got {list(self.duration_s)}")
        if ranged and self.distribution not in (None, "uniform"):
            raise ValueError(f"distribution: a range of durations is drawn uniformly, not {self.distribution}")
        if not ranged and self.distribution == "uniform":
            raise ValueError("distribution: uniform needs duration_s as a range [min, max]")
        return self

    def gap_ns(self, rng: np.random.Generator) -> int:
        return round(rng.exponential(1.0 / self.rate_per_s) * 1e9)

    def duration_ns(self, rng: np.random.Generator) -> int:
        if isinstance(self.duration_s, tuple):
            return round(rng.uniform(*self.duration_s) * 1e9)
        if self.distribution == "exponential":
            return round(rng.exponential(self.duration_s) * 1e9)
        return round(self.duration_s * 1e9)


class FaultSpec(Strict):
    """One fault of a mission: what, where, when."""

    fault: str
    """Registry name of the fault model (``stuck``, ``bias``...)."""
    stream: str
    """The stream it acts on (``agv/ir``, ``agv/wheel_cmd``, ``arm/wrench``...)."""
    indices: Optional[tuple[int, ...]] = None
    """Elements of the stream it targets (0-based); null: every element (or ``targets``)."""
    targets: Optional[KOfN] = None
    """Elements drawn at random instead of ``indices``: ``{k_of: [...], k: [1, 3]}``."""
    start_s: float = Field(0.0, ge=0)
    """Simulated time it starts (s)."""
    end_s: Optional[float] = None
    """Simulated time it ends (s); null: never."""
    schedule: Optional[RandomSchedule] = None
    """Random occurrences between start_s and end_s instead of one occurrence over the window."""
    params: dict[str, Any] = {}
    """The fault model's parameters (checked against the model's own schema)."""
    name: Optional[str] = None
    """Name in events and of its generator; default ``<fault>:<stream>:<position in the list>``."""
    _parsed: Any = PrivateAttr(None)

    @field_validator("fault")
    @classmethod
    def _known_fault(cls, v: str) -> str:
        return FAULTS.require(v)

    @field_validator("stream")
    @classmethod
    def _known_stream(cls, v: str) -> str:
        if v not in CATALOGUE:
            raise ValueError(f"stream {v!r} is not one of {', '.join(CATALOGUE)}")
        return v

    @field_validator("params")
    @classmethod
    def _params(cls, v: dict[str, Any], info) -> dict[str, Any]:
        fault = info.data.get("fault")
        if fault is not None:
            FAULTS[fault][0].model_validate(v)  # its errors keep their place: faults.N.params.<key>
        return v

    @model_validator(mode="after")
    def _check(self) -> "FaultSpec":
        size = CATALOGUE[self.stream].size
        for key, chosen in (("indices", self.indices), ("targets.k_of", self.targets and self.targets.k_of)):
            if chosen is None:
                continue
            if not chosen or len(set(chosen)) != len(chosen):
                raise ValueError(f"{key}: give distinct element indices, at least one")
            bad = [i for i in chosen if not 0 <= i < size]
            if bad:
                raise ValueError(f"{key}: {bad} outside 0..{size - 1} of {self.stream}")
        if self.indices is not None and self.targets is not None:
            raise ValueError("give indices or targets, not both")
        if self.end_s is not None and self.end_s <= self.start_s:
            raise ValueError(f"end_s ({self.end_s}) must be after start_s ({self.start_s})")
        self._parsed = FAULTS[self.fault][0].model_validate(self.params)
        self.model()  # the model's own checks against the stream (ValueError with its reason)
        return self

    def parsed_params(self) -> Strict:
        """The parameters validated by the fault model's schema."""
        if self._parsed is None:
            self._parsed = FAULTS[self.fault][0].model_validate(self.params)
        return self._parsed

    def model(self) -> FaultModel:
        """A fresh model of this fault on its stream."""
        return FAULTS[self.fault][1](self.parsed_params(), CATALOGUE[self.stream])


class _Active:
    """One fault of a run, with its model, generators, schedule and state."""

    def __init__(self, spec: FaultSpec, name: str, code: int, rng: np.random.Generator) -> None:
        self.spec, self.name, self.code = spec, name, code
        self.plan_rng, self.rng = rng.spawn(2)
        self.model: FaultModel = spec.model()
        self.params = spec.parsed_params().model_dump(mode="json")
        size = CATALOGUE[spec.stream].size
        self.fixed = np.arange(size) if spec.indices is None else np.array(spec.indices)
        self.run_targets = None if spec.targets is None or spec.targets.redraw != "run" else spec.targets.draw(self.plan_rng)
        self.index = self.fixed
        self.window_start_ns = round(spec.start_s * 1e9)
        self.window_end_ns = None if spec.end_s is None else round(spec.end_s * 1e9)
        s = spec.schedule
        self.next_ns: int | None = self.window_start_ns if s is None else self.window_start_ns + s.gap_ns(self.plan_rng)
        self.end_ns: int | None = None
        self.active = False
        self.occurrences = 0
        self.failed = 0
        """Values failed in the occurrence under way."""

    def targets(self) -> np.ndarray:
        t = self.spec.targets
        if t is None:
            return self.fixed
        return self.run_targets if self.run_targets is not None else t.draw(self.plan_rng)

    def begin(self, t_ns: int, history: Sequence[np.ndarray]) -> None:
        self.active = True
        self.occurrences += 1
        self.failed = 0
        self.index = self.targets()
        s = self.spec.schedule
        end = self.window_end_ns
        if s is not None:
            own = t_ns + s.duration_ns(self.plan_rng)
            end = own if end is None else min(own, end)
            if end <= t_ns:  # at least the first sample (a zero duration, or the window's end)
                end = t_ns + 1
        self.end_ns = end
        index = self.index
        lo = int(index[0])
        contiguous = np.array_equal(index, np.arange(lo, lo + len(index)))
        self.select = slice(lo, lo + len(index)) if contiguous else index
        """The targets as a slice where they are contiguous (a view, cheaper than a gather)."""
        self.model.begin(index, t_ns, self.rng, history)

    def finish(self) -> None:
        self.active = False
        s = self.spec.schedule
        if s is None or (s.max_occurrences is not None and self.occurrences >= s.max_occurrences):
            self.next_ns = None
            return
        nxt = self.end_ns + s.gap_ns(self.plan_rng)
        self.next_ns = None if self.window_end_ns is not None and nxt >= self.window_end_ns else nxt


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
        self.kinds = fault_kinds()
        """Kind names of :meth:`last_truth` (``none`` first)."""
        names = set()
        for i, spec in enumerate(specs):
            name = spec.name or f"{spec.fault}:{spec.stream}:{i}"
            if name in names:
                raise ConfigError(f"faults.{i}.name: {name!r} is used twice")
            names.add(name)
            active = _Active(spec, name, self.kinds.index(spec.fault), generator(f"faults/{name}"))
            self.faults.append(active)
            self._by_stream.setdefault(spec.stream, []).append(active)
        self._history: dict[str, deque] = {
            s: deque(maxlen=max(f.model.history for f in fs)) for s, fs in self._by_stream.items()
            if max(f.model.history for f in fs) > 0
        }
        self._healthy: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for name, s in CATALOGUE.items():
            failed, kind = np.zeros(s.size, dtype=bool), np.zeros(s.size, dtype=np.int8)
            failed.flags.writeable = kind.flags.writeable = False
            self._healthy[name] = (failed, kind)
        self._hits: dict[str, list[tuple[np.ndarray, int]]] = {}
        """Per stream, the elements each fault failed in the last value, and its kind index."""
        self._quiet_until = {stream: _quiet_until(fs) for stream, fs in self._by_stream.items()}
        """Per stream, the time before which none of its faults is under way or starts (ns; -1
        while one is under way): a value before it passes with nothing to visit."""

    def apply(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, Sequence[Event]]:
        """The observed ``value`` of ``stream`` at ``t_ns`` and the events this call caused."""
        targeting = self._by_stream.get(stream)
        if not targeting:
            return value, ()
        history = self._history.get(stream)
        if t_ns < self._quiet_until[stream]:  # no fault under way on the stream, none due yet
            if history is not None:
                history.append(value.astype(float))
            self._hits[stream] = []
            return value, ()
        out: np.ndarray | None = None
        hits: list[tuple[np.ndarray, int]] = []
        events: list[Event] = []
        for f in targeting:
            if f.active and f.end_ns is not None and t_ns >= f.end_ns:
                events.append(self._event(f, t_ns, "fault_end", {"occurrence": f.occurrences, "failed_values": f.failed}))
                f.finish()
            if not f.active:
                if f.next_ns is None or t_ns < f.next_ns:
                    continue
                f.begin(t_ns, () if history is None else list(history))
                events.append(self._event(f, t_ns, "fault_start", {
                    "occurrence": f.occurrences, "indices": f.index.tolist(), "params": f.params,
                }))
            if out is None:
                out = value.astype(float)  # a copy
            index = f.index
            if len(index) == len(out):  # every element: the model may work on the layer's own copy
                observed, failed = f.model.corrupt(out, t_ns, f.rng)
                out = observed
            else:  # the layer's own copy too, or a gather of it; either way the result goes back
                select = f.select
                observed, failed = f.model.corrupt(out[select], t_ns, f.rng)
                out[select] = observed
            if failed is getattr(f.model, "every", None):
                hits.append((index, f.code))
                f.failed += len(index)
            else:
                hit = index[failed]
                hits.append((hit, f.code))
                f.failed += len(hit)
        if history is not None:
            history.append(value.astype(float))
        self._hits[stream] = hits
        if events:  # a fault started or ended: the stream's quiet time moves
            self._quiet_until[stream] = _quiet_until(targeting)
        return (value if out is None else out), events

    def last_truth(self, stream: str) -> tuple[np.ndarray, np.ndarray]:
        """Ground truth of the last value of ``stream`` through :meth:`apply`: ``(failed, kind)``,
        a bool mask and the index in :attr:`kinds` of the fault that made each value (the last
        one applied, where several overlap), both of the stream's shape; for datasets and tests,
        never an input of the masker. Built on request, so a run that does not ask pays nothing."""
        hits = self._hits.get(stream)
        if not hits:
            return self._healthy[stream]
        size = len(self._healthy[stream][0])  # the stream's size (the catalogue's, kept)
        failed, kind = np.zeros(size, dtype=bool), np.zeros(size, dtype=np.int8)
        for hit, code in hits:
            failed[hit] = True
            kind[hit] = code
        return failed, kind

    def under_way(self, stream: str) -> list[int]:
        """The positions in the mission's ``faults:`` of the entries with an occurrence under way
        on ``stream`` (what a located error names: ``faults.2``)."""
        return [i for i, f in enumerate(self.faults) if f.active and f.spec.stream == stream]

    def counts(self) -> dict[str, int]:
        """Fault occurrences that started in the run so far, by fault kind."""
        out: dict[str, int] = {}
        for f in self.faults:
            if f.occurrences:
                out[f.spec.fault] = out.get(f.spec.fault, 0) + f.occurrences
        return out

    @staticmethod
    def _event(f: _Active, t_ns: int, kind: str, data: dict) -> Event:
        return Event(FAULT_EVENTS, t_ns, kind, f.name, {"fault": f.spec.fault, "stream": f.spec.stream, **data})


def _quiet_until(faults: Sequence[_Active]) -> float:
    """The earliest time one of ``faults`` starts, none being under way (ns; inf if none will);
    -1 while one is under way."""
    if any(f.active for f in faults):
        return -1
    return min((f.next_ns for f in faults if f.next_ns is not None), default=math.inf)
