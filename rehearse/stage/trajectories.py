"""Sketched trajectories (initial conditions, paper Fig. 13) and facing along a motion.

A group keeps its formation while its centre follows a sketched polyline or a
Catmull-Rom spline through the sketched points, at an eased constant pace over the
segment.  ``orient="translate"`` keeps the formation's orientation; ``"rotate"``
turns it with the path's tangent (as a marching block turns a corner).
"""

from __future__ import annotations

import numpy as np

from ..motion.rotations import wrap_deg
from ..show.model import Facing
from ..show.model import rotation as _rotation
from .avoidance import smoothstep
from .errors import StageError
from .formations import bearing_to_vector, vector_to_bearing


def catmull_rom(points: np.ndarray, samples_per_span: int = 24) -> np.ndarray:
    """A centripetal Catmull-Rom curve through ``points`` (k, 2), densely sampled (k-1 spans).

    Centripetal parametrisation (alpha = 1/2) never forms cusps or loops between
    unevenly spaced sketch points, which the uniform one does.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) < 3:
        return p
    ext = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    out = []
    for i in range(1, len(ext) - 2):
        p0, p1, p2, p3 = ext[i - 1], ext[i], ext[i + 1], ext[i + 2]
        t0 = 0.0
        t1 = t0 + max(np.hypot(*(p1 - p0)) ** 0.5, 1e-6)
        t2 = t1 + max(np.hypot(*(p2 - p1)) ** 0.5, 1e-6)
        t3 = t2 + max(np.hypot(*(p3 - p2)) ** 0.5, 1e-6)
        t = np.linspace(t1, t2, samples_per_span, endpoint=False)[:, None]
        a1 = (t1 - t) / (t1 - t0) * p0 + (t - t0) / (t1 - t0) * p1
        a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
        a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
        b1 = (t2 - t) / (t2 - t0) * a1 + (t - t0) / (t2 - t0) * a2
        b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
        out.append((t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2)
    out.append(p[-1:])
    return np.vstack(out)


def _along(curve: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit tangents at arc lengths ``s`` along a polyline ``curve``."""
    seg = np.diff(curve, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    keep = length > 1e-12
    seg, length = seg[keep], length[keep]
    start = curve[:-1][keep]
    if len(seg) == 0:
        return np.repeat(curve[:1], len(s), axis=0), np.tile([0.0, -1.0], (len(s), 1))
    cum = np.concatenate([[0.0], np.cumsum(length)])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = np.clip((s - cum[i]) / length[i], 0.0, 1.0)
    return start[i] + seg[i] * t[:, None], seg[i] / length[i][:, None]


def group_along_path(
    positions: np.ndarray,
    facing: np.ndarray,
    path: np.ndarray,
    times: np.ndarray,
    orient: str = "translate",
    spline: bool = False,
    facing_mode: Facing | None = "keep",
    where: str = "",
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (F, n, 2) m and facing (F, n) deg of a group whose centre follows ``path`` over ``times`` (F,) s.

    The path starts where the group's centre is: when its first point is elsewhere
    the centre is joined to it first.  ``facing_mode``: ``"keep"`` (the formation's
    facing, turned with it when rotating), ``"path"`` (the direction of travel),
    ``"audience"``, a bearing, or ``{"towards": [x, y]}``.
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(path) < 1:
        raise StageError(f"{where}a sketched path needs at least one point")
    if orient not in ("translate", "rotate"):
        raise StageError(f"{where}orient {orient!r}; expected 'translate' or 'rotate'")
    centre = positions.mean(axis=0)
    if np.hypot(*(path[0] - centre)) > 0.05:
        path = np.vstack([centre, path])
    curve = catmull_rom(path) if spline else path
    total = float(np.hypot(*np.diff(curve, axis=0).T).sum()) if len(curve) > 1 else 0.0
    u = (times - times[0]) / max(times[-1] - times[0], 1e-9)
    c, tan = _along(curve, smoothstep(u) * total)
    offsets = positions - centre
    F, n = len(times), len(positions)
    travel = vector_to_bearing(tan)  # (F,)
    if orient == "rotate":
        turn = _turn(travel, times)
        rot = np.stack([_rotation(a) for a in turn])  # (F, 2, 2)
        pos = c[:, None, :] + np.einsum("fij,nj->fni", rot, offsets)
    else:
        turn = np.zeros(F)
        pos = c[:, None, :] + offsets[None]
    base = np.asarray(facing, dtype=float).reshape(n)
    if facing_mode == "keep":
        fac = wrap_deg(base[None] + turn[:, None])
    elif facing_mode == "path":
        fac = np.repeat(travel[:, None], n, axis=1)
    else:
        fac = fixed_facing(facing_mode, pos, where)
    return pos, fac


def _turn(travel: np.ndarray, times: np.ndarray) -> np.ndarray:
    """How far (deg, (F,)) a formation rotating with the path has turned since the start, ``travel`` the path's
    bearing (F,) at ``times`` (F,) s."""
    turn = np.unwrap(np.radians(travel))
    turn = np.degrees(turn - turn[0])
    # A block turns its corners over about a second, not in one frame: smooth the heading
    # (sigma 0.5 s) on a uniform clock, since samples at measure ends are unevenly spaced.
    from scipy.ndimage import gaussian_filter1d  # lazy: scipy.ndimage costs ~0.5 s at import

    if len(times) > 2 and times[-1] > times[0]:
        clock = np.linspace(times[0], times[-1], max(3, int((times[-1] - times[0]) * 60) + 1))
        even = gaussian_filter1d(np.interp(clock, times, turn), 0.5 * 60, mode="nearest")
        turn = np.interp(times, clock, even)
        turn -= turn[0]
    return turn


def fixed_facing(mode: Facing | None, pos: np.ndarray, where: str = "") -> np.ndarray:
    """Facing (F, n) deg for ``"audience"``, a bearing, or ``{"towards": [x, y]}`` over positions (F, n, 2)."""
    F, n = pos.shape[:2]
    if mode == "audience":
        return np.zeros((F, n))
    if isinstance(mode, (int, float)) and not isinstance(mode, bool):
        return np.full((F, n), float(wrap_deg(mode)))
    if isinstance(mode, dict) and "towards" in mode:
        return vector_to_bearing(np.asarray(mode["towards"], dtype=float) - pos)
    raise StageError(f"{where}facing {mode!r}; expected 'path', 'interpolate', 'keep', 'audience', a bearing "
                     "or {'towards': [x, y]}")


def travel_facing(pos: np.ndarray, times: np.ndarray, start: np.ndarray, end: np.ndarray,
                  min_speed: float = 0.15) -> np.ndarray:
    """Facing (F, n) deg along the direction of travel, easing from ``start`` and into ``end`` facing.

    While a dancer is (nearly) still the facing blends between its start and end
    facing; over the last and first 15 % of the motion it turns into the marks' facing.
    """
    F, n = pos.shape[:2]
    vel = np.gradient(pos, times, axis=0) if F > 1 else np.zeros_like(pos)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    heading = vector_to_bearing(vel)
    u = ((times - times[0]) / max(times[-1] - times[0], 1e-9))[:, None]
    rest = interpolate_facing(start, end, u[:, 0])
    # Weight of the heading: zero when still or at the very ends, one when moving in the middle.
    w = np.clip(speed / (2 * min_speed), 0.0, 1.0) * np.clip(np.minimum(u, 1 - u) / 0.15, 0.0, 1.0)
    delta = wrap_deg(heading - rest)
    return wrap_deg(rest + w * delta)


def interpolate_facing(start: np.ndarray, end: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Facing (F, n) deg turning the shorter way from ``start`` (n,) to ``end`` (n,) over eased progress ``u`` (F,)."""
    d = wrap_deg(np.asarray(end, dtype=float) - np.asarray(start, dtype=float))
    return wrap_deg(np.asarray(start)[None] + smoothstep(np.asarray(u))[:, None] * d[None])


__all__ = ["catmull_rom", "group_along_path", "fixed_facing", "travel_facing", "interpolate_facing", "bearing_to_vector"]
