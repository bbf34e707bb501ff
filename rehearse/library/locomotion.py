"""Locomotion of a clip, per measure: how far the root travels and turns, in the dancer's own facing frame.

Facing is the horizontal direction the pelvis points: ``left x up`` where "left"
is the left thigh minus the right one (so it is independent of how the rig
oriented its root).  For measure k the displacement between its start and end
boundary is expressed in the facing frame at its start: ``forward`` along the
facing, ``left`` to the dancer's left; ``turn`` is the change of facing in degrees,
counter-clockwise seen from above, unwrapped so a pirouette counts 360.
Lengths are in metres (file units x ``metres_per_unit``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..motion.contacts import find_feet
from ..motion.kinematics import forward_kinematics, up_axis
from ..motion.skeleton import Motion, Skeleton


@dataclass(frozen=True)
class MeasureLocomotion:
    """One measure's root motion: ``forward_m``/``left_m`` in metres, ``turn_deg`` counter-clockwise."""

    measure: int  # 0-based within the clip
    forward_m: float
    left_m: float
    turn_deg: float


def facing_angles(motion: Motion, up: tuple[int, float] | None = None) -> tuple[np.ndarray, np.ndarray, int]:
    """Per frame: the root's ground-plane position (F x 2), the unwrapped facing angle (radians), and the up axis.

    Ground coordinates are the two non-up axes in cyclic order after up (so for
    y-up: (z, x)), which makes counter-clockwise-from-above positive.  ``up`` (axis, sign)
    overrides the estimate: a library passes its own, so a clip danced lying down keeps it.
    """
    up = up if up is not None else up_axis(motion)
    pose = forward_kinematics(motion)
    got = facing_of_positions(motion.skeleton, pose.positions, up)
    if got is None:  # no legs (a test rig): the root's own z axis is its facing
        rotations = forward_kinematics(motion, rotations=True).rotations
        assert rotations is not None  # asked for with rotations=True
        got = facing_of_root(motion.skeleton, pose.positions, rotations, up)
    return got[0], np.unwrap(got[1]), up[0]


def facing_of_positions(skeleton: Skeleton, positions: np.ndarray, up: tuple[int, float]
                        ) -> tuple[np.ndarray, np.ndarray] | None:
    """The reading of :func:`facing_angles` from FK joint ``positions`` (F x J x 3) already at hand: the root's
    ground position (F x 2) and the facing angle (F, radians, *not* unwrapped: frames may be unrelated);
    None for a skeleton without two legs."""
    try:
        feet = find_feet(skeleton)
    except ValueError:
        return None
    axis, sign = up
    a, b = (axis + 1) % 3, (axis + 2) % 3
    up_vec = np.zeros(3)
    up_vec[axis] = sign
    fwd = np.cross(positions[:, feet.hips["L"]] - positions[:, feet.hips["R"]], up_vec)
    root = positions[:, skeleton.roots[0]]
    return root[:, [a, b]], np.arctan2(fwd[:, b], fwd[:, a]) * sign


def facing_of_root(skeleton: Skeleton, positions: np.ndarray, rotations: np.ndarray, up: tuple[int, float]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`facing_of_positions` for a skeleton without legs: the root's own z axis is its facing."""
    axis, sign = up
    a, b = (axis + 1) % 3, (axis + 2) % 3
    root = skeleton.roots[0]
    fwd = rotations[:, root, :, 2]
    return positions[:, root][:, [a, b]], np.arctan2(fwd[:, b], fwd[:, a]) * sign


def measure_locomotion(
    motion: Motion, boundaries: np.ndarray, metres_per_unit: float = 1.0, up: tuple[int, float] | None = None
) -> list[MeasureLocomotion]:
    """Locomotion for each measure between consecutive fractional frame ``boundaries`` of the clip."""
    ground, ang, _ = facing_angles(motion, up)
    frames = np.arange(motion.frame_count, dtype=np.float64)
    b = np.clip(np.asarray(boundaries, dtype=np.float64), 0, motion.frame_count - 1)
    gx = np.interp(b, frames, ground[:, 0])
    gy = np.interp(b, frames, ground[:, 1])
    th = np.interp(b, frames, ang)
    out = []
    for k in range(len(b) - 1):
        d = np.array([gx[k + 1] - gx[k], gy[k + 1] - gy[k]]) * metres_per_unit
        f = np.array([np.cos(th[k]), np.sin(th[k])])
        left = np.array([-f[1], f[0]])
        out.append(MeasureLocomotion(k, float(d @ f), float(d @ left), float(np.degrees(th[k + 1] - th[k]))))
    return out
