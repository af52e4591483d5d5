"""The Khepera II mobile robot: a differential-drive pybullet multibody, its motors and encoders.

Device units at the edges, as the real robot speaks them:

- speed commands in *Khepera speed units*: 1 unit = 8 mm/s of wheel travel, at most ±127
  (the firmware's pulses per 10 ms); :data:`SPEED_UNIT_MPS`;
- encoder counts and position increments in *pulses*: 1 pulse = 0.08 mm of wheel travel (the
  dissertation's wheel unit "1/12 mm"); :data:`PULSE_M`.

Frames: the robot frame has its origin on the axle midpoint at wheel-centre height, x forward,
y to the left, z up. Poses ``(x, y, yaw)`` are in the world frame (m, m, rad, yaw about +z).
Wheel order is always ``(left, right)``.

The body is built in code from :class:`KheperaConfig`: a 70 mm x 30 mm cylinder on two
spherical wheels (15 mm) 52.6 mm apart, and two frictionless caster spheres front and back.
Spherical wheels touch the floor in one point right under the axle, so the rolling radius and
the track width are those configured and straight lines stay straight.

:class:`Encoders` is the wheel encoder sensor; the robot's position mode is
:class:`robots.khepera_position.PositionController`, its profile :class:`PositionControllerConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet
from pydantic import Field, field_validator, model_validator

from common.config import Strict
from common.devices import (ENCODER_PULSE_M, KHEPERA, KHEPERA_POSITION_ACCEL_MPS2, KHEPERA_POSITION_GAIN_PER_S,
                            KHEPERA_POSITION_SPEED_MPS, KHEPERA_POSITION_TOLERANCE_PULSES,
                            KHEPERA_SPEED_UNIT_PULSES_PER_S)
from common.streams import ENCODERS, WHEEL_CMD

__all__ = [
    "MAX_SPEED_UNITS",
    "PULSE_M",
    "SPEED_UNIT_MPS",
    "ClipRecord",
    "Encoders",
    "Khepera",
    "KheperaConfig",
    "PositionControllerConfig",
    "mps_to_units",
    "units_to_mps",
]

PULSE_M = ENCODER_PULSE_M
"""Wheel travel of one encoder pulse (m): the dissertation's "1/12 mm"
(:data:`common.devices.ENCODER_PULSE_M`)."""
SPEED_UNIT_MPS = KHEPERA_SPEED_UNIT_PULSES_PER_S * PULSE_M
"""One Khepera speed unit (m/s of wheel travel): 1 pulse per 10 ms, 0.008 m/s
(:data:`common.devices.KHEPERA_SPEED_UNIT_PULSES_PER_S` pulses of :data:`PULSE_M`)."""
MAX_SPEED_UNITS = 127
"""The largest speed command the Khepera II accepts (units), ±1.016 m/s."""

BODY_COLOR = (0.25, 0.45, 0.25, 1.0)
WHEEL_COLOR = (0.1, 0.1, 0.1, 1.0)
WHEELS = ("left", "right")
"""Wheel names in the order of every (2,) array; link index = position in this tuple."""


def units_to_mps(units: np.ndarray | float) -> np.ndarray | float:
    """Khepera speed units -> wheel speed (m/s)."""
    return units * SPEED_UNIT_MPS


def mps_to_units(speed: np.ndarray | float) -> np.ndarray | float:
    """Wheel speed (m/s) -> Khepera speed units (fractional; the device rounds)."""
    return speed / SPEED_UNIT_MPS


class PositionControllerConfig(Strict):
    """The position mode's speed profile (the Khepera's ``J`` command)."""

    max_speed_mps: float = Field(KHEPERA_POSITION_SPEED_MPS, gt=0)
    """Cruise wheel speed of a position move (m/s); the firmware default is 20 units."""
    accel_mps2: float = Field(KHEPERA_POSITION_ACCEL_MPS2, gt=0)
    """Wheel acceleration and deceleration of a move (m/s²)."""
    kp_per_s: float = Field(KHEPERA_POSITION_GAIN_PER_S, ge=0)
    """Gain from position error (pulses) to corrective speed (pulses/s) on top of the profile (1/s);
    the device's own, :data:`common.devices.KHEPERA_POSITION_GAIN_PER_S`, by default."""
    tolerance_pulses: int = Field(KHEPERA_POSITION_TOLERANCE_PULSES, ge=0)
    """A move is done when the profile has ended and both wheels are this close to target (pulses)."""


