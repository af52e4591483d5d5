"""Fault models on streams: pure functions of (value, time, own generator, parameters).

Every model acts on the elements of one stream a fault targets, one occurrence at a time (see
:class:`faults.registry.FaultModel`), and keeps the observed value a device could give: inside
the stream's valid range (:attr:`common.streams.Stream.low` .. ``high``), and in whole counts
on the streams whose device speaks integers (the IR ring, the encoders, the F/T sensor). The
one exception is ``dropout``, whose value is missing (NaN).

Parameters are in the stream's own unit (IR counts, encoder pulses, Khepera speed units, F/T
counts, rad) unless named otherwise; times in seconds.

========== ======================================================= ======================
name       what the device does                                    may equal the truth
========== ======================================================= ======================
bias       adds ``offset``                                         yes (clipped at a limit)
stuck      holds the last healthy value before the fault, or       yes
           ``value``
dead       reads 0, or the stream's floor                          yes
covered    IR only: ``white`` cover saturates near 1023, ``black`` yes
           cap reads the ambient floor (50-80 counts)
replace    an arbitrary value in the device range (or [low, high]) yes
spike      an outlier of ± ``magnitude``                           yes (clipped at a limit)
drift      an offset growing as a ramp or a random walk from 0     yes (at its first sample)
noise      a burst of Gaussian noise of ``std``                    yes
dropout    the value is missing (NaN)                              no
gain       scaled by ``factor``                                    yes (a zero stays zero)
sign_flip  the sign is reversed (signed streams: commands)         yes (a zero stays zero)
delay      the healthy value of ``samples`` samples ago            yes
========== ======================================================= ======================
"""

from __future__ import annotations

import math
from collections import deque
from typing import Literal, Optional, Sequence

import numpy as np
from pydantic import Field, model_validator

from common.config import Strict
from common.streams import ENCODERS, IR, WRENCH, Stream
from faults.registry import NoParams, register_fault

__all__ = [
    "INTEGER_STREAMS",
    "Bias",
    "BiasParams",
    "Covered",
    "CoveredParams",
    "Dead",
    "DeadParams",
    "Delay",
    "DelayParams",
    "Drift",
    "DriftParams",
    "Dropout",
    "Gain",
    "GainParams",
    "Noise",
    "NoiseParams",
    "Replace",
    "ReplaceParams",
    "SignFlip",
    "Spike",
    "SpikeParams",
    "StreamFault",
    "Stuck",
    "StuckParams",
]

INTEGER_STREAMS = frozenset({IR.name, ENCODERS.name, WRENCH.name})
"""Streams whose device speaks whole counts: a faulted value is rounded to a whole number too."""


