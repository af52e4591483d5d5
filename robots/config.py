"""The base of every robot configuration: frozen, unknown keys rejected.

``robots`` imports nothing from ``cell``, so it keeps its own copy of the one-line base that
``cell.config`` uses. A bad value raises ``pydantic.ValidationError``, whose message names the
key path; ``cell`` turns it into a one-line-per-problem user error.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

__all__ = ["Strict"]


class Strict(BaseModel):
    """Base of every robot config: immutable, unknown keys rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid")
