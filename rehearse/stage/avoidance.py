"""Collision-free, on-time paths between two sets of positions (boundary-condition transitions).

Each dancer tracks a straight line with an eased timing (smoothstep: still at both
ends, 1.5x the mean speed in the middle) and steers around the others, vectorised
over all pairs at every frame:

1. **anticipation** (velocity-obstacle style): for every pair, the closest approach of
   the straight continuation of their motion within ``horizon_s``; when it is closer
   than the two radii plus a margin, each dancer takes its share of the sideways
   velocity change that clears it by then (a scripted dancer, an *obstacle*, takes
   none, so the free dancer takes all).  Head-on pairs both pass on their right.
2. **hard separation**: positions are projected apart (Jacobi passes) wherever two
   dancers on stage are closer than their two radii, so the plan never overlaps.
3. **arrival**: the tracking gain rises as the deadline nears, and the last frame is
   the mark itself, so every dancer is on its mark at the segment's last measure.

Dancers outside ``bounds`` (in the wings) are not constrained: backstage they may pass.
Pure and deterministic: arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Steering:
    """Parameters of :func:`steer` (metres, seconds)."""

    horizon_s: float = 1.5  # look-ahead for anticipation; longer = earlier, wider detours
    margin: float = 0.2  # clearance kept beyond two radii when anticipating (near-misses start at 0.6)
    gain: float = 2.0  # 1/s: how fast a dancer pushed off its line returns to it
    max_speed: float = 4.0  # m/s: cap on a steered velocity (a sprint on stage)
    passes: int = 40  # separation projection passes per frame (early exit when clear)


def smoothstep(u: np.ndarray) -> np.ndarray:
    """Eased progress 3u^2 - 2u^3 of normalised time ``u`` in [0, 1]: zero speed at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


@dataclass(frozen=True)
class _Pairs:
    """Who meets whom in one transition: n steered dancers against n + m (themselves, then the obstacles)."""

    n: int
    m: int
    contact: np.ndarray  # (n, n + m) metres: the two radii of every pair
    share: np.ndarray  # (n + m,): the part of a pair's correction a steered dancer takes (obstacles give none)
    self_pair: np.ndarray  # (n, n + m) bool: a dancer against itself

    @classmethod
    def of(cls, radius: np.ndarray | float, n: int, obstacle_radius: np.ndarray | float, m: int) -> _Pairs:
        """The pairs of ``n`` dancers of ``radius`` and ``m`` obstacles of ``obstacle_radius`` (metres)."""
        r_a = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).astype(float)
        r_o = np.broadcast_to(np.asarray(obstacle_radius, dtype=float), (m,)).astype(float)
        r_all = np.concatenate([r_a, r_o])
        self_pair = np.zeros((n, n + m), dtype=bool)
        self_pair[np.arange(n), np.arange(n)] = True
        return cls(n, m, r_a[:, None] + r_all[None, :], np.concatenate([np.full(n, 0.5), np.ones(m)]), self_pair)


@dataclass(frozen=True)
class _Confinement:
    """The stage box (lo, hi corners in metres) and which dancers must stay inside it."""

    lo: np.ndarray
    hi: np.ndarray
    mask: np.ndarray  # (n, 1) bool

    @classmethod
    def of(cls, bounds: tuple[float, float, float, float], start: np.ndarray, goal: np.ndarray) -> _Confinement:
        """Only dancers that start and end on stage are kept inside it; entrances and exits cross its edge."""
        lo = np.array([bounds[0], bounds[2]])
        hi = np.array([bounds[1], bounds[3]])
        return cls(lo, hi, (_inside(start, lo, hi) & _inside(goal, lo, hi))[:, None])

    def clip(self, p: np.ndarray) -> np.ndarray:
        """``p`` with the confined dancers put back inside the box."""
        return np.where(self.mask, np.clip(p, self.lo, self.hi), p)


