"""Formations: where a group stands, from a sketched shape, a density, a pattern and a symmetry.

A :class:`Formation` (the show document's type, :mod:`rehearse.show.model`, with its :class:`Shape`)
is the choreographer's intention (paper section 4.3.1):

* **shape** — the sketch: open ``polyline``, closed ``polygon``, ``circle``, ``arc``,
  ``line``, ``v``, ``block`` (a rectangle) or explicit ``points``;
* **density** — ``spacing`` (metres between neighbours; for ``even`` a minimum) or
  ``density`` (dancers per square metre, area patterns);
* **pattern** — ``even`` (evenly along the outline; the default), ``grid``
  (square lattice filling the area), ``diagonal`` (staggered / triangular lattice),
  ``poisson`` (random with a minimum spacing, seeded);
* **symmetry** — ``mirror``: a drawn line; dancers stand in mirrored pairs and with
  an odd count one stands on the axis;
* **facing** — ``"audience"``, ``"centre"`` (towards the formation's centre),
  ``"along"`` (along the outline, or around the centre for area patterns), a fixed
  bearing in degrees, or ``{"towards": [x, y]}``.

Angles follow the package convention (see :mod:`rehearse.stage`): bearings in
degrees, 0 = towards the audience (-y), 90 = stage left (+x).  :func:`layout`
turns a formation and a dancer count into marks; it is pure and deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..motion.rotations import wrap_deg
from ..show.model import AREA_SHAPES, PATTERNS, SHAPES, Formation, Shape, bearing_to_vector
from ..show.model import resample as _resample
from .errors import StageError

__all__ = ["AREA_SHAPES", "DEFAULT_RADIUS", "PATTERNS", "SHAPES", "Formation", "Marks", "Shape", "bearing_to_vector",
           "layout", "polyline_length", "vector_to_bearing"]

DEFAULT_RADIUS = 0.35  # metres: a dancer's personal disc (shoulders plus arm swing)


# -- angles -------------------------------------------------------------------------------------


def vector_to_bearing(v: np.ndarray) -> np.ndarray:
    """Bearing in degrees [-180, 180) of floor vector(s) (..., 2); a zero vector gives 0 (audience)."""
    v = np.asarray(v, dtype=float)
    return wrap_deg(np.degrees(np.arctan2(v[..., 0], -v[..., 1])))


# -- shapes -------------------------------------------------------------------------------------


def polyline_length(v: np.ndarray, closed: bool = False) -> float:
    """Length in metres of a polyline (closed: including the closing edge)."""
    v = np.asarray(v, dtype=float)
    if closed:
        v = np.vstack([v, v[:1]])
    return float(np.hypot(*np.diff(v, axis=0).T).sum()) if len(v) > 1 else 0.0


# -- formations ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Marks:
    """Marks on the floor: positions (n, 2) in metres and facing bearings (n,) in degrees."""

    positions: np.ndarray
    facing: np.ndarray

    def __len__(self) -> int:
        return len(self.positions)


def layout(formation: Formation, count: int, radius: float = DEFAULT_RADIUS, where: str = "") -> Marks:
    """The ``count`` marks of ``formation``, deterministic; raises :class:`StageError` when they do not fit.

    ``radius`` (metres) is the dancers' radius: marks closer than two radii are an error,
    because no plan could keep those dancers apart.  ``where`` prefixes error messages
    (e.g. ``"segment 'wedge in' (measure 5): "``).
    """
    f = formation
    label = f"{where}formation {f.name!r}"
    if count < 0:
        raise StageError(f"{label}: negative dancer count {count}")
    if f.pattern not in PATTERNS:
        raise StageError(f"{label}: unknown pattern {f.pattern!r}; expected one of {', '.join(PATTERNS)}")
    if count == 0:
        return Marks(np.zeros((0, 2)), np.zeros(0))
    spacing = _spacing(f, label)
    if f.shape.kind == "points":
        pts = np.asarray(f.shape.points, dtype=float).reshape(-1, 2)
        if len(pts) != count:
            raise StageError(f"{label}: has {len(pts)} explicit points for {count} dancers")
        tangents = _around(pts, pts.mean(axis=0))
    elif f.pattern == "even" or not f.shape.closed:
        if f.pattern != "even":
            raise StageError(f"{label}: pattern {f.pattern!r} needs an area shape ({', '.join(AREA_SHAPES)}); "
                             f"{f.shape.kind!r} takes 'even'")
        pts, tangents = _even(f, count, spacing, label)
    else:
        pts = _area(f, count, spacing, label)
        tangents = _around(pts, f.shape.centroid())
    _check_spacing(pts, radius, label)
    return Marks(pts, _facing(f, pts, tangents, label))


def _spacing(f: Formation, label: str) -> float | None:
    if f.spacing is not None and f.density is not None:
        raise StageError(f"{label}: give spacing or density, not both")
    if f.spacing is not None:
        if not f.spacing > 0:
            raise StageError(f"{label}: spacing must be positive, got {f.spacing}")
        return float(f.spacing)
    if f.density is not None:
        if not f.density > 0:
            raise StageError(f"{label}: density must be positive, got {f.density}")
        if f.pattern == "diagonal":  # triangular lattice: one dancer per (sqrt(3)/2) s^2
            return float(np.sqrt(2.0 / (np.sqrt(3.0) * f.density)))
        return float(1.0 / np.sqrt(f.density))
    return None


def _check_spacing(pts: np.ndarray, radius: float, label: str) -> None:
    if len(pts) < 2:
        return
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    i, j = np.unravel_index(np.argmin(d), d.shape)
    if d[i, j] < 2 * radius - 1e-9:
        raise StageError(f"{label}: marks {i + 1} and {j + 1} are {d[i, j]:.2f} m apart, closer than two "
                         f"dancer radii ({2 * radius:.2f} m); more marks than space allows")


def _signed(f: Formation, pts: np.ndarray) -> np.ndarray:
    """Signed distance (metres) of points from the mirror axis, positive on its left."""
    (ax, ay), (bx, by) = f.mirror  # type: ignore[misc]
    d = np.array([bx - ax, by - ay])
    n = np.array([-d[1], d[0]]) / np.hypot(*d)
    return (pts - [ax, ay]) @ n


def _reflect(f: Formation, pts: np.ndarray) -> np.ndarray:
    (ax, ay), (bx, by) = f.mirror  # type: ignore[misc]
    d = np.array([bx - ax, by - ay]) / np.hypot(bx - ax, by - ay)
    rel = pts - [ax, ay]
    along = rel @ d
    return np.array([ax, ay]) + 2 * along[:, None] * d - rel


def _even(f: Formation, count: int, spacing: float | None, label: str) -> tuple[np.ndarray, np.ndarray]:
    v = f.shape.vertices()
    closed = f.shape.closed
    length = polyline_length(v, closed)
    slots = count if closed else count - 1
    if spacing is not None and slots > 0 and length + 1e-9 < spacing * slots:
        room = int(length / spacing) + (0 if closed else 1)
        raise StageError(f"{label}: {count} marks need {spacing * slots:.2f} m of outline at {spacing:.2f} m "
                         f"spacing, the {f.shape.kind} is {length:.2f} m (room for {room}); "
                         "more marks than space allows")
    if f.mirror is None:
        if count == 1:
            pts, tan = _resample(v, False, 201)
            return pts[100:101], tan[100:101]
        return _resample(v, closed, count)
    # Mirror: spread the pairs evenly over the part of the outline on the axis' left, measured
    # from the axis, so the gap across the axis equals the gap between neighbours; then reflect.
    dense, tan = _resample(v, closed, 4000)
    side = _signed(f, dense)
    if closed:  # start the loop in the middle of the right-hand part so the left part is one run
        r = int(np.argmin(side))
        dense, tan, side = np.roll(dense, -r, axis=0), np.roll(tan, -r, axis=0), np.roll(side, -r)
    idx = np.flatnonzero(side > 1e-6)
    if len(idx) == 0:
        raise StageError(f"{label}: the shape has no part on the left of its mirror line")
    if not closed and abs(side[idx[0]]) > abs(side[idx[-1]]):
        idx = idx[::-1]
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dense[idx], axis=0).T))])
    half = cum[-1]
    pairs = count // 2
    k = np.arange(pairs, dtype=float)
    odd = count % 2 == 1
    if closed:
        s_at = (k + 1) * half / (pairs + 0.5) if odd else (k + 0.5) * half / max(pairs, 1)
    elif odd:
        s_at = (k + 1) * half / max(pairs, 1)
    else:
        s_at = (k + 0.5) * half / (pairs - 0.5) if pairs > 1 else np.array([half])
    chosen = idx[np.clip(np.searchsorted(cum, s_at - 1e-9), 0, len(idx) - 1)]
    pts, tans = dense[chosen], tan[chosen]
    mp = _reflect(f, pts)
    mt = _reflect(f, pts + tans) - mp
    out_p, out_t = [pts, mp], [tans, -mt]  # mirrored dancers go the other way: "along" stays continuous
    if odd:
        # The crossing sample, projected onto the axis (it is within a sample's length of it).
        c = dense[idx[0]:idx[0] + 1]
        out_p.append((c + _reflect(f, c)) / 2)
        out_t.append(tan[idx[0]:idx[0] + 1])
    return np.vstack(out_p)[:count], np.vstack(out_t)[:count]


def _lattice(f: Formation, spacing: float, odd: bool = False, shift: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Lattice candidates covering the shape, in the order of distance from the centre."""
    v = f.shape.vertices()
    c = f.shape.centroid()
    span = float(np.hypot(*(v - c).T).max()) + spacing
    k = int(np.ceil(span / spacing)) + 1
    if k > 400:
        raise StageError(f"formation {f.name!r}: spacing {spacing:.3f} m is too fine for the shape")
    g = np.arange(-k, k + 1, dtype=float)
    if f.mirror is not None:
        # Lattice in the axis frame so pairs sit at equal distances either side of the line.
        (ax, ay), (bx, by) = f.mirror
        d = np.array([bx - ax, by - ay]) / np.hypot(bx - ax, by - ay)
        n = np.array([-d[1], d[0]])
        origin = np.array([ax, ay]) + ((c - [ax, ay]) @ d) * d
        u, w = np.meshgrid(g, g, indexing="ij")
        u = u * spacing
        w = w * spacing
        if f.pattern == "diagonal":
            # Staggered rows: every other row shifted half a spacing (both rows stay symmetric).
            w = w * np.sqrt(3) / 2
            u = u + (np.abs(np.round(w / (spacing * np.sqrt(3) / 2))) % 2) * spacing / 2
        elif not odd:
            u = u + spacing / 2  # an even count: no column on the axis, pairs a spacing apart

        pts = origin + u.reshape(-1, 1) * n + w.reshape(-1, 1) * d
    else:
        a, b = np.meshgrid(g, g, indexing="ij")
        if f.pattern == "diagonal":
            b = b * np.sqrt(3) / 2
            a = a + (b.round(6) / (np.sqrt(3) / 2)).round().astype(int) % 2 * 0.5
        pts = c + spacing * (np.stack([a.ravel(), b.ravel()], axis=1) + shift)
    pts = pts[f.shape.contains(pts)]
    key = np.round(np.hypot(*(pts - c).T), 6)
    order = np.lexsort((pts[:, 0], pts[:, 1], key))  # ties: downstage first, then stage right first
    return pts[order]


