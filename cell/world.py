"""The world: one pybullet client, a fixed physics step, an integer clock and the cell layout.

The World creates its own client (DIRECT unless ``gui``) and hands it to everything that
needs physics; nothing in celltwin uses pybullet's global client, so two worlds can live in
one process. Simulated time is ``t_ns = tick * dt_ns``.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from cell.quiet import quiet_fd

with quiet_fd(2):  # the C module prints its build time on import
    import pybullet
import pybullet_data
from pybullet_utils.bullet_client import BulletClient

from cell.config import Box, LayoutConfig, WorldConfig
from cell.seeds import Seeds

__all__ = ["Layout", "World"]

TABLE_COLOR = (0.55, 0.45, 0.35, 1.0)
WALL_COLOR = (0.9, 0.9, 0.9, 1.0)
"""Walls are white, like the paper the Khepera IR calibration was made against."""
PART_COLOR = (0.2, 0.5, 0.9, 1.0)
OBSTACLE_COLOR = (0.85, 0.85, 0.8, 1.0)


@dataclass(frozen=True)
class Layout:
    """Body ids of the built cell, by name."""

    floor: int
    table: int
    parts: dict[str, int]
    stations: dict[str, tuple[float, float, float]]
    """Station name -> point on the table top, world frame (m)."""
    walls: tuple[int, ...]
    obstacles: dict[str, int]


class World:
    """Owns the physics client, the clock and the per-component generators.

    Args:
        config: physics rate and layout.
        seed: the mission seed; components get generators through :meth:`generator`.
        gui: open the pybullet GUI instead of DIRECT.
    """

    def __init__(self, config: WorldConfig | None = None, seed: int = 0, gui: bool = False) -> None:
        self.config = config or WorldConfig()
        self.seeds = Seeds(seed)
        self.dt_ns: int = self.config.physics.dt_ns
        self.dt_s: float = self.dt_ns * 1e-9
        self.tick: int = 0
        with quiet_fd(1):  # the C library prints argv[0]= on connect
            self.client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
        self.client.setAdditionalSearchPath(pybullet_data.getDataPath())
        self.client.setTimeStep(self.dt_s)
        self.client.setGravity(0.0, 0.0, self.config.physics.gravity)
        self.client.setPhysicsEngineParameter(
            numSolverIterations=self.config.physics.solver_iterations, deterministicOverlappingPairs=1
        )
        self.layout = build_layout(self.client, self.config.layout)
        self._step_simulation = self.client.stepSimulation

    @property
    def t_ns(self) -> int:
        """Simulated time (ns) at the current tick."""
        return self.tick * self.dt_ns

    def generator(self, name: str) -> np.random.Generator:
        """The random generator of component ``name`` (see :class:`cell.seeds.Seeds`)."""
        return self.seeds.generator(name)

    def step(self) -> None:
        """Advance physics by one fixed step. The only place that steps the simulation."""
        self._step_simulation()
        self.tick += 1

    def state_hash(self) -> str:
        """SHA-256 over every body's base pose and velocity and every joint's position and velocity."""
        c = self.client
        h = hashlib.sha256()
        for i in range(c.getNumBodies()):
            body = c.getBodyUniqueId(i)
            pos, orn = c.getBasePositionAndOrientation(body)
            lin, ang = c.getBaseVelocity(body)
            h.update(np.array(pos + orn + lin + ang, dtype=np.float64).tobytes())
            n = c.getNumJoints(body)
            if n:
                states = c.getJointStates(body, range(n))
                h.update(np.array([s[0:2] for s in states], dtype=np.float64).tobytes())
        h.update(str(self.tick).encode())
        return h.hexdigest()

    def close(self) -> None:
        """Disconnect the client; the world cannot be used afterwards."""
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def build_layout(client: BulletClient, layout: LayoutConfig) -> Layout:
    """Create the floor, the table with its parts, and the walled AGV arena with its obstacles."""
    floor = client.loadURDF("plane.urdf", useFixedBase=True)
    t = layout.table
    table = _box(client, (*t.center_xy, t.top_z / 2), t.size, mass=0.0, color=TABLE_COLOR)
    stations = {s.name: (s.xy[0], s.xy[1], t.top_z) for s in layout.stations}
    parts = {}
    for part in layout.parts:
        x, y, z = stations[part.station]
        parts[part.name] = _box(
            client, (x, y, z + part.size[2] / 2), part.size, mass=part.mass, color=PART_COLOR, yaw=part.yaw
        )
    walls = tuple(
        _box(client, (w.xy[0], w.xy[1], w.size[2] / 2), w.size, 0.0, WALL_COLOR, w.yaw) for w in arena_walls(layout)
    )
    obstacles = {
        o.name: _box(client, (o.xy[0], o.xy[1], o.size[2] / 2), o.size, o.mass, OBSTACLE_COLOR, o.yaw)
        for o in layout.arena.obstacles
    }
    return Layout(floor, table, parts, stations, walls, obstacles)


def arena_walls(layout: LayoutConfig) -> tuple[Box, ...]:
    """The four walls around the arena's inner extent, as boxes."""
    a = layout.arena
    (cx, cy), (sx, sy), t, hgt = a.center_xy, a.size, a.wall_thickness, a.wall_height
    return (
        Box(name="wall_north", xy=(cx, cy + (sy + t) / 2), size=(sx + 2 * t, t, hgt)),
        Box(name="wall_south", xy=(cx, cy - (sy + t) / 2), size=(sx + 2 * t, t, hgt)),
        Box(name="wall_east", xy=(cx + (sx + t) / 2, cy), size=(t, sy, hgt)),
        Box(name="wall_west", xy=(cx - (sx + t) / 2, cy), size=(t, sy, hgt)),
    )


def _box(
    client: BulletClient,
    center: tuple[float, float, float],
    size: tuple[float, float, float],
    mass: float,
    color: tuple[float, float, float, float],
    yaw: float = 0.0,
) -> int:
    half = [s / 2 for s in size]
    shape = client.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
    visual = client.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=color)
    orn = client.getQuaternionFromEuler((0.0, 0.0, yaw)) if yaw else (0.0, 0.0, 0.0, 1.0)
    return client.createMultiBody(
        baseMass=mass, baseCollisionShapeIndex=shape, baseVisualShapeIndex=visual, basePosition=center, baseOrientation=orn
    )

