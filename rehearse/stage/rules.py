"""Procedural evolution rules (paper 4.3.2): steering forces on each dancer, within the stage.

Every dancer is an autonomous agent on the stage floor.  Rules add steering
accelerations (m/s^2), vectorised over dancers:

* ``attract`` / ``repel`` — around ``point`` [x, y] with ``strength`` and ``falloff``
  (metres at which the pull halves: magnitude ``strength / (1 + (d/falloff)^2)``);
* ``spread`` — push away from everyone else and the stage edges, filling the stage;
* OpenSteer's building blocks: ``separation``, ``cohesion``, ``alignment`` (within
  ``radius`` metres), ``wander`` (a seeded smooth random heading), ``seek`` and
  ``flee`` (a ``point``).

``cross_over`` is not a force: the group swaps sides through itself across ``axis``
(a line [[x, y], [x, y]], default the up-down line through the group's centre), each dancer going to its mirror
position with the collision-free steering of :mod:`rehearse.stage.avoidance`; every
path bows ``bulge`` metres (default 0.8) to its own right mid-way, so partners meeting
head-on pass shoulder to shoulder by design.

All of it is seeded and deterministic; dancers keep some personal space (a push
within ``SPACE`` metres of contact), never overlap (the same hard separation as
transitions) and stay inside the stage.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..show.model import FORCES, Rule
from ..show.model import RULE_KINDS as KINDS
from .avoidance import separate, steer
from .errors import StageError
from .formations import vector_to_bearing

__all__ = ["FORCES", "KINDS", "SPACE", "Rule", "mirror", "simulate"]

SPACE = 0.35  # metres of clearance beyond contact that procedural dancers keep from each other


def simulate(
    start: np.ndarray,
    facing: np.ndarray,
    times: np.ndarray,
    rules: list[Rule],
    radius: np.ndarray | float = 0.35,
    bounds: tuple[float, float, float, float] = (-6.0, 6.0, 0.0, 8.0),
    seed: int = 0,
    max_speed: float = 1.5,
    drag: float = 1.5,
    where: str = "",
    obstacles: np.ndarray | None = None,
    obstacle_radius: np.ndarray | float = 0.35,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (F, n, 2) m and facing (F, n) deg of dancers following ``rules`` over ``times`` (F,) s.

    ``obstacles`` (F, m, 2): other dancers already planned (NaN where absent); the rules'
    dancers keep their personal space from them and never overlap them.
    """
    start = np.asarray(start, dtype=float).reshape(-1, 2)
    n, F = len(start), len(times)
    crossing = _cross_over_rule(rules, where)
    if crossing is not None:
        pos = _cross_over(start, times, crossing, radius, bounds, obstacles, obstacle_radius)
        return pos, _heading(pos, times, np.asarray(facing, dtype=float))
    crowd = _Crowd.of(radius, n, obstacle_radius, 0 if obstacles is None else obstacles.shape[1], bounds)
    rng = np.random.default_rng(seed)
    wander = rng.uniform(-np.pi, np.pi, n)
    p = start.copy()
    v = np.zeros((n, 2))
    out = np.empty((F, n, 2))
    out[0] = p
    for k in range(1, F):
        dt = times[k] - times[k - 1]
        if dt <= 0:
            out[k] = p
            continue
        o_now, o_next = (None, None) if obstacles is None or not crowd.m else \
            (np.nan_to_num(obstacles[k - 1], nan=1e6), np.nan_to_num(obstacles[k], nan=1e6))
        acc = crowd.acceleration(rules, p, v, o_now, wander, rng, dt, max_speed)
        v = _capped(v + (acc - drag * v) * dt, max_speed)
        p_new = np.clip(p + v * dt, crowd.lo, crowd.hi)
        if n > 1 or crowd.m:
            p_new = crowd.separated(p_new, o_next)
        v = (p_new - p) / dt
        p = p_new
        out[k] = p
    return out, _heading(out, times, np.asarray(facing, dtype=float))


def _cross_over_rule(rules: list[Rule], where: str) -> Rule | None:
    """The ``cross_over`` rule when it is the motion, None for forces; unknown kinds and a cross-over mixed
    with forces are StageErrors (``where`` prefixes the message)."""
    for r in rules:
        if r.kind not in KINDS:
            raise StageError(f"{where}unknown rule {r.kind!r}; expected one of {', '.join(KINDS)}")
    crossing = [r for r in rules if r.kind == "cross_over"]
    if crossing and len(rules) > 1:
        raise StageError(f"{where}cross_over is a complete motion; it cannot be combined with other rules")
    return crossing[0] if crossing else None


