"""Joining clips at measure boundaries: root alignment and a slerp cross-fade into the next clip.

Library clips carry their measure boundaries as fractional frame indices
(``Clip.boundaries``) and overlap their neighbours by a frame or two around
them.  The joined motion puts output frame o at the song's frame o: each clip
covers the output frames whose time falls inside its measures, each sampled at
the clip's nearest frame, so a measure boundary is always within half a frame of
its place and the error never adds up over many joins.

At a join, the next clip B is first moved on the floor and turned about the
vertical so that, at the instant of the last output frame of clip A, B's root
ground position and facing equal A's (fairmotion's ``append`` does the same).
Then the two clips are cross-faded over ``blend_s`` (a fraction of a beat),
centred on the seam: through the last half of the window A's pose is slerped
towards B's first pose, through the first half of B A's last pose is slerped into
B's own (each joint's local rotation; the root height alike; the root's floor
position is each clip's own, already continuous).  Centred, a foot or hand in
full swing at the end of A slows into B's start instead of stopping dead on the
boundary frame.  A natural continuation inside a take has no seam and comes out
as the take itself.

A foot that is on the floor across the join stays where the previous clip put
it (on the floor plane; its height follows the blend): the blend would
otherwise drag it from the old clip's footprint to the new one's.  Through the
rest of that contact the leg is bent onto the footprint by a two-bone IK (hip,
knee, ankle; the foot keeps its world orientation); when the foot lifts, the
remaining offset fades out over ``PLANT_FADE_S``, in the air.  A natural
continuation inside a take has nothing blended, so nothing is planted and it
comes out as the take.

:func:`plant_contacts` does the same for every contact of a motion: after
:func:`rehearse.synth.following.follow_path` has moved the root under planted feet
(the correction that puts each measure on its mark), it holds each contact on its
touch-down footprint again.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from ..errors import RehearseError
from ..library.locomotion import facing_of_positions, facing_of_root
from ..motion import quaternions
from ..motion.contacts import Contacts, find_feet, foot_contacts, ground_contacts
from ..motion.kinematics import Pose, forward_kinematics, forward_kinematics_values, skeleton_height
from ..motion.rotations import euler_to_matrix, matrix_to_euler
from ..motion.skeleton import EndSite, Motion, Skeleton

T = TypeVar("T")

# The cross-fade across a seam: 1/4 s at any frame rate, a fraction of a beat at dance tempi (a beat is
# 0.3-0.75 s).  On the demo show 1/8 s put the change of pose into too few frames: the lead's joins reached
# 1.3x the frame change of the clips as danced, against 0.9x with 1/4 s.
DEFAULT_BLEND_S = 0.25
# After a planted foot lifts, its footprint's offset fades out over this long in the air: with 1/8 s the fade
# added up to 1.7 cm a frame to a foot swinging off the floor on the demo show (d1: 10.0 cm against 8.3 unplanted).
PLANT_FADE_S = 0.25


class JoinError(RehearseError, ValueError):
    """Clips that cannot be joined (other skeletons or frame rates, a root without position channels)."""


def _root_columns(motion: Motion) -> tuple[int, list[int], str, list[int]]:
    sk = motion.skeleton
    root = sk.roots[0]
    pos = [sk.channel_index(root, f"{a}position") for a in "XYZ"]
    order = sk.rotation_order(root)
    if any(p is None for p in pos) or len(order) != 3:
        raise JoinError("joining needs a root with X/Y/Z position and three rotation channels")
    rot = [sk.channel_index(root, f"{a}rotation") for a in order]
    return root, pos, order, rot  # type: ignore[return-value]


def _turn_about_up(up: tuple[int, float], angle: float | np.ndarray) -> np.ndarray:
    """Rotations (... x 3 x 3, one per ``angle``) about the up axis that add ``angle`` (radians) to the facing
    angle of locomotion."""
    axis, sign = up
    a, b = (axis + 1) % 3, (axis + 2) % 3
    psi = np.asarray(angle, dtype=np.float64) * sign  # facing angles are measured with the up sign folded in
    g = np.zeros(psi.shape + (3, 3))
    g[..., axis, axis] = 1.0
    g[..., a, a], g[..., a, b], g[..., b, a], g[..., b, b] = np.cos(psi), -np.sin(psi), np.sin(psi), np.cos(psi)
    return g


def _per_skeleton(fn: Callable[[Skeleton], T]) -> Callable[[Skeleton], T]:
    """``fn(skeleton)`` worked out once per skeleton object (skeletons compare by value but are not hashable;
    one library has one, so a handful of entries, each keeping its skeleton alive so its id stays its own)."""
    cache: dict[int, tuple[Skeleton, T]] = {}

    def cached(sk: Skeleton) -> T:
        hit = cache.get(id(sk))
        if hit is None or hit[0] is not sk:
            if len(cache) >= 16:
                cache.clear()
            hit = cache[id(sk)] = (sk, fn(sk))
        return hit[1]

    return cached


def _facing_of_rows(skeleton: Skeleton, rows: np.ndarray, up: tuple[int, float]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rehearse.library.locomotion.facing_angles` of single frames (channel rows, unrelated to each
    other, so not unwrapped): ground positions (n x 2) and facing angles (n, radians); one FK for them all."""
    pose = forward_kinematics_values(skeleton, rows)
    got = facing_of_positions(skeleton, pose.positions, up)
    if got is None:  # no legs: the root's axis, which needs the rotations
        pose = forward_kinematics_values(skeleton, rows, rotations=True)
        assert pose.rotations is not None  # asked for
        got = facing_of_root(skeleton, pose.positions, pose.rotations, up)
    return got


