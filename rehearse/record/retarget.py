"""Joint streams onto the configured skeleton: stream axes and units, and rotations from positions.

Position-only streams (Kinect, OSCeleton) give world positions of some joints.
Every take is a BVH, so each joint needs a local rotation.  A joint's rotation
is taken as the *swing* that turns its rest-pose bone (the rig's OFFSET of the
child) onto the streamed direction from the joint to its child, seen from the
parent's already fitted frame; a joint with several children (hips, chest)
gets the rotation that best turns all its rest bones onto the streamed
directions (Kabsch, unit vectors, so a dancer whose proportions differ from
the rig's does not bias it).  Twist about a single bone is not observable from
positions: it is left at the rest pose (zero), and the child's own swing
absorbs it, so the joint positions still come out right.

Joints the stream does not give are reached through ("effective" children:
the first streamed joints below, with the summed rest offset): the joint above
fits them as a whole, then each unstreamed joint on the way aims at the
streamed joints below it, taking up what the rigid fit above could not (a
pelvis that is not rigid: CMU's LHipJoint moves); with nothing streamed below,
a joint keeps its rest rotation.  A child at zero distance (CMU rigs put
LHipJoint, LowerBack, Neck and the clavicles on their parent) says nothing
about its parent's rotation and hands the job on to its own children.  A root
the stream lacks (OSCeleton has no pelvis) is placed by the best rigid fit,
rotation and translation, of its effective children.

Vectorised over frames; the loop runs over the rig's joints once.
"""

from __future__ import annotations

import numpy as np

from ..errors import RehearseError
from ..motion import Skeleton
from ..motion.rotations import matrix_to_quaternion

_EPS = 1e-9


class RetargetError(RehearseError):
    """A joint stream that cannot be put on the skeleton (one line, says why)."""


def _axis_map(axes: tuple[str, ...] | list[str]) -> tuple[list[int], np.ndarray]:
    """For each skeleton axis, the stream axis it comes from and its sign (``["x", "-y", "z"]``)."""
    return ["xyz".index(a.lstrip("-")) for a in axes], np.array([-1.0 if a.startswith("-") else 1.0 for a in axes])


def apply_axes(positions: np.ndarray, axes: tuple[str, ...] | list[str], scale: float = 1.0) -> np.ndarray:
    """Stream positions (... x 3) in the skeleton's axes and units: skeleton axis i = sign * stream axis."""
    src, sign = _axis_map(axes)
    return np.asarray(positions, np.float64)[..., src] * (sign * scale)


def unapply_axes(positions: np.ndarray, axes: tuple[str, ...] | list[str], scale: float = 1.0) -> np.ndarray:
    """The inverse of :func:`apply_axes` (skeleton positions as the stream would send them)."""
    src, sign = _axis_map(axes)
    p = np.asarray(positions, np.float64)
    out = np.empty_like(p)
    out[..., src] = p * (sign / scale)
    return out


def effective_children(sk: Skeleton, streamed: np.ndarray) -> list[list[tuple[int, np.ndarray]]]:
    """Per joint, the streamed joints whose direction fixes its rotation, with their summed rest offsets."""
    kids = [sk.children(j) for j in range(sk.joint_count)]
    out: list[list[tuple[int, np.ndarray]]] = [[] for _ in range(sk.joint_count)]

    def walk(j: int, c: int, acc: np.ndarray) -> None:
        off = acc + sk.offsets[c]
        if streamed[c]:
            if np.linalg.norm(off) > _EPS:
                out[j].append((c, off))
            return  # a streamed child on top of its parent: its own rotation takes over from here
        for g in kids[c]:
            walk(j, g, off)

    for j in range(sk.joint_count):
        for c in kids[j]:
            walk(j, c, np.zeros(3))
    return out


def fit_scale(sk: Skeleton, world: np.ndarray, streamed: np.ndarray) -> float:
    """Skeleton units per stream unit: the median ratio of rest bone lengths to streamed ones."""
    ratios = []
    for j, kids in enumerate(effective_children(sk, streamed)):
        if not streamed[j]:
            continue
        for c, off in kids:
            d = np.linalg.norm(world[:, c] - world[:, j], axis=-1)
            d = d[np.isfinite(d) & (d > _EPS)]
            if len(d):
                ratios.append(np.linalg.norm(off) / np.median(d))
    if not ratios:
        raise RetargetError("the stream gives no bone of the skeleton (two joints a bone apart): cannot fit its scale")
    return float(np.median(ratios))


