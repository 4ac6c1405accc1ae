import math

import mujoco
import numpy as np

from perception.pose import (Pose, interpolate, quat_from_rotvec, quat_from_yaw, quat_multiply, quat_to_matrix,
                             quat_to_rotvec)


def _random_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def test_quaternion_helpers_agree_with_mujoco():
    rng = np.random.default_rng(3)
    for _ in range(20):
        a, b = _random_quat(rng), _random_quat(rng)
        ref = np.zeros(4)
        mujoco.mju_mulQuat(ref, a, b)
        np.testing.assert_allclose(quat_multiply(a, b), ref, atol=1e-12)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, a)
        np.testing.assert_allclose(quat_to_matrix(a), mat.reshape(3, 3), atol=1e-12)
        v = rng.normal(size=3)
        q = np.zeros(4)
        mujoco.mju_axisAngle2Quat(q, v / np.linalg.norm(v), np.linalg.norm(v))
        np.testing.assert_allclose(quat_from_rotvec(v), q, atol=1e-12)
        np.testing.assert_allclose(quat_to_rotvec(quat_from_rotvec(0.5 * v)), 0.5 * v, atol=1e-9)


def test_interpolate_hits_both_ends_and_turns_steadily():
    start = Pose(np.zeros(3), quat_from_yaw(0.0))
    end = Pose(np.array([1.0, 0.0, 0.0]), quat_from_yaw(math.radians(40)))
    f = np.array([0.0, 0.25, 1.0])
    positions, vectors = interpolate(start, end, f, np.tile([1.0, 0.0, 0.0], (3, 1)))
    np.testing.assert_allclose(positions[:, 0], f)
    yaw = np.degrees(np.arctan2(vectors[:, 1], vectors[:, 0]))
    np.testing.assert_allclose(yaw, [0.0, 10.0, 40.0], atol=1e-9)


def test_compose_applies_the_mount():
    body = Pose(np.array([1.0, 2.0, 3.0]), quat_from_yaw(math.pi / 2))
    mount = Pose(np.array([0.1, 0.0, -0.1]), np.array([1.0, 0, 0, 0]))
    np.testing.assert_allclose(body.compose(mount).position_m, [1.0, 2.1, 2.9], atol=1e-12)
