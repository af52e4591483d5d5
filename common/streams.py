"""The stream catalogue: every stream of the cell, declared once.

A stream is a fixed-shape float array sampled at a nominal period and stamped with integer
nanoseconds of simulated time. Its name is also its log topic; the stages of the tick are
suffixes (``agv/ir/true``, ``agv/ir/observed``, ``agv/ir/masked``, ``agv/ir/flags``). The Twin,
the fault layer, the predictor's input checks and the log schemas read this module; no other
file spells a stream name as a literal.

Event topics (ground truth of faults, grasp outcomes, mission events) are declared here too:
events are records, not arrays (see :mod:`common.events`).

This module imports nothing of the project and no pybullet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "CATALOGUE",
    "ENCODERS",
    "EVENT_TOPICS",
    "FAULT_EVENTS",
    "GRASP_EVENTS",
    "GRASP_OUTCOME",
    "IR",
    "JOINT_CMD",
    "MISSION_EVENTS",
    "PHASE_EVENTS",
    "PREDICTOR_EVENTS",
    "EXPECTED_STAGES",
    "STAGES",
    "Stream",
    "StreamError",
    "WHEEL_CMD",
    "WRENCH",
    "stream",
]

STAGES = ("true", "observed", "masked", "flags")
"""The stages of a stream in a tick. For a sensor: the healthy device value, what the cell sees
after the fault layer, after the predictor's masking, and the predictor's per-value flags. For
a command: the planner's desired command, after the fault layer, after masking, and the flags."""


EXPECTED_STAGES = ("expected", "expected_std")
"""Two more stages of a sensor whose unit predicts its readings (the IR ring of a localised AGV):
the reading expected before the sensor is read, as shown to the masker, and its standard
deviation; written only when a unit shares an expectation."""


class StreamError(ValueError):
    """An unknown stream name, or a value of the wrong shape for its stream."""


@dataclass(frozen=True)
class Stream:
    """One stream of the cell.

    Attributes:
        name: stream name, also its log topic (``agv/ir``).
        kind: ``sensor`` (sampled after the physics step) or ``command`` (sent before it).
        shape: shape of every value.
        unit: unit of the values, as the device speaks them.
        frame: coordinate frame or space of the values.
        period_ms: nominal sampling or control period (ms); a mission may set another.
        low, high: valid range of each element (the device's own limits), shape ``shape``.
        channels: name of each element, in order.
        description: one line for people and log schemas.
        dtype: element type of every stage but ``flags`` (which is ``bool``).
        stages: the stages this stream is written in (see :data:`STAGES`).
        watcher: the predictor service's watcher of this stream, by its registry name
            (``predictor.service.watchers``: ``ir``, ``wrench``, ``grasp``, ``command``, ``wheel_command``,
            ``counter``, ``history``); a mission may choose another.
    """

    name: str
    kind: str
    shape: tuple[int, ...]
    unit: str
    frame: str
    period_ms: float
    low: tuple[float, ...]
    high: tuple[float, ...]
    channels: tuple[str, ...]
    description: str
    dtype: str = "float64"
    stages: tuple[str, ...] = STAGES
    watcher: str = "history"
    _low: np.ndarray = field(init=False, repr=False, compare=False)
    _high: np.ndarray = field(init=False, repr=False, compare=False)
    _size: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n = int(np.prod(self.shape))
        object.__setattr__(self, "_size", n)
        if not (len(self.low) == len(self.high) == len(self.channels) == n):
            raise ValueError(f"{self.name}: low, high and channels must have {n} elements")
        if self.kind not in ("sensor", "command"):
            raise ValueError(f"{self.name}: kind must be sensor or command")
        object.__setattr__(self, "_low", np.array(self.low, dtype=float).reshape(self.shape))
        object.__setattr__(self, "_high", np.array(self.high, dtype=float).reshape(self.shape))

    def topic(self, stage: str) -> str:
        """The log topic of one stage (``agv/ir/observed``)."""
        if stage not in self.stages:
            raise StreamError(f"{self.name}: no stage {stage!r} (stages: {', '.join(self.stages)})")
        return f"{self.name}/{stage}"

    @property
    def size(self) -> int:
        """Number of elements in one value."""
        return self._size

    def in_range(self, value: np.ndarray) -> np.ndarray:
        """Bool array of ``value``'s shape: finite and inside the valid range."""
        v = np.asarray(value, dtype=float)
        with np.errstate(invalid="ignore"):
            return np.isfinite(v) & (v >= self._low) & (v <= self._high)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The valid range as two float arrays of the stream's shape: ``(low, high)``."""
        return self._low, self._high

    def check_shape(self, value: np.ndarray, where: str = "") -> np.ndarray:
        """``value`` as a float array of this stream's shape, or StreamError naming the stream."""
        v = np.asarray(value, dtype=float)
        if v.shape != self.shape:
            raise StreamError(f"{where or self.name}: expected shape {self.shape}, got {v.shape}")
        return v