def align_to(prev: Motion, nxt: Motion, up: tuple[int, float], prev_frame: int = -1, next_frame: int = 0) -> Motion:
    """``nxt`` moved on the floor and turned about the vertical so its ``next_frame`` stands as ``prev``'s ``prev_frame``.

    Height is untouched (the floor is the floor).  Positions in file units.
    """
    # only the two frames that meet need FK (a facing angle is per frame; a 2 pi unwrap makes the same turn)
    rows = np.stack([prev.values[prev_frame % prev.frame_count], nxt.values[next_frame % nxt.frame_count]])
    ground, yaw = _facing_of_rows(nxt.skeleton, rows, up)
    v = move_on_floor(nxt, up, float(yaw[0] - yaw[1]), ground[1], ground[0])
    return Motion(nxt.skeleton, nxt.frame_time, v, source=nxt.source)


def move_on_floor(motion: Motion, up: tuple[int, float], turn: float, pivot: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``motion``'s channel values turned by ``turn`` (radians of facing angle) about the vertical through floor
    point ``pivot`` and moved so that ``pivot`` lands on floor point ``target`` (both 2-vectors, file units)."""
    _, pos_cols, order, rot_cols = _root_columns(motion)
    axis = up[0]
    a, b = (axis + 1) % 3, (axis + 2) % 3
    g = _turn_about_up(up, turn)
    p3, t3 = np.zeros(3), np.zeros(3)
    p3[[a, b]], t3[[a, b]] = pivot, target
    v = motion.values.copy()
    # a root's position channels replace its offset (see motion.kinematics): they are its world position
    v[:, pos_cols] = (v[:, pos_cols] - p3) @ g.T + t3
    rot = euler_to_matrix(np.radians(v[:, rot_cols]), order)
    v[:, rot_cols] = np.degrees(matrix_to_euler(g @ rot, order))
    return v


def _floor_map(up: tuple[int, float], turn: float, pivot: np.ndarray, target: np.ndarray,
               point: np.ndarray) -> np.ndarray:
    """Floor ``point`` (2-vector) under the move of :func:`move_on_floor`."""
    axis = up[0]
    a, b = (axis + 1) % 3, (axis + 2) % 3
    g = _turn_about_up(up, turn)[np.ix_([a, b], [a, b])]
    return g @ (np.asarray(point) - pivot) + target


def _rotation_groups(motion: Motion) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Rotation order -> (joints, J_g x 3 columns) for joints with three rotation channels."""
    return _rotation_groups_of(motion.skeleton)


@_per_skeleton
def _leg_columns(sk: Skeleton) -> np.ndarray:
    """Channels of the root and of every joint from it down to the feet: where two clips must differ for a
    seam to move a foot (an upper body danced from another clip does not)."""
    try:
        feet = find_feet(sk)
    except ValueError:  # no legs: every channel counts
        return np.arange(sk.channel_count)
    joints = _chains(sk, [feet.joints[side][0] for side in ("L", "R")])
    return np.array([sk.channel_starts[j] + i for j in joints for i in range(len(sk.channels[j]))], dtype=np.intp)


def _chains(sk: Skeleton, ends: Sequence[int]) -> list[int]:
    """The joints from the root down to each of ``ends``, sorted (so a parent comes before its children, as in
    the file)."""
    keep: set[int] = set()
    for j in ends:
        while j >= 0 and j not in keep:
            keep.add(j)
            j = sk.parents[j]
    return sorted(keep)


@_per_skeleton
def _rotation_groups_of(sk: Skeleton) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """:func:`_rotation_groups` per skeleton (by identity: one library has one), worked out once: the skeleton's
    rotation groups (:meth:`~rehearse.motion.skeleton.Skeleton.rotation_groups`) of three distinct axes."""
    return {o: (js, cols) for o, js, cols in sk.rotation_groups() if len(o) == 3 and len(set(o)) == 3}


def join(motions: Sequence[Motion], up: tuple[int, float], *, boundaries: Sequence[tuple[float, float]] | None = None,
         blend_s: float = DEFAULT_BLEND_S, plant_feet: bool = True) -> Motion:
    """One motion of ``motions`` played in order, each aligned to and blended from the one before.

    ``boundaries`` gives each clip's first and last measure boundary as fractional
    frame indices (``(clip.boundaries[0], clip.boundaries[-1])``); by default a clip's
    first and last frames, so clips abut on a shared frame.  Output frame 0 is the
    first boundary; the result ends on the last.  ``blend_s`` seconds.  ``plant_feet``
    keeps a foot that is down across a join from sliding (see the module docstring).
    """
    if not motions:
        raise JoinError("nothing to join")
    first = motions[0]
    for m in motions[1:]:
        same = m.skeleton is first.skeleton or not m.skeleton.topology_differences(first.skeleton)
        if not same or abs(m.frame_time - first.frame_time) > 1e-9:
            raise JoinError("clips to join must share one skeleton and frame rate (one library holds one)")
    bounds = list(boundaries) if boundaries is not None else [(0.0, m.frame_count - 1.0) for m in motions]
    if len(bounds) != len(motions):
        raise JoinError(f"{len(motions)} clips but {len(bounds)} boundary pairs")
    fill, done = _fill(motions, bounds)
    moves = _seam_moves(motions, fill, up)
    placed = [m.values if n == 0 or fill[n][2] is None else move_on_floor(m, up, *moves[n])
              for n, m in enumerate(motions)]
    blend_frames = max(1, round(blend_s / first.frame_time))
    fades, cuts = _seams(placed, fill, done, blend_frames, first.skeleton)
    joined = Motion(first.skeleton, first.frame_time, np.concatenate([placed[n][idx] for n, (idx, _, _) in
                                                                      enumerate(fill)]), source="joined")
    if fades:
        _crossfade(joined, fades, up)
    if plant_feet and cuts:
        joined = _plant(joined, cuts, max(1, round(PLANT_FADE_S / first.frame_time)), up)
    return joined


# per clip: the frames of it that fill the output, its first output frame, and where it meets the clip before
# (that clip, its frame and this clip's frame that meet, and the output frame where they do; None: no seam)
_Fill = tuple[np.ndarray, int, tuple[int, int, int, int] | None]


def _fill(motions: Sequence[Motion], bounds: list[tuple[float, float]]) -> tuple[list[_Fill], int]:
    """Which frames of each clip fill which output frames, and where each clip meets the one before; and the
    output's frame count."""
    fill: list[_Fill] = []
    done, t = 0, 0.0  # output frames written; output time (frames) of the current clip's first boundary
    prev, prev_last = -1, 0  # the last clip with output frames; its frame shown last
    for n, (m, (b0, b1)) in enumerate(zip(motions, bounds, strict=True)):
        t_next = t + (b1 - b0)
        # output frames whose time lies in this clip's measures (the last clip also takes its end boundary)
        stop = int(np.floor(t_next + 1e-9)) + 1 if n == len(motions) - 1 else int(np.ceil(t_next - 1e-9))
        idx = np.clip(np.rint(b0 + np.arange(done, stop) - t).astype(int), 0, m.frame_count - 1)
        seam = None
        if prev >= 0:
            # B's frame at the instant of A's last output frame: where A's pose is carried into B
            ref, a_frame, meet = int(np.rint(b0 + (done - 1) - t)), prev_last, done - 1
            if ref < 0 and a_frame + 1 < motions[prev].frame_count:
                # B starts after that instant (clips abutting on a shared frame): meet one frame later,
                # where A's last frame and B's first are the same instant
                ref, a_frame, meet = ref + 1, a_frame + 1, done
            seam = (prev, a_frame, int(np.clip(ref, 0, m.frame_count - 1)), meet)
        fill.append((idx, done, seam))
        if len(idx):
            prev, prev_last = n, int(idx[-1])
        done, t = stop, t_next
    return fill, done


def _seam_moves(motions: Sequence[Motion], fill: list[_Fill], up: tuple[int, float]
                ) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Per clip, the floor move (:func:`move_on_floor`'s turn, pivot, target) that puts it where the one before
    leaves off: the facing of all frames that meet from one FK of the clips as they are, then each clip's move
    composed with its predecessor's (the moves are rigid)."""
    seams = [(n, s) for n, (_, _, s) in enumerate(fill) if s is not None]
    moves: list[tuple[float, np.ndarray, np.ndarray]] = [(0.0, np.zeros(2), np.zeros(2))] * len(motions)
    if seams:
        rows = np.stack([r for n, (p, a_frame, ref, _) in seams
                         for r in (motions[p].values[a_frame], motions[n].values[ref])])
        ground, yaw = _facing_of_rows(motions[0].skeleton, rows, up)
        for k, (n, (p, _, _, _)) in enumerate(seams):
            turn_p, pivot_p, target_p = moves[p]
            meets = _floor_map(up, turn_p, pivot_p, target_p, ground[2 * k])  # A's frame, as A was moved
            moves[n] = (float(yaw[2 * k] + turn_p - yaw[2 * k + 1]), ground[2 * k + 1], meets)
    return moves


def _seams(placed: list[np.ndarray], fill: list[_Fill], done: int, blend_frames: int, skeleton: Skeleton
           ) -> tuple[list[_Fade], list[_Seam]]:
    """The cross-fades at the real seams between the ``placed`` clips' values (not a take's own continuation),
    half before and half after each, and the seams where the legs differ (their feet are planted from the first
    faded frame)."""
    cuts: list[_Seam] = []
    fades: list[_Fade] = []
    starts = [d for _, d, _ in fill] + [done]
    for n, (idx, start, seam) in enumerate(fill):
        if seam is None or not len(idx):
            continue
        v = placed[n]
        p, a_frame, ref, meet = seam
        pv = placed[p]
        differs = np.abs(pv[a_frame] - v[ref]) > 1e-6
        if not differs.any():
            continue
        before = min(blend_frames // 2, (start - starts[p]) // 2)
        after = max(1, min(blend_frames - blend_frames // 2, len(idx) // 2))
        frames = np.arange(start - before, start + after)
        fades.append(_Fade(frames, pv[np.clip(a_frame + frames - meet, 0, len(pv) - 1)],
                           v[np.clip(ref + frames - meet, 0, len(v) - 1)],
                           _crossfade_weights(before, after), start, differs))
        if differs[_leg_columns(skeleton)].any():
            cuts.append(_Seam(start - before, starts[n + 1]))  # plant feet from the first faded frame
    return fades, cuts


@dataclass(frozen=True)
class _Fade:
    """A cross-fade at a seam: output ``frames``, the previous clip's rows ``a`` and the next clip's rows ``b``
    there (channel values, both on the floor as joined), the next clip's share ``w`` per frame; ``seam`` is the
    next clip's first output frame (the root's floor position is each clip's own on its side of it).  A joint
    whose channels meet exactly (a take's own continuation under another upper body) is not faded."""

    frames: np.ndarray
    a: np.ndarray
    b: np.ndarray
    w: np.ndarray
    seam: int
    differs: np.ndarray  # per channel: whether the two clips meet apart there (only those are faded)


def _crossfade_weights(before: int, after: int) -> np.ndarray:
    """The next clip's share at ``before`` frames before a seam and ``after`` from it: a smoothstep from 0 to
    1, one half on each side, passing 1/2 between the last frame of the old clip and the first of the new."""
    x = np.concatenate([(np.arange(before) - before + 0.5) / (before + 0.5),
                        (np.arange(after) + 0.5) / (after + 0.5)])  # -1..1, 0 at the seam
    return _smoothstep((x + 1.0) / 2.0)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    """0 at 0, 1 at 1, with zero slope at both ends: the shape of every fade here."""
    return 3 * x**2 - 2 * x**3


def _crossfade(joined: Motion, fades: list[_Fade], up: tuple[int, float]) -> None:
    """Every seam's frames set (in place) to the previous clip's pose slerped into the next clip's.

    Centred on the seam, the fade starts the change of pose before the boundary: a foot or
    hand in full swing at the end of one clip slows into the next clip's start rather than
    stopping dead on the boundary frame, so the frame-to-frame change there stays within
    the clips' own.  Every seam of the walk is done in one batch.  Three-axis rotations
    are slerped per joint (shortest way, written on the nearer of the two clips' Euler
    branches), other channels are mixed linearly, except the root's floor position: the
    alignment already made the two clips meet there, so each side keeps its own.
    """
    v = joined.values
    frames = np.concatenate([f.frames for f in fades])
    a = np.concatenate([f.a for f in fades])
    b = np.concatenate([f.b for f in fades])
    w = np.concatenate([f.w for f in fades])
    side_b = np.concatenate([f.frames >= f.seam for f in fades])
    mixed = a + (b - a) * w[:, None]
    _, pos_cols, _, _ = _root_columns(joined)
    floor = [c for i, c in enumerate(pos_cols) if i != up[0]]
    mixed[:, floor] = np.where(side_b[:, None], b[:, floor], a[:, floor])
    for order, (_, cols) in _rotation_groups(joined).items():
        q = quaternions.slerp(quaternions.from_euler(a[:, cols], order), quaternions.from_euler(b[:, cols], order),
                              w[:, None])
        near = np.where(side_b[:, None, None], b[:, cols], a[:, cols])
        mixed[:, cols] = quaternions.to_euler(q, order, near)
    differs = np.concatenate([np.broadcast_to(f.differs, f.a.shape) for f in fades])
    for _, cols in _rotation_groups(joined).values():  # a joint is faded whole or not at all
        differs[:, cols] = differs[:, cols].any(axis=-1, keepdims=True)
    v[frames] = np.where(differs, mixed, np.where(side_b[:, None], b, a))


# ---------------------------------------------------------------- planted feet


@dataclass(frozen=True)
class _Seam:
    """A join at output frame ``start`` (the next clip's first frame); that clip lasts until ``stop``."""

    start: int
    stop: int


def _axis_angle(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about unit ``axis`` (..., 3) by ``angle`` (...) radians (Rodrigues)."""
    x, y, z = np.moveaxis(axis, -1, 0)
    c, s = np.cos(angle), np.sin(angle)
    t = 1.0 - c
    return np.stack([
        np.stack([c + x * x * t, x * y * t - z * s, x * z * t + y * s], -1),
        np.stack([y * x * t + z * s, c + y * y * t, y * z * t - x * s], -1),
        np.stack([z * x * t - y * s, z * y * t + x * s, c + z * z * t], -1),
    ], -2)


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12), n[..., 0]


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.arccos(np.clip(np.sum(u * v, axis=-1), -1.0, 1.0))


def two_bone_ik(motion: Motion, frames: np.ndarray, ankle: int, targets: np.ndarray) -> Motion:
    """``motion`` with the leg above ``ankle`` (hip = its grandparent, knee = its parent) bent so the ankle
    reaches ``targets`` (len(frames) x 3, file units) at ``frames``; the foot keeps its world orientation.

    Analytic: the knee angle is set so hip-to-ankle has the target's distance (bending in
    the leg's current plane), then the hip swings the leg onto the target.  Out-of-reach
    targets straighten the leg towards them.  Vectorised over the frames.
    """
    frames = np.asarray(frames, dtype=np.intp)
    _leg(motion.skeleton, ankle)
    if frames.size == 0:
        return motion
    pose = forward_kinematics(motion, frames, rotations=True)
    assert pose.rotations is not None  # asked for
    v = motion.values.copy()
    _leg_ik(motion, v, frames, ankle, np.asarray(targets, dtype=np.float64), pose.positions, pose.rotations)
    return Motion(motion.skeleton, motion.frame_time, v, source=motion.source)


def _leg(sk: Skeleton, ankle: int) -> tuple[int, int]:
    """(hip, knee) above ``ankle``; JoinError when there are not two bones."""
    knee = sk.parents[ankle]
    hip = sk.parents[knee] if knee >= 0 else -1
    if hip < 0:
        raise JoinError(f"joint {sk.names[ankle]!r} has no two bones above it for leg IK")
    return hip, knee


def _can_bend(sk: Skeleton, ankle: int) -> bool:
    """Whether the leg above ``ankle`` has the two bones and three-axis rotations leg IK writes."""
    try:
        joints = (*_leg(sk, ankle), ankle)
    except JoinError:
        return False
    return all(len(o) == 3 and len(set(o)) == 3 for o in (sk.rotation_order(j) for j in joints))


def _legs_fk(motion: Motion, frames: np.ndarray | slice, ankles: Sequence[int], *, rotations: bool = True,
             end_sites: Sequence[int] = ()) -> tuple[Pose, np.ndarray, np.ndarray]:
    """FK at ``frames`` of only the joints from the root down to ``ankles`` (and the skeleton's ``end_sites``
    on them): the pose, and per skeleton joint and End Site its column in it (-1 where not computed).  Leg IK
    and contact detection read nothing else, and the chains are a fifth of a body's joints: the same
    arithmetic per joint at a fifth of the work."""
    sk = motion.skeleton
    joints = _chains(sk, ankles)
    col = np.full(sk.joint_count, -1, dtype=np.intp)
    col[joints] = np.arange(len(joints))
    ecol = np.full(len(sk.end_sites), -1, dtype=np.intp)
    ecol[list(end_sites)] = np.arange(len(end_sites))
    sub = Skeleton(tuple(sk.names[j] for j in joints), tuple(int(col[sk.parents[j]]) if sk.parents[j] >= 0 else -1
                                                               for j in joints),
                   sk.offsets[joints], tuple(sk.channels[j] for j in joints),
                   tuple(EndSite(int(col[sk.end_sites[e].parent]), sk.end_sites[e].offset) for e in end_sites))
    chans = np.concatenate([np.arange(sk.channel_starts[j], sk.channel_starts[j] + len(sk.channels[j]))
                            for j in joints]).astype(np.intp)
    rows = motion.values[frames]
    return forward_kinematics_values(sub, rows[:, chans], rotations=rotations), col, ecol


@dataclass(frozen=True)
class _FeetPose:
    """A pose of some joints read with the whole skeleton's joint and End Site indices (for foot_contacts)."""

    positions: _Columns
    end_sites: _Columns


def _leg_ik(motion: Motion, v: np.ndarray, frames: np.ndarray, ankle: int, t: np.ndarray, p: np.ndarray,
            g: np.ndarray, col: np.ndarray | None = None) -> None:
    """:func:`two_bone_ik` into channel values ``v``, from the FK positions ``p`` and rotations ``g`` of ``frames``
    (joint j in column ``col[j]`` of them when given, as from :func:`_legs_fk`)."""
    sk = motion.skeleton
    hip, knee = _leg(sk, ankle)
    if col is not None:  # read through the column map: a view of the computed joints only
        p, g = _Columns(p, col), _Columns(g, col)  # type: ignore[assignment]
    a, b, c = p[:, hip], p[:, knee], p[:, ankle]
    lab = np.linalg.norm(b - a, axis=-1)
    lcb = np.linalg.norm(c - b, axis=-1)
    lat = _soft_reach(np.linalg.norm(t - a, axis=-1), lab + lcb)
    ac, _ = _unit(c - a)
    ab, _ = _unit(b - a)
    ba, bc = -ab, _unit(c - b)[0]
    # angles at the hip (ankle-hip-knee) and at the knee, now and wanted (law of cosines)
    hip_now, knee_now = _angle(ac, ab), _angle(ba, bc)
    hip_want = np.arccos(np.clip((lcb**2 - lab**2 - lat**2) / (-2 * lab * lat), -1, 1))
    knee_want = np.arccos(np.clip((lat**2 - lab**2 - lcb**2) / (-2 * lab * lcb), -1, 1))
    axis0, n0 = _unit(np.cross(ac, ab))
    bend = n0 > 1e-9  # a straight leg has no plane to bend in: leave its bend alone
    w0 = _axis_angle(axis0, np.where(bend, hip_want - hip_now, 0.0))
    w1 = _axis_angle(axis0, np.where(bend, knee_want - knee_now, 0.0))
    # where the ankle is after the bend, then the swing that takes it onto the target
    b1 = a + np.einsum("fij,fj->fi", w0, b - a)
    c1 = b1 + np.einsum("fij,fj->fi", w1 @ w0, c - b)
    axis2, n2 = _unit(np.cross(c1 - a, t - a))
    w2 = _axis_angle(axis2, np.where(n2 > 1e-12, _angle(_unit(c1 - a)[0], _unit(t - a)[0]), 0.0))
    g_hip = w2 @ w0 @ g[:, hip]
    g_knee = w2 @ w1 @ w0 @ g[:, knee]
    parent = sk.parents[hip]
    g_par = g[:, parent] if parent >= 0 else np.broadcast_to(np.eye(3), g_hip.shape)
    local = {hip: np.swapaxes(g_par, -1, -2) @ g_hip, knee: np.swapaxes(g_hip, -1, -2) @ g_knee,
             ankle: np.swapaxes(g_knee, -1, -2) @ g[:, ankle]}
    for j, r in local.items():
        order = sk.rotation_order(j)
        if len(order) != 3 or len(set(order)) != 3:
            raise JoinError(f"leg IK needs three rotation channels on {sk.names[j]!r}")
        cols = np.array([sk.channel_index(j, f"{x}rotation") for x in order], dtype=np.intp)  # all three exist
        ang = np.degrees(matrix_to_euler(r, order))
        old = motion.values[np.ix_(frames, cols)]
        v[np.ix_(frames, cols)] = ang + 360.0 * np.round((old - ang) / 360.0)


# A swing foot catching up on a footprint moved further than its own swing goes at most this fast, in body
# heights per second (a 1.75 m dancer: 2.6 m/s on top of the step's own), starting earlier and landing later
# when it must; meanwhile it clears the floor by SWING_LIFT of the body's height.
SWING_CATCH_UP = 1.5
SWING_LIFT = 0.03
# a foot in the air longer than this (s) moves on to its next footprint only in its last SWING_S
SWING_S = 0.3

# the last share of a leg's length over which its reach is softened (see _soft_reach)
SOFT_REACH = 0.03


def _soft_reach(distance: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Hip-to-ankle distances the IK aims for: ``distance`` itself up to (1 - SOFT_REACH) of the leg's
    ``length``, then approaching the full length smoothly and never reaching it (soft IK).

    Near full extension the knee angle changes without bound for a small change in reach, so a
    target that comes back within reach would snap a straightened knee to its bend in one frame
    (a knee moved 10 cm in a frame on the demo show); softened, the leg never locks straight.
    """
    soft = SOFT_REACH * length
    start = length - soft
    over = np.maximum(distance - start, 0.0)
    return np.clip(np.where(distance > start, start + soft * (1.0 - np.exp(-over / np.maximum(soft, 1e-12))),
                            distance), 1e-6, length * (1 - 1e-6))


class _Columns:
    """``array[:, j]`` read as ``array[:, col[j]]``: joint indices of the whole skeleton on a pose of some joints."""

    def __init__(self, array: np.ndarray, col: np.ndarray) -> None:
        self.array, self.col = array, col

    def __getitem__(self, key: tuple) -> np.ndarray:
        rows, j = key
        return self.array[rows, self.col[j]]


def _runs(mask: np.ndarray, at: int) -> tuple[int, int]:
    """The run of True in ``mask`` that contains index ``at``: [start, stop)."""
    lo = at
    while lo > 0 and mask[lo - 1]:  # a contact lasts a fraction of a second: a few dozen steps at most
        lo -= 1
    hi = at
    while hi < mask.size and mask[hi]:
        hi += 1
    return lo, hi


def _plant(joined: Motion, seams: list[_Seam], fade_frames: int, up: tuple[int, float]) -> Motion:
    """Feet down across a join stay on the previous clip's footprint until they lift (then fade to their own)."""
    try:
        feet = find_feet(joined.skeleton)
    except ValueError:  # no legs, nothing to plant
        return joined
    # contacts read the feet only: FK of the chains down to them (the joined walk is in the clips' time,
    # 1.47x the song's frames for the demo's 94 bpm takes on a 138 bpm song)
    foot = [j for side in ("L", "R") for j in feet.joints[side]]
    ends = [e for side in ("L", "R") for e in feet.end_sites[side]]
    sub, col, ecol = _legs_fk(joined, slice(None), foot, rotations=False, end_sites=ends)
    # foot_contacts reads a Pose's positions[:, joints] and end_sites[:, sites] only, which _Columns answers
    legs = _FeetPose(_Columns(sub.positions, col), _Columns(sub.end_sites, ecol))
    down = foot_contacts(joined, pose=legs).both  # type: ignore[arg-type]  # (_FeetPose: a Pose's duck type)
    # one working copy edited in place seam by seam (two_bone_ik would copy the whole motion per contact)
    v = joined.values.copy()
    out = Motion(joined.skeleton, joined.frame_time, v, source=joined.source)
    for seam in seams:
        j = seam.start
        if j < 1 or j >= out.frame_count:
            continue
        for c, side in enumerate(("L", "R")):
            ankle = feet.joints[side][0]
            # a foot in the air may move (the blend is not a slide there); a leg without rotations cannot bend
            if not (down[j - 1, c] and down[j, c]) or not _can_bend(out.skeleton, ankle):
                continue
            _, stop = _runs(down[:, c], j)
            stop = min(stop, seam.stop)
            fade = np.arange(stop, min(stop + fade_frames, seam.stop, out.frame_count))
            frames = np.concatenate([np.arange(j, stop), fade])
            # one FK of the frame before the seam (the footprint) and of the frames to bend
            pose = forward_kinematics_values(out.skeleton, v[np.concatenate([[j - 1], frames])], rotations=True)
            assert pose.rotations is not None  # asked for
            here = pose.positions[1:, ankle]
            # the footprint: where the foot was at j - 1, on the floor plane; heights as blended
            path = np.repeat(pose.positions[:1, ankle], len(frames), axis=0)
            path[:, up[0]] = here[:, up[0]]
            keep = np.ones(len(frames))
            k = np.arange(len(fade)) / max(len(fade), 1)
            keep[stop - j:] = 1 - _smoothstep(k)  # fade the offset out once the foot is in the air
            _leg_ik(out, v, frames, ankle, here + keep[:, None] * (path - here), pose.positions[1:],
                    pose.rotations[1:])
    return out


# the share of a lengthened swing spent lifting the foot before it travels (and setting it down after)
_RISE = 0.2


def footprint_offsets(points: np.ndarray, down: np.ndarray, max_step: float | None = None,
                      swing_frames: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """Per frame (F x D, like ``points``): the move that holds a foot on one footprint during each contact, and
    per frame (F) how far it is lifted off the floor while it moves between two (0..1, see below).

    ``points`` (F x D) is where the foot is drawn (its floor coordinates), ``down`` (F,) whether it is on the
    ground.  During each contact the foot stays on one footprint, the mean of where it is drawn over the
    contact (footprint-preserving path editing: Gleicher 2001, "Motion path editing"; Kovar, Schreiner and
    Gleicher 2002, "Footskate cleanup for motion capture editing"): the mean, not the touch-down, so a
    stride lengthened by a moving root stretches the leg half before and half after mid-stance.  Between two
    contacts the move goes smoothly (C1) from the one at lift-off to the one at the next touch-down, so the
    swing foot covers whatever the footprints added, over the last ``swing_frames`` frames before it lands
    (the whole swing when shorter).  Before the first contact and after the last it holds.

    ``max_step`` (units per frame): a swing too short to cover the change between two footprints at that
    speed starts earlier and lands later, taking up to half of each neighbouring contact, and goes straight
    from footprint to footprint; the second array is then a smooth 0..1..0 bump over that longer swing, for
    the caller to lift the foot clear of the floor (a foot that must reach further lifts, it does not shuffle
    across the floor).
    """
    pts = np.asarray(points, dtype=np.float64)
    d = np.asarray(down, dtype=bool)
    n = len(pts)
    out = np.zeros_like(pts)
    lift = np.zeros(n)
    if n == 0 or not d.any():
        return out, lift
    starts, stops, prints, run = _footprints(pts, d)
    out[d] = prints[run[d]] - pts[d]
    held = out.copy()
    gap = np.flatnonzero(~d)
    k = run[gap]
    before, after = k < 0, k >= len(starts) - 1
    out[gap[before]] = out[starts[0]]
    out[gap[after & ~before]] = out[stops[-1] - 1]
    # every swing at once: each frame between two contacts blends the lift-off and touch-down moves; a foot
    # long in the air (a held pose with a foot raised, a jump) keeps its lift-off move and goes on to the next
    # footprint only over the last SWING_S before it lands, so a hold stands still
    mid = ~before & ~after
    if mid.any():
        t, km = gap[mid], k[mid]
        off, z = stops[km] - 1, starts[km + 1]  # the lift-off and touch-down frames
        a = np.maximum(off, z - np.maximum(swing_frames, 1))  # when the foot sets off for the next footprint
        w = _smoothstep(np.clip((t - a) / (z - a), 0.0, 1.0))[:, None]
        out[t] = held[off] * (1 - w) + held[z] * w
    if max_step is not None and len(starts) > 1:
        _lengthened_swings(out, lift, pts, prints, starts, stops, max_step)
    return out, lift


def _footprints(pts: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The contacts of a foot drawn at ``pts`` (F x D) and down at ``d`` (F,): their first and one-past-last
    frames, their footprints (the mean of where the foot is drawn over each), and per frame its latest contact
    (-1 before the first)."""
    edges = np.diff(np.concatenate([[0], d.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    total = np.concatenate([np.zeros((1,) + pts.shape[1:]), np.cumsum(pts, axis=0)])
    prints = (total[stops] - total[starts]) / (stops - starts)[:, None]
    return starts, stops, prints, np.cumsum(edges[:-1] == 1) - 1


def _lengthened_swings(out: np.ndarray, lift: np.ndarray, pts: np.ndarray, prints: np.ndarray, starts: np.ndarray,
                       stops: np.ndarray, max_step: float) -> None:
    """:func:`footprint_offsets`'s swings too short to cover the change between two footprints at ``max_step``
    (units per frame): started earlier and landed later, taking up to half of each neighbouring contact, and
    gone straight from footprint to footprint; ``out`` (the moves) and ``lift`` (0..1..0) written over them.
    ``starts`` / ``stops`` are the contacts' first and one-past-last frames, ``prints`` their footprints."""
    # the swings between contacts: lift-off at lo (the last frame down), touch-down at hi
    lo, hi = stops[:-1] - 1, starts[1:].copy()
    dist = np.linalg.norm(prints[1:] - prints[:-1], axis=-1)
    need = np.ceil(dist / max(max_step, 1e-12) / (1 - 2 * _RISE)).astype(np.intp)
    short = np.maximum(need - (hi - lo), 0)
    room_lo = (stops[:-1] - starts[:-1]) // 2
    room_hi = (stops[1:] - starts[1:]) // 2
    grow_lo = np.minimum((short + 1) // 2, room_lo)
    grow_hi = np.minimum(short - grow_lo, room_hi)
    grow_lo = np.minimum(short - grow_hi, room_lo)
    lo, hi = lo - grow_lo, hi + grow_hi
    g = np.flatnonzero(short > 0)  # the lengthened swings, all at once (a few per second of motion)
    if not g.size:
        return
    frames = np.maximum(hi[g] - lo[g] - 1, 0)  # frames strictly between lift-off and touch-down
    gg = np.repeat(g, frames)
    t = lo[gg] + 1 + np.arange(gg.size) - np.repeat(np.cumsum(frames) - frames, frames)
    u = (t - lo[gg]) / (hi[gg] - lo[gg])
    # from footprint to footprint, as a step is taken: the foot rises in its first fifth, travels in the
    # middle three, is set down in the last; the drawn foot's own skim over the floor does not show
    w = _smoothstep(np.clip((u - _RISE) / (1 - 2 * _RISE), 0.0, 1.0))[:, None]
    out[t] = prints[gg] * (1 - w) + prints[gg + 1] * w - pts[t]
    lift[t] = _smoothstep(np.clip(u / _RISE, 0.0, 1.0)) * _smoothstep(np.clip((1 - u) / _RISE, 0.0, 1.0))


def plant_contacts(motion: Motion, *, up: tuple[int, float], contacts: Contacts | np.ndarray | None = None,
                   pose: Pose | None = None) -> Motion:
    """Every foot contact of ``motion`` held on one footprint: foot-skate cleanup after editing the root.

    Contacts are read from height alone (:func:`rehearse.motion.contacts.ground_contacts`: the frames the
    standard foot-skate measure counts as grounded), or given as ``contacts`` (an F x 2 boolean array, or a
    :class:`~rehearse.motion.contacts.Contacts`).  During each contact the ankle stays, on the floor plane,
    on its footprint (:func:`footprint_offsets`; its height as it is), by :func:`two_bone_ik`; in the air
    the swing foot moves on to its next footprint, at most :data:`SWING_CATCH_UP` body heights a second
    faster than its own swing (a longer swing then lifts it :data:`SWING_LIFT` of the body's height clear).  For motion whose root was moved under planted feet, such
    as :func:`rehearse.synth.following.follow_path`'s; the source's own skate goes too.  ``pose``: the
    motion's FK positions when already at hand (:func:`rehearse.synth.following.follow_path_pose`).
    """
    try:
        feet = find_feet(motion.skeleton)
    except ValueError:  # no legs, nothing to plant
        return motion
    pose = forward_kinematics(motion) if pose is None else pose
    if isinstance(contacts, Contacts):
        down = contacts.both
    elif contacts is not None:
        down = np.asarray(contacts, dtype=bool)
    else:
        down = ground_contacts(motion, pose=pose, up=up)
    body = skeleton_height(motion, up)
    work = []  # (ankle, frames, targets) per foot
    for col, side in enumerate(("L", "R")):
        ankle = feet.joints[side][0]
        if not down[:, col].any() or not _can_bend(motion.skeleton, ankle):
            continue
        frames, targets = _ankle_targets(motion, pose, feet.joints[side], down[:, col], up, body)
        if frames.size:
            work.append((ankle, frames, targets))
    if not work:
        return motion
    # one FK with rotations for both legs: a leg's IK moves nothing of the other leg
    union = np.unique(np.concatenate([f for _, f, _ in work]))
    sub, cols, _ = _legs_fk(motion, union, [a for a, _, _ in work])
    assert sub.rotations is not None  # asked for
    v = motion.values.copy()
    for ankle, frames, targets in work:
        at = np.searchsorted(union, frames)
        _leg_ik(motion, v, frames, ankle, targets, sub.positions[at], sub.rotations[at], cols)
    return Motion(motion.skeleton, motion.frame_time, v, source=motion.source)


def _ankle_targets(motion: Motion, pose: Pose, foot: list[int], down: np.ndarray, up: tuple[int, float],
                   body: float) -> tuple[np.ndarray, np.ndarray]:
    """The frames where the ankle (``foot[0]``) of a foot whose joints are ``foot`` must move to hold its
    footprints (:func:`footprint_offsets` of its contacts ``down``), and where it must go there (file units);
    a swing made longer lifts the whole foot clear of the floor (``body``: the body's height)."""
    a, b = (up[0] + 1) % 3, (up[0] + 2) % 3
    here = pose.positions[:, foot[0]]
    shift = np.zeros_like(here)
    shift[:, [a, b]], lift = footprint_offsets(here[:, [a, b]], down, SWING_CATCH_UP * body * motion.frame_time,
                                               max(1, round(SWING_S / motion.frame_time)))
    if lift.any():  # a swing made longer lifts the whole foot clear of the floor, never less than it was
        pts = pose.positions[:, foot, up[0]] * up[1]
        clear = np.maximum(pts.min(axis=0) + SWING_LIFT * body - pts, 0.0).max(axis=1)
        shift[:, up[0]] = up[1] * lift * clear
    frames = np.flatnonzero(np.linalg.norm(shift, axis=1) > 0)
    return frames, here[frames] + shift[frames]


# ---------------------------------------------------------------- sequenced walks


def sequence_motion(lib: object, graph: object, seq: object, *, blend_s: float = DEFAULT_BLEND_S) -> Motion:
    """The motion of a sequenced walk (:class:`~rehearse.synth.StepSequence`) from a library's clip files.

    Output frame 0 is the first measure's start; measure boundaries stay within half
    a frame of their place on the library's frame grid.
    """
    clips = [graph.clips[c] for c in seq.clips]  # type: ignore[attr-defined]
    motions = [lib.motion(c.id) for c in clips]  # type: ignore[attr-defined]
    bounds = [(c.boundaries[0], c.boundaries[-1]) if len(c.boundaries) >= 2 else (0.0, m.frame_count - 1.0)
              for c, m in zip(clips, motions, strict=True)]
    up = lib.up or (1, 1.0)  # type: ignore[attr-defined]
    return join(motions, up, boundaries=bounds, blend_s=blend_s)
