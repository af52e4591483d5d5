"""The Twin: composes the world, the robots and the stream stages, and owns the tick.

One tick (see the project's DESIGN)::

    plan -> desired command -> faults (commands) -> predictor.mask -> actuators -> hooks -> physics step
    physics -> sensors (true) -> faults (observed) -> predictor.mask (masked + flags) -> controllers -> hooks
    every stage -> sink (values and events)

The Twin only orders these phases; it is the only caller of ``World.step``. Robots are wrapped
as :class:`Unit`\\ s. Sensors return what a healthy device would read; the Twin passes every
reading and every command through the same seam, :meth:`FaultLayer.apply`, which returns the
observed value and the events it caused, then through :meth:`Masker.mask`. Scenarios and
probes act through :class:`Hook`\\ s before and after the physics step. The defaults (no faults,
a pass-through masker, a sink that records nothing, no hooks) change nothing.

Anything that runs an episode (a mission, a staged grasp failure, a dataset generator, an
experiment, a bench script) runs it through :meth:`Twin.tick`, usually via
:meth:`Twin.run_episode`, which also drives the sink's lifecycle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Protocol, Sequence

import numpy as np

from cell.world import World
from common.errors import UserError
from common.events import Event
from common.streams import EXPECTED_STAGES, GRASP_EVENTS, GRASP_OUTCOME, MISSION_EVENTS, PHASE_EVENTS, STAGES, stream as catalogue_stream
from logs.sink import NullSink, RunInfo, Sink
from predictor.maskers import PassThrough

__all__ = ["FaultLayer", "Hook", "Masker", "MissingValueError", "NoFaults", "Sensor", "SensorSlot", "Twin", "Unit"]


class FaultLayer(Protocol):
    """The fault layer's seam, on commands and sensor readings alike."""

    def apply(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, Sequence[Event]]:
        """``(observed, events)`` for ``value`` of ``stream`` at ``t_ns``. Must not modify
        ``value`` in place; ``events`` is the ground truth of what it did (may be empty)."""
        ...

    def last_truth(self, stream: str) -> tuple[np.ndarray, np.ndarray]:
        """Ground truth of the last value of ``stream`` through :meth:`apply`: ``(failed, kind)``
        of the stream's shape (kind: an index into the layer's fault kinds, -1 for none)."""
        ...


class MissingValueError(UserError):
    """A missing value (NaN, a fault's dropout) reached a unit's controllers or actuators: the
    masker let it through (the pass-through masker does), and no controller can act on it.
    :attr:`stream` names the stream it came on."""

    def __init__(self, message: str, stream: str) -> None:
        super().__init__(message)
        self.stream = stream

    def __reduce__(self):  # whole across processes (a sweep's workers)
        return type(self), (str(self), self.stream)


def _missing(unit: "Unit", stream: str, t_ns: int, what: str) -> str:
    return (f"{stream} at t = {t_ns * 1e-9:.3f} s: a missing value (NaN) reached the {unit.name}'s {what}; "
            f"a dropout on a stream a controller uses needs a masker that replaces missing values "
            f"(predictor.masker), or target a stream no controller reads")


class NoFaults:
    """The seam when no fault is configured: every value passes unchanged, no event."""

    def apply(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, Sequence[Event]]:
        return value, ()

    def last_truth(self, stream: str) -> tuple[np.ndarray, np.ndarray]:
        shape = catalogue_stream(stream).shape
        return np.zeros(shape, dtype=bool), np.full(shape, -1)


class Masker(Protocol):
    """The predictor service's slot: flags failed values and replaces them with expected ones."""

    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(masked, flags)``: ``masked`` finite, of ``value``'s shape; ``flags`` bool, the same shape."""
        ...

    def take_events(self) -> Sequence[Event]:
        """Events decided since the last call (grasp verdicts...); the Twin asks once per tick."""
        ...

    def plan(self, stream: str, t_ns: int, desired: np.ndarray) -> None:
        """The planner's desired command, shared before it goes through the fault layer (when
        the mission shares it: ``predictor.share_desired``). On :data:`common.streams.PHASE_EVENTS`
        ``desired`` is the arm's new skill phase instead, ``{"phase": name, "problems": [n, ...]}``,
        shared at each change before the phase's first command; a masker that has no use for it
        ignores it."""
        ...

    def expect(self, stream: str, t_ns: int, expected: np.ndarray, std: np.ndarray) -> None:
        """The reading a unit expects next on ``stream`` at ``t_ns``, with the standard deviation
        of that expectation, shared before the sensor is read (``predictor.share_expected``)."""
        ...

    def feedback(self, topic: str, t_ns: int, truth: Mapping[str, Any]) -> None:
        """Learning feedback, after the value was masked (predict first, then learn): for a
        stream, ``{"failed": (shape) bool, "kind": (shape) int}`` from the fault layer; for
        ``arm/grasp`` events, the event's data (the staged class). Only when the mission turns
        feedback on (``predictor.learn``): the one path from ground truth to the predictor."""
        ...


