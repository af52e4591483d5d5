"""Configuration of the world: physics rate and the cell layout.

Every config is a frozen pydantic model that rejects unknown keys. Lengths in metres, masses
in kilograms, angles in radians, rates in hertz. Intrinsic checks happen at construction;
checks that need the world (a sensor period against the physics step) go through
:func:`period_steps`.
"""

from __future__ import annotations

from fractions import Fraction
from typing import Annotated

from pydantic import Field, model_validator

from common.errors import ConfigError
from common.config import Strict

__all__ = [
    "ArenaConfig",
    "Box",
    "LayoutConfig",
    "ObstacleConfig",
    "PartConfig",
    "PhysicsConfig",
    "StationConfig",
    "TableConfig",
    "WorldConfig",
    "period_steps",
]

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
Length = Annotated[float, Field(gt=0)]
"""A length that must be > 0 (m)."""
Extent2 = tuple[Length, Length]
Extent3 = tuple[Length, Length, Length]


class PhysicsConfig(Strict):
    rate_hz: int = Field(240, gt=0, le=10_000)
    """Physics rate (Hz); the fixed step is 1/rate_hz s, kept as integer nanoseconds."""
    gravity: float = Field(-9.81, ge=-100.0, le=100.0)
    """Gravity along world z (m/s²)."""
    solver_iterations: int = Field(20, gt=0)
    """Constraint solver iterations per step. 20 keeps every behaviour test (grasps, the force
    rise across rates, AGV paths) within tolerance at a fifth less cost per step than 50;
    at 10 grasps slip and the AGV drifts."""

    @property
    def dt_ns(self) -> int:
        """The physics step (ns), 1e9 / rate_hz rounded to the nearest nanosecond."""
        return round(1_000_000_000 / self.rate_hz)


class TableConfig(Strict):
    center_xy: Vec2 = (0.65, 0.0)
    """Table centre in the world (m)."""
    size: Extent3 = (0.6, 0.8, 0.4)
    """Table extent x, y, z (m); its top is at z = size[2]."""

    @property
    def top_z(self) -> float:
        """Height of the table top (m)."""
        return self.size[2]


class StationConfig(Strict):
    name: str
    xy: Vec2
    """Station position on the table, world frame (m)."""


class PartConfig(Strict):
    name: str
    station: str
    """Name of the station the part rests on."""
    size: Extent3 = (0.05, 0.05, 0.05)
    """Box extent (m)."""
    mass: float = Field(0.2, gt=0)
    """Mass (kg)."""
    yaw: float = 0.0
    """Rotation about world z (rad)."""


class Box(Strict):
    """An axis-aligned box in the AGV arena."""

    name: str
    xy: Vec2
    """Centre, world frame (m)."""
    size: Extent3
    """Extent x, y, z (m)."""
    yaw: float = 0.0


class ObstacleConfig(Box):
    mass: float = Field(0.5, ge=0)
    """Mass (kg); 0 makes it static."""


class ArenaConfig(Strict):
    center_xy: Vec2 = (0.0, -1.2)
    """Arena centre (m)."""
    size: Extent2 = (1.2, 1.2)
    """Inner extent x, y (m)."""
    wall_height: float = Field(0.06, gt=0)
    wall_thickness: float = Field(0.02, gt=0)
    obstacles: tuple[ObstacleConfig, ...] = ()


class LayoutConfig(Strict):
    table: TableConfig = TableConfig()
    stations: tuple[StationConfig, ...] = (
        StationConfig(name="s1", xy=(0.55, -0.15)),
        StationConfig(name="s2", xy=(0.55, 0.15)),
    )
    parts: tuple[PartConfig, ...] = (PartConfig(name="block1", station="s1"),)
    arena: ArenaConfig = ArenaConfig()

    @model_validator(mode="after")
    def _references(self) -> "LayoutConfig":
        names = [s.name for s in self.stations]
        if len(set(names)) != len(names):
            raise ValueError(f"station names must be unique: {names}")
        for part in self.parts:
            if part.station not in names:
                raise ValueError(f"part {part.name!r} names station {part.station!r}, which is not one of {names}")
        return self


class WorldConfig(Strict):
    physics: PhysicsConfig = PhysicsConfig()
    layout: LayoutConfig = LayoutConfig()


def period_steps(period_ms: float, dt_ns: int, key: str) -> int:
    """Physics steps in one sensor/control period, or ConfigError naming ``key``.

    The period must be a whole multiple (to 1 ns per step) of the physics step ``dt_ns``.
    """
    period_ns = Fraction(period_ms).limit_denominator(1_000_000) * 1_000_000
    steps = round(period_ns / dt_ns)
    if steps < 1 or abs(period_ns - steps * dt_ns) > steps:
        dt_ms = dt_ns / 1e6
        raise ConfigError(
            f"{key}: {period_ms} ms is not a whole multiple of the physics step {dt_ms:.6g} ms "
            f"({float(period_ns / dt_ns):.3f} steps); use a multiple such as {max(1, steps) * dt_ms:.6g} ms, "
            f"or change physics.rate_hz"
        )
    return steps
