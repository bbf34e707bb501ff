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

from .rotations import euler_polynomials, sincos_degrees_into
from .skeleton import Motion, Skeleton

_CHUNK = 512  # frames per chunk: measured best of 128-2048 (256-1024 within noise); ~6 MB working set


@dataclass(frozen=True)
class _Layout:
    """Column indices of a skeleton's channels, precomputed once per FK call."""

    pos_joint: np.ndarray
    pos_axis: np.ndarray
    pos_col: np.ndarray
    rot_groups: tuple[tuple[str, np.ndarray, np.ndarray], ...]  # (order, joints, columns J_g x n)


def _layout(sk: Skeleton) -> _Layout:
    pj, pa, pc = [], [], []
    for j, chans in enumerate(sk.channels):
        for k, ch in enumerate(chans):
            if ch.endswith("position"):
                pj.append(j)
                pa.append("XYZ".index(ch[0]))
                pc.append(sk.channel_starts[j] + k)
    return _Layout(np.array(pj, dtype=np.intp), np.array(pa, dtype=np.intp), np.array(pc, dtype=np.intp),
                   tuple(sk.rotation_groups()))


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
    levels: list[tuple[slice, np.ndarray | slice]] = []
    for d in range(1, int(depth.max(initial=0)) + 1):
        idx = np.flatnonzero(depth[perm] == d)
        gathered = where[[parents[j] for j in perm[idx]]]
        par: np.ndarray | slice = gathered
        if np.array_equal(gathered, np.arange(gathered[0], gathered[0] + len(gathered))):
            par = slice(int(gathered[0]), int(gathered[0]) + len(gathered))  # a view instead of a gather
        levels.append((slice(int(idx[0]), int(idx[-1]) + 1), par))
    return perm, levels


class _Scratch:
    """Arrays (J_g x n) handed out once per FK call, so the chunk loop allocates nothing.

    Fresh temporaries of a few hundred kB are not free on this VM: every one is a new
    mapping whose pages fault in on first touch, which cost more than the maths.
    """

    def __init__(self, dtype: type) -> None:
        self.dtype = dtype

    def new(self, *shape: int) -> np.ndarray:
        return np.zeros(shape, self.dtype)


def _entry_program(terms: list, cs: dict[tuple[str, int], np.ndarray], out: np.ndarray,
                   pairs: dict[tuple, np.ndarray], scratch: _Scratch) -> list[tuple]:
    """In-place operations that evaluate one rotation entry (a sum of signed cos/sin products) into ``out``.

    Returns a list of (ufunc, args) to run per chunk; products of the first two factors
    of degree-3 terms are shared between entries through ``pairs`` (computed once per chunk).
    """
    ops: list[tuple] = []
    terms = sorted(terms, key=lambda t: -t[0])  # a positive term first: out = a - b needs no negation
    tmp = None
    for n_term, (sign, factors) in enumerate(terms):
        target = out if n_term == 0 else None
        if len(factors) == 1:
            value = cs[factors[0]]
            if target is not None:
                ops.append((np.copyto, (target, value)))
        else:
            if len(factors) == 2:
                a, b = cs[factors[0]], cs[factors[1]]
            else:
                key = factors[:2]
                if key not in pairs:
                    pairs[key] = scratch.new(*out.shape)
                a = pairs[key]
                rest = factors[2:]
                b = cs[rest[0]]
                if len(rest) > 1:  # repeated axes (not seen in real files): multiply the rest in turn
                    b = scratch.new(*out.shape)
                    ops.append((np.copyto, (b, cs[rest[0]])))
                    for f in rest[1:]:
                        ops.append((np.multiply, (b, cs[f], b)))
            if target is None:
                tmp = tmp if tmp is not None else scratch.new(*out.shape)
                target = tmp
            ops.append((np.multiply, (a, b, target)))
            value = target
        if n_term == 0:
            if sign < 0:
                ops.append((np.negative, (out, out)))
        else:
            ops.append(((np.add if sign > 0 else np.subtract), (out, value, out)))
    return ops


def forward_kinematics_values(
    skeleton: Skeleton, values: np.ndarray, *, rotations: bool = False, dtype: type = np.float64
) -> Pose:
    """:func:`forward_kinematics` on a raw frames x channels array (degrees, file units).

    Per chunk of frames, in component-major layout (3, 3, joint, frame) with joints
    in depth order: sines and cosines of every rotation channel at once, each joint's
    local matrix from the closed-form products of its three angles
    (:func:`~rehearse.motion.rotations.euler_polynomials`), then one batched product
    with the parents' world rotations per depth level.  Every operation writes into
    arrays made once per call (:class:`_ChunkedFK`).
    """
    values = np.asarray(values, dtype=np.float64)
    n_frames, n_joints, n_ends = values.shape[0], skeleton.joint_count, len(skeleton.end_sites)
    out_pos: np.ndarray = np.empty((n_frames, n_joints, 3), dtype)
    out_end: np.ndarray = np.empty((n_frames, n_ends, 3), dtype)
    out_rot: np.ndarray | None = np.empty((n_frames, n_joints, 3, 3), dtype) if rotations else None
    if n_frames == 0:
        return Pose(out_pos, out_end, out_rot)
    fk = _ChunkedFK(skeleton, min(n_frames, _CHUNK), dtype)
    for lo in range(0, n_frames, fk.n):
        hi = min(n_frames, lo + fk.n)
        fk.world(values[lo:hi])
        fk.write(lo, hi, out_pos, out_rot, out_end)
    return Pose(out_pos, out_end, out_rot)


