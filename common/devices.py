"""Constants of the cell's devices, declared once: the robot side models the device with them and
the service side expects the device to behave by them.

Each is a property of the real device (the Khepera II and its IR ring, the arm's wrist sensor
and the monitor that recorded the UCI LP files), not a setting of either side. This module
imports nothing of the project and no pybullet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ENCODER_PULSE_M",
    "IR_FULL_SCALE",
    "IR_NOISE_REL",
    "IR_NOISE_STD_COUNTS",
    "IR_SATURATED_COUNTS",
    "KHEPERA_POSITION_ACCEL_MPS2",
    "KheperaRing",
    "KHEPERA",
    "KHEPERA_POSITION_GAIN_PER_S",
    "KHEPERA_POSITION_SPEED_MPS",
    "KHEPERA_POSITION_TOLERANCE_PULSES",
    "KHEPERA_SPEED_UNIT_PULSES_PER_S",
    "LP_RULE",
    "LPRule",
    "WHEEL_FEEDBACK_GAIN",
    "WRIST_FT",
    "WristFT",
    "ir_noise_std",
]


# --- the arm's wrist F/T sensor and the real robot's failure monitor (the UCI LP files) --------
@dataclass(frozen=True)
class LPRule:
    """The failure-detection rule of the real robot's monitor, which opened every window of the
    UCI LP files: the wrist reading's deviation from its value at the start of the motion (F/T
    counts)."""

    force_counts: float = 20.0
    """A window opens when |F - F0| exceeds this (counts; 20 = 3.3 N). The real LP1 windows'
    first samples set it: the front collisions' first sample lies a median 21 counts from rest
    (p10 12), where a 30-count rule put the twin's at 35."""
    torque_counts: float = 30.0
    """...or when |T - T0| exceeds this (counts; 30 = 0.5 N·m)."""
    baseline_samples: int = 3
    """Readings averaged into F0, T0 at the start of the motion."""
    window: int = 15
    """Readings in a window (15, one every 21 ms: a 315 ms window)."""


LP_RULE = LPRule()
"""The rule as the real robot ran it."""


@dataclass(frozen=True)
class WristFT:
    """The wrist F/T sensor of the cell's arm and the load it carries at rest: the sensor's
    counts, white noise and limits, and the tool on it (the Panda's hand and fingers), whose
    weight is what the sensor reads at rest. Frame: the sensor's (``panda_hand``: z along the
    tool axis, towards the fingertips); counts Fx Fy Fz Tx Ty Tz."""

    force_resolution: float = 0.165
    """N per count on Fx, Fy, Fz."""
    torque_resolution: float = 0.0165
    """N·m per count on Tx, Ty, Tz (the force resolution over a 0.1 m lever)."""
    noise_std_counts: tuple[float, float, float, float, float, float] = (0.3, 0.3, 1.0, 0.4, 0.5, 0.2)
    """Standard deviation of the white noise of a healthy reading, per channel (counts)."""
    saturation_counts: int = 4095
    """Readings are clipped to ± this (counts)."""
    tool_mass_kg: float = 1.01
    """The hand (0.81 kg) and its two fingers (0.1 kg each): 9.91 N, about +60 counts of Fz with
    the tool pointing down."""
    tool_com_m: tuple[float, float, float] = (0.0, 0.0, 0.0476)
    """The tool's centre of mass in the sensor frame (m): on the axis, 48 mm out of the flange."""
    tool_point_m: tuple[float, float, float] = (0.0, 0.0, 0.105)
    """The tool point, midway between the finger pads, in the sensor frame (m): where a contact
    on the fingers acts."""

    @property
    def resolution(self) -> np.ndarray:
        """(6,) N or N·m per count, channel by channel."""
        return np.array([self.force_resolution] * 3 + [self.torque_resolution] * 3)


WRIST_FT = WristFT()
"""The arm's wrist sensor and tool as the cell has them (:mod:`robots.ft_sensor` models the
device with these defaults; the service's wrench watcher expects it to behave by them)."""


