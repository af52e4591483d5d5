"""The wrist force/torque sensor: pybullet's joint reaction wrench, turned into raw device counts.

Frame and sign. The sensor sits on a fixed joint between the flange and the tool (on the Panda,
``panda_hand_joint``). Its frame is the tool-side link frame of that joint (the hand frame: origin
on the flange, z along the tool axis pointing away from the arm, towards the fingertips). The
wrench is the load the tool puts on the sensor, which in equilibrium is the sum of what the
environment exerts on the tool, gravity included: force in N, torque in N·m about the frame's
origin. Hanging at rest with the tool pointing down, the tool's weight reads as positive Fz;
pressing the fingertips down on a part pushes the tool back towards the arm, so Fz falls, through
zero and below when the push exceeds the tool's weight (the UCI LP "obstruction" instances read
Fz in the negative hundreds). pybullet reports the opposite (the force the parent link exerts on
the child, torque about the child's centre of mass); :meth:`WristFTSensor.wrench` converts.

Device model. ``counts = round(wrench / resolution + bias + noise)``, saturated at
``±saturation_counts``: the integer counts the UCI Robot Execution Failures files record, one
line of six (Fx Fy Fz Tx Ty Tz) every 21 ms. Calibration against LP1: the real "normal"
instances rest near Fx, Fy = -1, Fz = +60 to +63, Tx = -3, Ty = -1, Tz = 0 counts, with a
within-window spread of about 0.3 (Fx, Fy), 1 (Fz) and 0.5 (Tx, Ty) counts in the quietest
windows. The Panda's hand and fingers weigh 1.01 kg = 9.91 N, so a force resolution of
0.165 N/count puts them at Fz = +60 at rest; the other channels' rest values are the bias.
The torque resolution, 0.0165 N·m/count, is the force resolution over a 0.1 m lever: a lateral
push on the fingertips then reads about as many counts in torque as in force, as in the LP
collision instances. The noise is white, drawn from the sensor's own generator.

Per-episode variation (:data:`LP1_SENSOR`, calibrated to the 21 real normal windows of LP1, whose
window means differ from one another and whose samples scatter by several counts). Each sensor,
when it is built (one per episode), draws from its generator:

- an offset on every channel (``bias_spread_counts``, normal around ``bias_counts``): zero drift
  and mounting;
- a static lateral pull of the cable on the tool (``cable_spread_counts``, normal around
  ``cable_counts``, Fx and Fy counts) acting ``cable_lever_m`` below the sensor, so it also reads
  as torque: Tx = -10 L Fy, Ty = +10 L Fx in counts (``10 = force_resolution /
  torque_resolution``), the Fy-Tx coupling of a load held off-axis (the real windows' means
  follow Tx = -7 - 3.2 Fy, a lever of 0.32 m);
- a vibration level, uniform in ``vibration_scale``: at every reading the moving arm's
  structure-borne vibration adds white force noise of ``vibration_counts`` (Fx Fy Fz) times that
  level, the lateral part acting ``vibration_levers_m`` below the sensor (within a real window
  Tx follows -1.35 Fy, correlation -0.85, and Ty follows +Fx, 0.68), the axial part alone.

The default :class:`FTSensorConfig` has none of it (fixed offsets, small white noise): the
calibrated model is :data:`LP1_SENSOR`, which the LP1 generator uses.

pybullet returns an all-zero reaction wrench for a joint whose sensor was never enabled, which
looks exactly like a dead sensor. The sensor is enabled when it is built, and every reading
checks it: an exactly zero wrench (which a loaded tool never gives) raises
:class:`FTSensorError`. pybullet computes reaction wrenches during a physics step, so sample only
after the world has stepped at least once.

Sampling: ``sample(t_ns)`` is called by the cell every ``period_ms``; the cell turns the period
into whole physics steps with ``cell.config.period_steps`` (21 ms is 21 steps at 1 kHz; at 240 Hz
it is not a whole number of steps, and 20.833 ms = 5 steps is the nearest, which the default
period, null, takes).
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from pydantic import Field

from common.config import Strict
from common.devices import WRIST_FT
from common.streams import WRENCH

__all__ = ["CHANNELS", "FTSensorConfig", "FTSensorError", "LP1_SENSOR", "WristFTSensor"]

CHANNELS = ("Fx", "Fy", "Fz", "Tx", "Ty", "Tz")
"""The six channels, in the order of the UCI LP files and of every wrench array here."""

Six = tuple[float, float, float, float, float, float]

NOISE_BLOCK = 256
"""Readings' worth of noise drawn from the generator at a time."""


class FTSensorError(RuntimeError):
    """The F/T sensor is not delivering (its pybullet sensor is disabled)."""


