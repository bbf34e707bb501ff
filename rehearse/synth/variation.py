"""Crowd variation and recombination (paper section 5.2.3 and 5.2.1).

Copies of one dancer's motion for a crowd are made different in two ways, both
seeded so a show renders the same twice:

* a **time warp**: within each measure, time runs a little early or late along a
  smooth monotone curve, with every measure boundary frame fixed, so the copies
  stay on the music and on their marks but do not move in lockstep;
* **upper-body amplitude**: each upper-body joint's rotation swings further from
  or closer to its mean pose (scaled in the rotation's log space), with the lower
  body untouched because that is where floor contacts live.

**Recombination** takes the upper body of one stylistic variation of a step and
the lower body (and root) of another.

The split of the skeleton: the *upper body* is the root's torso branch (the
branch carrying the arms and head, as in
:func:`rehearse.motion.kinematics._torso_and_legs`: spine upwards, e.g. CMU
``abdomen``/``chest``/``neck``/arms or ``LowerBack``/``Spine``...); the *lower
body* is everything else: the root (position and rotation), any pelvis chain
below the spine, hips, legs and feet.
"""

from __future__ import annotations

import numpy as np

from ..errors import RehearseError
from ..motion import quaternions as Q
from ..motion.kinematics import _torso_and_legs
from ..motion.resample import source_frames
from ..motion.skeleton import Motion
from .joins import _rotation_groups

# time warps larger than this fraction of a measure fold time back (the warp's slope would reach zero)
MAX_WARP = 0.3
# crowd copies: upper-body amplitude drawn from 1 +- this
AMPLITUDE_SPREAD = 0.15
# frames per chunk of quaternion work: temporaries of a few MB stay in cache (as forward kinematics does)
_CHUNK = 2048
# the amplitude's mean pose is taken over every this-many frames: the same mean to a hair, a fraction of the work
_MEAN_STRIDE = 4


class VariationError(RehearseError, ValueError):
    """Motions that cannot be varied or recombined (other skeletons or lengths, bad parameters)."""


def upper_body_joints(motion: Motion) -> np.ndarray:
    """Indices of the upper-body joints (the root's torso branch: spine upwards), sorted."""
    torso, _ = _torso_and_legs(motion.skeleton)
    root = motion.skeleton.roots[0]
    return np.array(sorted(j for j in torso if j != root), dtype=np.intp)


