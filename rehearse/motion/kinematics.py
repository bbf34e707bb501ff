"""Forward kinematics, rest pose, height and up axis of a skeleton.

Positions are in the file's units; rotations are 3x3 matrices acting on column
vectors.  Position channels *replace* the joint's OFFSET on their axes (what
Blender's importer does, and the only reading under which the Bandai and Rokoko
files look right), they are not added to it.  Work is vectorised over frames and
done in chunks of frames so the temporaries stay in cache.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rotations import euler_components_cs, sincos_degrees
from .skeleton import Motion, Skeleton

_CHUNK = 1024  # frames per chunk: big enough to amortise Python overhead, small enough for cache


@dataclass(frozen=True)
class _Layout:
    """Column indices of a skeleton's channels, precomputed once per FK call."""

    pos_joint: np.ndarray
    pos_axis: np.ndarray
    pos_col: np.ndarray
    rot_groups: tuple[tuple[str, np.ndarray, np.ndarray], ...]  # (order, joints, columns J_g x n)


def _layout(sk: Skeleton) -> _Layout:
    pj, pa, pc = [], [], []
    groups: dict[str, tuple[list[int], list[list[int]]]] = {}
    for j, chans in enumerate(sk.channels):
        start = sk.channel_starts[j]
        rot_cols = []
        for k, ch in enumerate(chans):
            if ch.endswith("position"):
                pj.append(j)
                pa.append("XYZ".index(ch[0]))
                pc.append(start + k)
            else:
                rot_cols.append(start + k)
        order = sk.rotation_order(j)
        if order:
            g = groups.setdefault(order, ([], []))
            g[0].append(j)
            g[1].append(rot_cols)
    rot = tuple((o, np.array(js), np.array(cs)) for o, (js, cs) in groups.items())
    return _Layout(np.array(pj, dtype=np.intp), np.array(pa, dtype=np.intp), np.array(pc, dtype=np.intp), rot)


@dataclass(frozen=True)
class Pose:
    """World positions ``positions`` (F x J x 3), End Site positions ``end_sites`` (F x E x 3),
    and world rotations ``rotations`` (F x J x 3 x 3, or None when not asked for)."""

    positions: np.ndarray
    end_sites: np.ndarray
    rotations: np.ndarray | None = None


def forward_kinematics(
    motion: Motion,
    frames: np.ndarray | list[int] | slice | None = None,
    *,
    rotations: bool = False,
    dtype: type = np.float64,
) -> Pose:
    """World positions (file units) of every joint and End Site for ``frames`` (default all).

    ``rotations=True`` also returns the world rotation matrices (F x J x 3 x 3).
    ``dtype=np.float32`` computes in single precision, as Blender does: about twice
    as fast, positions good to ~1e-6 of body height (plenty for display and contacts).
    """
    values = motion.values if frames is None else motion.values[frames]
    return forward_kinematics_values(motion.skeleton, np.atleast_2d(values), rotations=rotations, dtype=dtype)


def _depth_order(parents: tuple[int, ...]) -> tuple[np.ndarray, list[tuple[slice, np.ndarray | slice]]]:
    """A joint order by depth, and per depth level the slice of joints and their parents (in that order).

    Working in this order makes every level a contiguous block, so one level of the
    chain is a handful of array operations with no gathers on the output side.
    """
    depth = np.zeros(len(parents), dtype=np.intp)
    for j, p in enumerate(parents):
        depth[j] = depth[p] + 1 if p >= 0 else 0
    perm = np.argsort(depth, kind="stable")
    where = np.empty_like(perm)
    where[perm] = np.arange(len(perm))
    levels = []
    for d in range(1, int(depth.max(initial=0)) + 1):
        idx = np.flatnonzero(depth[perm] == d)
        par = where[[parents[j] for j in perm[idx]]]
        if np.array_equal(par, np.arange(par[0], par[0] + len(par))):
            par = slice(int(par[0]), int(par[0]) + len(par))  # a view instead of a gather
        levels.append((slice(int(idx[0]), int(idx[-1]) + 1), par))
    return perm, levels


