"""The IR ring's ray batches; from other poses, only the rays that may meet something are cast.

A ray costs Bullet about 1 µs in ``rayTestBatch`` even when it meets nothing, much of it the
narrow phase against the robot's own body, beside which every ray of the ring starts. The
localiser casts the ring's rays from its estimate and six sigma points (:meth:`RayCaster.cast_from`,
280 rays), of which about one in five passes near a body. Those are cast as they are, in one
batch, so each keeps Bullet's result to the bit (a ray's result does not depend on the other rays
of its batch); every other ray gets Bullet's result for a miss (no body, no link, hit fraction 1,
zero hit position and normal). A ray is left out when both hold:

* **no other body is near it.** Bullet tests a ray only against the bodies whose broadphase
  box it crosses; those whose box meets the square round all the rays are asked of Bullet
  itself (``getOverlappingObjects``), and the ray must pass more than :data:`MARGIN_M` from each
  one's bounding box (``getAABB``). Bullet's convex ray test reports a hit only where some
  point of the ray lies within 1 cm of the shape (its sub-simplex cast stops once its simplex,
  of points of the ray less points of the shape, comes within a squared distance of 1e-4 m² of
  the origin); a triangle mesh's hits lie on its triangles.
* **it stays clear of the robot's own body**, read from Bullet's collision shapes at
  construction (the body's cylinders and casters, the wheel spheres), by more than
  :data:`CLEARANCE_M`: the ring's rays run in the body's sensor groove
  (:attr:`robots.khepera.KheperaConfig.sensor_groove_depth`), 5 mm clear of the body and 3 mm
  above the wheels, and a ray from a pose off the robot's is moved by at most the poses'
  difference (:meth:`RayCaster._shift`); from a pose further off, every ray of it is cast. This
  one rests on the geometry, not on Bullet's tolerance, which reaches further: Bullet never
  reports the body for a ray that clears it (the ring's own reading, every ray cast, never meets
  its body; the tests compare every ray left out with Bullet's result).

The ring's own reading (:meth:`RayCaster.cast_local`) casts all its forty rays: in the robot's
own frame they are cheap, and leaving some out costs about what it saves.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet

__all__ = ["CLEARANCE_M", "MARGIN_M", "NEAR_M", "RayCaster"]

MARGIN_M = 0.015
"""Distance beyond another body's bounding box past which a ray is not cast (m): one and a half
times the distance within which Bullet's convex ray test may report a hit, and less than the
ring's height above the floor (17.9 mm), which every ray would otherwise come near."""
CLEARANCE_M = 0.001
"""Distance by which a ray left out clears each of the robot's own shapes (m)."""
NEAR_M = 0.02
"""Beyond the robot's reach by this much (m), a point of a ray from another pose is taken as
far from the robot; nearer, it is bounded by how far the other pose moves it."""


