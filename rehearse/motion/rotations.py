"""Rotations for BVH maths: Euler angles in a joint's channel order, matrices and quaternions.

BVH defines a joint's rotation as the product of its rotation channels in the
order they are listed: ``Zrotation Xrotation Yrotation`` means R = Rz(z) Rx(x) Ry(y)
acting on column vectors (so the last-listed axis is applied to the vector first).
Angles in files are degrees; functions here take radians unless they say degrees.
Everything is vectorised over any leading shape.
"""

from __future__ import annotations

import numpy as np

_AXIS = {"X": 0, "Y": 1, "Z": 2}
# An entry of a symbolic 3x3 rotation: an array over the angles' shape, or a plain float where it is constant.
_Entry = float | np.ndarray


def wrap_deg(deg: np.ndarray | float) -> np.ndarray:
    """Angles in degrees wrapped into [-180, 180), as float64 (facings, bearings, Euler steps)."""
    return (np.asarray(deg, dtype=np.float64) + 180.0) % 360.0 - 180.0


def wrap_rad(rad: np.ndarray | float) -> np.ndarray:
    """Angles in radians wrapped into [-pi, pi); a float array keeps its dtype (the follow's float32 paths)."""
    a = np.asarray(rad)
    return (a + np.pi) % (2 * np.pi) - np.pi


def _elementary(axis: int, c: np.ndarray, s: np.ndarray) -> list[list[_Entry]]:
    """Rotation about one axis as a 3x3 nested list whose constant entries are plain floats."""
    m: list[list[_Entry]] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m[i][i], m[j][j], m[i][j], m[j][i] = c, c, -s, s
    return m


def _product(a: list[list[_Entry]], b: list[list[_Entry]]) -> list[list[_Entry]]:
    """3x3 product that skips the constant 0 and 1 entries, so three elementary rotations cost ~25 array ops."""
    out: list[list[_Entry]] = []
    for r in range(3):
        row: list[_Entry] = []
        for c in range(3):
            acc: _Entry = 0.0
            for k in range(3):
                x, y = a[r][k], b[k][c]
                if isinstance(x, float) and x == 0.0 or isinstance(y, float) and y == 0.0:
                    continue
                term = y if isinstance(x, float) and x == 1.0 else x if isinstance(y, float) and y == 1.0 else x * y
                acc = term if isinstance(acc, float) and acc == 0.0 else acc + term
            row.append(acc)
        out.append(row)
    return out


def euler_components(angles: list[np.ndarray], order: str) -> list[list[_Entry]]:
    """The 9 entries of the rotation for angle arrays ``angles[k]`` (radians, one per letter of ``order``).

    Entries are arrays of the angles' shape, or plain floats where they are constant.
    """
    m: list[list[_Entry]] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    for a, letter in zip(angles, order, strict=True):
        m = _product(m, _elementary(_AXIS[letter], np.cos(a), np.sin(a)))
    return m


