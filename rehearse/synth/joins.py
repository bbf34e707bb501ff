"""Joining clips at measure boundaries: root alignment and a slerp blend into the next clip.

Library clips carry their measure boundaries as fractional frame indices
(``Clip.boundaries``) and overlap their neighbours by a frame or two around
them.  The joined motion puts output frame o at the song's frame o: each clip
covers the output frames whose time falls inside its measures, each sampled at
the clip's nearest frame, so a measure boundary is always within half a frame of
its place and the error never adds up over many joins.

At a join, the next clip B is first moved on the floor and turned about the
vertical so that, at the instant of the last output frame of clip A, B's root
ground position and facing equal A's (fairmotion's ``append`` does the same).
The remaining pose difference at that instant is then carried into B and faded
out over ``blend_frames`` frames (a fraction of a beat): each joint's local
rotation is slerped from A's rotation back onto B's own, and the root height
offset is faded alike.  A natural continuation inside a take therefore comes out
as the take itself.

Not done yet: keeping a planted foot fixed through the blend (issue 4, "Joins").
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import RehearseError
from ..motion.rotations import euler_to_matrix, matrix_to_euler, matrix_to_quaternion, quaternion_to_matrix, slerp
from ..motion.skeleton import Motion

# 1/8 s at any frame rate: a fraction of a beat at dance tempi (a beat is 0.3-0.75 s).
DEFAULT_BLEND_S = 0.125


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


def _turn_about_up(up: tuple[int, float], angle: float) -> np.ndarray:
    """3 x 3 rotation about the up axis that adds ``angle`` (radians) to the facing angle of locomotion."""
    axis, sign = up
    a, b = (axis + 1) % 3, (axis + 2) % 3
    psi = angle * sign  # facing angles are measured with the up sign folded in
    g = np.eye(3)
    g[a, a], g[a, b], g[b, a], g[b, b] = np.cos(psi), -np.sin(psi), np.sin(psi), np.cos(psi)
    return g


def align_to(prev: Motion, nxt: Motion, up: tuple[int, float], prev_frame: int = -1, next_frame: int = 0) -> Motion:
    """``nxt`` moved on the floor and turned about the vertical so its ``next_frame`` stands as ``prev``'s ``prev_frame``.

    Height is untouched (the floor is the floor).  Positions in file units.
    """
    from ..library.locomotion import facing_angles
    from ..motion.kinematics import forward_kinematics

    root, pos_cols, order, rot_cols = _root_columns(nxt)
    axis = up[0]
    g_prev, yaw_prev, _ = facing_angles(prev, up)
    g_next, yaw_next, _ = facing_angles(nxt, up)
    turn = _turn_about_up(up, float(yaw_prev[prev_frame] - yaw_next[next_frame]))
    a, b = (axis + 1) % 3, (axis + 2) % 3
    world = forward_kinematics(nxt).positions[:, root]  # root world = offset + channels
    pivot = np.zeros(3)
    pivot[[a, b]] = g_next[next_frame]
    target = np.zeros(3)
    target[[a, b]] = g_prev[prev_frame]
    moved = (world - pivot) @ turn.T + target
    v = nxt.values.copy()
    v[:, pos_cols] = moved - nxt.skeleton.offsets[root]
    rot = euler_to_matrix(np.radians(v[:, rot_cols]), order)
    v[:, rot_cols] = np.degrees(matrix_to_euler(turn @ rot, order))
    return Motion(nxt.skeleton, nxt.frame_time, v, source=nxt.source)


def _rotation_groups(motion: Motion) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Rotation order -> (joints, J_g x 3 columns) for joints with three rotation channels."""
    sk = motion.skeleton
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    for j in range(sk.joint_count):
        order = sk.rotation_order(j)
        if len(order) == 3 and len(set(order)) == 3:
            js, cols = groups.setdefault(order, ([], []))
            js.append(j)
            cols.append([sk.channel_index(j, f"{x}rotation") for x in order])
    return {o: (np.array(js), np.array(cols)) for o, (js, cols) in groups.items()}