class RayCaster:
    """One ``rayTestBatch`` of a robot's rays, the rays that provably meet nothing left out.

    Args:
        client: the world's pybullet client.
        body: the robot's body id (its own shapes are read once, here).
        start, end: the rays in the robot's base frame ((n, 3) m), cast from the robot
            (:meth:`cast_local`) or from other poses of it (:meth:`cast_from`).
        length: every ray's length (m).
    """

    def __init__(self, client, body: int, start: np.ndarray, end: np.ndarray, length: float) -> None:
        self.client = client
        self.body = body
        self._ray_batch = client.rayTestBatch  # the hot path: bound once
        self._overlapping, self._aabb = client.getOverlappingObjects, client.getAABB
        self._base, self._matrix = client.getBasePositionAndOrientation, client.getMatrixFromQuaternion
        self.start, self.end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        self._start_list, self._end_list = self.start.tolist(), self.end.tolist()
        self.length = length
        self.direction = (self.end - self.start) / length
        """Each ray's unit direction in the base frame ((n, 3))."""
        self._lx, self._ly = self.start[None, :, :1], self.start[None, :, 1:2]
        self._dx, self._dy = self.direction[None, :, :1], self.direction[None, :, 1:2]
        """The rays' starts' and directions' x and y in the base frame, each (1, n, 1), for :meth:`cast_from`."""
        pieces = _robot_pieces(client, body)
        self._reach = float(np.max(np.hypot(pieces[:, 0], pieces[:, 1]) + pieces[:, 2]))
        """Horizontal distance from the base's axis beyond which no shape of the robot reaches (m)."""
        self._gap = _gaps(pieces, self.start, self.end)
        """Each ray's distance from the robot's shapes, at least ((n,) m)."""
        self._gap_min = float(self._gap.min())
        self._near_norm = float(np.hypot(self._reach + NEAR_M, np.abs(self.start[:, 2]).max()))
        """The largest distance from the base's origin of a ray's point within NEAR_M of the robot's reach (m)."""
        self._far_norm = float(np.linalg.norm(np.concatenate([self.start, self.end]), axis=1).max())
        """The largest distance of a ray's point from the base's origin (m)."""
        self._z_lo = float(min(self.start[:, 2].min(), self.end[:, 2].min()))
        self._z_hi = float(max(self.start[:, 2].max(), self.end[:, 2].max()))
        """The heights the rays span in the base frame (m)."""

    def pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The robot's base position ((3,) m) and rotation matrix ((3, 3)), world frame."""
        pos, orn = self._base(self.body)
        return np.asarray(pos), np.asarray(self._matrix(orn)).reshape(3, 3)

    def cast_local(self, bodies: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """The rays from the robot where it is, in its base frame (Bullet's ``parentObjectUniqueId``),
        every one cast: each one's hit fraction ((n,)) and body ((n,) int, -1 for none; None
        unless ``bodies``)."""
        hits = self._ray_batch(self._start_list, self._end_list, parentObjectUniqueId=self.body,
                               parentLinkIndex=-1, numThreads=1)
        return np.array([h[2] for h in hits]), (np.array([h[0] for h in hits]) if bodies else None)

    def cast_from(self, poses: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray, np.ndarray]:
        """The rays from other poses of the robot ((m, 3) x, y, yaw, world frame), at the body's
        current height and with the body level, in the world frame: the hit fractions, bodies and
        normals ((m n,), (m n,), (m n, 3)), Bullet's for every ray, and the rays' starts and
        unit directions ((m, n, 3)).

        Whether a ray may come near another body is asked of the rays from the first pose only:
        each point of a ray from another pose lies within ``|dq| + |dyaw| |l|`` of the same
        point from the first (``dq``, ``dyaw`` the poses' difference, ``l`` the point in the base
        frame), so the first pose's ray is tested with the margin widened by the largest such
        distance."""
        pos, orn = self._base(self.body)
        rot = self._matrix(orn)  # row-major (9,)
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        m = len(poses)
        # x and y of every ray at once: (q + R l)_x = qx + c lx + (-s) ly, _y = qy + s lx + c ly,
        # each element the same sums and products, in the same order, as one axis at a time
        cos_sin, minus_sin_cos = np.empty((m, 1, 2)), np.empty((m, 1, 2))
        cos_sin[:, 0, 0] = minus_sin_cos[:, 0, 1] = c
        cos_sin[:, 0, 1] = s
        minus_sin_cos[:, 0, 0] = -s
        start = np.empty((m, len(self.start), 3))
        start[..., :2] = poses[:, None, :2] + cos_sin * self._lx + minus_sin_cos * self._ly
        start[..., 2] = pos[2] + self.start[:, 2]
        direction = np.zeros((m, len(self.start), 3))
        direction[..., :2] = cos_sin * self._dx + minus_sin_cos * self._dy
        end = start + self.length * direction
        rows = poses.tolist()
        x0, y0, yaw0 = rows[0]
        far = self._far_norm
        spread = max(math.hypot(x - x0, y - y0) + abs(yaw - yaw0) * far for x, y, yaw in rows)
        near = self._near_others(start[0], direction[0], spread, (x0, y0, pos[2]))
        shift = self._shift(rows, pos, rot, c.tolist(), s.tolist())
        if self._gap_min - max(shift) > CLEARANCE_M:  # every ray clears the robot from every pose
            cast = near[None, :].repeat(m, axis=0).reshape(-1)
        else:
            cast = (near[None, :] | (self._gap[None, :] - np.array(shift)[:, None] <= CLEARANCE_M)).reshape(-1)
        return self._cast(start.reshape(-1, 3), end.reshape(-1, 3), cast), start, direction

    def _shift(self, poses: list, pos, rot, c: list, s: list) -> list[float]:
        """How far, at most, a point of a ray near the robot moves from where it is in the base
        frame when the rays are cast from each pose ((x, y, yaw) each) instead of from the robot
        (m per pose; inf where a ray's far part could come near the robot), for the robot at
        ``pos`` with the rotation matrix ``rot`` (row-major (9,)), and ``c``, ``s`` the cosines
        and sines of the poses' yaws. A ray from a pose meets the robot as the local ray meets a
        copy of it moved by the rigid motion ``rot^T (Rz(yaw) l + q - pos)``: its translation's
        length plus ``|Rz(yaw) - rot|`` (the Frobenius norm, ``sqrt(6 - 2 tr(Rz' rot))``) times
        the point's distance from the base's origin. Seven poses: plain floats, cheaper than numpy."""
        diagonal, across, vertical = rot[0] + rot[4], rot[3] - rot[1], rot[8]
        px, py = pos[0], pos[1]
        far, near, limit = self._far_norm, self._near_norm, NEAR_M - CLEARANCE_M
        out = []
        for (x, y, _), cos, sin in zip(poses, c, s):
            spin = math.sqrt(max(6.0 - 2.0 * (cos * diagonal + sin * across + vertical), 0.0))
            move = math.hypot(x - px, y - py)
            out.append(move + spin * near if move + spin * far < limit else math.inf)
        return out

    def _near_others(self, start: np.ndarray, direction: np.ndarray, widen: float, centre) -> np.ndarray:
        """Which rays, in the world frame ((n, 3) starts and unit directions, from the pose at
        ``centre`` (x, y, and the rays' base height z)), pass within :data:`MARGIN_M` plus
        ``widen`` of the bounding box of a body other than the robot that Bullet would test them
        against ((n,) bool). Bullet is asked for the bodies whose broadphase box meets the square
        round every ray (``getOverlappingObjects``); a box beyond the rays' reach from the
        centre, or above or below them, is passed over; for the others, the separating-axis test
        in the plane (the box's two axes and the one across the ray)."""
        cx, cy, cz = centre
        reach = self._far_norm + widen
        lo, hi = (cx - reach, cy - reach, cz + self._z_lo), (cx + reach, cy + reach, cz + self._z_hi)
        found = self._overlapping(lo, hi) or ()
        grow = MARGIN_M + widen
        reach2 = reach * reach
        boxes = []
        for body, link in found:
            if body == self.body:
                continue
            box_lo, box_hi = self._aabb(body, link)
            if box_lo[2] - MARGIN_M > hi[2] or box_hi[2] + MARGIN_M < lo[2]:  # the poses differ in the plane only
                continue
            gx = max(box_lo[0] - grow - cx, cx - box_hi[0] - grow, 0.0)
            gy = max(box_lo[1] - grow - cy, cy - box_hi[1] - grow, 0.0)
            if gx * gx + gy * gy <= reach2:
                boxes.append(((box_lo[0] + box_hi[0]) / 2, (box_lo[1] + box_hi[1]) / 2,
                              (box_hi[0] - box_lo[0]) / 2 + grow, (box_hi[1] - box_lo[1]) / 2 + grow))
        if not boxes:
            return np.zeros(len(start), dtype=bool)
        bx, by, hx, hy = np.array(boxes).T  # (K,) each
        arm = (0.5 * self.length) * direction[:, :2]  # from each ray's middle to its end
        mid = start[:, :2] + arm
        ax, ay = arm[:, :1], arm[:, 1:]
        rx, ry = np.abs(arm).T[:, :, None]
        ox, oy = mid[:, :1] - bx, mid[:, 1:] - by  # (n, K)
        apart = (np.abs(ox) > hx + rx) | (np.abs(oy) > hy + ry) | (np.abs(ax * oy - ay * ox) > hx * ry + hy * rx)
        return ~apart.all(axis=1)

    def _cast(self, start: np.ndarray, end: np.ndarray, cast: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bullet's results for the rays marked ``cast``, a miss's for the others."""
        n = len(start)
        fraction, bodies, normal = np.ones(n), np.full(n, -1), np.zeros((n, 3))
        index = np.flatnonzero(cast)
        if len(index):
            body, _, frac, _, hit_normal = zip(*self._ray_batch(start[index], end[index], numThreads=1))
            fraction[index] = frac
            met = [i for i, b in enumerate(body) if b >= 0]
            if met:  # a miss's normal is zero, as Bullet gives it
                bodies[index] = body
                normal[index[met]] = [hit_normal[i] for i in met]
        return fraction, bodies, normal


def _gaps(pieces: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """A lower bound of each segment's distance from the pieces ((n,) m; 0 for one that meets
    one): per piece, the larger of the horizontal gap beyond its radius and the vertical gap
    beyond its heights."""
    d = end - start
    px, py, pr, pz0, pz1 = (p[None, :] for p in pieces.T)
    rx, ry = start[:, 0, None] - px, start[:, 1, None] - py
    a = np.maximum(d[:, 0] ** 2 + d[:, 1] ** 2, 1e-300)[:, None]
    u = np.clip(-(rx * d[:, 0, None] + ry * d[:, 1, None]) / a, 0.0, 1.0)
    across = np.hypot(rx + u * d[:, 0, None], ry + u * d[:, 1, None]) - pr
    z0, z1 = np.minimum(start[:, 2], end[:, 2])[:, None], np.maximum(start[:, 2], end[:, 2])[:, None]
    up = np.maximum(pz0 - z1, z0 - pz1)
    return np.maximum(np.maximum(across, up), 0.0).min(axis=1)


def _robot_pieces(client, body: int) -> np.ndarray:
    """Each collision shape of ``body`` as a vertical cylinder in the base frame that holds it
    ((P, 5): axis x, y, radius, bottom z, top z; m): the base's cylinders and spheres, and each
    link's spheres about their joint's origin (a wheel turns about it). Other shapes are an error."""
    pieces = []
    for link in range(-1, client.getNumJoints(body)):
        if link == -1:
            origin = np.zeros(3)
        else:
            info = client.getJointInfo(body, link)
            if info[16] != -1:
                raise ValueError(f"body {body}: link {link} hangs from link {info[16]}, not from the base")
            origin = np.asarray(info[14])
        for shape in client.getCollisionShapeData(body, link):
            kind, dims, local = shape[2], shape[3], np.asarray(shape[5])
            if kind == pybullet.GEOM_CYLINDER and link == -1 and np.allclose(np.abs(shape[6][3]), 1.0):
                (x, y, z), (height, radius) = local, dims[:2]
                pieces.append((x, y, radius, z - height / 2, z + height / 2))
            elif kind == pybullet.GEOM_SPHERE:
                radius = dims[0] + (np.linalg.norm(local) if link != -1 else 0.0)
                x, y, z = origin + (local if link == -1 else 0.0)
                pieces.append((x, y, radius, z - radius, z + radius))
            else:
                raise ValueError(f"body {body}: link {link} has a collision shape of type {kind}, "
                                 "which the ray caster does not bound")
    return np.asarray(pieces, dtype=float)