_PANDA_LOW = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973, 0.0)
_PANDA_HIGH = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973, 0.08)

WRENCH = Stream(
    name="arm/wrench",
    kind="sensor",
    shape=(6,),
    unit="counts (F: 0.165 N, T: 0.0165 N·m per count by default)",
    frame="panda_hand (sensor frame: z along the tool, towards the fingertips)",
    period_ms=21.0,
    low=(-4095.0,) * 6,
    high=(4095.0,) * 6,
    channels=("Fx", "Fy", "Fz", "Tx", "Ty", "Tz"),
    description="wrist force/torque, raw integer counts as in the UCI LP files",
    # the wrench watcher: sensor faults flagged and masked before the grasp monitor reads the
    # wrench (docs/service.md, "The wrench watcher"); a mission may choose the monitor alone, grasp
    watcher="wrench",
)
JOINT_CMD = Stream(
    name="arm/joint_cmd",
    kind="command",
    shape=(8,),
    unit="rad (joints 1-7), m (gripper opening)",
    frame="joint space",
    period_ms=50.0,
    low=_PANDA_LOW,
    high=_PANDA_HIGH,
    channels=tuple(f"q{i}" for i in range(1, 8)) + ("opening",),
    description="Panda joint position targets and gripper opening",
    watcher="command",
)
IR = Stream(
    name="agv/ir",
    kind="sensor",
    shape=(8,),
    unit="counts, 0 far .. 1023 near",
    frame="agv base (K-Team sensor order: left, front-left, front x2, front-right, right, back x2)",
    period_ms=50.0,
    low=(0.0,) * 8,
    high=(1023.0,) * 8,
    channels=tuple(f"ir{i}" for i in range(8)),
    description="Khepera II infrared proximity ring",
    stages=STAGES + EXPECTED_STAGES,
    watcher="ir",
)
ENCODERS = Stream(
    name="agv/encoders",
    kind="sensor",
    shape=(2,),
    unit="pulses (0.08 mm of wheel travel)",
    frame="wheels (left, right)",
    period_ms=25.0,
    low=(-(2.0**31),) * 2,
    high=(2.0**31 - 1,) * 2,
    channels=("left", "right"),
    description="Khepera II wheel encoder counts",
    watcher="counter",
)
WHEEL_CMD = Stream(
    name="agv/wheel_cmd",
    kind="command",
    shape=(2,),
    unit="Khepera speed units (8 mm/s of wheel travel)",
    frame="wheels (left, right)",
    period_ms=25.0,
    low=(-127.0,) * 2,
    high=(127.0,) * 2,
    channels=("left", "right"),
    description="Khepera II wheel speed commands",
    watcher="wheel_command",
)

CATALOGUE: dict[str, Stream] = {s.name: s for s in (WRENCH, JOINT_CMD, IR, ENCODERS, WHEEL_CMD)}
"""Every stream of the cell, by name."""

FAULT_EVENTS = "faults/events"
"""Ground truth of the fault layer: a fault's start and end, with the values it failed."""
GRASP_EVENTS = "arm/grasp"
"""Grasp outcomes: the staged class of an approach and its window (ground truth, kind ``window``),
and the robot's own outcome of an approach its skill ended (kind :data:`GRASP_OUTCOME`)."""
GRASP_OUTCOME = "outcome"
"""The kind of a :data:`GRASP_EVENTS` event that gives the robot's own outcome of an approach:
``{"index", "part", "start_ns", "made", "stopped"}`` (:attr:`robots.grasp_skill.GraspApproach.outcomes`);
what the robot knows (the grasp made, the guard stopped it), not a staged class."""
PREDICTOR_EVENTS = "predictor/events"
"""What the predictor service decided: grasp verdicts, detector state changes."""
MISSION_EVENTS = "mission/events"
"""The run's own events: start, scripted timeline entries, end."""
PHASE_EVENTS = "arm/phase"
"""The arm's skill phase, at each change: ``{"phase": "approach" | "transfer" | "place" | "idle",
"problems": [1] | [2, 3, 5] | [4, 5] | []}``, the UCI problems whose windows the phase yields."""
EVENT_TOPICS = (FAULT_EVENTS, GRASP_EVENTS, PHASE_EVENTS, PREDICTOR_EVENTS, MISSION_EVENTS)


def stream(name: str) -> Stream:
    """The catalogue entry of ``name``, or StreamError listing the known streams."""
    try:
        return CATALOGUE[name]
    except KeyError:
        raise StreamError(f"unknown stream {name!r}; streams: {', '.join(CATALOGUE)}") from None
