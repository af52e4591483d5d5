"""Registries: things by stable name, for missions and command lines to name them by string.

One :class:`Registry` per kind of thing (fault models, maskers, sinks, grasp scenarios, window
models, trainers). ``@REGISTRY.register(name)`` adds a class or factory under ``name`` (a
second one under the same name is an error); :meth:`Registry.require` checks a name a user
gave and says which are available.
"""

from __future__ import annotations

from typing import Callable, TypeVar

__all__ = ["Registry"]

T = TypeVar("T")


class Registry(dict[str, T]):
    """Items of one kind by stable name (a dict; registration order is kept).

    Args:
        what: the kind, in words, for messages (``fault``, ``masker``, ``grasp scenario``).
    """

    def __init__(self, what: str) -> None:
        super().__init__()
        self.what = what

    def add(self, name: str, item: T) -> T:
        """Register ``item`` under ``name``; ValueError if the name is taken."""
        if name in self:
            raise ValueError(f"{self.what} {name!r} is registered twice")
        self[name] = item
        return item

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator form of :meth:`add`: ``@REGISTRY.register("stuck")``."""

        def decorate(item: T) -> T:
            return self.add(name, item)

        return decorate

    def require(self, name: str) -> str:
        """``name`` if registered, else ValueError listing the registered names."""
        if name not in self:
            raise ValueError(f"{self.what} {name!r} is not available ({self.what}s: {', '.join(sorted(self)) or 'none'})")
        return name
