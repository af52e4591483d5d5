"""The arm's settings (:class:`ArmConfig`): the Panda's model, joints, servo, gripper, finger pads
and wrist sensor, and the arm's command and ready posture (:mod:`robots.arm` builds the arm)."""

from __future__ import annotations

import numpy as np
from pydantic import Field, model_validator

from common.config import Strict
from robots.ft_sensor import FTSensorConfig

__all__ = ["ArmConfig", "COMMAND_SIZE", "READY_POSE"]

Vec3 = tuple[float, float, float]

READY_POSE: tuple[float, ...] = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
"""The Panda's ready posture (rad, joints 1..7): tool pointing straight down."""

COMMAND_SIZE = 8
"""An arm command: 7 joint position targets (rad) then the gripper opening (m, between the pads)."""


class ArmConfig(Strict):
    """The arm, its mount, its motors and its compliant finger pads."""

    urdf: str = "franka_panda/panda.urdf"
    """Model file: a path relative to pybullet_data's folder, or absolute."""
    base_xyz: Vec3 = (0.1, 0.0, 0.4)
    """Position of the arm's base, world frame (m): beside the table, at the height of its top."""
    base_yaw: float = 0.0
    """Rotation of the base about world z (rad)."""
    pedestal: bool = True
    """Build a static column from the floor up to the base."""
    pedestal_size: tuple[float, float] = (0.2, 0.2)
    """Footprint of the pedestal, x and y (m)."""
    home: tuple[float, ...] = READY_POSE
    """Joint positions at build time and the posture the IK null space pulls towards (rad)."""
    arm_joints: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))
    """The seven arm joints, base to wrist."""
    finger_joints: tuple[str, str] = ("panda_finger_joint1", "panda_finger_joint2")
    """The two prismatic finger joints; each opens by half the gripper opening."""
    finger_links: tuple[str, str] = ("panda_leftfinger", "panda_rightfinger")
    """Links that get a spherical fingertip pad and the compliant contact parameters."""
    tool_link: str = "panda_grasptarget"
    """The link whose origin is the tool point."""
    sensor_joint: str = "panda_hand_joint"
    """The fixed joint between flange and hand that carries the wrist F/T sensor."""
    control_period_ms: float = Field(50.0, gt=0)
    """Control period (ms); the caller turns it into whole physics steps (12 at 240 Hz, 50 at 1 kHz)."""
    ik_every: int = Field(2, ge=1, le=20)
    """The Cartesian skills take an IK step every this many control periods and interpolate the
    joint targets in between."""
    max_speed: float = Field(0.25, gt=0, le=1.0)
    """Cartesian speed limit of the tool point (m/s); every skill segment must respect it."""
    max_accel: float = Field(0.5, gt=0, le=10.0)
    """Acceleration of the tool point at the start and end of every straight move (m/s²)."""
    servo_frequency_hz: float = Field(4.0, gt=0, le=20)
    """Natural frequency of the joint servo (Hz), the same at any physics rate."""
    servo_damping_ratio: float = Field(1.0, gt=0)
    """Damping ratio of the joint servo (1 = critically damped)."""
    gravity_update_rad: float = Field(0.02, gt=0)
    """The gravity offset is recomputed when a joint has moved this far since it last was (rad)."""
    finger_time_constant_s: float = Field(0.02, gt=0)
    """Time constant of the finger motors (s): each step closes dt / tau of the opening error."""
    ik_damping: float = Field(0.01, gt=0, le=1.0)
    """Damping of the least-squares IK step (m-equivalent)."""
    nullspace_gain: float = Field(0.2, ge=0, le=1)
    """Fraction of the posture error towards ``home`` removed per control period in the IK null space."""
    grip_force: float = Field(10.0, gt=0)
    """Force limit of each finger motor (N): the gripping force on a part."""
    finger_mimic: bool = True
    """Drive the first finger and make the second mimic it at every step (needs the interpolator
    hook); false: two independent motors, each given the same target, for comparison."""
    visuals: bool = True
    """Load the model's visual meshes (false: collision shapes only, for headless generation;
    loading the Panda's visual meshes is most of the cost of building the arm)."""
    max_opening: float = Field(0.08, gt=0, le=0.08)
    """Widest gripper opening (m)."""
    pads: bool = True
    """Add the spherical fingertip pads (false: the model's flat finger ends, for comparison)."""
    pad_stiffness: float | None = Field(5000.0, gt=0)
    """Contact stiffness of each finger (N/m), pad and mesh: two pads pressing 3 mm give about 30 N.
    Null keeps the model's own contact parameters (the Panda's: 30 kN/m, 1 kN·s/m)."""
    pad_damping: float = Field(20.0, ge=0)
    """Contact damping of each finger (N·s/m), with ``pad_stiffness``."""
    pad_radius: float = Field(0.006, gt=0, le=0.008)
    """Radius of the spherical pad on each fingertip (m)."""
    pad_protrusion: float = Field(0.005, gt=0, le=0.006)
    """How far each pad reaches past the end of its finger (m)."""
    ft: FTSensorConfig = FTSensorConfig()
    """The wrist force/torque sensor on ``sensor_joint``."""

    @model_validator(mode="after")
    def _consistent(self) -> "ArmConfig":
        if len(self.home) != len(self.arm_joints):
            raise ValueError(f"home: {len(self.home)} positions for {len(self.arm_joints)} arm_joints")
        if not all(np.isfinite(self.home)):
            raise ValueError("home: positions must be finite")
        if self.pad_protrusion > self.pad_radius:
            raise ValueError(f"pad_protrusion: {self.pad_protrusion} m is more than pad_radius {self.pad_radius} m")
        return self