def _rotation_columns(motion: Motion, joints: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Rotation order -> (joints, J x 3 columns) for the given joints that have three rotation channels."""
    wanted = np.asarray(joints, dtype=np.intp)
    out = {}
    for order, (js, cols) in _rotation_groups(motion).items():
        keep = np.isin(js, wanted)
        if keep.any():
            out[order] = (js[keep], cols[keep])
    return out


def _columns_of(motion: Motion, joints: np.ndarray) -> np.ndarray:
    sk = motion.skeleton
    return np.array([sk.channel_starts[j] + k for j in joints for k in range(len(sk.channels[j]))], dtype=np.intp)


# ---------------------------------------------------------------- time warp


def _warp_positions(b: np.ndarray, n: int, a1: np.ndarray, a2: np.ndarray) -> np.ndarray:
    """Source frame for each output frame: inside measure k, tau -> tau + a1 sin^2(pi tau) + a2 sin^2(2 pi tau) / 2.

    Its slope is 1 + pi (a1 sin(2 pi tau) + a2 sin(4 pi tau)) >= 1 - pi (|a1| + |a2|) > 0, so the
    warp is monotone; tau = 0 and 1 (the boundaries) map to themselves, and there the slope is 1:
    a varied copy moves at its own speed across every measure boundary, so the warp never
    speeds up the join the motion graph made there.
    """
    idx = np.arange(n, dtype=np.float64)
    k = np.clip(np.searchsorted(b, idx, side="right") - 1, 0, len(b) - 2)
    lo, hi = b[k].astype(np.float64), b[k + 1].astype(np.float64)
    tau = (idx - lo) / (hi - lo)
    inside = (idx > b[0]) & (idx < b[-1])
    warped = tau + a1[k] * np.sin(np.pi * tau) ** 2 + a2[k] * np.sin(2 * np.pi * tau) ** 2 / 2
    pos = np.where(inside, lo + warped * (hi - lo), idx)
    pos[b] = b  # boundary frames exactly (sin(pi) is not exactly 0 in floating point)
    return pos


def time_warp(motion: Motion, boundaries: np.ndarray, rng: np.random.Generator, strength: float = 0.05) -> Motion:
    """``motion`` retimed by a smooth monotone warp in each measure, every boundary frame kept bit for bit.

    ``boundaries`` (M+1,) are the measure boundary frames (rounded to whole frames);
    ``strength`` is the largest shift as a fraction of a measure (below :data:`MAX_WARP`).
    Frames outside the first and last boundary are untouched.  Rotations are resampled
    with slerp, positions linearly (as :func:`rehearse.motion.resample.sample_at`).
    """
    return _vary(motion, warp_positions(motion.frame_count, boundaries, rng, strength), 1.0)


def warp_positions(frames: int, boundaries: np.ndarray, rng: np.random.Generator, strength: float = 0.05) -> np.ndarray:
    """For each of ``frames`` output frames, the fractional frame a random time warp shows there.

    The warp of :func:`time_warp` drawn from ``rng``: monotone, the (rounded) ``boundaries``
    map to themselves with slope 1, no shift over ``strength`` of a measure.  For folding the
    warp into another resampling (``rehearse synth`` composes it with the song retiming).
    """
    if not 0.0 <= strength < MAX_WARP:
        raise VariationError(f"time warp strength is a fraction of a measure in [0, {MAX_WARP}), got {strength}")
    b = np.clip(np.rint(np.asarray(boundaries, dtype=np.float64)).astype(np.intp), 0, frames - 1)
    if b.size < 2 or np.any(np.diff(b) <= 0):
        raise VariationError("time warp: boundaries must be at least two increasing frames")
    m = len(b) - 1
    # amplitudes with |a1| + |a2| <= strength, so the shift never exceeds it
    share = rng.uniform(0.0, 1.0, m)
    sign = rng.choice([-1.0, 1.0], size=(2, m))
    return _warp_positions(b, frames, strength * share * sign[0], strength * (1.0 - share) * sign[1])


# ---------------------------------------------------------------- amplitude


def scale_upper_body(motion: Motion, scale: float, *, mean_pose: np.ndarray | None = None) -> Motion:
    """Upper-body joint rotations swung ``scale`` times as far from the mean pose; lower body bit for bit.

    For each upper-body joint (:func:`upper_body_joints`) with three rotation channels,
    R = M exp(scale * log(M^T R)) with M its mean rotation: over the motion's own frames (every
    :data:`_MEAN_STRIDE`-th: the same mean to a hair),
    or from ``mean_pose`` (channel values, degrees, one frame) when given, so copies of
    one clip can share a mean.  ``scale`` 1 returns the motion's values unchanged.
    """
    if not np.isfinite(scale) or scale < 0:
        raise VariationError(f"amplitude scale must be a finite number >= 0, got {scale}")
    return _vary(motion, None, scale, mean_pose)


def sample_scaled(motion: Motion, positions: np.ndarray, scale: float) -> Motion:
    """``scale_upper_body(sample_at(motion, positions), scale)`` in one pass over the rotations.

    ``positions`` are fractional frames of ``motion`` (any number of them); the amplitude's mean
    pose is ``motion``'s own (over its frames).  Each rotation is turned into a quaternion and back
    once, where the two calls do it twice for the upper body.
    """
    if not np.isfinite(scale) or scale < 0:
        raise VariationError(f"amplitude scale must be a finite number >= 0, got {scale}")
    return _vary(motion, np.asarray(positions, dtype=np.float64), scale)


def _vary(motion: Motion, pos: np.ndarray | None, scale: float, mean_pose: np.ndarray | None = None) -> Motion:
    """``motion`` sampled at fractional frames ``pos`` (None: as it is), upper body scaled by ``scale``.

    Sampling reads positions linearly and three-axis rotations by slerp, as
    :func:`rehearse.motion.resample.sample_at` does; frames that fall on a source frame are
    that frame bit for bit.  Both edits happen on one set of quaternions, so a crowd copy
    converts each rotation once each way.  Channels nothing changes are copied as they are.
    """
    n = motion.frame_count
    src_v = motion.values
    if n == 0 or (pos is None and scale == 1.0):
        return Motion(motion.skeleton, motion.frame_time, src_v.copy() if pos is None else src_v[:0].copy(),
                      source=motion.source)
    upper = set(upper_body_joints(motion).tolist()) if scale != 1.0 else set()
    groups = _scaled_groups(motion, upper, pos is not None, mean_pose)
    lower = np.setdiff1d(np.arange(motion.skeleton.channel_count), _columns_of(motion, np.array(sorted(upper))))
    if pos is not None:
        pos = np.clip(pos, 0.0, n - 1)
        i0 = np.minimum(np.floor(pos).astype(np.intp), n - 1)
        i1 = np.minimum(i0 + 1, n - 1)
        t = pos - i0
    out_n = n if pos is None else len(pos)
    v = np.empty((out_n, src_v.shape[1]))
    # a chunk of output frames at a time, every channel of it: its temporaries stay in cache (fresh arrays the
    # size of a 3-minute take fault their pages in, which costs more than the maths)
    for lo in range(0, out_n, _CHUNK):
        hi = min(out_n, lo + _CHUNK)
        if pos is None:
            v[lo:hi] = _scaled_rows(src_v[lo:hi].copy(), groups, scale)
            continue
        a0, a1, tc = i0[lo:hi], i1[lo:hi], t[lo:hi, None]
        v0 = src_v[a0]
        vc = v0 + (src_v[a1] - v0) * tc  # right for positions and single-axis angles
        v[lo:hi] = _scaled_rows(vc, groups, scale, (src_v, a0, a1, tc))
        whole = tc[:, 0] == 0  # a source frame comes back bit for bit, but for the upper body scaled
        if whole.any():
            v[lo:hi][np.ix_(np.flatnonzero(whole), lower)] = v0[whole][:, lower]
    return Motion(motion.skeleton, motion.frame_time, v, source=motion.source)


# per rotation group: order, columns, which joints are upper body, their mean and its inverse (None: none is)
_Group = tuple[str, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]


def _scaled_groups(motion: Motion, upper: set[int], sampled: bool, mean_pose: np.ndarray | None) -> list[_Group]:
    """The rotation groups :func:`_vary` rewrites (all of them when ``sampled``, else those of the ``upper``
    joints), each with its upper-body joints' mean rotation (of the take, or of ``mean_pose``) and its inverse."""
    src_v = motion.values
    joints = np.arange(motion.skeleton.joint_count) if sampled else np.array(sorted(upper), dtype=np.intp)
    groups: list[_Group] = []
    for order, (js, cols) in _rotation_columns(motion, joints).items():
        mine = np.array([j in upper for j in js])
        mean = back = None
        if mine.any():
            mean = (Q.mean(Q.from_euler(src_v[::_MEAN_STRIDE][:, cols[mine]], order)) if mean_pose is None else
                    Q.from_euler(np.asarray(mean_pose, dtype=np.float64)[cols[mine]], order))
            back = Q.conjugate(mean)[:, None]
        groups.append((order, cols, mine, mean, back))
    return groups