def forward_kinematics_values(
    skeleton: Skeleton, values: np.ndarray, *, rotations: bool = False, dtype: type = np.float64
) -> Pose:
    """:func:`forward_kinematics` on a raw frames x channels array (degrees, file units)."""
    sk = skeleton
    values = np.asarray(values, dtype=np.float64)
    n_frames, n_joints = values.shape[0], sk.joint_count
    lay = _layout(sk)
    perm, levels = _depth_order(sk.parents)
    where = np.empty_like(perm)
    where[perm] = np.arange(n_joints)
    n_roots = len(sk.roots)
    ends = sk.end_sites
    end_parent = where[np.array([e.parent for e in ends], dtype=np.intp)]
    end_offset = np.array([e.offset for e in ends], dtype=dtype).reshape(len(ends), 3)
    pos_joint = where[lay.pos_joint]
    groups: list[tuple[str, np.ndarray | slice, np.ndarray]] = []
    covered = []
    for order, joints, cols in lay.rot_groups:
        wj = where[joints]
        sort = np.argsort(wj)
        wj, cols = wj[sort], cols[sort]
        covered.append(wj)
        # usually one order covers a contiguous run of joints: a slice writes without a scatter
        contiguous = np.array_equal(wj, np.arange(wj[0], wj[0] + len(wj)))
        groups.append((order, slice(int(wj[0]), int(wj[0]) + len(wj)) if contiguous else wj, cols))
    no_rot = np.setdiff1d(np.arange(n_joints), np.concatenate(covered or [np.zeros(0, np.intp)]))
    offsets_t = sk.offsets[perm].T[:, :, None].astype(dtype)
    out_pos = np.empty((n_frames, n_joints, 3), dtype)
    out_end = np.empty((n_frames, len(ends), 3), dtype)
    out_rot = np.empty((n_frames, n_joints, 3, 3), dtype) if rotations else None

    def chunk(lo: int) -> None:
        hi = min(n_frames, lo + _CHUNK)
        n = hi - lo
        # component-major layout (3, 3, joint, frame) in depth order: every op below
        # runs over contiguous frame vectors and a whole depth level at once
        vt = np.ascontiguousarray(values[lo:hi].T, dtype=dtype)
        t = np.empty((3, n_joints, n), dtype)
        t[:] = offsets_t
        if lay.pos_col.size:
            t[lay.pos_axis, pos_joint] = vt[lay.pos_col]
        lr = np.empty((3, 3, n_joints, n), dtype)
        for order, joints, cols in groups:
            if dtype == np.float64:
                sin, cos = sincos_degrees(vt[cols])  # (J_g, k, n)
            else:  # float32 sin/cos are vectorised already
                ang = vt[cols] * dtype(np.pi / 180.0)
                sin, cos = np.sin(ang), np.cos(ang)
            k = len(order)
            m = euler_components_cs([cos[:, i] for i in range(k)], [sin[:, i] for i in range(k)], order)
            for r in range(3):
                for c in range(3):
                    lr[r, c, joints] = m[r][c]
        if no_rot.size:
            lr[:, :, no_rot] = np.eye(3)[:, :, None, None]
        wr = np.empty_like(lr)
        wp = np.empty((3, n_joints, n), dtype)
        wr[:, :, :n_roots] = lr[:, :, :n_roots]
        wp[:, :n_roots] = t[:, :n_roots]
        for block, par in levels:
            rp = wr[:, :, par]
            # einsum's fused loop measured ~1.5x faster here than broadcasting products and sums
            np.einsum("ikjn,kljn->iljn", rp, lr[:, :, block], out=wr[:, :, block])
            wp[:, block] = wp[:, par] + np.einsum("ikjn,kjn->ijn", rp, t[:, block])
        out_pos[lo:hi] = wp[:, where].transpose(2, 1, 0)
        if out_rot is not None:
            out_rot[lo:hi] = wr[:, :, where].transpose(3, 2, 0, 1)
        if len(ends):
            tip = wp[:, end_parent] + np.einsum("ikjn,kj->ijn", wr[:, :, end_parent], end_offset.T)
            out_end[lo:hi] = tip.transpose(2, 1, 0)

    # (two threads over chunks were measured slower: the ops are small and GIL-bound)
    for lo in range(0, n_frames, _CHUNK):
        chunk(lo)
    return Pose(out_pos, out_end, out_rot)