# --- the Khepera II's IR proximity ring ----------------------------------------------------------
IR_FULL_SCALE = 1023.0
"""The largest IR reading (counts): 0 far .. 1023 near."""
IR_SATURATED_COUNTS = 1015.0
"""A reading at or above this is at saturation (an obstacle at 8 mm or less, or a white cover):
the noise of a healthy sensor there is clipped by the full scale, so readings repeat."""
IR_NOISE_STD_COUNTS = 3.0
"""Constant part of a healthy IR reading's noise standard deviation (counts)."""
IR_NOISE_REL = 0.02
"""Part of a healthy IR reading's noise standard deviation proportional to the reading."""


def ir_noise_std(counts: np.ndarray | float) -> np.ndarray:
    """The healthy noise deviation of an IR reading of ``counts`` (counts, any shape)."""
    return IR_NOISE_STD_COUNTS + IR_NOISE_REL * np.asarray(counts, dtype=float)


@dataclass(frozen=True)
class KheperaRing:
    """The Khepera II's body and IR ring as both sides see them (robot frame: x forward, y left;
    angles counter-clockwise from x): where each sensor sits and looks, its fan of rays, the
    K-Team calibration against white paper and the track of the wheels."""

    headings_deg: tuple[float, ...] = (90.0, 45.0, 10.0, -10.0, -45.0, -90.0, -170.0, 170.0)
    """Direction each sensor looks in (deg)."""
    positions_deg: tuple[float, ...] = (68.0, 43.0, 13.0, -13.0, -43.0, -68.0, -158.0, 158.0)
    """Where each sensor sits on the rim of the body (deg)."""
    rim_m: float = 0.035
    """Radius of the body at the sensors (m)."""
    rays_per_sensor: int = 5
    """Rays in each sensor's opening, evenly spread over the half-angle."""
    cone_half_angle_deg: float = 20.0
    """Half-angle of the opening (deg)."""
    weight_power: float = 1.0
    """Each ray's counts weigh ``cos(angle from the axis) ** weight_power`` in the reading."""
    max_range_m: float = 0.25
    """Length of each ray (m); beyond it the sensor reads its ambient floor."""
    calibration: tuple[tuple[float, int], ...] = (
        (8.0, 1023), (10.0, 1000), (20.0, 450), (30.0, 275), (40.0, 190), (50.0, 150),
        (60.0, 125), (70.0, 110), (80.0, 100), (90.0, 90), (100.0, 80))
    """K-Team calibration against white paper: (distance from the sensor in mm, counts)."""
    ambient_decay_mm: float = 20.0
    """Length over which the curve decays from its last point to the sensor's ambient floor (mm)."""
    axle_width_m: float = 0.0526
    """Track of the two wheels (m)."""


KHEPERA = KheperaRing()
"""The cell's Khepera (:mod:`robots.ir` and :mod:`robots.khepera` model the device with these
defaults; the IR watcher's learned surroundings expect it to behave by them)."""


# --- the Khepera II's wheels, encoders and position controller -----------------------------------
ENCODER_PULSE_M = 0.08e-3
"""Wheel travel of one encoder pulse (m): the dissertation's "1/12 mm"."""
KHEPERA_SPEED_UNIT_PULSES_PER_S = 100.0
"""One Khepera speed unit: 1 pulse per 10 ms (pulses/s)."""
KHEPERA_POSITION_GAIN_PER_S = 20.0
"""The position mode's gain from position error (pulses) to corrective speed (pulses/s) (1/s)."""
KHEPERA_POSITION_ACCEL_MPS2 = 0.4
"""The position mode's wheel acceleration and deceleration of a move (m/s²)."""
KHEPERA_POSITION_SPEED_MPS = 0.16
"""The position mode's cruise wheel speed (m/s; 20 speed units, the firmware's default)."""
KHEPERA_POSITION_TOLERANCE_PULSES = 2
"""A position move is done when its profile has ended and both wheels are this close to their
targets (pulses): the controller then commands exactly 0 for one period."""
WHEEL_FEEDBACK_GAIN = KHEPERA_POSITION_GAIN_PER_S / KHEPERA_SPEED_UNIT_PULSES_PER_S
"""The wheel command's gain on the encoder counts in position mode (speed units per pulse):
``command = plan term - WHEEL_FEEDBACK_GAIN * counts``, so the command plus this times the
counts follows the plan alone."""