def steer(
    start: np.ndarray,
    goal: np.ndarray,
    times: np.ndarray,
    radius: np.ndarray | float = 0.35,
    obstacles: np.ndarray | None = None,
    obstacle_radius: np.ndarray | float = 0.35,
    bounds: tuple[float, float, float, float] | None = None,
    params: Steering = Steering(),
    bulge: float = 0.0,
    regions: list[tuple[float, float, float, float]] | None = None,
) -> np.ndarray:
    """Positions (F, n, 2) in metres of n dancers going from ``start`` to ``goal`` over ``times`` (F,) s.

    ``obstacles`` (F, m, 2): scripted dancers to avoid (NaN where absent); ``bounds`` =
    (xmin, xmax, ymin, ymax) of the stage: dancers inside it stay inside and apart.
    Frame 0 is ``start`` and the last frame is exactly ``goal``.  ``bulge`` (metres) bows
    every reference line to its own right by that much at mid-way, so dancers meeting
    head-on (a cross-over) pass each other on the right by design rather than by dodging.
    ``regions`` (boxes xmin, xmax, ymin, ymax: the stage and its wings) are where dancers
    entering or leaving may walk; a push never moves them outside all of them.
    """
    start = np.asarray(start, dtype=float).reshape(-1, 2)
    goal = np.asarray(goal, dtype=float).reshape(-1, 2)
    times = np.asarray(times, dtype=float)
    n, F = len(start), len(times)
    out = np.empty((F, n, 2))
    out[0] = start
    if n == 0 or F < 2:
        out[1:] = goal
        return out
    pairs = _Pairs.of(radius, n, obstacle_radius, 0 if obstacles is None else obstacles.shape[1])
    box = None if bounds is None else _Confinement.of(bounds, start, goal)
    run = _Transition(times, _reference_paths(start, goal, times, bulge), obstacles, pairs, bounds, box, regions,
                      params)
    p, v = start.copy(), np.zeros((n, 2))
    for k in range(1, F):
        dt = times[k] - times[k - 1]
        if dt > 0:
            p_new = run.step(k, p, v)
            p, v = p_new, (p_new - p) / dt
        out[k] = p
    out[-1] = goal
    return out