def rest_pose(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Joint (J x 3) and End Site (E x 3) positions from the offsets alone (no channels), file units."""
    sk = skeleton
    pos = np.zeros((sk.joint_count, 3))
    for j, p in enumerate(sk.parents):
        pos[j] = sk.offsets[j] + (pos[p] if p >= 0 else 0.0)
    ends = np.array([pos[e.parent] + np.asarray(e.offset) for e in sk.end_sites]).reshape(-1, 3)
    return pos, ends


def _subtree(sk: Skeleton, joint: int) -> list[int]:
    out, stack = [], [joint]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(sk.children(j))
    return out


def _sample_frames(motion: Motion, count: int = 64) -> np.ndarray:
    return np.unique(np.linspace(0, max(motion.frame_count - 1, 0), count).round().astype(np.intp))


def _torso_and_legs(sk: Skeleton) -> tuple[list[int], list[int]]:
    """Joints of the torso (the root's biggest branch: it carries arms and head) and of the legs (the rest)."""
    root = sk.roots[0]
    j = root
    while len(sk.children(j)) == 1:  # e.g. a root with a single pelvis child
        j = sk.children(j)[0]
    kids = sk.children(j)
    if len(kids) < 2:
        return _subtree(sk, root), [root]
    branches = sorted((_subtree(sk, k) for k in kids), key=len, reverse=True)
    return branches[0], [x for b in branches[1:] for x in b]


def up_axis(motion: Motion | Skeleton) -> tuple[int, float]:
    """The world up axis (0=x, 1=y, 2=z) and its sign (+1 or -1).

    Up is the axis along which the torso lies furthest from the legs, averaged
    over sampled frames (a Skeleton alone uses its offsets-only pose, which in
    some files lies on its side, so pass the Motion when you have it).
    """
    sk = motion if isinstance(motion, Skeleton) else motion.skeleton
    if isinstance(motion, Skeleton) or motion.frame_count == 0:
        pos = rest_pose(sk)[0][None]
    else:
        pos = forward_kinematics(motion, _sample_frames(motion)).positions
    torso, legs = _torso_and_legs(sk)
    direction = (pos[:, torso].mean(axis=1) - pos[:, legs].mean(axis=1)).mean(axis=0)
    axis = int(np.argmax(np.abs(direction)))
    return axis, float(np.sign(direction[axis]) or 1.0)


def parse_up_axis(text: str) -> tuple[int, float]:
    """``"y"``, ``"-z"``, ``"+y"`` ... as (axis index, sign); ValueError otherwise."""
    t = text.strip().lower()
    sign = -1.0 if t.startswith("-") else 1.0
    t = t.lstrip("+-")
    if t not in ("x", "y", "z"):
        raise ValueError(f"an up axis is x, y or z (optionally signed), got {text!r}")
    return "xyz".index(t), sign


def skeleton_height(motion: Motion | Skeleton, up: tuple[int, float] | None = None) -> float:
    """Standing height in file units: the median over sampled frames of the body's extent along the up axis.

    The median keeps raised arms or a crouch in a few frames from moving the figure.
    ``up`` overrides the estimated up axis (as from :func:`parse_up_axis`).
    """
    axis, _ = up if up is not None else up_axis(motion)
    if isinstance(motion, Skeleton) or motion.frame_count == 0:
        sk = motion if isinstance(motion, Skeleton) else motion.skeleton
        pos, ends = rest_pose(sk)
        allp = np.concatenate([pos, ends])[None]
    else:
        pose = forward_kinematics(motion, _sample_frames(motion))
        allp = np.concatenate([pose.positions, pose.end_sites], axis=1)
    extent = allp[:, :, axis].max(axis=1) - allp[:, :, axis].min(axis=1)
    return float(np.median(extent))


def metres_per_unit(height: float) -> float:
    """A guess of the scale to metres from a standing height in file units (assumes a 1.0-2.2 m figure)."""
    for scale in (1.0, 0.01, 0.0254, 0.1, 0.001, 0.056444):  # m, cm, inch, dm, mm, CMU ASF units
        if 1.0 <= height * scale <= 2.2:
            return scale
    return 1.0