class Hook(Protocol):
    """A scenario or probe: acts on the world before the physics step and reads it after.

    Hooks see the Twin (its world, units and :meth:`Twin.emit`); they may place, move or push
    bodies and read any state, but do not step the world.
    """

    def before_step(self, twin: "Twin") -> None: ...

    def after_step(self, twin: "Twin") -> None: ...


class Sensor(Protocol):
    """A sensor as the Twin samples it: the healthy device value of its stream."""

    stream: str

    def sample(self, t_ns: int) -> np.ndarray:
        """One healthy reading at simulated time ``t_ns`` (fixed shape, device units)."""
        ...


@dataclass(frozen=True)
class SensorSlot:
    """A sensor and its period in whole physics steps."""

    sensor: Sensor
    steps: int


class Unit(Protocol):
    """A robot as the Twin drives it.

    Attributes:
        name: unit name (``arm``, ``agv``).
        command_stream: stream name of its command (``agv/wheel_cmd``).
        control_steps: control period in whole physics steps.
        sensors: its sensors with their periods.
        hooks: hooks the unit's own devices need around every physics step (the arm's
            per-step target interpolator); the Twin runs them before its other hooks.

    A unit whose controller runs skill phases also has ``phase``: ``(name, problems)``, the phase
    under way and the UCI problems its windows serve (``("transfer", (2, 3, 5))``); the Twin
    emits each change on :data:`common.streams.PHASE_EVENTS` (see :meth:`Twin.tick`). A unit
    whose skill judges its own grasps also has ``take_outcomes()``: the outcomes of the approaches
    ended since the last call, which the Twin emits on :data:`common.streams.GRASP_EVENTS` (kind
    :data:`common.streams.GRASP_OUTCOME`); they are the robot's own, not a staged truth, and reach no masker.
    """

    name: str
    command_stream: str
    control_steps: int
    sensors: tuple[SensorSlot, ...]
    hooks: tuple[Hook, ...]

    def plan(self, t_ns: int) -> np.ndarray:
        """The desired command for this control period (fixed shape, device units)."""
        ...

    def apply(self, command: np.ndarray) -> None:
        """Drive the actuators with ``command``; they hold it until the next control period,
        and for good once the unit is done (a done unit is no longer commanded)."""
        ...

    def observe(self, stream: str, t_ns: int, value: np.ndarray) -> None:
        """Feed a masked sensor value to the unit's controllers."""
        ...

    @property
    def done(self) -> bool: ...

    def summary(self) -> dict:
        """What the unit did, in plain figures (JSON-serialisable)."""
        ...


class _Stages:
    """The topics of one stream, spelled once: its four stages, and the two of an expected
    reading when the stream has them (None otherwise)."""

    __slots__ = ("stream", "true", "observed", "masked", "flags", "expected", "expected_std")

    def __init__(self, name: str) -> None:
        s = catalogue_stream(name)
        self.stream = name
        self.true, self.observed, self.masked, self.flags = (s.topic(stage) for stage in STAGES)
        self.expected, self.expected_std = (s.topic(stage) if stage in s.stages else None for stage in EXPECTED_STAGES)


@dataclass
class Twin:
    """Orders the phases of a tick over a world and its units; the only caller of ``world.step``."""

    world: World
    units: tuple[Unit, ...]
    faults: FaultLayer = field(default_factory=NoFaults)
    masker: Masker = field(default_factory=PassThrough)
    sink: Sink = field(default_factory=NullSink)
    hooks: tuple[Hook, ...] = ()
    share_desired: bool = False
    """Show the masker each planned command before the fault layer (:meth:`Masker.plan`)."""
    feedback: bool = False
    """Give the masker the fault layer's ground truth and the grasp events (:meth:`Masker.feedback`)."""
    share_expected: bool = False
    """Show the masker the reading a unit expects before each of its sensors is read
    (:meth:`Masker.expect`), for units that predict their readings (an ``expect(stream, t_ns)``
    method returning ``(expected, std)`` or None, as the AGV's localiser does)."""

    def __post_init__(self) -> None:
        self._due: list[tuple[int, Unit, Sensor, _Stages]] = [
            (slot.steps, unit, slot.sensor, _Stages(slot.sensor.stream)) for unit in self.units for slot in unit.sensors
        ]
        self._expects = {id(unit): getattr(unit, "expect", None) for unit in self.units}
        self._commands = [(unit, _Stages(unit.command_stream)) for unit in self.units]
        self._applied: dict[str, np.ndarray] = {}
        """The last command each command stream's unit applied: what it holds where a value is missing."""
        self._held: set[str] = set()
        """Command streams whose unit held a command (their mission event is out)."""
        self.hooks = tuple(hook for unit in self.units for hook in unit.hooks) + tuple(self.hooks)
        self._phases: dict[str, tuple | None] = {
            unit.name: None for unit in self.units if getattr(unit, "phase", None) is not None}
        """The last phase emitted, per unit that has phases (a unit whose ``phase`` is None shares none)."""
        self._judges = tuple(unit for unit in self.units if hasattr(unit, "take_outcomes"))
        """The units that judge their own grasps (``take_outcomes``)."""
        self.status: str | None = None
        """How the last :meth:`run_episode` ended (one of ``logs.sink.END_STATES``)."""

    @property
    def done(self) -> bool:
        """Every unit has finished its plan."""
        return all(unit.done for unit in self.units)

    def emit(self, event: Event) -> None:
        """Send an event to the sink (hooks and scenarios use this for their ground truth); with
        :attr:`feedback` on, grasp events also reach the masker as learning feedback."""
        self.sink.event(event)
        if self.feedback and event.topic == GRASP_EVENTS:
            self.masker.feedback(GRASP_EVENTS, event.t_ns, event.data)

    def tick(self) -> None:
        """One physics step with its command and sensing phases. A unit's change of skill phase
        (``unit.phase``) is shared before the commands are planned and after the hooks ran."""
        world = self.world
        tick, t_ns = world.tick, world.t_ns
        if self._phases:
            self._share_phases(t_ns)
        for unit, stages in self._commands:
            if tick % unit.control_steps == 0 and not unit.done:
                desired = unit.plan(t_ns)
                if self.share_desired:
                    self.masker.plan(stages.stream, t_ns, desired)
                command = self._through(stages, t_ns, desired)
                if not np.isfinite(command).all():
                    command = self._hold(unit, stages.stream, t_ns, command, desired)
                unit.apply(command)
                self._applied[stages.stream] = command
        for hook in self.hooks:
            hook.before_step(self)
        world.step()
        tick, t_ns = world.tick, world.t_ns
        for steps, unit, sensor, stages in self._due:
            if tick % steps == 0:
                if self.share_expected:
                    self._share_expected(unit, stages, t_ns)
                value = self._through(stages, t_ns, sensor.sample(t_ns))
                try:
                    unit.observe(stages.stream, t_ns, value)
                except ValueError as exc:
                    if np.isfinite(value).all():
                        raise
                    raise MissingValueError(f"{_missing(unit, stages.stream, t_ns, 'controllers')} ({exc})",
                                            stages.stream) from None
        for hook in self.hooks:
            hook.after_step(self)
        if self._phases:
            self._share_phases(t_ns)
        for unit in self._judges:
            for outcome in unit.take_outcomes():
                self.sink.event(Event(GRASP_EVENTS, t_ns, GRASP_OUTCOME, unit.name, outcome))
        for event in self.masker.take_events():
            self.sink.event(event)

    def _hold(self, unit: Unit, stream: str, t_ns: int, command: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """A command with missing values (NaN: a dropout the masker let through): the unit keeps
        what it applied last for those elements, as a motor controller keeps its last setpoint
        when a command does not arrive; the first time per stream a mission event says so. With
        nothing applied yet on the stream, a located error (:class:`MissingValueError`)."""
        last = self._applied.get(stream)
        if last is None:
            upstream = "" if np.isfinite(desired).all() else " (planned from a missing reading)"
            raise MissingValueError(_missing(unit, stream, t_ns, "actuators before any command it could hold" + upstream),
                                    stream)
        if stream not in self._held:
            self._held.add(stream)
            self.emit(Event(MISSION_EVENTS, t_ns, "held", unit.name,
                            {"stream": stream, "text": f"a missing value reached the {unit.name}'s actuators: it "
                                                       f"holds its last command there (first at this time)"}))
        return np.where(np.isfinite(command), command, last)

    def _share_phases(self, t_ns: int) -> None:
        """Each unit's skill phase, when it changed: an event to the sink, and, with
        :attr:`share_desired`, to the masker through :meth:`Masker.plan`."""
        for unit in self.units:
            if unit.name not in self._phases:
                continue
            name, problems = phase = unit.phase
            if phase == self._phases[unit.name]:
                continue
            self._phases[unit.name] = phase
            data = {"phase": name, "problems": [int(n) for n in problems]}
            self.sink.event(Event(PHASE_EVENTS, t_ns, "phase", unit.name, data))
            if self.share_desired:
                self.masker.plan(PHASE_EVENTS, t_ns, data)

    def _share_expected(self, unit: Unit, stages: _Stages, t_ns: int) -> None:
        """The unit's expected reading, to the masker and (on the stream's expected stages) to the
        sink, so a replay of the log can show the masker the same."""
        expect = self._expects[id(unit)]
        expected = expect(stages.stream, t_ns) if expect is not None else None
        if expected is None:
            return
        value, std = expected
        self.masker.expect(stages.stream, t_ns, value, std)
        if stages.expected is not None:
            value, std = np.asarray(value, dtype=float), np.asarray(std, dtype=float)
            self.sink.write(stages.expected, t_ns, value)
            self.sink.write(stages.expected_std, t_ns, std if std.shape == value.shape else np.broadcast_to(std, value.shape))

    def _through(self, stages: _Stages, t_ns: int, value: np.ndarray) -> np.ndarray:
        """One value through the seam: true -> faults -> observed -> mask -> masked + flags."""
        sink = self.sink
        sink.write(stages.true, t_ns, value)
        observed, events = self.faults.apply(stages.stream, t_ns, value)
        for event in events:
            sink.event(event)
        sink.write(stages.observed, t_ns, observed)
        masked, flags = self.masker.mask(stages.stream, t_ns, observed)
        sink.write(stages.masked, t_ns, masked)
        sink.write(stages.flags, t_ns, flags)
        if self.feedback:
            failed, kind = self.faults.last_truth(stages.stream)
            self.masker.feedback(stages.stream, t_ns, {"failed": failed, "kind": kind})
        return masked

    def run(self, max_ticks: int, progress: Callable[[int], None] | None = None,
            until: Callable[["Twin"], bool] | None = None) -> int:
        """Tick until every unit is done (or ``until(twin)`` is true, when given) or ``max_ticks``;
        returns the ticks run.

        ``progress``, if given, is called with the number of ticks since its last call.
        """
        finished = until or (lambda twin: twin.done)
        start = self.world.tick
        report_every = max(1, round(0.1 / self.world.dt_s))
        while self.world.tick - start < max_ticks and not finished(self):
            self.tick()
            if progress is not None and (self.world.tick - start) % report_every == 0:
                progress(report_every)
        ran = self.world.tick - start
        if progress is not None:
            progress(ran % report_every)
        return ran

    def run_episode(self, run: RunInfo, max_ticks: int, progress: Callable[[int], None] | None = None,
                    until: Callable[["Twin"], bool] | None = None) -> int:
        """:meth:`run` inside the sink's lifecycle: open with ``run``, close with how it ended
        (``completed``, ``stopped`` at ``max_ticks``, ``error``, ``interrupted`` on Ctrl-C), the
        close in a ``finally`` (an open that Ctrl-C or an error cut short is closed too, so a log
        stopped while it opens ends cleanly). Returns the ticks run; :attr:`status` says how it ended."""
        self.status = "error"
        self._applied, self._held = {}, set()
        try:
            self.sink.open(run)
            self.emit(Event(MISSION_EVENTS, self.world.t_ns, "start", run.mission, {"seed": run.seed}))
            ticks = self.run(max_ticks, progress=progress, until=until)
            finished = until(self) if until is not None else self.done
            self.status = "completed" if finished else "stopped"
            self.emit(Event(MISSION_EVENTS, self.world.t_ns, "end", run.mission, {"status": self.status, "ticks": ticks}))
            return ticks
        except KeyboardInterrupt:
            self.status = "interrupted"
            raise
        finally:
            self.sink.close(self.status)