def _scaled_rows(vc: np.ndarray, groups: list[_Group], scale: float,
                 sampled: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Rows ``vc`` (a chunk of output frames) with each group's rotations slerped between source frames ``a0``
    and ``a1`` at ``tc`` (``sampled``: source values, a0, a1, tc; None: ``vc`` as they are) and the upper
    body's spread about its mean scaled by ``scale``; on the (interpolated) originals' angle branch."""
    if sampled is not None:
        src_v, a0, a1, tc = sampled
        span, k0, k1 = source_frames(a0, a1)  # each source frame of the chunk turned into a quaternion once
    for order, cols, mine, mean, back in groups:
        if sampled is None:
            q = Q.from_euler(vc[:, cols], order)
        else:
            qs = Q.from_euler(src_v[span][:, cols], order)
            q = Q.slerp(qs[:, k0], qs[:, k1], tc)
        if mean is not None and back is not None:
            q[:, :, mine] = Q.multiply(mean[:, None], Q.exp(scale * Q.log(Q.multiply(back, q[:, :, mine]))))
        vc[:, cols] = Q.to_euler(q, order, vc[:, cols])
    return vc


# ---------------------------------------------------------------- crowds and recombination


def vary(motion: Motion, boundaries: np.ndarray, rng: np.random.Generator, *, strength: float = 0.05,
         scale: float = 1.0) -> Motion:
    """``scale_upper_body(time_warp(motion, boundaries, rng, strength), scale)`` in one pass (same warp for
    the same ``rng`` state; the amplitude's mean is the unwarped motion's), about half the work of the two."""
    if not np.isfinite(scale) or scale < 0:
        raise VariationError(f"amplitude scale must be a finite number >= 0, got {scale}")
    return _vary(motion, warp_positions(motion.frame_count, boundaries, rng, strength), scale)


def crowd_copies(motion: Motion, boundaries: np.ndarray, n: int, seed: int, *, strength: float = 0.05,
                 spread: float = AMPLITUDE_SPREAD) -> list[Motion]:
    """``n`` varied copies of ``motion``: each time-warped (``strength``) and with upper-body amplitude in
    1 +- ``spread``.  The same seed gives identical arrays; copy i depends only on (seed, i)."""
    if n < 0:
        raise VariationError(f"crowd copies: n must be >= 0, got {n}")
    out = []
    for child in np.random.SeedSequence(seed).spawn(n):
        rng = np.random.default_rng(child)
        scale = float(rng.uniform(1.0 - spread, 1.0 + spread))
        out.append(vary(motion, boundaries, rng, strength=strength, scale=scale))
    return out


def recombine(upper_from: Motion, lower_from: Motion) -> Motion:
    """The upper body (spine upwards) of ``upper_from`` on the lower body and root of ``lower_from``.

    Both must be the same step on one skeleton with one frame count (cut from one
    library, the measures align them by construction, as the paper argues).  Upper-body
    channels are taken as they are: their rotations are relative to the lower body's pelvis.
    """
    if upper_from.skeleton.topology_differences(lower_from.skeleton):
        raise VariationError("recombine: the two motions must share one skeleton")
    if upper_from.frame_count != lower_from.frame_count:
        raise VariationError(f"recombine: {upper_from.frame_count} frames against {lower_from.frame_count}; "
                             "recombine clips of one step and measure count")
    v = lower_from.values.copy()
    cols = _columns_of(lower_from, upper_body_joints(lower_from))
    v[:, cols] = upper_from.values[:, cols]
    return Motion(lower_from.skeleton, lower_from.frame_time, v, source="recombined")
