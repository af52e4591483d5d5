"""Registries: things by stable name, for missions and command lines to name them by string.

One :class:`Registry` per kind of thing (fault models, maskers, sinks, grasp scenarios, window
models, trainers). ``@REGISTRY.register(name)`` adds a class or factory under ``name`` (a
second one under the same name is an error); :meth:`Registry.require` checks a name a user
gave and says which are available.

An entry can also be declared by where it lives, ``"module:attribute"``
(:meth:`Registry.declare`): the name is known at once (listed, accepted by
:meth:`Registry.require`) and its module is imported on the first lookup of the item. A
registry can then name an item whose module imports the registry's own, with no import cycle,
and without loading that module for a program that never uses it.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Callable, TypeVar

__all__ = ["Registry", "UnknownName"]

T = TypeVar("T")


class _Declared:
    """An entry known by where it lives, not yet imported."""

    __slots__ = ("module", "attribute")

    def __init__(self, path: str) -> None:
        module, sep, attribute = path.partition(":")
        if not sep or not module or not attribute:
            raise ValueError(f"{path!r} is not a 'module:attribute' path")
        self.module, self.attribute = module, attribute

    def __repr__(self) -> str:
        return f"{self.module}:{self.attribute}"

    def names(self, item: object) -> bool:
        """Whether ``item`` is the attribute this entry names (by its defining module and name)."""
        return (getattr(item, "__module__", None) == self.module
                and getattr(item, "__qualname__", None) == self.attribute)


class UnknownName(KeyError):
    """A name that is not registered (:meth:`Registry.lookup`)."""


class Registry(Mapping[str, T]):
    """Items of one kind by stable name (a read-only mapping; registration order is kept).

    Args:
        what: the kind, in words, for messages (``fault``, ``masker``, ``grasp scenario``).
    """

    def __init__(self, what: str) -> None:
        self.what = what
        self._items: dict[str, T | _Declared] = {}

    def add(self, name: str, item: T) -> T:
        """Register ``item`` under ``name``; ValueError if the name is taken (by another item
        than the one a :meth:`declare` named there)."""
        held = self._items.get(name)
        if name in self._items and not (isinstance(held, _Declared) and held.names(item)):
            raise ValueError(f"{self.what} {name!r} is registered twice")
        self._items[name] = item
        return item

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator form of :meth:`add`: ``@REGISTRY.register("stuck")``."""

        def decorate(item: T) -> T:
            return self.add(name, item)

        return decorate

    def declare(self, name: str, path: str) -> None:
        """Know ``name`` as the item at ``path`` (``"package.module:attribute"``), imported on its
        first lookup. The module may register the item itself when imported (``@register``
        under the same name, the attribute named here); ValueError if the name is taken."""
        if name in self._items:
            raise ValueError(f"{self.what} {name!r} is registered twice")
        self._items[name] = _Declared(path)

    def remove(self, name: str) -> None:
        """Forget ``name`` (a test's own temporary entry); KeyError if it is not registered."""
        del self._items[name]

    def __getitem__(self, name: str) -> T:
        item = self._items[name]
        if isinstance(item, _Declared):
            found = getattr(importlib.import_module(item.module), item.attribute)
            if self._items[name] is item:  # the module did not register it itself
                self._items[name] = found
            item = self._items[name]
            if item is not found:
                raise ValueError(f"{self.what} {name!r}: {self._items[name]!r} was registered, "
                                 f"not the declared {found!r}")
        return item

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def lookup(self, name: str) -> T:
        """The item registered as ``name``; UnknownName listing the registered names otherwise."""
        try:
            return self[name]
        except KeyError:
            raise UnknownName(f"unknown {self.what} {name!r}; known: {', '.join(self)}") from None

    def require(self, name: str) -> str:
        """``name`` if registered, else ValueError listing the registered names."""
        if name not in self:
            raise ValueError(f"{self.what} {name!r} is not available ({self.what}s: {', '.join(sorted(self)) or 'none'})")
        return name
