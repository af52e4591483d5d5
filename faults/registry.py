"""The fault registry: fault models by stable name, each with its validated parameters.

A fault model is registered with :func:`register_fault`, naming its parameter model (a
:class:`common.config.Strict` subclass, so unknown keys and bad values are rejected)::

    @register_fault("stuck", StuckParams)
    class Stuck(FaultModel): ...

Missions name faults by these strings; an unknown name is a located error listing the known ones.
"""

from __future__ import annotations

from typing import Callable, Protocol

import numpy as np

from common.config import Strict

__all__ = ["FAULTS", "FaultModel", "NoParams", "register_fault"]


class NoParams(Strict):
    """A fault model without parameters."""


class FaultModel(Protocol):
    """One fault acting on the values it targets.

    ``corrupt(value, t_ns, rng)`` gets the targeted elements of one value (a 1-D float array,
    a copy it may change and return), the time and the fault's own generator, and returns the
    observed elements and a bool mask of those it failed (a fault may leave a value unchanged,
    e.g. a replacement that lands on the truth; it is failed all the same). Models are pure
    functions of (value, time, generator, parameters, their own state since the fault began).
    """

    def corrupt(self, value: np.ndarray, t_ns: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]: ...


FAULTS: dict[str, tuple[type[Strict], Callable[..., FaultModel]]] = {}
"""Registered fault models: name -> (parameter model, factory taking the parameters and the stream)."""


def register_fault(name: str, params: type[Strict] = NoParams):
    """Class decorator: register a fault model under ``name`` with its parameter model."""

    def decorate(factory):
        if name in FAULTS:
            raise ValueError(f"a fault named {name!r} is already registered")
        FAULTS[name] = (params, factory)
        return factory

    return decorate
