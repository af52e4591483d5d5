"""The arm: a Franka Panda with its two-finger gripper (pybullet_data ``franka_panda/panda.urdf``).

Frames and units (SI: m, rad, N, N·m):

- world frame: the cell's, z up.
- tool point: the ``panda_grasptarget`` link, midway between the finger pads, 0.105 m out of the
  hand along its z axis; the Cartesian skills (:mod:`robots.grasp_skill`) move this point.
- hand frame: the ``panda_hand`` link, origin on the flange, z along the tool axis pointing out
  of the flange towards the fingertips. The wrist force/torque sensor (:mod:`robots.ft_sensor`)
  sits on the fixed ``panda_hand_joint`` between the flange (``panda_link8``) and the hand, and
  reports in this frame.

The arm is position controlled: :meth:`Arm.apply` sets the seven joint targets and the gripper
opening once per control period and pybullet's motors hold them in between. Held for a whole
period, a target that jumps at every update puts a sawtooth at the control rate into the wrist
force; :meth:`Arm.interpolator` gives a hook (``before_step``) that moves the targets along the
line from the previous command to the present one at every physics step, so the commands are
smooth at the physics rate, at the cost of one motor call per step. pybullet's position motor sets, each step, the joint velocity to
``v + kd (v_target - v) + kp (q_target - q) / dt``. With fixed gains that response scales with the
step (the default gains close a fixed fraction of the error per step: 4x faster at 1 kHz than at
240 Hz, and each new target is an impulse whose peak grows as the step shrinks). Here
``kp = (w dt)^2`` and ``kd = 2 z w dt``, so the joint follows ``q'' = w^2 (q_target - q) +
2 z w (v_target - v)``: a critically damped servo of natural frequency ``w =
2 pi servo_frequency_hz`` whatever the step, with bounded accelerations when targets change.
The target velocity is the change of target over the control period (feed-forward), so a
steady Cartesian motion is tracked without lag, and the motion between control periods is smooth.
pybullet applies gravity before the motor rows are solved, so a servo with ``kd < 1`` sags by
``(1 - kd) a_g / w^2`` (``a_g``: the joints' free-fall acceleration, ``-M(q)^-1 g(q)``), about a
centimetre at the tool, and by a different amount at each physics rate; :meth:`Arm.apply` adds
that offset to the targets, computed from pybullet's inverse dynamics and mass matrix (again
whenever a joint has moved ``gravity_update_rad`` since), so the joints settle on their targets
at any rate.

The fingers are coupled as on the real gripper, one driven and one mimicking it: the first
finger's motor closes to the commanded half-opening with the grip force, and before every
physics step the interpolator hook (:meth:`Arm.interpolator`) sets the second finger's target
to the first finger's position, so the two always stand at the same distance from the tool axis
and a closed grip centres the part between them instead of shoving it with whichever motor wins.
A gear constraint (``createConstraint(JOINT_GEAR)``) would couple them without a per-step call,
but pybullet's reaction wrench at the hand joint does not balance the gear's forces: closing
the fingers read 13.7 N of spurious Fy on the wrist, so the sensor could not be trusted. Without
the hook both fingers get the same target once (two independent motors).

Contact is compliant where the tool touches the world: the finger links get a contact stiffness
and damping (``changeDynamics(contactStiffness, contactDamping)``), a spring-damper, so that
pressing a part gives a force that grows with penetration instead of the timestep-dependent
impulse of pybullet's default rigid contact. Each finger also gets a spherical pad at its end
(added to the model's collision shapes when it is loaded; see :func:`robots.arm_model.build_model`), so
that a press touches at one point per finger and the force does not jump with the number of
points in pybullet's contact manifold.

Joints and links are looked up by name; nothing here uses the global pybullet client.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet
from scipy.linalg.lapack import dgesv

from robots.arm_config import COMMAND_SIZE, READY_POSE, ArmConfig
from robots.arm_model import load_model, lookup, names, pedestal
from robots.ft_sensor import WristFTSensor

__all__ = ["Arm", "ArmConfig", "ArmState", "COMMAND_SIZE", "READY_POSE", "TargetInterpolator", "down_orientation"]

@dataclass(frozen=True)
class ArmState:
    """A snapshot of the arm.

    Attributes:
        q: (7,) arm joint positions (rad).
        tool_xyz: (3,) tool point, world frame (m).
        tool_quat: (4,) tool orientation, world frame, quaternion x y z w.
        opening: gripper opening between the pads (m).
        q_movable: (9,) every movable joint in ``Arm.movable`` order (rad, m).
    """

    q: np.ndarray
    tool_xyz: np.ndarray
    tool_quat: np.ndarray
    opening: float
    q_movable: np.ndarray


def down_orientation(client, yaw: float = 0.0) -> np.ndarray:
    """Quaternion (x y z w) of a tool pointing straight down, its fingers closing along world
    y rotated by ``yaw`` (rad) about world z."""
    return np.array(client.getQuaternionFromEuler((np.pi, 0.0, yaw)))


class Arm:
    """A Panda arm built into the given client.

    Args:
        client: the world's pybullet client (a ``BulletClient``).
        config: model, mount, motors and pads.
        dt_ns: the physics step (ns); sets the motors' position gain.
    """

    def __init__(self, client, config: ArmConfig | None = None, *, dt_ns: int) -> None:
        self.client = client
        self.config = c = config or ArmConfig()
        self.dt_s = dt_ns * 1e-9
        orn = client.getQuaternionFromEuler((0.0, 0.0, c.base_yaw))
        self.body: int
        self.body, self._finger_points = load_model(client, c, basePosition=c.base_xyz, baseOrientation=orn,
                                                     useFixedBase=True)
        self.pedestal: int | None = pedestal(client, c) if c.pedestal else None
        joints, links, self._info = names(client, self.body)
        self.arm_joints = [lookup(joints, name, "arm.arm_joints", c.urdf) for name in c.arm_joints]
        self.finger_joints = [lookup(joints, name, "arm.finger_joints", c.urdf) for name in c.finger_joints]
        self.tool_link = lookup(links, c.tool_link, "arm.tool_link", c.urdf)
        self.sensor_joint = lookup(joints, c.sensor_joint, "arm.sensor_joint", c.urdf)
        self.movable = [j for j in range(len(self._info)) if self._info[j][2] != pybullet.JOINT_FIXED]
        """Indices of every movable joint, the order pybullet's Jacobian and IK use."""
        self._cols = np.array([self.movable.index(j) for j in self.arm_joints])
        self._finger_cols = [self.movable.index(j) for j in self.finger_joints]
        self.lower = np.array([self._info[j][8] for j in self.arm_joints])
        self.upper = np.array([self._info[j][9] for j in self.arm_joints])
        self.max_force = [self._info[j][10] for j in self.arm_joints]
        self.home = np.array(c.home)
        if np.any(self.home < self.lower) or np.any(self.home > self.upper):
            raise ValueError(f"arm.home: {c.home} lies outside the joint limits of {c.urdf}")
        self.finger_links = [lookup(links, name, "arm.finger_links", c.urdf) for name in c.finger_links]
        if c.pad_stiffness is not None:
            for link in self.finger_links:
                client.changeDynamics(self.body, link, contactStiffness=c.pad_stiffness, contactDamping=c.pad_damping)
        for j, q in zip(self.arm_joints, self.home):
            client.resetJointState(self.body, j, float(q))
        for j in self.finger_joints:
            client.resetJointState(self.body, j, c.max_opening / 2)
        w = 2 * np.pi * c.servo_frequency_hz
        self.control_period_s = c.control_period_ms * 1e-3
        self.position_gain = (w * self.dt_s) ** 2
        self.velocity_gain = 2 * c.servo_damping_ratio * w * self.dt_s
        self._gains_p, self._gains_v = [self.position_gain] * 7, [self.velocity_gain] * 7
        self._sag = (1 - self.velocity_gain) / w**2
        """Gravity sag of the servo per unit of free-fall joint acceleration (s²)."""
        self.finger_gain = min(1.0, self.dt_s / c.finger_time_constant_s)
        self._last_targets: list[float] | None = None
        # pybullet_utils' BulletClient builds a new partial on every attribute access (~5 us):
        # bind the calls made every control period once.
        self._get_joint_states = client.getJointStates
        self._get_link_state = client.getLinkState
        self._jacobian = client.calculateJacobian
        self._inverse_dynamics = client.calculateInverseDynamics
        self._mass_matrix = client.calculateMassMatrix
        self._set_motors = client.setJointMotorControlArray
        self._set_finger = client.setJointMotorControl2
        self._get_joint_state = client.getJointState
        self._read_q: np.ndarray | None = None
        self._offset_q: np.ndarray | None = None
        self._offset = np.zeros(len(self.arm_joints))
        self._half_opening: float | None = None
        self._holding = False
        """The motors already hold the last targets with zero target velocity."""
        self._zeros = [0.0] * len(self.movable)
        self._damping = (c.ik_damping**2) * np.eye(6)
        self._interpolating = False
        self._mimic = False
        self._mimic_target = math.inf
        self._mimic_force = 4 * c.grip_force
        """Force limit of the mimicking finger (N): stronger than the driven one, so that it holds
        its place against the driven finger's push and the grip stays centred."""
        """The second finger mimics the first at every step (set by :meth:`interpolator`)."""
        self._from: list[float] | None = None
        """Interpolation: motor targets (offset included) at the start of the present control period..."""
        self._to: list[float] | None = None
        """...and at its end; None when holding."""
        self._velocity: list[float] = [0.0] * 7
        self._sub = 0
        self._steps = max(1, round(self.control_period_s / self.dt_s))
        self.apply(np.concatenate([self.home, [c.max_opening]]))

    # --- reading -----------------------------------------------------------------------------

    def joint_positions(self) -> np.ndarray:
        """(9,) positions of every movable joint in :attr:`movable` order (rad, m)."""
        return np.array([s[0] for s in self._get_joint_states(self.body, self.movable)])

    def state(self) -> ArmState:
        """The arm's joint positions, tool pose and gripper opening now."""
        q = self.joint_positions()
        link = self._get_link_state(self.body, self.tool_link)
        self._read_q = q
        return ArmState(q[self._cols], np.array(link[4]), np.array(link[5]), float(q[self._finger_cols].sum()), q)

    def fingertip_depth(self) -> float:
        """How far (m) the lowest point of the fingers lies below the tool point along world z.

        Meaningful when the tool points down. Read from the pads and the vertices of the fingers'
        collision meshes (bounding boxes would include the collision margin, a few millimetres)."""
        client = self.client
        tool_z = client.getLinkState(self.body, self.tool_link)[4][2]
        lowest = np.inf
        for link, points in zip(self.finger_links, self._finger_points):
            pos, orn = client.getLinkState(self.body, link)[4:6]
            rot = np.array(client.getMatrixFromQuaternion(orn)).reshape(3, 3)
            lowest = min(lowest, float((points @ rot.T + pos)[:, 2].min()))
        return tool_z - lowest

    # --- the tool as a staged scenario sees it (faults.grasp_scenarios.Tool) -------------------

    def hand_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,), (3,): the lowest and highest corners of the world-frame bounding box of the hand
        (the link after :attr:`sensor_joint`) and the fingers (m)."""
        lows, highs = [], []
        for link in (self.sensor_joint, *self.finger_links):
            lo, hi = self.client.getAABB(self.body, link)
            lows.append(lo)
            highs.append(hi)
        return np.min(lows, axis=0), np.max(highs, axis=0)

    def finger_positions(self) -> list[np.ndarray]:
        """(3,) world position of each finger link's frame (m)."""
        return [np.array(self.client.getLinkState(self.body, link)[0]) for link in self.finger_links]

    def fingertip_height(self) -> float:
        """World height of the fingers' lowest point (m; the tool pointing down)."""
        return self.client.getLinkState(self.body, self.tool_link)[4][2] - self.fingertip_depth()

    def contact_force(self, body: int) -> float:
        """Sum of the normal forces (N) of the arm's contacts with ``body`` now."""
        return sum(cp[9] for cp in self.client.getContactPoints(self.body, body))

    def wrist_sensor(self, rng) -> WristFTSensor:
        """The wrist F/T sensor on :attr:`sensor_joint`, enabled now (see :mod:`robots.ft_sensor`)."""
        return WristFTSensor(self.client, self.body, self.sensor_joint, self.config.ft, rng)

    # --- inverse kinematics ------------------------------------------------------------------

    def ik(self, xyz: np.ndarray, quat: np.ndarray, state: ArmState | None = None) -> np.ndarray:
        """Joint targets (7,) rad that move the tool point towards ``xyz`` (world, m) with
        orientation ``quat`` (x y z w), one damped least-squares step from the present joints.

        The skills call it every ``ik_every`` control periods on a path that has moved a
        centimetre or two at most since; one step is enough, the error it leaves is second order
        in that distance and the next step starts from where the arm really is. The exact null space of the
        Jacobian pulls the posture towards ``home`` without moving the tool. Targets are clipped
        to the joint limits. ``state``, if given, is a reading of :meth:`state` taken since the
        last physics step (saves reading it again).
        """
        c = self.config
        s = state if state is not None else self.state()
        zeros = self._zeros
        lin, ang = self._jacobian(self.body, self.tool_link, (0.0, 0.0, 0.0), s.q_movable.tolist(), zeros, zeros)
        jac = np.array(lin + ang)[:, self._cols]
        err = np.empty(6)
        err[:3] = xyz - s.tool_xyz
        err[3:] = _rotation_error(quat, s.tool_quat)
        q = s.q
        jjt = jac @ jac.T
        posture = c.nullspace_gain * (self.home - q)
        task = _solve(jjt + self._damping, err, "the damped IK step")
        null = _solve(jjt, jac @ posture, "the IK null space (the arm is at a singularity)")
        dq = jac.T @ (task - null) + posture
        return np.minimum(np.maximum(q + dq, self.lower), self.upper)

    def reset_pose(self, xyz: np.ndarray, quat: np.ndarray, opening: float, iterations: int = 60,
                   tolerance: float = 1e-5) -> np.ndarray:
        """Put the arm, at rest, where the tool point is at ``xyz`` (world, m) with orientation
        ``quat``, the gripper ``opening`` (m) wide, and make the motors hold it: kinematic IK
        iterations from the present joints (``resetJointState``, no physics step), for an episode
        that starts near its work instead of travelling from ``home``. Returns the (7,) joints.
        Raises ValueError if the pose is not reached within ``tolerance`` (m)."""
        client = self.client
        half = min(max(opening, 0.0), self.config.max_opening) / 2
        for j in self.finger_joints:
            client.resetJointState(self.body, j, half)
        xyz = np.asarray(xyz, dtype=float)
        for _ in range(iterations):
            state = self.state()
            if np.linalg.norm(state.tool_xyz - xyz) < tolerance and abs(_angle(quat, state.tool_quat)) < 1e-4:
                break
            q = self.ik(xyz, np.asarray(quat, dtype=float), state)
            for j, value in zip(self.arm_joints, q.tolist()):
                client.resetJointState(self.body, j, value)
        state = self.state()
        if np.linalg.norm(state.tool_xyz - xyz) >= 10 * tolerance:
            raise ValueError(f"arm.reset_pose: {xyz.tolist()} not reached (off by {np.linalg.norm(state.tool_xyz - xyz):.2e} m)")
        command = np.concatenate([state.q, [opening]])
        self._last_targets = None
        self._holding = False
        self._offset_q = None
        self.apply(command)
        self.apply(command)
        return state.q

    # --- acting ------------------------------------------------------------------------------

    def apply(self, command: np.ndarray) -> None:
        """Set the motors: ``command`` (8,) = 7 joint targets (rad), gripper opening (m).

        The joints' target velocity is the change of target since the previous call over one
        control period (zero on the first call). The gravity offset (module docstring) is
        computed at the joint positions the last :meth:`state` read, if it was read since the
        previous call (the planner's reading of this control period), else read now, and
        recomputed only when the posture has moved ``gravity_update_rad``. The opening is clipped
        to 0..max_opening; each finger goes to half of it with a force limit of ``grip_force``,
        set only when the opening changes. Nothing is set when the motors already hold these
        targets at rest. Targets persist in pybullet until the next call."""
        command = np.asarray(command, dtype=float)
        values = command.tolist() if command.shape == (COMMAND_SIZE,) else None
        if values is None or not all(map(math.isfinite, values)):
            raise ValueError(
                f"arm command: expected {COMMAND_SIZE} finite values (7 joints rad, opening m), got {command!r}"
            )
        c, client = self.config, self.client
        targets = values[:7]
        half = min(max(values[7], 0.0), c.max_opening) / 2
        if half != self._half_opening:
            self._half_opening = half
            joints = self.finger_joints[:1] if self._mimic else self.finger_joints
            client.setJointMotorControlArray(
                self.body, joints, pybullet.POSITION_CONTROL, targetPositions=[half] * len(joints),
                forces=[c.grip_force] * len(joints), positionGains=[self.finger_gain] * len(joints),
            )
        previous = targets if self._last_targets is None else self._last_targets
        still = targets == previous
        if still and self._holding:
            return
        q = self._read_q if self._read_q is not None else self.joint_positions()
        self._read_q = None
        if self._offset_q is None or np.abs(q - self._offset_q).max() > c.gravity_update_rad:
            qs = q.tolist()
            hold = self._inverse_dynamics(self.body, qs, self._zeros, self._zeros)
            mass = self._mass_matrix(self.body, qs)
            self._offset = self._sag * _solve(np.array(mass), np.array(hold), "the mass matrix")[self._cols]
            self._offset_q = q
        self._holding = still
        self._last_targets = targets
        rate = 1.0 / self.control_period_s
        offset = self._offset.tolist()
        goal = [t + o for t, o in zip(targets, offset)]
        self._velocity = [(t - p) * rate for t, p in zip(targets, previous)]
        if self._interpolating and not still:
            self._from = [p + o for p, o in zip(previous, offset)]
            self._to = goal
            self._sub = 0
            return  # the interpolator sets the motors before every step of the period
        self._to = None
        self._set_motors(
            self.body, self.arm_joints, pybullet.POSITION_CONTROL,
            targetPositions=goal, targetVelocities=self._velocity,
            forces=self.max_force, positionGains=[self.position_gain] * 7, velocityGains=[self.velocity_gain] * 7,
        )

    def reconfigure(self, config: ArmConfig) -> None:
        """Take the settings of ``config`` that the arm reads while it runs (acceleration ramp, IK
        rate, grip force and the mimicking finger's force limit, the F/T model a new wrist sensor
        is drawn from); those read when the arm is built (model, servo, pads) stay as they are."""
        self.config = config
        self._mimic_force = 4 * config.grip_force

    def interpolator(self) -> "TargetInterpolator":
        """A hook for the Twin (``before_step``) that sets the joint targets at every physics step
        on the line from the previous command to the present one (see the module docstring).
        From the call on, :meth:`apply` leaves a moving target to it; install it in the Twin
        that drives this arm."""
        self._interpolating = True
        self._mimic = self.config.finger_mimic
        return TargetInterpolator(self)

    def _interpolate(self) -> None:
        """Motor targets for the coming physics step: the second finger's (at the first finger's
        position), and the joints' on the line of the present control period."""
        if self._mimic:
            first, second = self.finger_joints
            q = self._get_joint_state(self.body, first)[0]
            if abs(q - self._mimic_target) > 1e-8:  # the same target again would change nothing
                self._mimic_target = q
                self._set_finger(self.body, second, pybullet.POSITION_CONTROL, targetPosition=q,
                                 force=self._mimic_force, positionGain=1.0)
        if self._to is None:
            return
        self._sub += 1
        f = min(1.0, self._sub / self._steps)
        self._set_motors(
            self.body, self.arm_joints, pybullet.POSITION_CONTROL,
            targetPositions=[a + (b - a) * f for a, b in zip(self._from, self._to)],
            targetVelocities=self._velocity,
            forces=self.max_force, positionGains=self._gains_p, velocityGains=self._gains_v,
        )
        if f >= 1.0:
            self._to = None