def blend_into(prev_pose: np.ndarray, nxt: Motion, blend_frames: int, ref: int = 0) -> Motion:
    """``nxt`` with frame ``ref`` set to ``prev_pose`` (channel values), fading back to its own over ``blend_frames``.

    Rotations are slerped per joint (shortest way); root positions are offset
    linearly.  The fade is a smoothstep so velocity does not jump where it ends.
    """
    k = max(1, min(blend_frames, nxt.frame_count - ref))
    i = np.arange(k) / k
    keep = 1.0 - (3 * i**2 - 2 * i**3)  # share of the boundary difference still applied at frame ref + i
    win = slice(ref, ref + k)
    v = nxt.values.copy()
    _, pos_cols, _, _ = _root_columns(nxt)
    v[win, pos_cols] += keep[:, None] * (prev_pose[pos_cols] - nxt.values[ref, pos_cols])
    for order, (_, cols) in _rotation_groups(nxt).items():
        r_prev = euler_to_matrix(np.radians(prev_pose[cols]), order)  # J_g x 3 x 3
        r_next = euler_to_matrix(np.radians(nxt.values[win][:, cols]), order)  # k x J_g x 3 x 3
        delta = matrix_to_quaternion(r_prev @ np.swapaxes(r_next[0], -1, -2))  # J_g x 4, prev = delta @ next
        ident = np.zeros_like(delta)
        ident[:, 0] = 1.0
        q = slerp(ident[None], delta[None], keep[:, None])  # k x J_g x 4
        v[win, cols] = np.degrees(matrix_to_euler(quaternion_to_matrix(q) @ r_next, order))
    return Motion(nxt.skeleton, nxt.frame_time, v, source=nxt.source)


def join(motions: Sequence[Motion], up: tuple[int, float], *, boundaries: Sequence[tuple[float, float]] | None = None,
         blend_s: float = DEFAULT_BLEND_S) -> Motion:
    """One motion of ``motions`` played in order, each aligned to and blended from the one before.

    ``boundaries`` gives each clip's first and last measure boundary as fractional
    frame indices (``(clip.boundaries[0], clip.boundaries[-1])``); by default a clip's
    first and last frames, so clips abut on a shared frame.  Output frame 0 is the
    first boundary; the result ends on the last.  ``blend_s`` seconds.
    """
    if not motions:
        raise JoinError("nothing to join")
    first = motions[0]
    for m in motions[1:]:
        if m.skeleton.topology_differences(first.skeleton) or abs(m.frame_time - first.frame_time) > 1e-9:
            raise JoinError("clips to join must share one skeleton and frame rate (one library holds one)")
    bounds = list(boundaries) if boundaries is not None else [(0.0, m.frame_count - 1.0) for m in motions]
    if len(bounds) != len(motions):
        raise JoinError(f"{len(motions)} clips but {len(bounds)} boundary pairs")
    blend_frames = max(1, round(blend_s / first.frame_time))
    parts: list[np.ndarray] = []
    done, t = 0, 0.0  # output frames written; output time (frames) of the current clip's first boundary
    prev: Motion | None = None
    prev_last = 0  # frame index in prev of the last output frame
    for n, (m, (b0, b1)) in enumerate(zip(motions, bounds, strict=True)):
        t_next = t + (b1 - b0)
        # output frames whose time lies in this clip's measures (the last clip also takes its end boundary)
        stop = int(np.floor(t_next + 1e-9)) + 1 if n == len(motions) - 1 else int(np.ceil(t_next - 1e-9))
        out = np.arange(done, stop)
        idx = np.clip(np.rint(b0 + out - t).astype(int), 0, m.frame_count - 1)
        if prev is not None:
            # B's frame at the instant of A's last output frame: where A's pose is carried into B
            ref, a_frame = int(np.rint(b0 + (done - 1) - t)), prev_last
            if ref < 0 and a_frame + 1 < prev.frame_count:
                # B starts after that instant (clips abutting on a shared frame): meet one frame later,
                # where A's last frame and B's first are the same instant
                ref, a_frame = ref + 1, a_frame + 1
            ref = int(np.clip(ref, 0, m.frame_count - 1))
            m = align_to(prev, m, up, a_frame, ref)
            m = blend_into(prev.values[a_frame], m, blend_frames + 1, ref)
        parts.append(m.values[idx])
        if len(idx):
            prev, prev_last = m, int(idx[-1])
        done, t = stop, t_next
    return Motion(first.skeleton, first.frame_time, np.concatenate(parts), source="joined")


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
