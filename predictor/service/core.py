"""The predictor service: one object that watches every stream, flags failed values, replaces
them with expected ones, classifies grasps and learns while the cell runs.

:class:`PredictorService` registers streams from the catalogue (:mod:`common.streams`) and
answers ``observe(stream, t_ns, values) -> Verdict`` for one value of one stream. It is also the
Twin's masker (``mask``, ``take_events``, ``plan``, ``feedback``), registered as ``service`` in
:data:`predictor.maskers.MASKERS`, so a mission chooses it with
``predictor: {masker: service, mode: off | flag | mask}``.

Bad input never crashes it: NaN, infinities and values outside the stream's valid range are
flagged and masked; a value of the wrong shape, a non-numeric value or a stream that is unknown
or not registered is a :class:`~predictor.service.verdict.ServiceError` naming the stream; any
other well-formed call gets a verdict. Learning is prequential: a value is judged first, then
the feedback for it (``learn``/``feedback``) is stored, and a learning step runs every
``learn_every`` feedback values, outside ``observe``. Memory is bounded (fixed buffers), and so
is the work per observe (fixed-size arrays, no growing history).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Optional

import numpy as np
from pydantic import Field

from common.config import Strict
from common.events import Event
from common.streams import CATALOGUE, ENCODERS, GRASP_EVENTS, IR, JOINT_CMD, WHEEL_CMD, WRENCH, StreamError
from common.streams import stream as catalogue_stream
from predictor.service.grasp_monitor import GraspMonitor
from predictor.service.ir import IRWatcher
from predictor.service.verdict import ServiceError, Verdict
from predictor.service.watchers import CommandWatcher, HistoryWatcher, StepWatcher, Watcher, none_failed

__all__ = ["PredictorService", "ServiceSettings"]


WHEEL_Q = 1e6
"""White-noise acceleration variance of the wheel fallback's filter (speed units²/s³): the plan
term's rate changes by up to about 2.5 units per 25 ms period at a profile's corners (0.62 at
the median, 3.3 at most on ``service_wheel``)."""


class ServiceSettings(Strict):
    """The service's settings (a mission's ``predictor.params`` for masker ``service``)."""

    model: Optional[str] = None
    """A service model file to warm-start from (``celltwin service fit``); null: cold start."""
    streams: tuple[str, ...] = tuple(CATALOGUE)
    """Streams to watch (catalogue names)."""
    false_alarm: float = Field(0.005, gt=0, lt=0.5)
    """Target false-alarm rate per clean IR value of the learned threshold."""
    learn_every: int = Field(200, ge=1)
    """Feedback values of a stream between its learning steps."""
    command_tolerance: float = Field(1e-6, ge=0)
    """Largest |observed - desired| of a command that is still healthy (the command's unit)."""
    command_gate: float = Field(6.0, gt=0)
    """Without a shared desired command: innovation standard deviations that flag a command."""
    wheel_feedback_gain: float = Field(0.2, ge=0)
    """Without a shared desired command, with ``agv/encoders`` watched too: the wheel
    controller's gain on the encoder counts (speed units per pulse; the Khepera's position mode:
    kp 20/s times 0.01 units per pulse/s, kept equal by hand: the service does not import the
    robot). The fallback gates the command plus this times the counts, which follows the plan
    alone; 0, or without the encoders: the command alone, at ``command_gate``."""
    wheel_gate: float = Field(3.0, gt=0)
    """Without a shared desired command: innovation standard deviations that flag a wheel command
    (the gate on the command plus the counts term)."""
    onset_counts: float = Field(20.0, gt=0)
    """Force deviation (norm, F/T counts) that starts a grasp window (20 counts: 3.3 N, the
    robot's own rule, :class:`robots.grasp_skill.DetectorConfig`)."""
    torque_counts: float = Field(30.0, gt=0)
    """Torque deviation (norm, F/T counts) that starts a grasp window (30 counts: 0.5 N·m)."""
    map_gate: float = Field(3.4, gt=0)
    """An IR reading this many deviations from the map's prediction is failed (the prediction's
    own deviation beside the sensor's noise)."""
    map_gate_flagged: float = Field(2.2, gt=0)
    """The map gate of a sensor whose previous reading was failed (a fault tends to last: a
    replacement or a cap that landed once beyond the gate is watched closer until a reading
    falls back inside this one)."""
    map_trust: float = Field(3.0, ge=0)
    """Where the map's prediction is good to this many times the sensor's noise, it alone decides."""
    seed: int = Field(0, ge=0)
    """Initial weights of the learned detectors."""


class _Tally:
    """Prequential counts of one stream: verdicts judged against the feedback that followed."""

    __slots__ = ("tp", "fp", "fn", "tn", "curve", "_window")

    def __init__(self) -> None:
        self.tp = self.fp = self.fn = self.tn = 0
        self.curve: list[tuple[int, float]] = []
        """(t_ns, per-value accuracy over the last 200 feedback values) every 200 values."""
        self._window = [0, 0]

    def add(self, t_ns: int, flags: np.ndarray, truth: np.ndarray) -> None:
        tp = int((flags & truth).sum())
        fp = int((flags & ~truth).sum())
        fn = int((~flags & truth).sum())
        self.tp += tp
        self.fp += fp
        self.fn += fn
        self.tn += truth.size - tp - fp - fn
        self._window[0] += truth.size - fp - fn
        self._window[1] += 1
        if self._window[1] >= 200:
            self.curve.append((t_ns, self._window[0] / (self._window[1] * truth.size)))
            self._window = [0, 0]

    def as_dict(self) -> dict[str, Any]:
        pos, neg = self.tp + self.fn, self.fp + self.tn
        return {"tp": self.tp, "fp": self.fp, "fn": self.fn, "tn": self.tn,
                "recall": self.tp / pos if pos else None, "false_alarm": self.fp / neg if neg else None}


class _Slot:
    """A registered stream: its watcher and its checks, looked up once per observe."""

    __slots__ = ("name", "watcher", "low", "high", "low_list", "high_list", "all_valid", "mid", "shape", "last_flags",
                 "tally", "follower")

    def __init__(self, name: str, watcher: Watcher) -> None:
        s = catalogue_stream(name)
        self.name, self.watcher = name, watcher
        low, high = s.bounds
        self.low, self.high = low.reshape(-1), high.reshape(-1)
        self.low_list, self.high_list = self.low.tolist(), self.high.tolist()
        self.all_valid = none_failed(self.low.size)  # the "invalid" mask of every valid value, shared
        self.mid = 0.5 * (self.low + self.high)
        self.shape = s.shape
        self.last_flags: np.ndarray | None = None
        self.tally = _Tally()
        self.follower: Callable[[int, np.ndarray], None] | None = None
        """Called with every masked value: another stream's detector that uses this one."""


class PredictorService:
    """Flags and masks failed values of every registered stream; classifies grasps; learns online.

    Args:
        settings: a :class:`ServiceSettings` (or the dict of one); default settings if None.
    """

    def __init__(self, settings: ServiceSettings | Mapping[str, Any] | None = None) -> None:
        if settings is None:
            settings = ServiceSettings()
        elif not isinstance(settings, ServiceSettings):
            settings = ServiceSettings.model_validate(dict(settings))
        self.settings = settings
        self._slots: dict[str, _Slot] = {}
        self.grasp_outcomes: list[tuple[Optional[str], str]] = []
        """(predicted, staged) class of every grasp window with feedback, in order."""
        self._pending_grasp: list[Event] = []
        """Grasp verdicts decided and not yet paired with a staged outcome (feedback)."""
        self._awaiting: list[tuple[int, int, str]] = []
        """Staged outcomes (approach start, outcome time, class) not yet paired with a verdict."""
        self._undelivered: list[Event] = []
        """Grasp verdicts decided and not yet handed out by :meth:`take_events`."""
        for name in settings.streams:
            self.register(name)

    # registration ------------------------------------------------------------------------------
    def register(self, name: str) -> Watcher:
        """Watch stream ``name`` (a catalogue name) with its detector; returns the detector."""
        try:
            s = catalogue_stream(name)
        except StreamError as exc:
            raise ServiceError(str(exc)) from None
        cfg = self.settings
        if name == IR.name:
            watcher: Watcher = IRWatcher(s, false_alarm=cfg.false_alarm, learn_every=cfg.learn_every,
                                         map_gate=cfg.map_gate, map_gate_flagged=cfg.map_gate_flagged,
                                         map_trust=cfg.map_trust, seed=cfg.seed)
        elif name == WRENCH.name:
            watcher = GraspMonitor(s, onset_counts=cfg.onset_counts, torque_counts=cfg.torque_counts)
        elif s.kind == "command":
            watcher = CommandWatcher(s, tolerance=cfg.command_tolerance, gate=cfg.command_gate)
        else:
            watcher = StepWatcher(s)
        self._slots[name] = _Slot(name, watcher)
        if JOINT_CMD.name in self._slots and WRENCH.name in self._slots:
            # the grasp monitor takes its baseline at the start of each arm motion
            self._slots[JOINT_CMD.name].follower = self._slots[WRENCH.name].watcher.command
        if (name in (ENCODERS.name, WHEEL_CMD.name) and ENCODERS.name in self._slots and WHEEL_CMD.name in self._slots
                and cfg.wheel_feedback_gain > 0):
            # the wheel controller's next command is computed from these counts
            wheel = self._slots[WHEEL_CMD.name].watcher
            wheel.close_loop(cfg.wheel_feedback_gain, cfg.wheel_gate, WHEEL_Q)
            self._slots[ENCODERS.name].follower = wheel.feedback
        return watcher

    @property
    def streams(self) -> tuple[str, ...]:
        """Registered streams."""
        return tuple(self._slots)

    def watcher(self, name: str) -> Watcher:
        """The detector of a registered stream."""
        return self._slot(name).watcher

    def _slot(self, name: str) -> _Slot:
        slot = self._slots.get(name)
        if slot is None:
            if name not in CATALOGUE:
                raise ServiceError(f"unknown stream {name!r}; streams: {', '.join(CATALOGUE)}")
            raise ServiceError(f"stream {name!r} is not registered with this service (registered: {', '.join(self._slots)})")
        return slot

    # the hot path ------------------------------------------------------------------------------
    def observe(self, stream: str, t_ns: int, values) -> Verdict:
        """The verdict on one value of ``stream`` at simulated time ``t_ns`` (ns).

        ``values``: the stream's shape, in its unit; NaN, infinities and out-of-range elements
        are flagged and masked. A wrong shape, a non-numeric value or an unknown stream is a
        ServiceError naming the stream.
        """
        slot = self._slots.get(stream)
        if slot is None:
            slot = self._slot(stream)
        try:
            v = np.asarray(values, dtype=float)
        except (TypeError, ValueError):
            raise ServiceError(f"{stream}: a value must be {slot.shape} numbers, got {type(values).__name__}") from None
        if v.shape != slot.shape:
            raise ServiceError(f"{stream}: expected shape {slot.shape}, got {v.shape}")
        # the range check on Python floats (a few values: cheaper than numpy calls); NaN fails it
        if all(lo <= x <= hi for x, lo, hi in zip(v.ravel().tolist(), slot.low_list, slot.high_list)):
            failed, expected, score = slot.watcher.observe(t_ns, v, slot.all_valid)
            # nothing flagged (the watcher returned the shared empty mask): the value is its own mask
            masked = v if failed is slot.all_valid else np.where(failed, expected, v)
        else:
            invalid = ~((v >= slot.low) & (v <= slot.high))
            failed, expected, score = slot.watcher.observe(t_ns, v, invalid)
            # keep the promise: finite and in range, whatever a detector let through
            masked = np.where(failed, expected, v)
            masked = np.clip(np.where(np.isfinite(masked), masked, slot.mid), slot.low, slot.high)
        slot.last_flags = failed
        if slot.follower is not None:
            slot.follower(t_ns, masked)
        return Verdict(stream, t_ns, failed, masked, expected, score)

    def plan(self, stream: str, t_ns: int, desired) -> None:
        """The planner's desired command for ``t_ns``, shared before the fault layer."""
        self._slot(stream).watcher.plan(t_ns, desired)

    def expect(self, stream: str, t_ns: int, expected, std=0.0) -> None:
        """An expected value for the next observe at ``t_ns`` from outside the service (the IR
        reading predicted from a pose estimate and the map), with its error's deviation."""
        slot = self._slot(stream)
        watcher = slot.watcher
        if not hasattr(watcher, "expect"):
            raise ServiceError(f"{stream}: its detector takes no outside expectation")
        size = watcher.stream.size
        try:
            e = np.asarray(expected, dtype=float).reshape(-1)
            s = np.asarray(std, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ServiceError(f"{stream}: expectation: not numbers ({exc})") from None
        if e.shape != (size,) or s.shape not in ((), (size,)):
            raise ServiceError(f"{stream}: expectation: expected {size} values and one std or {size}, "
                               f"got {e.shape[0]} and {s.shape or 'one'}")
        if not (np.isfinite(e).all() and np.isfinite(s).all() and (s >= 0).all()):
            raise ServiceError(f"{stream}: expectation: values must be finite and std non-negative")
        watcher.expect(t_ns, e, s)

    def trigger_window(self, t_ns: int) -> None:
        """Start a grasp window with the next ``arm/wrench`` sample (an onset chosen outside)."""
        self._slot(WRENCH.name).watcher.trigger(t_ns)

    def reset_history(self) -> None:
        """Forget recent values of every stream (a new episode); keep what was learned."""
        for slot in self._slots.values():
            reset = getattr(slot.watcher, "reset_history", None)
            if reset is not None:
                reset()
            if isinstance(slot.watcher, HistoryWatcher):
                slot.watcher.kf.reset()
            slot.last_flags = None

    # learning ----------------------------------------------------------------------------------
    def learn(self, stream: str, t_ns: int, failed, kind=None) -> None:
        """Feedback for the last value of ``stream``: which elements were failed (bool, its shape)
        and, optionally, the fault kind of each. Judged against the verdict first (prequential)."""
        slot = self._slot(stream)
        truth = np.asarray(failed, dtype=bool)
        if truth.shape != slot.shape:
            raise ServiceError(f"{stream}: feedback expected shape {slot.shape}, got {truth.shape}")
        if slot.last_flags is not None:
            slot.tally.add(t_ns, slot.last_flags, truth)
        slot.watcher.learn(t_ns, truth, np.zeros(slot.shape, dtype=int) if kind is None else np.asarray(kind))

    def feedback(self, topic: str, t_ns: int, truth: Mapping[str, Any]) -> None:
        """The Twin's learning feedback: a stream's ``{"failed", "kind"}``, or a grasp event's data
        (its ``label`` or ``class``, and ``start_ns``, when its approach started: the outcome is
        paired with the verdict of a window that started since, see :meth:`_pair`)."""
        if topic == GRASP_EVENTS:
            staged = truth.get("class", truth.get("label"))
            if staged is None:
                return
            start = truth.get("start_ns")
            self._awaiting.append((-1 if start is None else int(start), int(t_ns), str(staged)))
            # a verdict decided on this very sample counts too: the Twin takes events after the
            # unit's feedback
            self._collect_grasp()
            return
        if topic in self._slots:
            self.learn(topic, t_ns, truth["failed"], truth.get("kind"))

    def report(self) -> dict[str, Any]:
        """Prequential figures so far: per stream, the flags judged against the feedback."""
        out: dict[str, Any] = {name: slot.tally.as_dict() for name, slot in self._slots.items()}
        if self.grasp_outcomes:
            out["grasp"] = {"windows": len(self.grasp_outcomes),
                            "accuracy": float(np.mean([p == t for p, t in self.grasp_outcomes]))}
        return out

    def curve(self, stream: str) -> list[tuple[int, float]]:
        """The prequential per-value accuracy curve of ``stream`` (t_ns, accuracy)."""
        return list(self._slot(stream).tally.curve)

    # the Twin's masker -------------------------------------------------------------------------
    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(masked, flags)`` of one value (the Twin's Masker); unregistered streams pass unflagged."""
        if stream not in self._slots:
            return value, np.zeros(np.shape(value), dtype=bool)
        v = self.observe(stream, t_ns, value)
        return v.masked, v.failed

    def take_events(self) -> Sequence[Event]:
        """Grasp verdicts decided since the last call (on ``predictor/events``)."""
        self._collect_grasp()
        events, self._undelivered = self._undelivered, []
        return events

    def _collect_grasp(self) -> None:
        """Move the verdicts the grasp monitor decided into the pending and undelivered lists."""
        slot = self._slots.get(WRENCH.name)
        if slot is not None:
            events = slot.watcher.take_events()
            self._undelivered.extend(events)
            self._pending_grasp.extend(events)
            del self._pending_grasp[:-16]  # bounded: verdicts never confirmed are dropped
        self._pair(None if slot is None else slot.watcher)

    def _pair(self, monitor: GraspMonitor | None) -> None:
        """Pair each staged outcome, oldest first, with the verdict whose window started during
        its approach (from the approach's start to the outcome): the service's own onset may
        come a few samples after the robot's, so its verdict may be decided after the outcome
        arrives, and the outcome waits for it while the monitor is collecting that window. An
        outcome without a verdict of its approach is paired with none (read as normal);
        verdicts whose window started before the approach are left unpaired."""
        since = None if monitor is None else monitor.collecting_since()
        while self._awaiting:
            start, end, staged = self._awaiting[0]
            pending = self._pending_grasp
            while pending and pending[0].data.get("window_start_ns", end) < start:
                pending.pop(0)  # from before this approach: no outcome claims it
            if pending and pending[0].data.get("window_start_ns", end) <= end:
                predicted = pending.pop(0).data.get("class")
            elif since is not None and start <= since <= end:
                return  # its verdict is on the way
            else:
                predicted = None
            self._awaiting.pop(0)
            self.grasp_outcomes.append((predicted, staged))