class TargetInterpolator:
    """Twin hook: before every physics step, the arm's joint targets for that step and the
    mimicking finger's target (see :meth:`Arm.interpolator`). It acts on its arm only and reads
    nothing else of the twin."""

    def __init__(self, arm: Arm) -> None:
        self.arm = arm

    def before_step(self, twin) -> None:
        self.arm._interpolate()

    def after_step(self, twin) -> None:
        pass


def _solve(a: np.ndarray, b: np.ndarray, what: str) -> np.ndarray:
    """x with a x = b (LAPACK ``gesv``: a fifth of ``numpy.linalg.solve``'s overhead on these sizes)."""
    _, _, x, info = dgesv(a, b)
    if info != 0:
        raise ValueError(f"arm: {what} is singular")
    return x


def _angle(desired, actual) -> float:
    """Angle (rad) between two orientations (quaternions x y z w)."""
    return float(np.linalg.norm(_rotation_error(desired, actual)))


def _rotation_error(desired, actual) -> tuple[float, float, float]:
    """Rotation vector (3,) rad, world frame, that turns quaternion ``actual`` into ``desired``
    (both x y z w)."""
    x1, y1, z1, w1 = (float(v) for v in desired)
    x2, y2, z2, w2 = -float(actual[0]), -float(actual[1]), -float(actual[2]), float(actual[3])
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    vx = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    vy = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    vz = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    if w < 0:
        w, vx, vy, vz = -w, -vx, -vy, -vz
    norm = math.sqrt(vx * vx + vy * vy + vz * vz)
    scale = 2.0 if norm < 1e-12 else 2.0 * math.atan2(norm, w) / norm
    return scale * vx, scale * vy, scale * vz
