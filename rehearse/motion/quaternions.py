"""Component-major unit quaternions for the per-frame rotation work of a whole take.

A quaternion array here has shape ``(4, ...)`` as (w, x, y, z): every operation then
runs over four contiguous arrays, which measured several times faster than ``(..., 4)``
on a 3-minute take.  BVH Euler angles (degrees, in a joint's channel order, R =
R_order[0] R_order[1] R_order[2] as in :mod:`rehearse.motion.rotations`) go in and
come out without 3 x 3 matrices: in, as the closed-form product of the three
half-angle rotations; out, from the five matrix entries the Euler reading needs,
computed straight from the quaternion.
"""

from __future__ import annotations

import numpy as np

from .rotations import _AXIS, sincos_degrees


def _axes(order: str) -> tuple[int, int, int, float]:
    """The three axes of a three-distinct-axis ``order`` and the sign of its permutation (+1 cyclic)."""
    if len(order) != 3 or len(set(order.upper())) != 3:
        raise ValueError(f"quaternions need an order of three distinct axes, got {order!r}")
    a, b, c = (_AXIS[ch] for ch in order.upper())
    return a, b, c, (1.0 if (b - a) % 3 == 1 else -1.0)


def from_euler(degrees: np.ndarray, order: str) -> np.ndarray:
    """Unit quaternions (4, ...) of BVH Euler angles (..., 3) in degrees, in channel ``order``.

    q = q_a(t1) q_b(t2) q_c(t3) multiplied out: with sigma the sign of the permutation,
    w = c1c2c3 - sigma s1s2s3, v_a = s1c2c3 + sigma c1s2s3, v_b = c1s2c3 - sigma s1c2s3,
    v_c = c1c2s3 + sigma s1s2c3 (half angles).
    """
    a, b, c, sigma = _axes(order)
    half = np.moveaxis(np.asarray(degrees, dtype=np.float64), -1, 0) * 0.5
    s, co = sincos_degrees(half)
    s1, s2, s3 = s
    c1, c2, c3 = co
    c1c2, s1s2, s1c2, c1s2 = c1 * c2, s1 * s2, s1 * c2, c1 * s2
    ss3 = sigma * s3
    q = np.empty((4, *half.shape[1:]))
    q[0] = c1c2 * c3 - s1s2 * ss3
    q[1 + a] = s1c2 * c3 + c1s2 * ss3
    q[1 + b] = c1s2 * c3 - s1c2 * ss3
    q[1 + c] = c1c2 * s3 + sigma * s1s2 * c3
    return q


def _entry(q: np.ndarray, i: int, j: int) -> np.ndarray:
    """Entry (i, j) of the rotation matrix of unit quaternions (4, ...)."""
    w, v = q[0], q[1:]
    if i == j:
        o1, o2 = (i + 1) % 3, (i + 2) % 3
        return 1.0 - 2.0 * (v[o1] * v[o1] + v[o2] * v[o2])
    k = 3 - i - j  # the third axis; w's term is signed by the cyclic order of (i, j)
    return 2.0 * (v[i] * v[j] - w * v[k]) if (j - i) % 3 == 1 else 2.0 * (v[i] * v[j] + w * v[k])


def to_euler(q: np.ndarray, order: str, near: np.ndarray | None = None) -> np.ndarray:
    """BVH Euler angles (..., 3) in degrees of quaternions (4, ...) (normalised here), in channel ``order``.

    The reading of :func:`rehearse.motion.rotations.matrix_to_euler` (same branch, same gimbal-lock rule:
    everything into the first angle); with ``near`` (..., 3, degrees) each angle is put on the
    360-degree branch nearest it, so a 179 -> -179 step stays a 2-degree step.
    """
    a, b, c, sign = _axes(order)
    q = q / np.sqrt(np.sum(q * q, axis=0))
    m_ac = _entry(q, a, c)
    t2 = np.arcsin(np.clip(sign * m_ac, -1.0, 1.0))
    t1 = np.arctan2(-sign * _entry(q, b, c), _entry(q, c, c))
    t3 = np.arctan2(-sign * _entry(q, a, b), _entry(q, a, a))
    lock = np.abs(m_ac) > 1.0 - 1e-12
    if np.any(lock):
        t3 = np.where(lock, 0.0, t3)
        t1 = np.where(lock, np.arctan2(sign * _entry(q, c, b), _entry(q, b, b)), t1)
    ang = np.degrees(np.stack([t1, t2, t3], axis=-1))
    if near is not None:
        ang += 360.0 * np.round((near - ang) / 360.0)
    return ang


def multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton products p q of quaternions (4, ...)."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return np.stack([pw * qw - px * qx - py * qy - pz * qz, pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx, pw * qz + px * qy - py * qx + pz * qw])


def conjugate(q: np.ndarray) -> np.ndarray:
    """The inverse rotations of unit quaternions (4, ...)."""
    return np.concatenate([q[:1], -q[1:]])


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternions (4, ...) at fractions ``t`` (broadcast to ...), the short way."""
    dot = np.sum(q0 * q1, axis=0)
    q1 = np.where(dot < 0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-9
    safe = np.where(near, 1.0, sin)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    return w0 * q0 + w1 * q1


def log(q: np.ndarray) -> np.ndarray:
    """Rotation vectors (3, ..., radians) of unit quaternions (4, ...), the short way."""
    q = np.where(q[:1] < 0, -q, q)
    v = q[1:]
    s = np.sqrt(np.sum(v * v, axis=0))
    angle = 2 * np.arctan2(s, q[0])
    return v * np.where(s > 1e-12, angle / np.maximum(s, 1e-12), 2.0)


def exp(r: np.ndarray) -> np.ndarray:
    """Unit quaternions (4, ...) of rotation vectors (3, ..., radians)."""
    angle = np.sqrt(np.sum(r * r, axis=0))
    half = angle / 2
    f = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([np.cos(half)[None], r * f])


def mean(q: np.ndarray) -> np.ndarray:
    """The mean rotation over frames (4 x F x J -> 4 x J): Markley's eigenvector of sum q q^T (sign-free)."""
    cov = np.einsum("ifj,kfj->jik", q, q)
    _, vecs = np.linalg.eigh(cov)
    return np.ascontiguousarray(vecs[..., -1].T)