def _cross_over(start: np.ndarray, times: np.ndarray, rule: Rule, radius: np.ndarray | float,
                bounds: tuple[float, float, float, float], obstacles: np.ndarray | None,
                obstacle_radius: np.ndarray | float) -> np.ndarray:
    """Positions (F, n, 2) m of the group swapping sides through itself across the rule's axis."""
    # Default axis: the up-down line through the group's centre, so its halves swap sides.
    cx = float(start[:, 0].mean()) if len(start) else 0.0
    goal = mirror(start, rule.axis or ((cx, 0.0), (cx, 1.0)))
    # Partners meet head-on in the middle: bow every path to its right so they pass shoulder to
    # shoulder (0.8 m gave the fewest tight passes over the demo at four tempi and the bench show).
    return steer(start, goal, times, radius, obstacles, obstacle_radius, bounds=bounds,
                 bulge=rule.extra.get("bulge", 0.8))


@dataclass(frozen=True)
class _Crowd:
    """The fixed geometry of one simulation: n rule-driven dancers, m scripted obstacles, the stage."""

    n: int
    m: int
    contact: np.ndarray  # (n, n) m: the two radii of every pair of dancers
    contact_o: np.ndarray  # (n, m) m: dancer plus obstacle radius
    lo: np.ndarray  # (n, 2) m: the lowest x, y of each dancer's centre (the stage less its radius)
    hi: np.ndarray  # (n, 2) m: the highest
    ii: np.ndarray  # every dancer-dancer and dancer-obstacle pair (i, j), for the hard separation
    jj: np.ndarray
    pair_contact: np.ndarray  # contact distance (m) of each pair ii-jj
    share: np.ndarray  # the part of each pair's push the dancer takes (obstacles are scripted: all of it)

    @classmethod
    def of(cls, radius: np.ndarray | float, n: int, obstacle_radius: np.ndarray | float, m: int,
           bounds: tuple[float, float, float, float]) -> _Crowd:
        """``n`` dancers of ``radius`` and ``m`` obstacles of ``obstacle_radius`` (m) in ``bounds``."""
        r_a = np.broadcast_to(np.asarray(radius, dtype=float), (n,)).astype(float)
        r_o = np.broadcast_to(np.asarray(obstacle_radius, dtype=float), (m,)).astype(float)
        contact, contact_o = r_a[:, None] + r_a[None, :], r_a[:, None] + r_o[None, :]
        lo = np.array([bounds[0], bounds[2]]) + r_a[:, None]
        hi = np.array([bounds[1], bounds[3]]) - r_a[:, None]
        ii, jj = np.nonzero(np.concatenate([~np.eye(n, dtype=bool), np.ones((n, m), dtype=bool)], axis=1))
        pair_contact = np.concatenate([contact, contact_o], axis=1)[ii, jj]
        return cls(n, m, contact, contact_o, lo, hi, ii, jj, pair_contact, np.where(jj < n, 0.5, 1.0))

    def acceleration(self, rules: list[Rule], p: np.ndarray, v: np.ndarray, obstacles: np.ndarray | None,
                     wander: np.ndarray, rng: np.random.Generator, dt: float, max_speed: float) -> np.ndarray:
        """Acceleration (n, 2) m/s^2 of dancers at ``p`` moving at ``v``: the rules' forces, personal space
        from each other and the ``obstacles`` (m, 2), and the walls."""
        acc = np.zeros((self.n, 2))
        dx = p[:, None, :] - p[None, :, :]  # from j to i
        d = np.sqrt((dx**2).sum(axis=2))
        np.fill_diagonal(d, np.inf)
        for r in rules:
            acc += _force(r, p, v, dx, d, self.lo, self.hi, wander, rng, dt, max_speed)
        # Personal space: a firm push within SPACE metres of contact, so rules that crowd dancers
        # together (an attractor) settle them a hand apart instead of squeezed shoulder to shoulder.
        acc += _space_push(dx, d, np.minimum(d, 1e6) - self.contact)  # the diagonal (self) is inf: far away
        if obstacles is not None:
            ox = p[:, None, :] - obstacles[None, :, :]
            od = np.sqrt((ox**2).sum(axis=2))
            acc += _space_push(ox, od, od - self.contact_o)
        # Walls: a firm push back within half a metre of the edge keeps everyone on stage.
        acc += 4.0 * (np.clip(self.lo + 0.5 - p, 0, None) - np.clip(p - (self.hi - 0.5), 0, None))
        return acc

    def separated(self, p: np.ndarray, others: np.ndarray | None) -> np.ndarray:
        """``p`` (n, 2) m projected apart from each other and from ``others`` (m, 2) m, within the stage."""
        p = separate(p, others, self.ii, self.jj, self.pair_contact, self.share, None, 40, self.n,
                     (self.lo, self.hi, np.ones((self.n, 1), bool)))
        return np.clip(p, self.lo, self.hi)