@dataclass(frozen=True)
class _RotationRows:
    """Where each rotation channel goes in the angle block: its column in the frame (``columns``, block row
    order), and per rotation group its order, its joints in depth order and the block rows of each letter."""

    columns: np.ndarray
    groups: list[tuple[str, np.ndarray, list[slice]]]
    covered: np.ndarray  # per depth-order joint: has rotation channels (the others keep the identity)


def _rotation_rows(lay: _Layout, where: np.ndarray, n_joints: int) -> _RotationRows:
    """Rotation channels as rows of one angle block: group by group, letter by letter."""
    rot_cols: list[np.ndarray] = []
    covered = np.zeros(n_joints, bool)
    row = 0
    groups = []
    for order, joints, cols in lay.rot_groups:
        wj = where[joints]
        sort = np.argsort(wj)
        wj, cols = wj[sort], cols[sort]
        covered[wj] = True
        k = len(order)
        groups.append((order, wj, [slice(row + i * len(wj), row + (i + 1) * len(wj)) for i in range(k)]))
        row += k * len(wj)
        rot_cols.extend(cols[:, i] for i in range(k))
    return _RotationRows(np.concatenate(rot_cols) if rot_cols else np.zeros(0, np.intp), groups, covered)


def _local_rotation_program(order: str, wj: np.ndarray, rows: list[slice], ang_sin: np.ndarray,
                            ang_cos: np.ndarray, lr: np.ndarray, buf: _Scratch) -> list[tuple]:
    """The in-place operations that fill the local rotations ``lr`` (3 x 3 x J x n) of one rotation group's
    joints ``wj`` from their angles' sines and cosines (block ``rows`` per letter); constant entries are set
    here, once."""
    contiguous = np.array_equal(wj, np.arange(wj[0], wj[0] + len(wj)))
    cs = {}
    for i in range(len(order)):
        cs[("c", i)] = ang_cos[rows[i]]
        cs[("s", i)] = ang_sin[rows[i]]
    pairs: dict[tuple, np.ndarray] = {}
    entry_ops = []
    for r, row_polys in enumerate(euler_polynomials(order)):
        for c, terms in enumerate(row_polys):
            if all(not factors for _, factors in terms):
                # a constant entry (0, or 1 on the axis of a single rotation): set once, never touched again
                lr[r, c, wj] = sum(sign for sign, _ in terms)
                continue
            if contiguous:
                target = lr[r, c, int(wj[0]):int(wj[0]) + len(wj)]
            else:
                target = buf.new(len(wj), lr.shape[-1])
            entry_ops.extend(_entry_program(terms, cs, target, pairs, buf))
            if not contiguous:
                entry_ops.append((_scatter, (lr[r, c], wj, target)))
    pair_ops = [(np.multiply, (cs[key[0]], cs[key[1]], arr)) for key, arr in pairs.items()]
    return pair_ops + entry_ops


