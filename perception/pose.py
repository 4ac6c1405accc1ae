"""Rigid poses and batched rotation helpers (quaternions [w, x, y, z])."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Pose:
    """A frame in the world: position in m and orientation quaternion [w, x, y, z]."""

    position_m: np.ndarray
    quat_wxyz: np.ndarray

    def compose(self, local: "Pose") -> "Pose":
        """The pose of `local` (given in this frame) in the world."""
        r = quat_to_matrix(self.quat_wxyz)
        return Pose(self.position_m + r @ local.position_m, quat_multiply(self.quat_wxyz, local.quat_wxyz))


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product, broadcasting over leading axes."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation by |v| rad about v, batched over leading axes."""
    v = np.asarray(rotvec, float)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    # sin(a/2)/a -> 1/2 for small angles, without dividing by zero.
    scale = np.where(angle > 1e-12, np.sin(0.5 * angle) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([np.cos(0.5 * angle), v * scale], axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, float)
    q = np.where(q[..., :1] < 0.0, -q, q)  # shortest rotation
    s = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, q[..., :1])
    scale = np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)
    return q[..., 1:] * scale


def quat_from_yaw(yaw_rad: float) -> np.ndarray:
    return np.array([np.cos(0.5 * yaw_rad), 0.0, 0.0, np.sin(0.5 * yaw_rad)])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def interpolate(start: Pose, end: Pose, fraction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions (n, 3) and rotation matrices (n, 3, 3) between two poses.

    Linear in position, constant angular rate in orientation (slerp), which
    is exact for a vehicle turning at a steady rate during one 25 ms scan.
    """
    f = np.asarray(fraction, float)[:, None]
    positions = start.position_m + f * (end.position_m - start.position_m)
    relative = quat_to_rotvec(quat_multiply(quat_conjugate(start.quat_wxyz), end.quat_wxyz))
    quats = quat_multiply(start.quat_wxyz, quat_from_rotvec(f * relative))
    return positions, quat_to_matrix(quats)