class StreamFault:
    """Base of the fault models: the targeted elements' valid range, clipping and rounding.

    Subclasses implement :meth:`corrupt`; :meth:`begin` records the targets' limits
    (``low``, ``high``) and the occurrence's first time (``t0_ns``).
    """

    history = 0
    may_leave_unchanged = True

    def __init__(self, params: Strict, stream: Stream) -> None:
        self.params = params
        self.stream = stream
        self.integer = stream.name in INTEGER_STREAMS
        self._all_low = np.asarray(stream.low, dtype=float)
        self._all_high = np.asarray(stream.high, dtype=float)
        self.low = self._all_low
        self.high = self._all_high
        self.t0_ns = 0

    def begin(self, index: np.ndarray, t_ns: int, rng: np.random.Generator, history: Sequence[np.ndarray]) -> None:
        self.low, self.high = self._all_low[index], self._all_high[index]
        self.t0_ns = t_ns
        self.every = np.ones(len(index), dtype=bool)
        """The failed mask of a fault that fails every targeted value (shared, not to be changed)."""

    def device(self, value: np.ndarray) -> np.ndarray:
        """``value`` as the device could read it: whole counts where it speaks integers, clipped
        into the valid range (NaN stays NaN)."""
        if self.integer:
            value = np.rint(value, out=value)
        return np.minimum(np.maximum(value, self.low, out=value), self.high, out=value)

    def corrupt(self, value: np.ndarray, t_ns: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _all(self, value: np.ndarray) -> np.ndarray:
        return self.every


class BiasParams(Strict):
    offset: float = Field(..., description="added to every targeted element (the stream's unit)")
    """Offset added to every targeted element (the stream's own unit)."""


@register_fault("bias", BiasParams)
class Bias(StreamFault):
    """A constant offset on every targeted element, clipped into the stream's valid range."""

    def corrupt(self, value, t_ns, rng):
        value += self.params.offset
        return self.device(value), self._all(value)


class StuckParams(Strict):
    value: Optional[float] = None
    """The value it is stuck at (the stream's unit); null: the last healthy value before the
    fault began (at a run's first sample, that sample's)."""


@register_fault("stuck", StuckParams)
class Stuck(StreamFault):
    """Stuck-at: every targeted element holds one value for the whole occurrence."""

    history = 1

    def __init__(self, params: StuckParams, stream: Stream) -> None:
        super().__init__(params, stream)
        if params.value is not None and not (min(stream.low) <= params.value <= max(stream.high)):
            raise ValueError(f"params.value: {params.value:g} is outside the range of {stream.name} "
                             f"({min(stream.low):g}..{max(stream.high):g})")
        self._held: np.ndarray | None = None
        self._last: np.ndarray | None = None

    def begin(self, index, t_ns, rng, history):
        super().begin(index, t_ns, rng, history)
        if self.params.value is not None:
            self._held = self.device(np.full(len(index), float(self.params.value)))
        else:
            self._held = None if not history else np.array(history[-1], dtype=float).ravel()[index]

    def corrupt(self, value, t_ns, rng):
        if self._held is None:
            self._held = value.copy()
        return self._held.copy(), self._all(value)


class DeadParams(Strict):
    reads: Literal["zero", "floor"] = "zero"
    """What a dead device reads: 0 (clipped into the range), or the bottom of the stream's range."""


@register_fault("dead", DeadParams)
class Dead(StreamFault):
    """A dead device: reads 0 (or the floor of its range) whatever happens."""

    def begin(self, index, t_ns, rng, history):
        super().begin(index, t_ns, rng, history)
        self._level = self.low.copy() if self.params.reads == "floor" else np.minimum(np.maximum(0.0, self.low), self.high)

    def corrupt(self, value, t_ns, rng):
        return self._level.copy(), self._all(value)


class CoveredParams(Strict):
    cover: Literal["white", "black"] = "white"
    """white: a reflecting cover on the sensor, which saturates; black: a light-absorbing cap,
    which blinds it to its ambient floor."""
    saturated_counts: float = Field(1020.0, ge=900, le=1023)
    """Mean reading under a white cover (counts)."""
    ambient_counts: tuple[float, float] = (50.0, 80.0)
    """Range the blind level of each covered sensor is drawn from, per occurrence (counts)."""
    noise_std_counts: float = Field(2.0, ge=0)
    """Noise on the covered reading (counts)."""

    @model_validator(mode="after")
    def _ambient(self) -> "CoveredParams":
        lo, hi = self.ambient_counts
        if not 0 <= lo <= hi <= 1023:
            raise ValueError("ambient_counts must satisfy 0 <= min <= max <= 1023")
        return self


@register_fault("covered", CoveredParams)
class Covered(StreamFault):
    """An IR sensor covered: saturated near 1023 (white cover) or blind at ambient (black cap)."""

    def __init__(self, params: CoveredParams, stream: Stream) -> None:
        if stream.name != IR.name:
            raise ValueError(f"covered applies to the IR ring ({IR.name}), not {stream.name}")
        super().__init__(params, stream)
        self._level = np.zeros(0)

    def begin(self, index, t_ns, rng, history):
        super().begin(index, t_ns, rng, history)
        p = self.params
        self._level = (np.full(len(index), p.saturated_counts) if p.cover == "white"
                       else rng.uniform(*p.ambient_counts, size=len(index)))

    def corrupt(self, value, t_ns, rng):
        observed = self._level + self.params.noise_std_counts * rng.standard_normal(value.shape)
        return self.device(observed), self._all(value)


class ReplaceParams(Strict):
    low: Optional[float] = None
    """Smallest replacement (the stream's unit); null: the bottom of the device range."""
    high: Optional[float] = None
    """Largest replacement; null: the top of the device range."""
    hold: bool = False
    """Draw one wrong value per occurrence and keep it (a plausible but false reading), instead of
    a new one at every sample (garbage)."""

    @model_validator(mode="after")
    def _order(self) -> "ReplaceParams":
        if self.low is not None and self.high is not None and self.high < self.low:
            raise ValueError(f"high ({self.high:g}) must not be below low ({self.low:g})")
        return self


@register_fault("replace", ReplaceParams)
class Replace(StreamFault):
    """Replaced by an arbitrary value drawn uniformly in the device range (whole counts on integer
    streams: ``floor(uniform(low, high + 1))``, as the dissertation's corrupted F/T values)."""

    def __init__(self, params: ReplaceParams, stream: Stream) -> None:
        super().__init__(params, stream)
        lo, hi = min(stream.low), max(stream.high)
        for key in ("low", "high"):
            v = getattr(params, key)
            if v is not None and not lo <= v <= hi:
                raise ValueError(f"params.{key}: {v:g} is outside the range of {stream.name} ({lo:g}..{hi:g})")
        self._held: np.ndarray | None = None

    def begin(self, index, t_ns, rng, history):
        super().begin(index, t_ns, rng, history)
        p = self.params
        if p.low is not None:
            self.low = np.maximum(self.low, p.low)
        if p.high is not None:
            self.high = np.minimum(self.high, p.high)
        self._held = None

    def _draw(self, n: int, rng: np.random.Generator) -> np.ndarray:
        if self.integer:  # floor(uniform(low, high + 1)), as predictor.study.data.corrupt draws
            return np.minimum(np.floor(self.low + (self.high + 1.0 - self.low) * rng.random(n)), self.high)
        return self.low + (self.high - self.low) * rng.random(n)

    def corrupt(self, value, t_ns, rng):
        if not self.params.hold:
            return self._draw(value.size, rng), self._all(value)
        if self._held is None:
            self._held = self._draw(value.size, rng)
        return self._held.copy(), self._all(value)


class SpikeParams(Strict):
    magnitude: float = Field(..., gt=0)
    """Size of the outlier (the stream's unit)."""
    sign: Literal["random", "positive", "negative"] = "random"
    """Direction of each spike: drawn per element and sample, or always up, or always down."""


@register_fault("spike", SpikeParams)
class Spike(StreamFault):
    """Outliers of ± ``magnitude`` on every sample of the occurrence (clipped into the range); a
    schedule of zero-length occurrences gives single-sample spikes."""

    def corrupt(self, value, t_ns, rng):
        p = self.params
        if p.sign == "random":
            step = np.where(rng.random(value.shape) < 0.5, -p.magnitude, p.magnitude)
        else:
            step = p.magnitude if p.sign == "positive" else -p.magnitude
        value += step
        return self.device(value), self._all(value)


class DriftParams(Strict):
    mode: Literal["ramp", "random_walk"] = "ramp"
    """ramp: the offset grows at ``rate_per_s``; random_walk: it takes Gaussian steps of
    ``std_per_sqrt_s`` times the square root of the time between samples."""
    rate_per_s: float = 0.0
    """Growth of the ramp (the stream's unit per second)."""
    std_per_sqrt_s: float = Field(0.0, ge=0)
    """Random walk intensity (the stream's unit per square root of a second)."""

    @model_validator(mode="after")
    def _some_drift(self) -> "DriftParams":
        if self.mode == "ramp" and self.rate_per_s == 0:
            raise ValueError("a ramp needs rate_per_s (non-zero)")
        if self.mode == "random_walk" and self.std_per_sqrt_s == 0:
            raise ValueError("a random walk needs std_per_sqrt_s (> 0)")
        return self


@register_fault("drift", DriftParams)
class Drift(StreamFault):
    """An offset that starts at 0 when the occurrence begins and drifts (ramp or random walk)."""

    def begin(self, index, t_ns, rng, history):
        super().begin(index, t_ns, rng, history)
        self._offset = np.zeros(len(index))
        self._last_ns = t_ns

    def corrupt(self, value, t_ns, rng):
        p = self.params
        if p.mode == "ramp":
            offset = p.rate_per_s * (t_ns - self.t0_ns) * 1e-9
        else:
            dt = max(0, t_ns - self._last_ns) * 1e-9
            self._offset = self._offset + p.std_per_sqrt_s * math.sqrt(dt) * rng.standard_normal(value.shape)
            offset = self._offset
        self._last_ns = t_ns
        value += offset
        return self.device(value), self._all(value)


class NoiseParams(Strict):
    std: float = Field(..., gt=0)
    """Standard deviation of the added Gaussian noise (the stream's unit)."""


@register_fault("noise", NoiseParams)
class Noise(StreamFault):
    """A noise burst: Gaussian noise of ``std`` on every sample of the occurrence."""

    def corrupt(self, value, t_ns, rng):
        value += self.params.std * rng.standard_normal(value.shape)
        return self.device(value), self._all(value)


@register_fault("dropout", NoParams)
class Dropout(StreamFault):
    """A missing value: NaN on every targeted element.

    The masker sees the NaN and must replace it; with the pass-through masker a NaN on a stream a
    controller reads (the encoders, a command) stops the run with a located error naming the
    stream and the time (see :meth:`cell.twin.Twin.tick`); on the IR ring it is recorded as is.
    """

    may_leave_unchanged = False

    def corrupt(self, value, t_ns, rng):
        return np.full(value.shape, np.nan), self._all(value)


class GainParams(Strict):
    factor: float
    """Scale applied to every targeted element (dimensionless; 1 changes nothing)."""


@register_fault("gain", GainParams)
class Gain(StreamFault):
    """A wrong gain: the value scaled by ``factor`` (clipped into the range)."""

    def corrupt(self, value, t_ns, rng):
        value *= self.params.factor
        return self.device(value), self._all(value)


@register_fault("sign_flip", NoParams)
class SignFlip(StreamFault):
    """The sign reversed (a swapped motor lead, a wrong direction bit): for signed streams, the
    wheel and joint commands and the encoders."""

    def __init__(self, params: NoParams, stream: Stream) -> None:
        if min(stream.low) >= 0:
            raise ValueError(f"sign_flip needs a signed stream; {stream.name} reads {min(stream.low):g}..{max(stream.high):g}")
        super().__init__(params, stream)

    def corrupt(self, value, t_ns, rng):
        np.negative(value, out=value)
        return self.device(value), self._all(value)


class DelayParams(Strict):
    samples: int = Field(..., ge=1, le=1000)
    """How many samples of the stream late the observed value is (a stale reading, a slow bus)."""


@register_fault("delay", DelayParams)
class Delay(StreamFault):
    """A late value: the healthy value of ``samples`` samples ago (the oldest known at a run's start)."""

    def __init__(self, params: DelayParams, stream: Stream) -> None:
        super().__init__(params, stream)
        self.history = params.samples
        self._buffer: deque = deque()

    def begin(self, index, t_ns, rng, history):
        super().begin(index, t_ns, rng, history)
        k = self.params.samples
        self._buffer = deque((np.array(h, dtype=float).ravel()[index] for h in history[-k:]), maxlen=k + 1)

    def corrupt(self, value, t_ns, rng):
        self._buffer.append(value.copy())
        return self._buffer[0].copy(), self._all(value)