class KheperaConfig(Strict):
    """Dimensions, masses, contact and drive limits of the Khepera II (SI units unless named)."""

    body_diameter: float = Field(2 * KHEPERA.rim_m, gt=0)
    """Body diameter (m)."""
    body_height: float = Field(0.030, gt=0)
    """Body height (m)."""
    ground_clearance: float = Field(0.003, gt=0)
    """Gap between the floor and the underside of the body (m)."""
    sensor_groove_height: float = Field(0.010, ge=0)
    """Height of the groove round the body at the IR sensors' height (m), see sensor_groove_depth."""
    sensor_groove_depth: float = Field(0.005, ge=0)
    """Depth of that groove (m). Bullet's ray test is slow for rays that start next to a convex
    surface; the groove keeps the IR rays 5 mm clear of the body, which makes an IR update about
    three times cheaper. Walls and obstacles taller than the groove meet the full rim."""
    body_mass: float = Field(0.070, gt=0)
    """Mass of the body without wheels (kg); with the wheels the robot weighs ~80 g."""
    wheel_diameter: float = Field(0.015, gt=0)
    """Wheel diameter (m): the rolling radius is half of it."""
    axle_width: float = Field(KHEPERA.axle_width_m, gt=0)
    """Distance between the wheel contact points (m), the track width of the kinematic model."""
    wheel_mass: float = Field(0.005, gt=0)
    """Mass of each wheel (kg)."""
    wheel_friction: float = Field(1.0, gt=0)
    """Wheel-floor lateral friction coefficient."""
    caster_radius: float = Field(0.0025, gt=0)
    """Radius of the front and back frictionless caster spheres (m)."""
    caster_lift: float = Field(0.0003, ge=0)
    """Height of the casters above the floor when the robot stands level (m). The centre of mass is
    on the axle, so the robot rests on its wheels and tips onto one caster by lift/offset (0.7
    degrees); with no lift the casters take weight off the wheels, which then slip."""
    caster_offset: float = Field(0.025, gt=0)
    """Distance of each caster from the axle along x (m)."""
    motor_torque: float = Field(0.001, gt=0)
    """Largest torque each wheel motor applies to reach its commanded speed (N·m). It bounds the
    acceleration (~3.3 m/s² for 80 g); from ~0.002 N·m up, a sudden stop of a fast turn exceeds the wheels' grip
    and the robot slides past its encoder count."""
    speed_range_mps: tuple[float, float] = (0.02, 0.5)
    """Working wheel speeds (m/s), from the dissertation: speed commands are clipped to ±max, and
    the cruise speeds of the position mode and of the waypoint tracker must lie in the range."""
    control_period_ms: float = Field(WHEEL_CMD.period_ms, gt=0)
    """Period of the wheel controllers (ms); a whole number of physics steps (6 at 240 Hz)."""
    position: PositionControllerConfig = PositionControllerConfig()

    @field_validator("speed_range_mps")
    @classmethod
    def _speed_range(cls, v: tuple[float, float]) -> tuple[float, float]:
        lo, hi = v
        top = MAX_SPEED_UNITS * SPEED_UNIT_MPS
        if not 0 < lo < hi <= top:
            raise ValueError(f"must satisfy 0 < min < max <= {top:g} m/s (127 units)")
        return v

    @model_validator(mode="after")
    def _consistent(self) -> "KheperaConfig":
        lo, hi = self.speed_range_mps
        if not lo <= self.position.max_speed_mps <= hi:
            raise ValueError(
                f"position.max_speed_mps must lie in speed_range_mps {(lo, hi)}, got {self.position.max_speed_mps}"
            )
        if self.axle_width + self.wheel_diameter > self.body_diameter + 1e-9:
            raise ValueError("axle_width + wheel_diameter must fit inside body_diameter")
        if self.caster_offset + self.caster_radius > self.body_diameter / 2:
            raise ValueError("caster_offset + caster_radius must fit inside the body radius")
        if self.sensor_groove_height >= self.body_height or self.sensor_groove_depth >= self.body_diameter / 4:
            raise ValueError(
                "sensor_groove_height must be below body_height, "
                "and sensor_groove_depth below a quarter of body_diameter"
            )
        return self

    @property
    def body_centre_z(self) -> float:
        """Height of the body's centre (and of the IR ring) in the robot frame (m)."""
        return self.ground_clearance + self.body_height / 2 - self.wheel_radius

    @property
    def wheel_radius(self) -> float:
        """Rolling radius (m)."""
        return self.wheel_diameter / 2

    @property
    def max_units(self) -> float:
        """The largest speed command accepted (units): the top of speed_range_mps."""
        return self.speed_range_mps[1] / SPEED_UNIT_MPS


@dataclass
class ClipRecord:
    """Speed commands that were beyond ±max_units and got clipped."""

    count: int = 0
    """How many apply() calls had at least one wheel clipped."""
    last_t_ns: int | None = None
    """Simulated time of the last clipped command (ns), if the caller gave it."""
    last_requested: np.ndarray | None = None
    """The last command as requested before clipping ((2,) units)."""


