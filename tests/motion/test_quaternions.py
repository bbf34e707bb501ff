"""Component-major quaternions (rehearse/motion/quaternions.py): BVH Euler angles in and out in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.motion import quaternions as Q
from rehearse.motion.rotations import euler_to_matrix, matrix_to_euler

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def _matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of component-major unit quaternions, entry by entry (the textbook form)."""
    w, x, y, z = q
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_quaternion_is_the_matrix_rotation(order):
    a = np.random.default_rng(1).uniform(-180, 180, (500, 3))
    q = Q.from_euler(a, order)
    assert q.shape == (4, 500)
    assert np.allclose(np.linalg.norm(q, axis=0), 1.0)
    assert np.allclose(_matrix(q), euler_to_matrix(np.radians(a), order), atol=1e-12, rtol=0)


@pytest.mark.parametrize("order", ORDERS)
def test_euler_angles_come_back_as_matrix_to_euler_reads_them(order):
    """to_euler is matrix_to_euler's reading (same branch, gimbal lock included), straight from the quaternion."""
    rng = np.random.default_rng(2)
    a = rng.uniform(-180, 180, (500, 3))
    a[:20, 1] = 90.0  # gimbal lock on the middle axis
    q = Q.from_euler(a, order)
    want = np.degrees(matrix_to_euler(euler_to_matrix(np.radians(a), order), order))
    got = Q.to_euler(q, order)
    # the same rotation (at gimbal lock the middle angle is read by arcsin near 1: good to ~1e-8)
    assert np.allclose(euler_to_matrix(np.radians(got), order), euler_to_matrix(np.radians(a), order), atol=1e-7)
    assert np.allclose(got[20:], want[20:], atol=1e-7)
    near = want + 360.0 * rng.integers(-2, 3, a.shape)  # whole turns away: each angle comes back nearest it
    assert np.allclose(Q.to_euler(q, order, near)[20:], near[20:], atol=1e-7)


def test_slerp_ends_midpoint_and_the_short_way():
    rng = np.random.default_rng(3)
    q0 = Q.from_euler(rng.uniform(-180, 180, (100, 3)), "ZXY")
    q1 = Q.from_euler(rng.uniform(-180, 180, (100, 3)), "ZXY")
    assert np.allclose(Q.slerp(q0, q1, np.zeros(100)), q0)
    ends = Q.slerp(q0, q1, np.ones(100))
    assert np.allclose(np.abs(np.sum(ends * q1, axis=0)), 1.0)  # q1 or -q1: one rotation
    mid = Q.slerp(q0, q1, np.full(100, 0.5))
    # the midpoint is as far (in angle) from both ends, and no further than half the short way
    d0, d1 = np.abs(np.sum(mid * q0, axis=0)), np.abs(np.sum(mid * q1, axis=0))
    assert np.allclose(d0, d1)
    assert np.all(np.arccos(np.clip(d0, 0, 1)) <= np.arccos(np.clip(np.abs(np.sum(q0 * q1, axis=0)), 0, 1)) / 2 + 1e-9)
    same = Q.slerp(q0, q0, np.full(100, 0.3))  # equal ends: no division by sin(0)
    assert np.allclose(same, q0)


def test_log_and_exp_invert_and_the_mean_of_one_rotation_is_itself():
    rng = np.random.default_rng(4)
    q = Q.from_euler(rng.uniform(-170, 170, (200, 3)), "XYZ")
    back = Q.exp(Q.log(q))
    assert np.allclose(np.abs(np.sum(back * q, axis=0)), 1.0)
    assert np.allclose(np.linalg.norm(Q.log(q), axis=0), 2 * np.arccos(np.clip(np.abs(q[0]), 0, 1)))
    ident = Q.multiply(Q.conjugate(q), q)
    assert np.allclose(np.abs(ident[0]), 1.0) and np.allclose(ident[1:], 0.0, atol=1e-12)
    one = np.repeat(q[:, :1, None], 50, axis=1)  # 4 x F x J: one rotation on every frame
    assert np.allclose(np.abs(np.sum(Q.mean(one)[:, 0] * q[:, 0])), 1.0)


def test_an_order_without_three_distinct_axes_is_refused():
    with pytest.raises(ValueError, match="three distinct axes"):
        Q.from_euler(np.zeros((1, 3)), "XXY")