@dataclass(frozen=True)
class _Transition:
    """What stays fixed over one :func:`steer` call; :meth:`step` moves the dancers on by one frame."""

    times: np.ndarray  # (F,) s
    ref: np.ndarray  # (F, n, 2) m: the reference paths
    obstacles: np.ndarray | None  # (F, m, 2) m
    pairs: _Pairs
    bounds: tuple[float, float, float, float] | None
    box: _Confinement | None
    regions: list[tuple[float, float, float, float]] | None
    params: Steering

    def step(self, k: int, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Positions (n, 2) m at frame ``k`` of dancers at ``p`` moving at ``v`` (m/s) at frame k - 1."""
        dt = self.times[k] - self.times[k - 1]
        obstacles, pairs, box = self.obstacles, self.pairs, self.box
        v_pref = _tracking_velocity(self.ref, p, self.times, k, self.params)
        o_now = obstacles[k - 1] if obstacles is not None and pairs.m else None
        o_next = obstacles[k] if obstacles is not None and pairs.m else None
        q, qv = _everyone(p, v, o_now, o_next, dt)
        xx = q[None, :, 0] - p[:, None, 0]
        xy = q[None, :, 1] - p[:, None, 1]
        dist = np.sqrt(xx * xx + xy * xy)
        v_pref = _anticipate(v_pref, q, qv, xx, xy, dist, pairs, self.bounds, self.params, dt)
        p_new = p + v_pref * dt
        if box is not None:
            p_new = box.clip(p_new)
        p_new = _separated(p_new, o_next, dist, pairs, self.bounds, box, self.params, dt)
        if box is not None:
            p_new = box.clip(p_new)
        if self.regions:
            # Entrances and exits keep to the stage and its wings; the confined are already on stage.
            inside = _into_regions(p_new, self.regions)
            p_new = inside if box is None else np.where(box.mask, p_new, inside)
        return p_new


def _reference_paths(start: np.ndarray, goal: np.ndarray, times: np.ndarray, bulge: float) -> np.ndarray:
    """(F, n, 2) metres: each dancer's eased straight line (bowed ``bulge`` metres to its right at mid-way)."""
    T = max(times[-1] - times[0], 1e-9)
    delta = goal - start
    u = (times - times[0]) / T
    ref = start[None] + smoothstep(u)[:, None, None] * delta[None]
    if bulge:
        length = np.hypot(delta[:, 0], delta[:, 1])
        right = np.stack([delta[:, 1], -delta[:, 0]], axis=1) / np.maximum(length, 1e-9)[:, None]
        ref = ref + (bulge * np.sin(np.pi * smoothstep(u)))[:, None, None] * right[None] * (length > 0.1)[None, :, None]
    return ref


def _tracking_velocity(ref: np.ndarray, p: np.ndarray, times: np.ndarray, k: int, pr: Steering) -> np.ndarray:
    """(n, 2) m/s towards frame ``k`` of the reference paths: their own velocity plus a pull back onto them
    that strengthens as the deadline nears (so everyone arrives), capped at the sprint speed."""
    dt = times[k] - times[k - 1]
    remaining = times[-1] - times[k - 1]
    gain = min(max(pr.gain, 2.0 / (remaining + dt)), 1.0 / dt)
    v_pref = (ref[k] - ref[k - 1]) / dt + gain * (ref[k - 1] - p)
    return _cap(v_pref, pr.max_speed)


def _everyone(p: np.ndarray, v: np.ndarray, o_now: np.ndarray | None, o_next: np.ndarray | None,
              dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (m) and velocities (m/s) of the steered dancers followed by the obstacles (still where absent)."""
    if o_now is None or o_next is None:
        return p, v
    o_vel = np.nan_to_num((o_next - o_now) / dt)
    return np.concatenate([p, o_now]), np.concatenate([v, o_vel])


def _anticipate(v_pref: np.ndarray, q: np.ndarray, qv: np.ndarray, xx: np.ndarray, xy: np.ndarray,
                dist: np.ndarray, pairs: _Pairs, bounds: tuple[float, float, float, float] | None,
                pr: Steering, dt: float) -> np.ndarray:
    """``v_pref`` (n, 2) m/s turned aside from every closest approach within the horizon that would come
    nearer than the two radii plus the margin (``xx``, ``xy``, ``dist``: offsets from each dancer to all of ``q``)."""
    speed = np.sqrt((v_pref * v_pref).sum(axis=1))
    q_speed = np.sqrt((qv * qv).sum(axis=1))
    # Broad phase on all pairs (cheap), then the exact maths only on pairs that can interact.
    reach = pairs.contact + pr.margin + pr.horizon_s * (speed[:, None] + q_speed[None, :])
    # Anticipation for every pair with at least one dancer on stage, so a queue out of a wing
    # files on in order; backstage pairs (both in the wings) are left alone, and the hard
    # separation only binds on stage.
    present = np.isfinite(q).all(axis=1)
    on = _active(q, bounds)
    near = (dist < reach) & present[None, :] & (on[:pairs.n, None] | on[None, :]) & ~pairs.self_pair
    ii, jj = np.nonzero(near)
    if not len(ii):
        return v_pref
    ex, ey = xx[ii, jj], xy[ii, jj]
    wx = v_pref[ii, 0] - qv[jj, 0]
    wy = v_pref[ii, 1] - qv[jj, 1]
    a = wx * wx + wy * wy
    # Time of closest approach; pairs not moving relative to each other get -1 (no threat).
    tc = np.where(a > 1e-9, (ex * wx + ey * wy) / np.where(a > 1e-9, a, 1.0), -1.0)
    cx = ex - wx * tc
    cy = ey - wy * tc
    dmin = np.sqrt(cx * cx + cy * cy)
    Rm = pairs.contact[ii, jj] + pr.margin
    threat = (tc > 0) & (tc < pr.horizon_s) & (dmin < Rm)
    if not threat.any():
        return v_pref
    ii, jj, wx, wy, a, tc, cx, cy, dmin, Rm = (z[threat] for z in (ii, jj, wx, wy, a, tc, cx, cy, dmin, Rm))
    # Head-on (closest approach almost through the centre): pass on the right of the relative motion.
    head_on = dmin < 1e-3
    wn = np.sqrt(a) + 1e-12
    ux = np.where(head_on, -wy / wn, cx / (dmin + 1e-12))
    uy = np.where(head_on, wx / wn, cy / (dmin + 1e-12))
    need = (Rm - dmin) / np.maximum(tc, dt) * pairs.share[jj]
    n = pairs.n
    v_pref = v_pref - np.stack([np.bincount(ii, need * ux, n), np.bincount(ii, need * uy, n)], axis=1)
    return _cap(v_pref, pr.max_speed)


def _separated(p_new: np.ndarray, o_next: np.ndarray | None, dist: np.ndarray, pairs: _Pairs,
               bounds: tuple[float, float, float, float] | None, box: _Confinement | None, pr: Steering,
               dt: float) -> np.ndarray:
    """``p_new`` (n, 2) m with the dancers on stage pushed apart, checking only the pairs that can touch after
    this frame's moves (each moves at most max_speed * dt; ``dist`` is their distance before it)."""
    touch = (dist < pairs.contact + 2.5 * pr.max_speed * dt + 0.01) & ~pairs.self_pair
    ii, jj = np.nonzero(touch)
    if not len(ii):
        return p_new
    others = None if o_next is None else np.nan_to_num(o_next, nan=1e6)
    limits = None if box is None else (box.lo, box.hi, box.mask)
    return separate(p_new, others, ii, jj, pairs.contact[ii, jj], pairs.share[jj], bounds, pr.passes, pairs.n, limits)


def _into_regions(p: np.ndarray, regions: list[tuple[float, float, float, float]]) -> np.ndarray:
    """Each point moved to the nearest point of the nearest box (unchanged when inside one)."""
    best = p.copy()
    dist = np.full(len(p), np.inf)
    for x0, x1, y0, y1 in regions:
        c = np.stack([np.clip(p[:, 0], x0, x1), np.clip(p[:, 1], y0, y1)], axis=1)
        d = np.hypot(*(c - p).T)
        better = d < dist
        best[better], dist[better] = c[better], d[better]
    return best


def _cap(v: np.ndarray, limit: float) -> np.ndarray:
    s = np.sqrt((v * v).sum(axis=1, keepdims=True))
    return np.where(s > limit, v * (limit / np.maximum(s, 1e-12)), v)


def _inside(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return ((p >= lo - 1e-9) & (p <= hi + 1e-9)).all(axis=1)


def _active(q: np.ndarray, bounds: tuple[float, float, float, float] | None) -> np.ndarray:
    """Dancers that count for spacing: on stage (all, when no bounds are given) and present."""
    ok = np.isfinite(q).all(axis=1)
    if bounds is None:
        return ok
    lo = np.array([bounds[0], bounds[2]]) - 0.01
    hi = np.array([bounds[1], bounds[3]]) + 0.01
    return ok & ((q >= lo) & (q <= hi)).all(axis=1)


def separate(p: np.ndarray, others: np.ndarray | None, ii: np.ndarray, jj: np.ndarray, R: np.ndarray,
              share: np.ndarray, bounds: tuple[float, float, float, float] | None, passes: int, n: int,
              box: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """Project agent positions apart (Jacobi passes over the candidate pairs ii-jj) until no pair on stage touches.

    ``box`` = (lo, hi, mask): after every pass the masked dancers are put back inside
    [lo, hi], so a dancer pushed against the edge of the stage pushes back on its neighbour
    instead of being clipped into it afterwards.
    """
    check = R + 1e-3  # contact: closer than the two radii plus a millimetre of rounding
    target = R + 3e-3  # pushed a little past it, so one pass usually settles a pair
    q0 = p if others is None else np.concatenate([p, others])
    active = _active(q0, bounds)  # who is on stage does not change within one frame's passes
    pair_on = active[ii] & active[jj]
    for _ in range(passes):
        q = p if others is None else np.concatenate([p, others])
        dx = p[ii, 0] - q[jj, 0]
        dy = p[ii, 1] - q[jj, 1]
        d = np.sqrt(dx * dx + dy * dy)
        over = (d < check) & pair_on
        if not over.any():
            break
        # Coincident dancers: separate along x by index so the push is deterministic.
        safe = np.where(d > 1e-9, d, 1.0)
        ex = np.where(d > 1e-9, dx / safe, np.where(ii > jj, 1.0, -1.0))
        ey = np.where(d > 1e-9, dy / safe, 0.0)
        push = np.where(over, (target - d) * share, 0.0)
        p = p + np.stack([np.bincount(ii, push * ex, n), np.bincount(ii, push * ey, n)], axis=1)
        if box is not None:
            p = np.where(box[2], np.clip(p, box[0], box[1]), p)
    return p