def _space_push(offsets: np.ndarray, dist: np.ndarray, gap: np.ndarray) -> np.ndarray:
    """Acceleration (n, 2) m/s^2 away from every neighbour closer than SPACE metres beyond contact
    (``offsets`` (n, k, 2) from it, ``dist`` their lengths, ``gap`` the clearance, metres)."""
    w = np.where(gap < SPACE, 3.0 * (SPACE - np.clip(gap, 0.0, SPACE)) / SPACE / np.maximum(dist, 1e-6), 0.0)
    return (offsets * w[..., None]).sum(axis=1)


def _capped(v: np.ndarray, max_speed: float) -> np.ndarray:
    """Velocities (n, 2) m/s no faster than ``max_speed``."""
    s = np.sqrt((v**2).sum(axis=1, keepdims=True))
    return np.where(s > max_speed, v * max_speed / np.maximum(s, 1e-12), v)


def mirror(points: np.ndarray, axis: tuple[tuple[float, float], tuple[float, float]]) -> np.ndarray:
    """Reflect points (n, 2) across the line through the two points of ``axis``."""
    a = np.asarray(axis[0], dtype=float)
    d = np.asarray(axis[1], dtype=float) - a
    d = d / np.hypot(*d)
    rel = np.asarray(points, dtype=float) - a
    return a + 2 * (rel @ d)[:, None] * d - rel


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.sqrt((v**2).sum(axis=-1, keepdims=True))
    return v / np.maximum(n, 1e-9), n[..., 0]


def _force(r: Rule, p: np.ndarray, v: np.ndarray, dx: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray,
           wander: np.ndarray, rng: np.random.Generator, dt: float, max_speed: float) -> np.ndarray:
    """Steering acceleration (n, 2) of one rule; ``dx[i, j] = p_i - p_j``, ``d`` their distances."""
    if r.kind in ("attract", "repel", "seek", "flee"):
        u, dist = _unit(np.asarray(r.point, dtype=float) - p)
        if r.kind in ("seek", "flee"):  # Reynolds: desired velocity at full speed minus current velocity
            desired = (1 if r.kind == "seek" else -1) * u * max_speed
            return r.strength * (desired - v)
        mag = r.strength / (1.0 + (dist / r.falloff) ** 2)
        # Attraction fades out inside a body width of the point so the crowd settles around it.
        if r.kind == "attract":
            return u * (mag * np.clip(dist / 0.5, 0.0, 1.0))[:, None]
        return -u * mag[:, None]
    if r.kind == "spread":
        inv = 1.0 / np.maximum(d, 0.1) ** 2
        push = (dx * inv[..., None]).sum(axis=1)
        wall = 1.0 / np.maximum(p - lo, 0.1) ** 2 - 1.0 / np.maximum(hi - p, 0.1) ** 2
        return r.strength * (push + wall)
    near = d < r.radius
    if r.kind == "separation":
        w = np.where(near, 1.0 / np.maximum(d, 0.05) ** 2, 0.0)
        return r.strength * (dx * w[..., None]).sum(axis=1)
    count = near.sum(axis=1)
    has = count > 0
    if r.kind == "cohesion":
        centre = (near[..., None] * p[None, :, :]).sum(axis=1) / np.maximum(count, 1)[:, None]
        return np.where(has[:, None], r.strength * (centre - p), 0.0)
    if r.kind == "alignment":
        mean_v = (near[..., None] * v[None, :, :]).sum(axis=1) / np.maximum(count, 1)[:, None]
        return np.where(has[:, None], r.strength * (mean_v - v), 0.0)
    if r.kind == "wander":
        # A heading that drifts by a seeded random walk (OpenSteer's steerForWander), per dancer.
        wander += rng.normal(0.0, 2.0 * np.sqrt(dt), len(wander))
        return r.strength * np.stack([np.cos(wander), np.sin(wander)], axis=1)
    raise StageError(f"unknown rule {r.kind!r}")


def _heading(pos: np.ndarray, times: np.ndarray, facing0: np.ndarray) -> np.ndarray:
    """Facing (F, n) along the velocity while moving faster than 0.15 m/s, held otherwise."""
    F = len(times)
    vel = np.gradient(pos, times, axis=0) if F > 1 else np.zeros_like(pos)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    heading = vector_to_bearing(vel)
    out = np.empty(pos.shape[:2])
    cur = facing0.astype(float).copy()
    moving = speed > 0.15
    for k in range(F):  # a running hold over frames; cheap (F small vectors)
        cur = np.where(moving[k], heading[k], cur)
        out[k] = cur
    return out