class Khepera:
    """A Khepera II in a pybullet world.

    Args:
        client: the world's pybullet client (a ``BulletClient``); every call goes through it.
        config: dimensions and limits.
        pose: start pose ``(x, y, yaw)`` in the world frame (m, m, rad).
    """

    stream_cmd = WHEEL_CMD.name
    """Name of the wheel command stream: (2,) speed units (left, right)."""

    def __init__(self, client, config: KheperaConfig | None = None, pose: tuple[float, float, float] = (0.0, 0.0, 0.0)):
        self.client = client
        self.config = config or KheperaConfig()
        self.body = _build(client, self.config, pose)
        self.wheel_joints = tuple(range(len(WHEELS)))
        """Joint index of each wheel, in :data:`WHEELS` order (the order the links were built in)."""
        self.command = np.zeros(2)
        """The speed command in force ((2,) units, after clipping)."""
        self.clipped = ClipRecord()
        self._rad_per_unit = SPEED_UNIT_MPS / self.config.wheel_radius
        self._max_units = self.config.max_units
        self._forces = (self.config.motor_torque,) * 2
        self._set_motors = client.setJointMotorControlArray
        self._joint_states = client.getJointStates
        self.apply(self.command)

    def apply(self, command: np.ndarray, t_ns: int | None = None) -> None:
        """Set both wheel motors to ``command`` ((2,) speed units, left and right; fractions allowed).

        Commands beyond ±max_units (the top of ``speed_range_mps``) are clipped and recorded in
        :attr:`clipped` (``t_ns``, if given, is recorded with them). The motors keep this speed
        until the next call.
        """
        try:
            left, right = (float(v) for v in command)
        except (TypeError, ValueError):
            raise ValueError(f"{self.stream_cmd}: expected 2 speeds (left, right) in units, got {command!r}") from None
        if not (math.isfinite(left) and math.isfinite(right)):
            raise ValueError(f"{self.stream_cmd}: speeds must be finite, got {(left, right)}")
        top = self._max_units
        cl, cr = min(top, max(-top, left)), min(top, max(-top, right))
        if cl != left or cr != right:
            self.clipped.count += 1
            self.clipped.last_t_ns = t_ns
            self.clipped.last_requested = np.array([left, right])
        self.command = np.array([cl, cr])
        k = self._rad_per_unit
        self._set_motors(self.body, self.wheel_joints, pybullet.VELOCITY_CONTROL,
                         targetVelocities=(cl * k, cr * k), forces=self._forces)

    def wheel_angles(self) -> np.ndarray:
        """Wheel joint angles ((2,) rad, left and right; positive drives forward)."""
        left, right = self._joint_states(self.body, self.wheel_joints)
        return np.array([left[0], right[0]])

    def wheel_travel(self) -> np.ndarray:
        """Distance rolled by each wheel since build ((2,) m, signed), from the joint angles."""
        return self.wheel_angles() * self.config.wheel_radius

    def pose(self) -> np.ndarray:
        """True pose ``(x, y, yaw)`` of the robot frame in the world (m, m, rad)."""
        pos, orn = self.client.getBasePositionAndOrientation(self.body)
        x, y, z, w = orn
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return np.array([pos[0], pos[1], yaw])

    def height(self) -> float:
        """Height of the robot frame above the world origin (m): wheel radius when level on the floor."""
        return self.client.getBasePositionAndOrientation(self.body)[0][2]

    def tilt(self) -> float:
        """Angle between the robot's z axis and the world's (rad)."""
        _, orn = self.client.getBasePositionAndOrientation(self.body)
        x, y, z, w = orn
        return math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y))))

    def reset_pose(self, pose: tuple[float, float, float]) -> None:
        """Place the robot level at ``pose`` (world frame), at rest; encoders keep their counts."""
        x, y, yaw = pose
        self.client.resetBasePositionAndOrientation(
            self.body, (x, y, self.config.wheel_radius), self.client.getQuaternionFromEuler((0, 0, yaw))
        )
        self.client.resetBaseVelocity(self.body, (0, 0, 0), (0, 0, 0))
        for joint, angle in zip(self.wheel_joints, self.wheel_angles()):
            self.client.resetJointState(self.body, joint, targetValue=float(angle), targetVelocity=0.0)


class Encoders:
    """The wheel encoders: (2,) pulse counts (left, right), 1 pulse = 0.08 mm of travel.

    Counts are the wheel travel divided by :data:`PULSE_M`, rounded down (a count increments
    when a whole pulse has passed): whole numbers, carried as float64 like every stream (exact
    up to 2**53 pulses). The encoder is exact: its faults are the fault layer's.
    """

    stream = ENCODERS.name

    def __init__(self, robot: Khepera) -> None:
        self.robot = robot
        self._pulses_per_rad = robot.config.wheel_radius / PULSE_M
        self._joint_states = robot.client.getJointStates

    def counts(self) -> np.ndarray:
        """The true counts now ((2,) whole pulses, float64)."""
        k = self._pulses_per_rad
        left, right = self._joint_states(self.robot.body, self.robot.wheel_joints)
        return np.array([math.floor(left[0] * k), math.floor(right[0] * k)], dtype=float)

    def sample(self, t_ns: int) -> np.ndarray:
        """One healthy reading of ``agv/encoders`` at simulated time ``t_ns`` ((2,) pulses)."""
        return self.counts()


def _build(client, cfg: KheperaConfig, pose: tuple[float, float, float]) -> int:
    """Create the multibody: base = grooved body cylinder + two casters; links = the wheels in WHEELS order."""
    r = cfg.wheel_radius
    body_r, body_h = cfg.body_diameter / 2, cfg.body_height
    body_z = cfg.body_centre_z
    """Centre of the body cylinder in the robot frame (origin at wheel-centre height)."""
    caster_z = cfg.caster_radius + cfg.caster_lift - r
    identity_q = (0.0, 0.0, 0.0, 1.0)
    band, rim_h = cfg.sensor_groove_height, (body_h - cfg.sensor_groove_height) / 2
    shells = [  # (radius, height, centre z): the rim below the groove, the groove's core, the rim above
        (body_r, rim_h, body_z - (band + rim_h) / 2),
        (body_r - cfg.sensor_groove_depth, band, body_z),
        (body_r, rim_h, body_z + (band + rim_h) / 2),
    ]
    base_shape = client.createCollisionShapeArray(
        shapeTypes=[pybullet.GEOM_CYLINDER] * 3 + [pybullet.GEOM_SPHERE] * 2,
        radii=[radius for radius, _, _ in shells] + [cfg.caster_radius] * 2,
        lengths=[height for _, height, _ in shells] + [0.0, 0.0],
        collisionFramePositions=[(0, 0, z) for _, _, z in shells]
        + [(cfg.caster_offset, 0, caster_z), (-cfg.caster_offset, 0, caster_z)],
        collisionFrameOrientations=[identity_q] * 5,
    )
    base_visual = client.createVisualShape(
        pybullet.GEOM_CYLINDER, radius=body_r, length=body_h, rgbaColor=BODY_COLOR, visualFramePosition=(0, 0, body_z)
    )
    wheel_shape = client.createCollisionShape(pybullet.GEOM_SPHERE, radius=r)
    wheel_visual = client.createVisualShape(
        pybullet.GEOM_CYLINDER,
        radius=r,
        length=0.003,
        rgbaColor=WHEEL_COLOR,
        visualFrameOrientation=client.getQuaternionFromEuler((math.pi / 2, 0, 0)),
    )
    half_track = cfg.axle_width / 2
    wheel_y = {"left": half_track, "right": -half_track}
    x, y, yaw = pose
    body = client.createMultiBody(
        baseMass=cfg.body_mass,
        baseCollisionShapeIndex=base_shape,
        baseVisualShapeIndex=base_visual,
        basePosition=(x, y, r),
        baseOrientation=client.getQuaternionFromEuler((0, 0, yaw)),
        linkMasses=[cfg.wheel_mass] * len(WHEELS),
        linkCollisionShapeIndices=[wheel_shape] * len(WHEELS),
        linkVisualShapeIndices=[wheel_visual] * len(WHEELS),
        linkPositions=[(0, wheel_y[w], 0) for w in WHEELS],
        linkOrientations=[identity_q] * len(WHEELS),
        linkInertialFramePositions=[(0, 0, 0)] * len(WHEELS),
        linkInertialFrameOrientations=[identity_q] * len(WHEELS),
        linkParentIndices=[0] * len(WHEELS),
        linkJointTypes=[pybullet.JOINT_REVOLUTE] * len(WHEELS),
        linkJointAxis=[(0, 1, 0)] * len(WHEELS),
    )
    # The body and casters slide without friction; the wheels grip. No velocity damping, so
    # the motors alone set the speed. Inertia of a solid cylinder about its centre, shifted to
    # the centre of mass on the axle (pybullet would take the compound's bounding box).
    m = cfg.body_mass
    i_xy = m * (3 * body_r**2 + body_h**2) / 12 + m * body_z**2
    client.changeDynamics(
        body, -1, lateralFriction=0.0, spinningFriction=0.0, rollingFriction=0.0, linearDamping=0.0, angularDamping=0.0,
        localInertiaDiagonal=(i_xy, i_xy, m * body_r**2 / 2),
    )
    for joint in range(len(WHEELS)):
        client.changeDynamics(
            body, joint, lateralFriction=cfg.wheel_friction, spinningFriction=0.0, rollingFriction=0.0
        )
    return body