class _ChunkedFK:
    """One :func:`forward_kinematics_values` call's buffers (chunks of ``n`` frames, joints in depth order) and
    its two steps per chunk: :meth:`world` (world rotations and positions) and :meth:`write` (to the output)."""

    def __init__(self, sk: Skeleton, n: int, dtype: type) -> None:
        self.n, buf = n, _Scratch(dtype)
        lay = _layout(sk)
        self.perm, levels = _depth_order(sk.parents)  # depth-order joint i is file joint perm[i]
        where = np.empty_like(self.perm)
        where[self.perm] = np.arange(sk.joint_count)
        self.n_roots = len(sk.roots)
        self.lr = buf.new(3, 3, sk.joint_count, n)  # local rotations
        self._rotation_programs(_rotation_rows(lay, where, sk.joint_count), buf, dtype)
        # local translations: the offsets, with position channels written over them per chunk
        self.t = buf.new(3, sk.joint_count, n)
        self.t[:] = sk.offsets[self.perm].T[:, :, None]
        self.pos_axis, self.pos_joint, self.pos_col = lay.pos_axis, where[lay.pos_joint], lay.pos_col
        self.vt = buf.new(sk.channel_count, n)
        self.wr = buf.new(3, 3, sk.joint_count, n)
        self.wp = buf.new(3, sk.joint_count, n)
        self.level_bufs = []
        for block, par in levels:
            size = block.stop - block.start
            gather = None if isinstance(par, slice) else (buf.new(3, 3, size, n), buf.new(3, size, n))
            self.level_bufs.append((block, par, gather, buf.new(3, size, n)))
        ends = sk.end_sites
        self.n_ends = len(ends)
        self.end_parent = where[np.array([e.parent for e in ends], dtype=np.intp)]
        self.end_offset: np.ndarray = np.array([e.offset for e in ends], dtype=dtype).reshape(self.n_ends, 3)
        if self.n_ends:
            self.end_rot = buf.new(3, 3, self.n_ends, n)
            self.end_pos = buf.new(3, self.n_ends, n)
            self.end_tip = buf.new(3, self.n_ends, n)

    def _rotation_programs(self, rows: _RotationRows, buf: _Scratch, dtype: type) -> None:
        """The angle block, its sines and cosines, and the operations that turn them into local rotations."""
        self.rot_cols, self.n_rot = rows.columns, rows.columns.size
        self.ang_sin = buf.new(max(self.n_rot, 1), self.n)
        self.ang_cos = buf.new(max(self.n_rot, 1), self.n)
        self.programs: list[tuple] = []
        for order, wj, block_rows in rows.groups:
            self.programs.extend(_local_rotation_program(order, wj, block_rows, self.ang_sin, self.ang_cos,
                                                         self.lr, buf))
        for j in np.flatnonzero(~rows.covered):
            self.lr[:, :, j] = np.eye(3, dtype=dtype)[:, :, None]
        self.sincos = sincos_degrees_into if dtype == np.float64 else _sincos_float

    def world(self, values: np.ndarray) -> None:
        """World rotations ``wr`` and positions ``wp`` of the frames ``values`` (at most ``n`` x channels)."""
        np.copyto(self.vt[:, :len(values)], values.T)
        if self.n_rot:
            np.take(self.vt, self.rot_cols, axis=0, out=self.ang_sin, mode="clip")
            self.sincos(self.ang_sin, self.ang_sin, self.ang_cos)
            for fn, args in self.programs:
                fn(*args)
        if self.pos_col.size:
            self.t[self.pos_axis, self.pos_joint] = self.vt[self.pos_col]
        wr, wp, lr, t = self.wr, self.wp, self.lr, self.t
        wr[:, :, :self.n_roots] = lr[:, :, :self.n_roots]
        wp[:, :self.n_roots] = t[:, :self.n_roots]
        for block, par, gather, ptmp in self.level_bufs:
            if isinstance(par, slice):  # a contiguous parent block: views, no gather buffers
                rp, pp = wr[:, :, par], wp[:, par]
            else:
                assert gather is not None  # made for every level whose parents are gathered
                rp, pp = gather
                np.take(wr, par, axis=2, out=rp, mode="clip")
                np.take(wp, par, axis=1, out=pp, mode="clip")
            # einsum's fused loop measured ~1.5x faster here than broadcasting products and sums
            np.einsum("ikjn,kljn->iljn", rp, lr[:, :, block], out=wr[:, :, block])
            np.einsum("ikjn,kjn->ijn", rp, t[:, block], out=ptmp)
            np.add(pp, ptmp, out=wp[:, block])

    def write(self, lo: int, hi: int, out_pos: np.ndarray, out_rot: np.ndarray | None, out_end: np.ndarray) -> None:
        """The chunk :meth:`world` computed as output frames ``lo:hi``, in file joint order, End Sites added."""
        m = hi - lo
        out_pos[lo:hi].transpose(2, 1, 0)[:, self.perm] = self.wp[:, :, :m]
        if out_rot is not None:
            out_rot[lo:hi].transpose(2, 3, 1, 0)[:, :, self.perm] = self.wr[:, :, :, :m]
        if self.n_ends:
            np.take(self.wr, self.end_parent, axis=2, out=self.end_rot, mode="clip")
            np.take(self.wp, self.end_parent, axis=1, out=self.end_pos, mode="clip")
            np.einsum("ikjn,kj->ijn", self.end_rot, self.end_offset.T, out=self.end_tip)
            self.end_tip += self.end_pos
            np.copyto(out_end[lo:hi].transpose(2, 1, 0), self.end_tip[:, :, :m])


def _scatter(dest: np.ndarray, index: np.ndarray, src: np.ndarray) -> None:
    dest[index] = src


def _sincos_float(degrees: np.ndarray, sin: np.ndarray, cos: np.ndarray) -> None:
    """Sine and cosine in single precision (numpy's float32 sin/cos are vectorised already)."""
    np.multiply(degrees, np.float32(np.pi / 180.0), out=cos)
    np.sin(cos, out=sin)
    np.cos(cos, out=cos)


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


# the length units a BVH is found in (metres per file unit), in the order a height is tried against them
LENGTH_UNITS = {1.0: "metres", 0.01: "centimetres", 0.0254: "inches", 0.1: "decimetres", 0.001: "millimetres",
                0.056444: "CMU ASF units"}
# a standing figure's height, in metres, by which a file's unit is guessed
STANDING_HEIGHT_M = (1.0, 2.2)


def metres_per_unit(height: float) -> float:
    """A guess of the scale to metres from a standing height in file units (the first of :data:`LENGTH_UNITS`
    that makes it a :data:`STANDING_HEIGHT_M` figure; 1.0 if none does)."""
    lo, hi = STANDING_HEIGHT_M
    for scale in LENGTH_UNITS:
        if lo <= height * scale <= hi:
            return scale
    return 1.0
