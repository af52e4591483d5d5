"""One random generator per component, derived from the mission seed by component name.

A component's stream depends only on (seed, name): adding or removing another component
never shifts it. Names are hashed with a stable digest (not Python's salted ``hash``).
"""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["Seeds"]


class Seeds:
    """Hands out independent ``numpy.random.Generator``s keyed by component name."""

    def __init__(self, seed: int) -> None:
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.seed = seed
        self._issued: set[str] = set()

    def generator(self, name: str) -> np.random.Generator:
        """The generator for component ``name``; each name may be asked for once."""
        if name in self._issued:
            raise ValueError(f"a generator for {name!r} was already issued")
        self._issued.add(name)
        key = int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=(key,)))