def _poisson(f: Formation, count: int, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Dart throwing inside the shape: a dart is kept when ``spacing`` from all kept (and their mirrors).

    Darts come in batches; each batch is first screened against the marks already kept
    (vectorised), and only its survivors are taken one by one.
    """
    v = f.shape.vertices()
    lo, hi = v.min(axis=0), v.max(axis=0)
    pairs = f.mirror is not None
    kept = np.zeros((0, 2))
    if pairs and count % 2:
        c = f.shape.centroid()
        kept = ((_reflect(f, c[None])[0] + c) / 2)[None]  # the odd dancer: the centre, on the axis
    for _ in range(40):
        darts = rng.uniform(lo, hi, size=(256, 2))
        darts = darts[f.shape.contains(darts)]
        if pairs:
            darts = darts[_signed(f, darts) >= spacing / 2]
        for p in darts:
            group = np.vstack([p, _reflect(f, p[None])]) if pairs else p[None]
            if len(kept):
                dd = np.hypot(kept[:, None, 0] - group[None, :, 0], kept[:, None, 1] - group[None, :, 1])
                if dd.min() < spacing:
                    continue
            kept = np.vstack([kept, group])
            if len(kept) >= count:
                return kept[:count]
    return kept


def _area(f: Formation, count: int, spacing: float | None, label: str) -> np.ndarray:
    area = f.shape.area()
    if spacing is None and f.pattern == "poisson":
        # Random packing jams near 55 % cover; start a little looser and tighten until all fit.
        s_try = 0.75 * float(np.sqrt(area / max(count, 1)))
        for _ in range(8):
            pts = _area_at(f, count, s_try)
            if len(pts) >= count:
                return pts[:count]
            s_try *= 0.9
        raise StageError(f"{label}: {count} marks do not fit in the {f.shape.kind}; more marks than space allows")
    if spacing is None:
        # The widest spacing at which ``count`` marks fit: bisection on the spacing (deterministic).
        lo, hi = 0.05, max(0.1, float(np.sqrt(area)) * 1.5)
        best = None
        for _ in range(30):
            mid = (lo + hi) / 2
            pts = _area_at(f, count, mid)
            if len(pts) >= count:
                best, lo = pts, mid
            else:
                hi = mid
            if hi - lo < 1e-3:
                break
        if best is None:
            raise StageError(f"{label}: {count} marks do not fit in the {f.shape.kind}")
        return best[:count]
    pts = _area_at(f, count, spacing)
    if len(pts) < count:
        raise StageError(f"{label}: room for {len(pts)} marks at {spacing:.2f} m spacing in the "
                         f"{f.shape.kind} ({area:.1f} m^2), {count} needed; more marks than space allows")
    return pts[:count]


def _area_at(f: Formation, count: int, spacing: float) -> np.ndarray:
    if f.pattern == "poisson":
        return _poisson(f, count, spacing, np.random.default_rng(f.seed))
    if f.mirror is None:
        # Anchor the lattice on the centre or half a spacing off it, whichever gives the most
        # compact block for this count (8 dancers: a 4 x 2 block, not a 3 x 3 missing one).
        # Balanced first (the block's centre on the shape's), then the smallest reach, then the tightest.
        best: np.ndarray | None = None
        score: tuple[float, ...] = (np.inf,)  # sorts after every real score
        c = f.shape.centroid()
        for shift in ((0.0, 0.0), (0.5, 0.0), (0.0, 0.5), (0.5, 0.5)):
            cand = _lattice(f, spacing, shift=shift)[:count]
            if len(cand) < count:
                continue
            r = np.hypot(*(cand - c).T)
            sc = (round(float(np.hypot(*(cand.mean(axis=0) - c))), 6), round(float(r.max()), 6),
                  round(float(r.sum()), 6))
            if sc < score:
                best, score = cand, sc
        return best if best is not None else cand
    cand = _lattice(f, spacing, odd=bool(count % 2))
    side = _signed(f, cand)
    left = cand[side > spacing * 0.25]
    axis = cand[np.abs(side) <= spacing * 0.25]
    pairs = count // 2
    if len(left) < pairs or (count % 2 and len(axis) == 0):
        return cand[:0]
    if count % 2:
        # The odd dancer stands on the axis; pairs come from lattice columns off the axis.
        pts = np.vstack([left[:pairs], _reflect(f, left[:pairs]), axis[:1]])
    else:
        # Even counts use the half-offset columns when the lattice has them, else the off-axis ones.
        pts = np.vstack([left[:pairs], _reflect(f, left[:pairs])])
    return pts


def _around(pts: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Unit tangents going counter-clockwise around ``centre`` (for ``along`` on area patterns)."""
    r = pts - centre
    t = np.stack([-r[:, 1], r[:, 0]], axis=1)
    n = np.hypot(*t.T)[:, None]
    return np.where(n > 1e-9, t / np.where(n > 1e-9, n, 1.0), [[1.0, 0.0]])


def _facing(f: Formation, pts: np.ndarray, tangents: np.ndarray, label: str) -> np.ndarray:
    fc = f.facing
    n = len(pts)
    if f.facings:
        if len(f.facings) != n:
            raise StageError(f"{label}: {len(f.facings)} facings for {n} marks")
        return wrap_deg(np.asarray(f.facings, dtype=float))
    if isinstance(fc, (int, float)) and not isinstance(fc, bool):
        return np.full(n, float(wrap_deg(fc)))
    if fc == "audience":
        return np.zeros(n)
    if fc == "centre":
        towards = f.shape.centroid()
    elif fc == "along":
        return vector_to_bearing(tangents)
    elif isinstance(fc, dict) and "towards" in fc:
        towards = np.asarray(fc["towards"], dtype=float)
    else:
        raise StageError(f"{label}: facing {fc!r}; expected 'audience', 'centre', 'along', a bearing in "
                         "degrees or {'towards': [x, y]}")
    d = towards - pts
    out = vector_to_bearing(d)
    return np.where(np.hypot(*d.T) < 1e-6, 0.0, out)
