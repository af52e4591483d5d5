"""Fault models on streams: pure functions of (value, time, own generator, parameters)."""

from __future__ import annotations

import numpy as np
from pydantic import Field

from common.config import Strict
from common.streams import Stream
from faults.registry import register_fault

__all__ = ["Bias", "BiasParams"]


class BiasParams(Strict):
    offset: float = Field(..., description="added to every targeted element (the stream's unit)")
    """Offset added to every targeted element (the stream's own unit)."""


@register_fault("bias", BiasParams)
class Bias:
    """A constant offset on every targeted element, clipped into the stream's valid range."""

    def __init__(self, params: BiasParams, stream: Stream) -> None:
        self.offset = params.offset
        self.low, self.high = min(stream.low), max(stream.high)

    def corrupt(self, value: np.ndarray, t_ns: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        observed = np.clip(value + self.offset, self.low, self.high)
        return observed, np.ones(value.shape, dtype=bool)