def sincos_degrees(degrees: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sine and cosine of angles in degrees (absolute error a few 1e-16 within a turn or two; ``d * pi / 360``
    is rounded once, unreduced, so the error grows with |d| as numpy's does on unreduced radians: ~1e-14 at 1e4).

    Through the half-angle tangent u = tan(d/2), because numpy's float64 ``tan`` is
    vectorised (SIMD) on this hardware while ``sin``/``cos`` are not: with
    w = 2 / (1 + u^2), sin = u w and cos = w - 1, six cheap passes plus one tan
    (measured ~5x faster than ``np.sin`` and ``np.cos``).  Near d = 180 degrees u is
    huge but sin = 2u/(1+u^2) ~ 2/u stays accurate in absolute terms, and tan's
    period (180 degrees of d/2) is exactly the 360 degrees of d.
    """
    d = np.asarray(degrees, dtype=np.float64)
    sin, cos = np.empty_like(d), np.empty_like(d)
    sincos_degrees_into(d, sin, cos)
    return sin, cos


def sincos_degrees_into(degrees: np.ndarray, sin: np.ndarray, cos: np.ndarray) -> None:
    """:func:`sincos_degrees` written into ``sin`` and ``cos`` (float64, same shape), no temporaries.

    ``degrees`` may be ``sin`` or ``cos`` itself (it is read before they are written).
    """
    np.multiply(degrees, np.pi / 360.0, out=sin)
    np.tan(sin, out=sin)  # u
    np.multiply(sin, sin, out=cos)
    cos += 1.0
    np.divide(2.0, cos, out=cos)  # w = 2 / (1 + u^2)
    sin *= cos  # sin = u w
    cos -= 1.0  # cos = w - 1 = (1 - u^2) / (1 + u^2)


Monomial = tuple[float, tuple[tuple[str, int], ...]]  # sign, factors ("c" or "s", angle index)


def euler_polynomials(order: str) -> list[list[list[Monomial]]]:
    """The 9 entries of the BVH rotation for ``order`` as sums of signed products of cos/sin.

    ``[[(+1.0, (("c", 0), ("s", 1))), ...], ...]`` means entry = +c0 s1 + ...; for three
    distinct axes every entry has one or two terms of degree <= 3, so forward kinematics
    can build a joint's matrix in ~20 in-place array operations instead of multiplying
    elementary matrices.
    """
    m: list[list[list[Monomial]]] = [[[(1.0, ())] if r == c else [] for c in range(3)] for r in range(3)]
    for k, letter in enumerate(order):
        e: list[list[list[Monomial]]] = [[[] for _ in range(3)] for _ in range(3)]
        a = _AXIS[letter]
        i, j = [(1, 2), (2, 0), (0, 1)][a]
        e[a][a] = [(1.0, ())]
        e[i][i] = e[j][j] = [(1.0, (("c", k),))]
        e[i][j] = [(-1.0, (("s", k),))]
        e[j][i] = [(1.0, (("s", k),))]
        m = [[[(sa * sb, fa + fb) for q in range(3) for sa, fa in m[r][q] for sb, fb in e[q][c]]
              for c in range(3)] for r in range(3)]
    return m


def euler_to_matrix(angles: np.ndarray, order: str) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from angles (..., len(order)) in radians, applied in BVH channel order."""
    angles = np.asarray(angles, dtype=np.float64)
    shape = angles.shape[:-1]
    m = euler_components([angles[..., k] for k in range(len(order))], order)
    out = np.empty(shape + (3, 3))
    for r in range(3):
        for c in range(3):
            out[..., r, c] = m[r][c]
    return out


def matrix_to_euler(m: np.ndarray, order: str) -> np.ndarray:
    """Angles (..., 3) in radians such that ``euler_to_matrix(angles, order)`` gives ``m``; order has 3 distinct axes."""
    m = np.asarray(m, dtype=np.float64)
    a, b, c = (_AXIS[x] for x in order)
    if len({a, b, c}) != 3:
        raise ValueError(f"matrix_to_euler needs three distinct axes, got {order!r}")
    # R = Ra(t1) Rb(t2) Rc(t3); sign of the permutation decides the signs below
    sign = 1.0 if (b - a) % 3 == 1 else -1.0
    t2 = np.arcsin(np.clip(sign * m[..., a, c], -1.0, 1.0))
    t1 = np.arctan2(-sign * m[..., b, c], m[..., c, c])
    t3 = np.arctan2(-sign * m[..., a, b], m[..., a, a])
    # gimbal lock: t2 = +-90 degrees; put everything into t1
    lock = np.abs(m[..., a, c]) > 1.0 - 1e-12
    if np.any(lock):
        t3 = np.where(lock, 0.0, t3)
        t1 = np.where(lock, np.arctan2(sign * m[..., c, b], m[..., b, b]), t1)
    return np.stack([t1, t2, t3], axis=-1)


def matrix_to_quaternion(m: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (w, x, y, z) from rotation matrices (..., 3, 3)."""
    m = np.asarray(m, dtype=np.float64)
    tr = m[..., 0, 0] + m[..., 1, 1] + m[..., 2, 2]
    cand = np.stack(
        [
            np.stack([1 + tr, m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1),
            np.stack([m[..., 2, 1] - m[..., 1, 2], 1 + 2 * m[..., 0, 0] - tr, m[..., 0, 1] + m[..., 1, 0],
                      m[..., 0, 2] + m[..., 2, 0]], -1),
            np.stack([m[..., 0, 2] - m[..., 2, 0], m[..., 0, 1] + m[..., 1, 0], 1 + 2 * m[..., 1, 1] - tr,
                      m[..., 1, 2] + m[..., 2, 1]], -1),
            np.stack([m[..., 1, 0] - m[..., 0, 1], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1],
                      1 + 2 * m[..., 2, 2] - tr], -1),
        ],
        axis=-2,
    )
    # pick the numerically largest of the four formulas per matrix (Shepperd's method)
    diag = np.stack([tr, m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]], -1)
    best = np.argmax(diag, axis=-1)
    q = np.take_along_axis(cand, best[..., None, None], axis=-2)[..., 0, :]
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def quaternion_to_matrix(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from quaternions (..., 4) as (w, x, y, z) (normalised here)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )
