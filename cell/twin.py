"""The Twin: composes the world, the robots and the stream stages, and owns the tick.

One tick (see the project's DESIGN):

    plan -> desired command -> command faults -> predictor.mask -> actuators -> physics step
    physics -> sensors (true) -> sensor faults (observed) -> predictor.mask -> controllers
    every stage -> sink

The Twin only orders these phases. Robots are wrapped as :class:`Unit`s; the fault layer,
the predictor service and the log writer plug in through :class:`CommandFaults`,
:class:`Masker` and :class:`Sink`, whose defaults pass values through unchanged and record
nothing. Sensor faults sit inside each sensor (its corrupt slot), so a reading arrives here
already carrying ``true`` and ``observed``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cell.world import World
from robots.sensors import Reading

__all__ = ["CommandFaults", "Masker", "NullSink", "PassThrough", "Sink", "SensorSlot", "Twin", "Unit"]


class Sink(Protocol):
    """Receives every stage of every stream: ``write("agv/ir/observed", t_ns, value)``."""

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None: ...


class NullSink:
    """Records nothing."""

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        pass


class CommandFaults(Protocol):
    """The fault layer's slot on commands: ``(stream, t_ns, desired) -> commanded``."""

    def __call__(self, stream: str, t_ns: int, value: np.ndarray) -> np.ndarray: ...


def no_command_faults(stream: str, t_ns: int, value: np.ndarray) -> np.ndarray:
    """The command slot when no fault is configured."""
    return value


class Masker(Protocol):
    """The predictor service's slot: flags failed values and replaces them with expected ones.

    ``mask(stream, t_ns, value) -> (masked, flags)``, ``flags`` a bool array of ``value``'s shape.
    """

    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


class PassThrough:
    """A masker that flags nothing and replaces nothing."""

    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return value, np.zeros(value.shape, dtype=bool)


class Sensor(Protocol):
    def sample(self, t_ns: int) -> Reading: ...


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
    """

    name: str
    command_stream: str
    control_steps: int
    sensors: tuple[SensorSlot, ...]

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


@dataclass
class Twin:
    """Orders the phases of a tick over a world and its units; the only caller of ``world.step``."""

    world: World
    units: tuple[Unit, ...]
    command_faults: CommandFaults = no_command_faults
    masker: Masker = field(default_factory=PassThrough)
    sink: Sink = field(default_factory=NullSink)

    def __post_init__(self) -> None:
        self._due: list[tuple[int, Unit, SensorSlot]] = [
            (slot.steps, unit, slot) for unit in self.units for slot in unit.sensors
        ]

    @property
    def done(self) -> bool:
        """Every unit has finished its plan."""
        return all(unit.done for unit in self.units)

    def tick(self) -> None:
        """One physics step with its command and sensing phases."""
        world, sink = self.world, self.sink
        tick, t_ns = world.tick, world.t_ns
        for unit in self.units:
            if tick % unit.control_steps == 0 and not unit.done:
                self._command(unit, t_ns)
        world.step()
        tick, t_ns = world.tick, world.t_ns
        for steps, unit, slot in self._due:
            if tick % steps == 0:
                reading = slot.sensor.sample(t_ns)
                stream = reading.stream
                sink.write(stream + "/true", t_ns, reading.true)
                sink.write(stream + "/observed", t_ns, reading.observed)
                masked, flags = self.masker.mask(stream, t_ns, reading.observed)
                sink.write(stream + "/masked", t_ns, masked)
                sink.write(stream + "/flags", t_ns, flags)
                unit.observe(stream, t_ns, masked)

    def _command(self, unit: Unit, t_ns: int) -> None:
        stream, sink = unit.command_stream, self.sink
        desired = unit.plan(t_ns)
        sink.write(stream + "/true", t_ns, desired)
        commanded = self.command_faults(stream, t_ns, desired)
        sink.write(stream + "/observed", t_ns, commanded)
        masked, flags = self.masker.mask(stream, t_ns, commanded)
        sink.write(stream + "/masked", t_ns, masked)
        sink.write(stream + "/flags", t_ns, flags)
        unit.apply(masked)

    def run(self, max_ticks: int, progress=None) -> int:
        """Tick until every unit is done or ``max_ticks``; returns the ticks run.

        ``progress``, if given, is called with the number of ticks since its last call.
        """
        start = self.world.tick
        report_every = max(1, round(0.1 / self.world.dt_s))
        while self.world.tick - start < max_ticks and not self.done:
            self.tick()
            if progress is not None and (self.world.tick - start) % report_every == 0:
                progress(report_every)
        ran = self.world.tick - start
        if progress is not None:
            progress(ran % report_every)
        return ran
