"""Rigid poses and rotation helpers (quaternions [w, x, y, z]).

Single rotations are done in plain floats: a scan composes a handful of
poses, and numpy's per-call overhead would cost more than the rays.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """A frame in the world: position in m and orientation quaternion [w, x, y, z]."""

    position_m: np.ndarray
    quat_wxyz: np.ndarray

    def compose(self, local: "Pose") -> "Pose":
        """The pose of `local` (given in this frame) in the world."""
        return Pose(self.position_m + quat_to_matrix(self.quat_wxyz) @ local.position_m,
                    quat_multiply(self.quat_wxyz, local.quat_wxyz))


def quat_multiply(a, b) -> np.ndarray:
    """Hamilton product a * b."""
    aw, ax, ay, az = (float(v) for v in a)
    bw, bx, by, bz = (float(v) for v in b)
    return np.array([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw])


def quat_conjugate(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=float)


def quat_from_rotvec(rotvec) -> np.ndarray:
    """Quaternion of the rotation by |v| rad about v."""
    x, y, z = (float(v) for v in rotvec)
    angle = math.sqrt(x * x + y * y + z * z)
    # sin(a/2)/a -> 1/2 for small angles, without dividing by zero.
    s = math.sin(0.5 * angle) / angle if angle > 1e-12 else 0.5
    return np.array([math.cos(0.5 * angle), x * s, y * s, z * s])


def quat_to_rotvec(q) -> np.ndarray:
    w, x, y, z = (float(v) for v in q)
    if w < 0.0:  # shortest rotation
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    scale = 2.0 * math.atan2(s, w) / s if s > 1e-12 else 2.0
    return np.array([x * scale, y * scale, z * scale])


def quat_from_yaw(yaw_rad: float) -> np.ndarray:
    return np.array([math.cos(0.5 * yaw_rad), 0.0, 0.0, math.sin(0.5 * yaw_rad)])


def quat_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a quaternion (normalised here)."""
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def interpolate(start: Pose, end: Pose, fraction: np.ndarray,
                vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frame positions (n, 3) between two poses, and `vectors` (n, 3) given in the
    moving frame expressed in the world at those instants.

    Linear in position, constant angular rate in orientation (slerp), which
    is exact for a vehicle turning at a steady rate during one 25 ms scan.
    Rodrigues' formula R0 Rot(k, t) v = cos t R0 v + sin t R0 [k]x v + (1 - cos t) R0 k k^T v,
    with the three 3x3 products formed once, so no per-instant matrices are built.
    """
    f = np.asarray(fraction, float)[:, None]
    positions = start.position_m + f * (end.position_m - start.position_m)
    rotvec = quat_to_rotvec(quat_multiply(quat_conjugate(start.quat_wxyz), end.quat_wxyz))
    angle = math.sqrt(float(rotvec @ rotvec))
    r0 = quat_to_matrix(start.quat_wxyz)
    v = np.asarray(vectors, float)
    if angle <= 1e-12:
        return positions, v @ r0.T
    kx, ky, kz = rotvec / angle
    cross = np.array([[0.0, -kz, ky], [kz, 0.0, -kx], [-ky, kx, 0.0]])
    k = np.array([kx, ky, kz])
    parts = v @ np.vstack([r0, r0 @ cross, r0 @ np.outer(k, k)]).T   # (n, 9)
    theta = f * angle
    cos, sin = np.cos(theta), np.sin(theta)
    return positions, cos * parts[:, 0:3] + sin * parts[:, 3:6] + (1.0 - cos) * parts[:, 6:9]
