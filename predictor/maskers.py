"""Maskers by name: what a mission's ``predictor:`` section can choose.

A masker answers ``mask(stream, t_ns, value) -> (masked, flags)`` and ``take_events()``; the
Twin calls it on every command and reading (see ``cell.twin.Masker``). Registered here by
stable name with :func:`register_masker`; an unknown name is a located error listing the
known ones. The predictor service is declared by where it lives (``predictor.service``) and
imported when a mission names it. This module imports neither torch nor pybullet.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping, Sequence

import numpy as np

from common.events import Event
from common.registry import Registry

__all__ = ["MASKERS", "FlagOnly", "PassThrough", "register_masker"]

MASKERS: Registry[Callable[[dict[str, Any]], Any]] = Registry("masker")
"""Registered maskers: name -> factory taking the section's ``params``."""

register_masker = MASKERS.register
"""Decorator: register a masker factory (a class or a function of ``params``) under a name."""


@register_masker("passthrough")
class PassThrough:
    """A masker that flags nothing and replaces nothing."""

    def __init__(self, params: dict[str, Any] | None = None) -> None:
        if params:
            raise ValueError(f"passthrough takes no params, got {sorted(params)}")

    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return value, np.zeros(value.shape, dtype=bool)

    def take_events(self) -> Sequence[Event]:
        return ()

    def plan(self, stream: str, t_ns: int, desired: np.ndarray) -> None:
        pass

    def expect(self, stream: str, t_ns: int, expected: np.ndarray, std: np.ndarray) -> None:
        pass

    def feedback(self, topic: str, t_ns: int, truth: Mapping[str, Any]) -> None:
        pass


class FlagOnly:
    """A masker's flags with the raw values: the mission's ``mode: flag`` (watch, do not act)."""

    def __init__(self, masker) -> None:
        self.masker = masker

    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        _, flags = self.masker.mask(stream, t_ns, value)
        return value, flags

    def take_events(self) -> Sequence[Event]:
        return self.masker.take_events()

    def plan(self, stream: str, t_ns: int, desired: np.ndarray) -> None:
        self.masker.plan(stream, t_ns, desired)

    def expect(self, stream: str, t_ns: int, expected: np.ndarray, std: np.ndarray) -> None:
        self.masker.expect(stream, t_ns, expected, std)

    def feedback(self, topic: str, t_ns: int, truth: Mapping[str, Any]) -> None:
        self.masker.feedback(topic, t_ns, truth)


MASKERS.declare("service", "predictor.service:service_masker")
"""The predictor service: known by name here, imported on its first lookup (it registers itself
there with :func:`register_masker` and imports this module for it)."""
