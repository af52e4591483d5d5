"""The fault registry: fault models by stable name, each with its validated parameters.

A fault model is registered with :func:`register_fault`, naming its parameter model (a
:class:`common.config.Strict` subclass, so unknown keys and bad values are rejected)::

    @register_fault("stuck", StuckParams)
    class Stuck(StreamFault): ...

Missions name faults by these strings; an unknown name is a located error listing the known ones.
:data:`FAULT_KINDS` numbers the kinds for per-value ground truth (0 is ``none``).
"""

from __future__ import annotations

from typing import Callable, Protocol, Sequence

import numpy as np

from common.config import Strict
from common.registry import Registry

__all__ = ["FAULTS", "FaultModel", "NoParams", "fault_kinds", "kind_index", "register_fault"]


class NoParams(Strict):
    """A fault model without parameters."""


class FaultModel(Protocol):
    """One fault acting on the values it targets, for one occurrence at a time.

    The factory registered for a name is called as ``factory(params, stream)`` (the validated
    parameters and the stream's catalogue entry) and raises ValueError if the fault does not
    apply to that stream (a sign flip on an unsigned stream, a cover on anything but the IR ring).

    ``begin(index, t_ns, rng, history)`` starts an occurrence: the stream elements it targets
    (``index``, 1-D ints, which may change from one occurrence to the next), its first sample's
    time, the fault's generator, and the stream's last ``history`` healthy values before this
    sample (oldest first, full-shape arrays; fewer at the start of a run). It resets any state.

    ``corrupt(value, t_ns, rng)`` gets the targeted elements of one value (a 1-D float array
    of the layer's own copy, which it may change and return, but must not keep: copy what it
    holds), the time and the fault's own generator, and returns the
    observed elements and a bool mask of those it failed. A fault may leave a value unchanged
    (a stuck sensor whose true value does not move, a replacement that lands on the truth); it
    is failed all the same, and the model says so with ``may_leave_unchanged``. Models are pure
    functions of (value, time, generator, parameters, their own state since ``begin``).
    """

    history: int
    """Previous healthy values of the stream that :meth:`begin` needs (0: none)."""
    may_leave_unchanged: bool
    """Whether a failed value can equal the true one."""

    def begin(self, index: np.ndarray, t_ns: int, rng: np.random.Generator,
              history: Sequence[np.ndarray]) -> None: ...

    def corrupt(self, value: np.ndarray, t_ns: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]: ...


FAULTS: Registry[tuple[type[Strict], Callable[..., FaultModel]]] = Registry("fault")
"""Registered fault models: name -> (parameter model, factory taking the parameters and the stream)."""


def register_fault(name: str, params: type[Strict] = NoParams):
    """Class decorator: register a fault model under ``name`` with its parameter model."""

    def decorate(factory):
        if name == "none":
            raise ValueError("'none' is the kind of a healthy value, not a fault name")
        FAULTS.add(name, (params, factory))
        return factory

    return decorate


def fault_kinds() -> tuple[str, ...]:
    """The kind names of per-value ground truth: ``none`` (0), then every registered fault in
    registration order (the order of :mod:`faults.models`)."""
    return ("none", *FAULTS)


def kind_index(name: str) -> int:
    """The index of fault ``name`` in :func:`fault_kinds`."""
    return fault_kinds().index(name)