class FTSensorConfig(Strict):
    """Device model of the wrist F/T sensor (counts unless named)."""

    period_ms: Optional[float] = Field(None, gt=0)
    """Sampling period (ms): 21 ms gives the LP window of 15 samples over 315 ms. A period given
    must be a whole multiple of the physics step; null (the default) is the device's 21 ms to the
    nearest whole number of steps (the cell's ``ArmUnit``: 21 steps at 1 kHz, 5 = 20.833 ms at
    240 Hz), so an arm runs at any physics rate without one."""
    force_resolution: float = Field(WRIST_FT.force_resolution, gt=0)
    """N per count on Fx, Fy, Fz."""
    torque_resolution: float = Field(WRIST_FT.torque_resolution, gt=0)
    """N·m per count on Tx, Ty, Tz."""
    bias_counts: Six = (-1.0, -1.0, 0.0, -3.0, -1.0, 0.0)
    """Offset added to every channel (counts)."""
    noise_std_counts: Six = WRIST_FT.noise_std_counts
    """Standard deviation of the white noise on each channel (counts)."""
    saturation_counts: int = Field(WRIST_FT.saturation_counts, gt=0)
    """Readings are clipped to ± this (counts)."""
    bias_spread_counts: Six = (0.0,) * 6
    """Standard deviation of the per-episode offset around ``bias_counts`` (counts)."""
    cable_counts: tuple[float, float] = (0.0, 0.0)
    """Mean static lateral pull of the cable on the tool, Fx and Fy (counts)."""
    cable_spread_counts: tuple[float, float] = (0.0, 0.0)
    """Standard deviation of the per-episode cable pull, Fx and Fy (counts)."""
    cable_lever_m: float = Field(0.0, ge=0)
    """How far below the sensor the cable pulls (m): its torque is the pull times this."""
    vibration_counts: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Standard deviation of the white vibration force, Fx Fy Fz (counts), at level 1."""
    vibration_levers_m: tuple[float, float] = (0.0, 0.0)
    """How far below the sensor the lateral vibration forces act (m): Fx's (read as Ty), Fy's (as Tx)."""
    vibration_scale: tuple[float, float] = (1.0, 1.0)
    """Range of the per-episode vibration level (uniform)."""

    @property
    def resolution(self) -> np.ndarray:
        """(6,) N or N·m per count, channel by channel."""
        return np.array([self.force_resolution] * 3 + [self.torque_resolution] * 3)

    def lever_counts(self, lever_m: float) -> float:
        """Torque counts per force count of a lateral force ``lever_m`` below the sensor."""
        return lever_m * self.force_resolution / self.torque_resolution


LP1_SENSOR = FTSensorConfig(
    period_ms=21.0,
    bias_counts=(-0.8, -0.2, 0.0, -7.2, -2.8, -0.2),
    bias_spread_counts=(0.3, 0.3, 2.0, 1.6, 1.2, 0.3),
    cable_counts=(0.0, 0.0),
    cable_spread_counts=(0.2, 0.85),
    cable_lever_m=0.32,
    noise_std_counts=(0.2, 0.2, 0.5, 0.8, 0.6, 0.4),
    vibration_counts=(0.95, 1.7, 4.6),
    vibration_levers_m=(0.2, 0.15),
    vibration_scale=(0.15, 1.35),
)
"""The wrist sensor calibrated to the real LP1 normal windows (21 windows of the approach): per
channel the spread of the window means (0.4, 0.9, 2.0, 3.3, 1.6, 0.3 counts) and the median
spread within a window (0.9, 1.5, 4.3, 2.6, 1.9, 0.5 counts), with the Fy-Tx coupling within
windows (slope -1.35) and across them (slope -3.2). 21 ms sampling (1 kHz physics)."""


class WristFTSensor:
    """A six-axis force/torque sensor on a fixed joint: ``sample(t_ns)`` -> ``arm/wrench``.

    Args:
        client: the world's pybullet client.
        body: the body that carries the sensor joint.
        joint: index of the sensor joint (look it up by name, e.g. ``Arm.sensor_joint``).
        config: the device model.
        rng: this sensor's generator (``world.generator("arm/wrench")``).
    """

    stream = WRENCH.name

    def __init__(self, client, body: int, joint: int, config: FTSensorConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        if rng is None:
            raise ValueError("WristFTSensor needs its own numpy Generator (world.generator('arm/wrench'))")
        if not 0 <= joint < client.getNumJoints(body):
            raise ValueError(f"WristFTSensor: body {body} has no joint {joint}")
        self.client, self.body, self.joint = client, body, joint
        self.config = c = config or FTSensorConfig()
        self.rng = rng
        self.name = client.getJointInfo(body, joint)[1].decode()
        client.enableJointForceTorqueSensor(body, joint, True)
        self._get_joint_state = client.getJointState
        """Bound once: pybullet_utils' BulletClient builds a new partial on every attribute access."""
        # pybullet reports the wrench at the child link's centre of mass, in its inertial frame.
        dyn = client.getDynamicsInfo(body, joint)
        self._com = tuple(float(v) for v in dyn[3])
        rot = np.array(client.getMatrixFromQuaternion(dyn[4])).reshape(3, 3)
        self._rot = None if np.allclose(rot, np.eye(3), atol=1e-12) else rot
        self._resolution = c.resolution
        self._per_count = 1.0 / c.resolution
        self._bias = self._episode_bias(c, rng)
        self._noise = np.array(c.noise_std_counts)
        lever_x, lever_y = (c.lever_counts(v) for v in c.vibration_levers_m)
        level = rng.uniform(*c.vibration_scale) if c.vibration_scale[0] != c.vibration_scale[1] else c.vibration_scale[0]
        vx, vy, vz = (level * v for v in c.vibration_counts)
        self.vibration_level = float(level)
        """This episode's vibration level (drawn when the sensor was built)."""
        self._vibration = np.array([
            [vx, 0.0, 0.0, 0.0, lever_x * vx, 0.0],
            [0.0, vy, 0.0, -lever_y * vy, 0.0, 0.0],
            [0.0, 0.0, vz, 0.0, 0.0, 0.0],
        ])
        """(3, 6): unit white vibration forces (Fx Fy Fz) -> counts on every channel."""
        self._vibrates = bool(np.any(self._vibration))
        self._noise_rows: list[list[float]] = []
        self._drawn = NOISE_BLOCK
        self._per_count_list = self._per_count.tolist()
        self._saturation = c.saturation_counts

    @staticmethod
    def _episode_bias(c: FTSensorConfig, rng: np.random.Generator) -> np.ndarray:
        """(6,) this episode's offsets (counts): the drawn offset and the cable's static pull."""
        bias = np.array(c.bias_counts, dtype=float)
        spread = np.array(c.bias_spread_counts)
        if spread.any():
            bias = bias + spread * rng.standard_normal(6)
        cable_spread = np.array(c.cable_spread_counts)
        pull = np.array(c.cable_counts, dtype=float)
        if cable_spread.any():
            pull = pull + cable_spread * rng.standard_normal(2)
        if pull.any():
            lever = c.lever_counts(c.cable_lever_m)
            bias += (pull[0], pull[1], 0.0, -lever * pull[1], lever * pull[0], 0.0)
        return bias

    @property
    def bias(self) -> np.ndarray:
        """(6,) this sensor's offsets (counts), drawn when it was built (see the module docstring)."""
        return self._bias.copy()

    def raw(self) -> tuple[float, ...]:
        """pybullet's reaction wrench as it reports it, 6 floats (force on the child, N; torque
        about its centre of mass, N·m; child inertial frame). Raises FTSensorError when all zero."""
        raw = self._get_joint_state(self.body, self.joint)[2]
        if not any(raw):
            raise FTSensorError(
                f"arm/wrench: joint {self.name!r} reads an all-zero wrench: its force/torque sensor is not "
                "enabled (enableJointForceTorqueSensor), or the world has not stepped since it was built"
            )
        return raw

    def wrench(self) -> np.ndarray:
        """(6,) Fx Fy Fz (N), Tx Ty Tz (N·m): the load of the tool on the sensor, sensor frame,
        torque about the frame's origin (see the module docstring)."""
        return np.array(self._wrench())

    def _wrench(self) -> tuple[float, float, float, float, float, float]:
        fx, fy, fz, tx, ty, tz = self.raw()
        if self._rot is not None:
            fx, fy, fz = (self._rot @ (fx, fy, fz)).tolist()
            tx, ty, tz = (self._rot @ (tx, ty, tz)).tolist()
        rx, ry, rz = self._com
        return (
            -fx, -fy, -fz,
            -(tx + ry * fz - rz * fy), -(ty + rz * fx - rx * fz), -(tz + rx * fy - ry * fx),
        )

    def to_counts(self, wrench: np.ndarray) -> np.ndarray:
        """Noise-free device reading (6,) of a wrench (6,) N, N·m: whole counts, bias included."""
        s = self.config.saturation_counts
        return np.clip(np.rint(np.asarray(wrench) / self._resolution + self._bias), -s, s)

    def to_wrench(self, counts: np.ndarray) -> np.ndarray:
        """The wrench (..., 6) N, N·m that counts (..., 6) stand for, bias removed."""
        return (np.asarray(counts, dtype=float) - self._bias) * self._resolution

    def counts(self) -> np.ndarray:
        """A healthy reading now: (6,) whole counts (float) Fx Fy Fz Tx Ty Tz.

        The white noise (and the vibration, when the model has it) is drawn from the sensor's generator in blocks of ``NOISE_BLOCK`` readings
        (the same sequence as one draw per reading, fewer calls)."""
        if self._drawn == NOISE_BLOCK:
            block = self._noise * self.rng.standard_normal((NOISE_BLOCK, 6)) + self._bias
            if self._vibrates:
                block += self.rng.standard_normal((NOISE_BLOCK, 3)) @ self._vibration
            self._noise_rows = block.tolist()
            self._drawn = 0
        noise = self._noise_rows[self._drawn]
        self._drawn += 1
        s = self._saturation
        return np.array([
            min(max(round(w * k + n), -s), s) for w, k, n in zip(self._wrench(), self._per_count_list, noise)
        ], dtype=float)

    def sample(self, t_ns: int) -> np.ndarray:
        """One healthy reading of ``arm/wrench`` at simulated time ``t_ns``: (6,) counts, sensor frame."""
        return self.counts()
