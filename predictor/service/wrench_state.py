"""The state of the wrench watcher (:mod:`predictor.service.wrench`) between readings: what it
reads from the settings, hears from the joint commands (the servo model, the fingers), keeps of
the stream (the last accepted readings, the replay test, a late stream, a contact) and learns
(the offsets, the inertial shares, the spread: :class:`~predictor.service.wrench_learner.
WrenchLearner`), with the learning feedback and the model file's arrays. The judgment of each
reading is the watcher's own (:class:`~predictor.service.wrench.WrenchWatcher`)."""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np

from common.devices import WRIST_FT
from common.streams import JOINT_CMD, Stream
from predictor.service.protocol import Listener
from predictor.service.settings import ServiceSettings
from predictor.service.wrench_checks import LateStream, RecentRange, ReplayTest
from predictor.service.wrench_contact import ContactTracker
from predictor.service.wrench_front import MonitorFront
from predictor.service.wrench_grip import Fingers
from predictor.service.wrench_learner import WrenchLearner
from predictor.service.wrench_model import ServoWrench

__all__ = ["WrenchState"]


def _floats(attr: str, doc: str) -> property:
    """An array property over the learner's list of Python floats ``attr`` (what the fast path reads)."""
    return property(lambda self: np.array(getattr(self.learner, attr)),
                    lambda self, value: setattr(self.learner, attr, np.asarray(value, dtype=float).tolist()), doc=doc)


class WrenchState(MonitorFront):
    """What the wrench watcher (:class:`~predictor.service.wrench.WrenchWatcher`) holds between
    readings, and what it is told: the servo model on the joint commands, the fingers, the
    contact, the stream's history, what it learned and the feedback on it.

    From the settings: ``wrench_*`` (gates, floor, model error, the servo, the contact bounds,
    repeats, learning rate) and everything the grasp monitor reads.
    """

    listens = (JOINT_CMD.name,)

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self.model = ServoWrench(settings.wrench_servo_hz, settings.wrench_servo_frequency_hz,
                                 settings.wrench_servo_damping, settings.wrench_interpolated)
        s = settings
        self.gate, self.gate_flagged = s.wrench_gate, s.wrench_gate_flagged
        self.base_var = np.square(np.array(WRIST_FT.noise_std_counts)) + s.wrench_floor**2
        self.model_error = s.wrench_model_error
        self.replays = ReplayTest(s.wrench_repeat)
        self.fingers = Fingers(s)
        self.touch = ContactTracker(s, stream.period_ms * 1e-3, self.fingers)
        self.period_ns = stream.period_ms * 1e6
        self._zero = np.zeros(6)
        self._base_var = self.base_var.tolist()
        self.fast = True
        """Whether finite readings past the first run on Python floats (:meth:`_fast`); off, every
        reading takes the numpy path (the tests compare the two)."""
        self.closer = s.wrench_gate_flagged <= s.wrench_gate
        """Whether the gate after a flag is the closer one (the float path takes such readings)."""
        self._gates = [s.wrench_gate] * 6
        self.late = LateStream(s.wrench_delay_hold, s.wrench_delay_on_time, s.wrench_delay_margin, s.wrench_gate)
        self.recent = RecentRange(s.wrench_replace_lateral, s.wrench_replace_axial)
        self._share = self.recent.share.tolist()
        self.cap = s.wrench_spread_cap
        self.learner = WrenchLearner(s, self._base_var)
        self._inert_row = [0.0] * 6
        self.knows = False
        """Whether it has learned anything (read a wrench, or loaded what an earlier run learned)."""
        self._payload_row = np.zeros(6)
        self.reset_history()

    offset = _floats("offset", "The sensor's offsets against the model (6,) counts, learned from accepted readings.")
    gain = _floats("gain", "Per channel, the learned share of the servo model's inertial load the sensor reads (6,).")

    @property
    def spread(self) -> np.ndarray:
        """The learned variance of healthy residuals beyond the noise (6,) counts²
        (:class:`~predictor.service.wrench_learner.WrenchLearner`)."""
        return np.array(self.learner.spread)

    @spread.setter
    def spread(self, value) -> None:
        self.learner.set_spread(value)

    def connect(self, stream: str) -> Listener | None:
        """The arm's joint commands: the servo model runs on them, and the monitor hears them."""
        return self.command

    def command(self, t_ns: int, command: np.ndarray) -> None:
        fingers = self.fingers
        if fingers.command(float(command[7])) and (self.touch.held.any() or fingers.payload_kg):
            # they open: what they held goes, and its load with it
            self.offset, fingers.payload_kg = self.offset - self.touch.held, 0.0
            self.touch.held = np.zeros(6)
        self.model.command(t_ns, command)
        self.monitor.command(t_ns, command)

    def reset_history(self) -> None:
        self.model.reset()
        self.monitor.reset_history()
        self.seen = 0
        self.setting_ns: int | None = None
        """When the last reading that set the offsets came (ns)."""
        self.level: np.ndarray | None = None
        """The last accepted reading (counts)."""
        self.prev_flags = self.nothing
        self.prev_peak = 0.0
        """The largest deviation of the last failed reading's failed channels, less the gate for
        each reading accepted since (0: none failed, or in contact): a contact may start after a
        mild flag (a slow push crossing the gate on one channel first, a servo's jolt at a
        motion's start followed by a reading back at the model), not after a gross one (a fault
        in progress)."""
        self.prev_dev = np.zeros(6)
        self.touch.reset()
        self.failed_readings: deque[tuple[int, list[float]]] = deque(maxlen=max(self.touch.resume - 1, 1))
        """The last failed readings as read (ns, counts): those before a contact that starts on a
        trail of them (:meth:`contact_found`)."""
        self.fingers.reset()
        self.replays.reset()
        self.recent.reset()
        self.late.reset()

    def contact_found(self, t_ns: int) -> None:
        """A contact starts on the reading at ``t_ns``: one found on a trail of failed readings (a
        fault covered its start) hands the monitor those readings, each the sample right after the
        one before, so that its window opens where the contact began."""
        if not self.touch.resumed:
            return
        period, trail, t = self.period_ns, [], t_ns
        for t_prev, x in reversed(self.failed_readings):
            if not 0 < t - t_prev <= 1.5 * period:
                break
            trail.append((t_prev, x))
            t = t_prev
        if trail:
            self.monitor.backdate(trail[::-1])

    # learning --------------------------------------------------------------------------------
    def learn(self, t_ns: int, failed: np.ndarray, kind: np.ndarray) -> None:
        """A reading the feedback says was failed does not teach the offsets; one of the first
        readings, which set them, starts the setting over (a fault from the first reading on
        would otherwise stand as the sensor's offset), and the monitor's baseline with it (the
        faulted reading may be in it)."""
        if failed.any():
            self.learner.undo()
            if t_ns == self.setting_ns:
                self.seen = 0
                self.monitor.rebase()
        self.learner.undo_state = None

    def state(self, prefix: str) -> dict[str, np.ndarray]:
        """The offsets, the spread and the inertial share, once it has learned them (a watcher
        that has read no wrench holds nothing: the first readings of the next run set them)."""
        return self.learner.arrays(prefix) if self.knows else {}

    def load(self, arrays: Mapping[str, np.ndarray], prefix: str) -> None:
        """The offsets and spread of a file written by this watcher; a file written while the
        grasp monitor watched the wrench holds none, and the first readings set them."""
        if self.learner.load(arrays, prefix):
            self.knows = True
