"""What the service answers, and the errors it raises for a call it cannot answer."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from common.errors import UserError
from common.streams import StreamError

__all__ = ["ServiceError", "Verdict"]


class ServiceError(UserError, StreamError):
    """A call the service cannot answer: an unknown or unregistered stream, a value of the wrong
    shape, a malformed message or dataset file. The message names the stream (or the file). (A
    model file that cannot be used is a :class:`predictor.modelfile.ModelFileError`.)"""


class Verdict(NamedTuple):
    """The service's answer for one value of a stream (an immutable named tuple: cheap to make
    on the hot path).

    Attributes:
        stream: the stream (``agv/ir``).
        t_ns: simulated time of the value (ns).
        failed: ``(shape)`` bool, the values the service holds failed.
        masked: ``(shape)`` float, the value with failed elements replaced by expected ones;
            always finite and inside the stream's valid range.
        expected: ``(shape)`` float, what the service expected each element to read.
        score: ``(shape)`` float in 0..1, how failed each element looks (the flag is
            ``score >= threshold`` of the stream's detector, or a rule: NaN, out of range,
            a command away from the shared desired one).
    """

    stream: str
    t_ns: int
    failed: np.ndarray
    masked: np.ndarray
    expected: np.ndarray
    score: np.ndarray

    def as_dict(self) -> dict:
        """Plain-JSON form (lists of numbers and booleans), as the endpoint sends it."""
        return {
            "stream": self.stream,
            "t_ns": int(self.t_ns),
            "failed": self.failed.tolist(),
            "masked": self.masked.tolist(),
            "expected": self.expected.tolist(),
            "score": self.score.tolist(),
        }
