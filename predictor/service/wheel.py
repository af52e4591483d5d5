"""The ``wheel_command`` watcher: the AGV's wheel commands, a :class:`~predictor.service.command.
CommandWatcher` that also hears the encoder counts.

The Khepera's position mode computes each wheel command from the encoder counts,
``command = plan term - WHEEL_FEEDBACK_GAIN * counts``. Without a shared desired command, where
the service watches ``agv/encoders`` too, the fallback gates the command plus the settings'
``wheel_feedback_gain`` times the latest masked counts, which follows the plan alone, at
``wheel_gate`` deviations of a filter with white-noise acceleration ``wheel_q``. With a gain of
0, or without the encoders, it gates the command alone, as any command.
"""

from __future__ import annotations

from common.streams import ENCODERS, Stream
from predictor.service.command import CommandWatcher
from predictor.service.protocol import Listener, register_watcher
from predictor.service.settings import ServiceSettings

__all__ = ["WheelCommandWatcher"]


@register_watcher("wheel_command")
class WheelCommandWatcher(CommandWatcher):
    """Wheel commands, their fallback closed on the encoder counts when those are watched."""

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self._loop = (settings.wheel_feedback_gain, settings.wheel_gate, settings.wheel_q)
        self.listens = (ENCODERS.name,) if settings.wheel_feedback_gain > 0 else ()

    def connect(self, stream: str) -> Listener | None:
        """The encoder counts are registered: close the fallback's loop on them."""
        self.close_loop(*self._loop)
        return self.feedback_value
