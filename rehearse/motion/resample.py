"""Resampling a Motion in time: positions interpolate linearly, rotations by slerp.

Rotation channels of a joint are turned into a quaternion per frame, slerped
between the two neighbouring frames, and turned back into Euler angles in the
joint's own channel order; the angles are then unwrapped towards the linearly
interpolated originals so a 179 -> -179 degree step stays a 2 degree step.
Frames that fall exactly on an input frame are copied bit for bit.
"""

from __future__ import annotations

import numpy as np

from ..errors import RehearseError
from . import quaternions
from .skeleton import Motion

_CHUNK = 2048  # frames per batch of the slerp


def _rotation_groups(motion: Motion) -> list[tuple[str, np.ndarray]]:
    """(rotation order, J_g x 3 channel columns) for the joints with three distinct rotation channels."""
    return [(o, cols) for o, _, cols in motion.skeleton.rotation_groups() if len(o) == 3 and len(set(o)) == 3]


def source_frames(a0: np.ndarray, a1: np.ndarray) -> tuple[slice | np.ndarray, np.ndarray, np.ndarray]:
    """The source frames a batch of samples reads, each once: (rows to read, the index into them of each
    sample's frame before, and after).  For about monotone positions (the usual) the rows are the span
    read, as a slice (a view, not a copy); otherwise the distinct frames."""
    first, last = int(a0.min()), int(a1.max())
    if last - first < 2 * a0.size:
        return slice(first, last + 1), a0 - first, a1 - first
    src, inverse = np.unique(np.concatenate([a0, a1]), return_inverse=True)
    return src, inverse[: a0.size], inverse[a0.size:]


def sample_at(motion: Motion, positions: np.ndarray, frame_time: float | None = None) -> Motion:
    """Motion at fractional frame ``positions`` (0 .. frame_count-1) of ``motion``; frame time given or kept."""
    pos = np.asarray(positions, dtype=np.float64)
    if motion.frame_count == 0 or pos.size == 0:
        return Motion(motion.skeleton, frame_time or motion.frame_time, np.zeros((0, motion.skeleton.channel_count)))
    pos = np.clip(pos, 0.0, motion.frame_count - 1)
    i0 = np.minimum(np.floor(pos).astype(np.intp), motion.frame_count - 1)
    i1 = np.minimum(i0 + 1, motion.frame_count - 1)
    t = pos - i0
    v0, v1 = motion.values[i0], motion.values[i1]
    out = v0 + (v1 - v0) * t[:, None]  # right for positions, a first guess for angles
    between = np.flatnonzero(t != 0)  # frames on an input frame are copied as they are (below)
    groups = _rotation_groups(motion)
    # every joint of one rotation order at once, in chunks of frames small enough to stay in cache
    # (fresh large temporaries fault their pages in, which costs more than the maths); each source
    # frame a chunk reads is turned into quaternions once, though two output frames may share it
    for lo in range(0, between.size, _CHUNK):
        rows = between[lo: lo + _CHUNK]
        src, k0, k1 = source_frames(i0[rows], i1[rows])
        tb = t[rows][:, None]
        outb = out[rows]
        for order, cols in groups:
            q = quaternions.from_euler(motion.values[src][:, cols], order)
            outb[:, cols] = quaternions.to_euler(quaternions.slerp(q[:, k0], q[:, k1], tb), order, outb[:, cols])
        out[rows] = outb
    exact = t == 0
    out[exact] = v0[exact]
    return Motion(motion.skeleton, frame_time or motion.frame_time, out, source=motion.source)


MAX_RESAMPLED_VALUES = 100_000_000  # frames x channels of a resampled take (800 MB as float64), as the BVH reader


class ResampleError(RehearseError, ValueError):
    """A resampling that cannot be done: a rate that is not a positive number, or an output beyond the bound."""


def resample(motion: Motion, fps: float) -> Motion:
    """``motion`` at ``fps`` frames per second over the same time span (frame 0 stays frame 0).

    :class:`ResampleError` (before anything is allocated) when ``fps`` is not a finite positive
    number or the output would hold more than :data:`MAX_RESAMPLED_VALUES` values (frames x channels).
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ResampleError(f"fps must be positive, got {fps}")
    new_ft = 1.0 / fps
    if abs(new_ft - motion.frame_time) < 1e-12 * motion.frame_time:
        return motion
    span = (motion.frame_count - 1) * motion.frame_time
    # the count in floating point first: a huge frame time or rate must be refused, not allocated
    count = np.floor(span / new_ft + 1e-9) + 1 if motion.frame_count else 0.0
    channels = max(motion.skeleton.channel_count, 1)
    if not np.isfinite(count) or count * channels > MAX_RESAMPLED_VALUES:
        where = f"{motion.source}: " if motion.source else ""
        raise ResampleError(f"{where}resampling {motion.frame_count} frames at {motion.frame_time:g} s to {fps:g} fps "
                            f"would make {count:,.0f} frames x {channels} channels, more than the "
                            f"{MAX_RESAMPLED_VALUES:,} values allowed")
    n = int(count)
    return sample_at(motion, np.arange(n) * (new_ft / motion.frame_time), new_ft)