def fit_local_scale(sk: Skeleton, translations: np.ndarray) -> float:
    """Skeleton units per stream unit for local translations: median of rest offset length / streamed length."""
    ratios = []
    for j in range(sk.joint_count):
        rest = np.linalg.norm(sk.offsets[j])
        if sk.parents[j] < 0 or rest < _EPS:
            continue
        d = np.linalg.norm(translations[:, j], axis=-1)
        d = d[np.isfinite(d) & (d > _EPS)]
        if len(d):
            ratios.append(rest / np.median(d))
    return float(np.median(ratios)) if ratios else 1.0


def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotations (F x 3 x 3) turning unit vector ``a`` (3) onto unit vectors ``b`` (F x 3)."""
    a = np.broadcast_to(a, b.shape)
    v = np.cross(a, b)
    c = np.einsum("fi,fi->f", a, b)
    k = np.zeros(b.shape[:1] + (3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    k[:, 1, 0], k[:, 2, 0], k[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.where(c > -1 + 1e-12, 1.0 / (1.0 + c), 0.0)
    r = np.eye(3) + k + (k @ k) * w[:, None, None]
    anti = c <= -1 + 1e-12  # opposite directions: half a turn about any axis perpendicular to a
    if anti.any():
        perp = np.cross(a[0], [1.0, 0, 0] if abs(a[0][0]) < 0.9 else [0, 1.0, 0])
        perp /= np.linalg.norm(perp)
        r[anti] = 2 * np.outer(perp, perp) - np.eye(3)
    return r


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotations R (F x 3 x 3) minimising sum |R a_i - b_i|^2 for rest vectors ``a`` (N x 3), targets ``b`` (F x N x 3)."""
    h = np.einsum("ni,fnj->fij", a, b)
    u, _s, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("fji,fkj->fik", vt, u)))
    d[d == 0] = 1.0
    fix = np.ones((len(b), 3))
    fix[:, 2] = d
    return np.einsum("fji,fj,fkj->fik", vt, fix, u)


def rotations_from_positions(sk: Skeleton, world: np.ndarray, streamed: np.ndarray | None = None
                             ) -> tuple[np.ndarray, np.ndarray]:
    """Local translations (F x J x 3) and rotations (F x J x 4, w x y z) that put ``sk``'s joints on ``world``.

    ``world`` is F x J x 3 in the skeleton's units and axes; joints not streamed
    (``streamed[j]`` False, default: any NaN in the column) are ignored.  The
    translations follow the recorder's joint-array convention (rest offset plus
    the channel value, so the root's channels get its world position).
    """
    world = np.asarray(world, np.float64)
    f, jn = world.shape[0], sk.joint_count
    if streamed is None:
        streamed = np.isfinite(world).all(axis=(0, 2))
    streamed = np.asarray(streamed, bool)
    if not streamed.any():
        raise RetargetError("the stream gives no joint of the skeleton")
    eff = effective_children(sk, streamed)
    wrot = np.zeros((f, jn, 3, 3))
    wpos = np.zeros((f, jn, 3))
    local = np.broadcast_to(np.eye(3), (f, jn, 3, 3)).copy()
    pos = np.broadcast_to(sk.offsets, (f, jn, 3)).copy()
    for j in range(jn):
        p = sk.parents[j]
        parent_rot = wrot[:, p] if p >= 0 else np.broadcast_to(np.eye(3), (f, 3, 3))
        kids = eff[j]
        if p < 0 and not streamed[j]:
            if len(kids) < 2:
                raise RetargetError(f"the stream gives no position for the root {sk.names[j]!r} and too few joints "
                                    "near it to place it")
            rest = np.array([o for _, o in kids])
            target = np.stack([world[:, c] for c, _ in kids], axis=1)
            rc, tc = rest.mean(0), target.mean(1)
            r = _kabsch(rest - rc, target - tc[:, None])
            wpos[:, j] = tc - np.einsum("fij,j->fi", r, rc)
            local[:, j] = r
        else:
            wpos[:, j] = world[:, j] if streamed[j] else wpos[:, p] + np.einsum("fij,j->fi", parent_rot, sk.offsets[j])
            if kids:  # streamed, or reached through: an unstreamed joint aims at the streamed joints below it
                inv = np.swapaxes(parent_rot, 1, 2)
                dirs = np.stack([np.einsum("fij,fj->fi", inv, world[:, c] - wpos[:, j]) for c, _ in kids], axis=1)
                norms = np.linalg.norm(dirs, axis=-1, keepdims=True)
                dirs = dirs / np.where(norms > _EPS, norms, 1.0)
                rest = np.array([o / np.linalg.norm(o) for _, o in kids])
                local[:, j] = _swing(rest[0], dirs[:, 0]) if len(kids) == 1 else _kabsch(rest, dirs)
        wrot[:, j] = parent_rot @ local[:, j]
        if p < 0:
            pos[:, j] = sk.offsets[j] + wpos[:, j]
    return pos, matrix_to_quaternion(local)
