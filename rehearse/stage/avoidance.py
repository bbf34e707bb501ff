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
        if F > 1:
            out[1:] = goal
        return out
    r_a = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).astype(float)
    m = 0 if obstacles is None else obstacles.shape[1]
    r_o = np.broadcast_to(np.asarray(obstacle_radius, dtype=float), (m,)).astype(float)
    r_all = np.concatenate([r_a, r_o])
    R = r_a[:, None] + r_all[None, :]  # contact distances, agents x (agents + obstacles)
    share = np.concatenate([np.full(n, 0.5), np.ones(m)])[None, :]  # obstacles do not give way
    self_pair = np.zeros((n, n + m), dtype=bool)
    self_pair[np.arange(n), np.arange(n)] = True
    t0, T = times[0], max(times[-1] - times[0], 1e-9)
    delta = goal - start
    u = (times - t0) / T
    ref = start[None] + smoothstep(u)[:, None, None] * delta[None]
    if bulge:
        length = np.hypot(delta[:, 0], delta[:, 1])
        right = np.stack([delta[:, 1], -delta[:, 0]], axis=1) / np.maximum(length, 1e-9)[:, None]
        ref = ref + (bulge * np.sin(np.pi * smoothstep(u)))[:, None, None] * right[None] * (length > 0.1)[None, :, None]
    p = start.copy()
    v = np.zeros((n, 2))
    if bounds is not None:
        lo = np.array([bounds[0], bounds[2]])
        hi = np.array([bounds[1], bounds[3]])
        # Only dancers that start and end on stage are kept inside it; entrances and exits cross its edge.
        confine = (_inside(start, lo, hi) & _inside(goal, lo, hi))[:, None]
    pr = params
    for k in range(1, F):
        dt = times[k] - times[k - 1]
        if dt <= 0:
            out[k] = p
            continue
        remaining = times[-1] - times[k - 1]
        gain = min(max(pr.gain, 2.0 / (remaining + dt)), 1.0 / dt)
        v_pref = (ref[k] - ref[k - 1]) / dt + gain * (ref[k - 1] - p)
        v_pref = _cap(v_pref, pr.max_speed)
        if m:
            o_now = obstacles[k - 1]
            o_next = obstacles[k]
            o_vel = np.nan_to_num((o_next - o_now) / dt)
            q = np.concatenate([p, o_now])
            qv = np.concatenate([v, o_vel])
        else:
            q, qv = p, v
        # Broad phase on all pairs (cheap), then the exact maths only on pairs that can interact.
        xx = q[None, :, 0] - p[:, None, 0]
        xy = q[None, :, 1] - p[:, None, 1]
        dist = np.sqrt(xx * xx + xy * xy)
        speed = np.sqrt((v_pref * v_pref).sum(axis=1))
        q_speed = np.sqrt((qv * qv).sum(axis=1))
        reach = R + pr.margin + pr.horizon_s * (speed[:, None] + q_speed[None, :])
        # Anticipation for every pair with at least one dancer on stage, so a queue out of a wing
        # files on in order; backstage pairs (both in the wings) are left alone, and the hard
        # separation below only binds on stage.
        present = np.isfinite(q).all(axis=1)
        on = _active(q, bounds)
        near = (dist < reach) & present[None, :] & (on[:n, None] | on[None, :]) & ~self_pair
        ii, jj = np.nonzero(near)
        if len(ii):
            ex, ey = xx[ii, jj], xy[ii, jj]
            wx = v_pref[ii, 0] - qv[jj, 0]
            wy = v_pref[ii, 1] - qv[jj, 1]
            a = wx * wx + wy * wy
            # Time of closest approach; pairs not moving relative to each other get -1 (no threat).
            tc = np.where(a > 1e-9, (ex * wx + ey * wy) / np.where(a > 1e-9, a, 1.0), -1.0)
            cx = ex - wx * tc
            cy = ey - wy * tc
            dmin = np.sqrt(cx * cx + cy * cy)
            Rm = R[ii, jj] + pr.margin
            threat = (tc > 0) & (tc < pr.horizon_s) & (dmin < Rm)
            if threat.any():
                ii, jj, wx, wy, a, tc, cx, cy, dmin, Rm = (z[threat] for z in (ii, jj, wx, wy, a, tc, cx, cy, dmin, Rm))
                # Head-on (closest approach almost through the centre): pass on the right of the relative motion.
                head_on = dmin < 1e-3
                wn = np.sqrt(a) + 1e-12
                ux = np.where(head_on, -wy / wn, cx / (dmin + 1e-12))
                uy = np.where(head_on, wx / wn, cy / (dmin + 1e-12))
                need = (Rm - dmin) / np.maximum(tc, dt) * share[0, jj]
                v_pref = v_pref - np.stack([np.bincount(ii, need * ux, n), np.bincount(ii, need * uy, n)], axis=1)
                v_pref = _cap(v_pref, pr.max_speed)
        p_new = p + v_pref * dt
        if bounds is not None:
            p_new = np.where(confine, np.clip(p_new, lo, hi), p_new)
        # -- hard separation: only pairs that can touch after this frame's moves (each moves <= max_speed*dt).
        touch = (dist < R + 2.5 * pr.max_speed * dt + 0.01) & ~self_pair
        ii, jj = np.nonzero(touch)
        if len(ii):
            others = None if not m else np.nan_to_num(o_next, nan=1e6)
            box = (lo, hi, confine) if bounds is not None else None
            p_new = _separate(p_new, others, ii, jj, R[ii, jj], share[0, jj], bounds, pr.passes, n, box)
        if bounds is not None:
            p_new = np.where(confine, np.clip(p_new, lo, hi), p_new)
        if regions:
            p_new = np.where(confine, p_new, _into_regions(p_new, regions)) if bounds is not None else \
                _into_regions(p_new, regions)
        v = (p_new - p) / dt
        p = p_new
        out[k] = p
    out[-1] = goal
    return out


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


def _separate(p: np.ndarray, others: np.ndarray | None, ii: np.ndarray, jj: np.ndarray, R: np.ndarray,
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
