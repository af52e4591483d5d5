"""The base of every configuration model: frozen, unknown keys rejected, numbers finite.

A bad value raises ``pydantic.ValidationError``, whose errors name the key path;
:func:`common.errors.format_validation_error` turns it into one line per problem.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

__all__ = ["Strict"]


class Strict(BaseModel):
    """Base of every config: immutable, unknown keys rejected, NaN and infinities rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)
