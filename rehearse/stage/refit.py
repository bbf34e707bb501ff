"""A show re-fitted to another venue: a smaller stage, other wings, a pit edge or a set piece in the way.

Everything the show places on the floor is carried over by the stage map (x scaled by the width
ratio, y by the depth ratio), except formations, which keep their shape: each is scaled uniformly
(proportions kept) by the smaller of the two ratios -- but never so far that its marks come closer
than the show's own minimum separation (spacing first, proportions second) -- and placed where the
map puts its centre, moved the least it takes to stay on the stage and clear of every obstacle.
A named entrance becomes the new venue's wing nearest to where the old one maps; sketched paths,
attraction points and pins follow the stage map, clamped so the group stays on the stage; then the
plan is re-derived (:func:`rehearse.stage.plan.evaluate`).

What could not be kept is reported: a formation that no longer fits at the spacing, a measure end
where two dancers stand closer than the show's own minimum, a speed (or other) warning the original
plan did not have, a mark or path inside an obstacle; with a per-dancer summary against the original.

Pure: :func:`refit` returns a new :class:`~rehearse.show.document.Show` and a :class:`RefitReport`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..show.model import Facing, Formation, Segment, Shape
from .errors import StageError
from .feasibility import Limits, Warning, in_wings
from .formations import layout
from .plan import Plan, evaluate, stored_plan
from .venue import Venue

if TYPE_CHECKING:
    from ..show.document import Group, Show, Wing

_SEARCH_STEP = 0.1  # metres between the places tried when a formation must move off an obstacle or an edge
_SEARCH_REACH = 3.0  # metres: how far a formation may move from where the stage map puts it
# Separations are compared within 5 mm: the avoidance steering holds two bodies at contact (two radii)
# to a few millimetres, so a crossing that touched at 0.703 m may touch at 0.701 m on the new stage.
SEPARATION_SLACK = 0.005


@dataclass(frozen=True)
class FormationFit:
    """How one formation was re-fitted: uniform ``scale``, its centre ``moved`` metres from where the stage
    map puts it, its closest marks ``spacing`` metres apart (``was`` before), and whether it ``fits``."""

    name: str
    scale: float
    moved: float
    spacing: float
    was: float
    fits: bool
    note: str = ""


@dataclass(frozen=True)
class DancerSummary:
    """One dancer against the original: fastest travel (m/s), distance travelled (m), mean distance (m) of
    the measure-end marks from the original's mapped onto the new stage, warnings before and after, and the
    wings used to enter (old -> new)."""

    dancer: str
    top_speed: tuple[float, float]
    travelled: tuple[float, float]
    off_map: float
    warnings: tuple[int, int]
    entrances: tuple[tuple[str, ...], tuple[str, ...]]

    def line(self) -> str:
        """One line for a terminal."""
        ent = ""
        if self.entrances[0] or self.entrances[1]:
            ent = f"; enters {'/'.join(self.entrances[0]) or '-'} -> {'/'.join(self.entrances[1]) or '-'}"
        return (f"{self.dancer}: top speed {self.top_speed[0]:.2f} -> {self.top_speed[1]:.2f} m/s, travels "
                f"{self.travelled[0]:.1f} -> {self.travelled[1]:.1f} m, marks {self.off_map:.2f} m from the scaled "
                f"original on average, warnings {self.warnings[0]} -> {self.warnings[1]}{ent}")

    def to_json(self) -> dict:
        """The summary as a JSON object (pairs are [before, after])."""
        return {"dancer": self.dancer, "top_speed": [round(v, 3) for v in self.top_speed],
                "travelled": [round(v, 2) for v in self.travelled], "off_map": round(self.off_map, 3),
                "warnings": list(self.warnings), "entrances": [list(e) for e in self.entrances]}


@dataclass
class RefitReport:
    """What :func:`refit` did and what it could not keep.

    ``min_separation``: the show's own minimum distance (m) between two dancers on stage at a measure end;
    ``too_close``: (measure, dancer, dancer, metres) where the new plan goes under it; ``new_warnings``:
    warnings with none of the same kind for the same dancer in the same measure in the original;
    ``wings``: (segment, old wing, new wing) remapped entrances; ``blocked``: sentences about marks or paths in
    an obstacle; ``formations``: one :class:`FormationFit` each; ``dancers``: the per-dancer summary;
    ``unplanned``: why the re-fitted show could not be planned at all ("" when it was; the show then has no
    plan and no separations, warnings or summary are measured).
    """

    venue: Venue
    old_size: tuple[float, float]
    min_separation: float
    formations: list[FormationFit] = field(default_factory=list)
    wings: list[tuple[str, str, str]] = field(default_factory=list)
    too_close: list[tuple[int, str, str, float]] = field(default_factory=list)
    new_warnings: list[Warning] = field(default_factory=list)
    blocked: list[str] = field(default_factory=list)
    dancers: list[DancerSummary] = field(default_factory=list)
    unplanned: str = ""

    @property
    def kept(self) -> bool:
        """Whether everything was kept: every formation fits at the spacing, no measure end under the
        show's minimum, no new warning, nothing in an obstacle."""
        return (all(f.fits for f in self.formations) and not self.too_close and not self.new_warnings
                and not self.blocked and not self.unplanned)

    def lines(self) -> list[str]:
        """The report as lines for a terminal."""
        st = self.venue.stage
        out = [f"refit from {self.old_size[0]:g} m x {self.old_size[1]:g} m to {self.venue.describe()}",
               f"the show's own minimum separation at a measure end: {self.min_separation:.2f} m"]
        for f in self.formations:
            flag = "" if f.fits else "NOT KEPT: "
            out.append(f"  {flag}formation {f.name!r}: scaled {f.scale:.2f}, moved {f.moved:.2f} m, closest marks "
                       f"{f.was:.2f} -> {f.spacing:.2f} m" + (f" ({f.note})" if f.note else ""))
        for seg, old, new in self.wings:
            out.append(f"  entrance of segment {seg!r}: wing {old} -> {new} (the nearest on the new stage)")
        if self.unplanned:
            return out + [f"NOT KEPT: the re-fitted show cannot be planned: {self.unplanned}"]
        if self.too_close:
            out.append(f"NOT KEPT: {len(self.too_close)} measure end(s) under the show's minimum separation:")
            out += [f"  measure {m}: {a} and {b} {d:.2f} m apart" for m, a, b, d in self.too_close]
        else:
            out.append(f"minimum separation kept at every measure end (>= {self.min_separation:.2f} m)")
        if self.new_warnings:
            out.append(f"NOT KEPT: {len(self.new_warnings)} warning(s) the original did not have:")
            out += [f"  {w.kind}: {w.message}" for w in self.new_warnings]
        else:
            out.append("no feasibility warning the original did not have")
        out += [f"NOT KEPT: {b}" for b in self.blocked]
        out.append(f"per dancer (original -> {st.width:g} x {st.depth:g} m):")
        out += [f"  {d.line()}" for d in self.dancers]
        return out

    def to_json(self) -> dict:
        """The report as one JSON object."""
        st = self.venue.stage
        return {"stage": {"width": st.width, "depth": st.depth, "wings": [w.name for w in st.wings],
                          "obstacles": [o.name for o in self.venue.obstacles]},
                "old_stage": list(self.old_size), "min_separation": round(self.min_separation, 3),
                "kept": self.kept,
                "formations": [dataclasses.asdict(f) for f in self.formations],
                "wings": [{"segment": s, "old": o, "new": n} for s, o, n in self.wings],
                "too_close": [{"measure": m, "dancers": [a, b], "distance": round(d, 3)} for m, a, b, d in self.too_close],
                "new_warnings": [w.to_json() for w in self.new_warnings], "blocked": list(self.blocked),
                "dancers": [d.to_json() for d in self.dancers], "unplanned": self.unplanned or None}


# -- geometry ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Affine:
    """p -> offset + scale * p, per axis (metres)."""

    scale: tuple[float, float]
    offset: tuple[float, float] = (0.0, 0.0)

    def __call__(self, p: Sequence[float] | np.ndarray) -> tuple[float, float]:
        """The image of point ``p`` (x, y metres)."""
        return (self.offset[0] + self.scale[0] * float(p[0]), self.offset[1] + self.scale[1] * float(p[1]))

    @property
    def k(self) -> float:
        """The length scale (for uniform maps)."""
        return self.scale[0]


def _shape(sh: Shape, t: _Affine) -> Shape:
    """``sh`` under a uniform map ``t`` (angles kept, lengths scaled)."""
    k = t.k
    return dataclasses.replace(sh, points=tuple(t(p) for p in sh.points), centre=t(sh.centre), radius=sh.radius * k,
                               arm=sh.arm * k, width=sh.width * k, depth=sh.depth * k)


def _facing(f: Facing, t: _Affine) -> Facing:
    """A facing under the map: a point faced towards moves with the stage, bearings and rules stay."""
    return {"towards": list(t(f["towards"]))} if isinstance(f, dict) and "towards" in f else f


def _formation(f: Formation, t: _Affine) -> Formation:
    """``f`` under a uniform map ``t``: its shape, spacing, density, mirror line and facing point."""
    k = t.k
    return dataclasses.replace(
        f, shape=_shape(f.shape, t), spacing=None if f.spacing is None else f.spacing * k,
        density=None if f.density is None else f.density / (k * k),
        mirror=None if f.mirror is None else (t(f.mirror[0]), t(f.mirror[1])), facing=_facing(f.facing, t))


def _closest(pts: np.ndarray) -> float:
    """The smallest distance (m) between two of the points (inf for fewer than two)."""
    if len(pts) < 2:
        return float("inf")
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    d[np.diag_indices(len(pts))] = np.inf
    return float(d.min())


def _measure_end_separation(plan: Plan) -> list[tuple[int, str, str, float]]:
    """Per measure end (1-based measure, 0 = the downbeat of measure 1 left out): the closest pair on stage."""
    out: list[tuple[int, str, str, float]] = []
    for m in range(1, len(plan.measure_frame)):
        f = int(plan.measure_frame[m])
        on = np.flatnonzero(plan.onstage[f])
        if len(on) < 2:
            continue
        p = plan.positions[f, on]
        d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
        d[np.diag_indices(len(on))] = np.inf
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        out.append((m, plan.dancers[on[i]], plan.dancers[on[j]], float(d[i, j])))
    return out


# -- which formations the show uses, for how many dancers ----------------------------------------------------


def _formation_counts(show: Show, plan: Plan) -> dict[str, set[int]]:
    """Formation name -> the dancer counts it is laid out for (from who each segment drives at its end)."""
    members: dict[str, set[str]] = {}
    for g in show.all_groups():
        members[g.id] = _all_members(g)
    for d in show.dancers:
        members.setdefault(d.id, {d.id})
    out: dict[str, set[int]] = {}
    for i, s in enumerate(show.segments):
        if s.type not in ("fixed", "boundary"):
            continue
        # a sample just inside its last measure: the end sample is the next segment's first too
        f = max(int(plan.measure_frame[min(s.last, len(plan.measure_frame) - 1)]) - 1,
                int(plan.measure_frame[s.first - 1]))
        driven = {plan.dancers[c] for c in np.flatnonzero(plan.segment[f] == i)}
        exits: set[str] = set()
        for e in s.exits:
            exits |= members.get(e, set())
        driven -= exits
        parts = [(None, s.formation)] if s.type == "fixed" else list(s.to)
        covered: set[str] = set()
        for part, name in parts:
            if name is None:
                continue
            who = driven - covered if part is None else (driven & members.get(part, set())) - covered
            covered |= who
            if who:
                out.setdefault(name, set()).add(len(who))
    return out


def _original_marks(show: Show, plan: Plan, radius: float) -> dict[int, dict[str, int]]:
    """Segment index -> dancer -> the mark number (1-based) the original plan gave them, for every boundary
    segment into one whole-group formation: pinned in the refit, so nobody swaps places with a neighbour
    because the stage got smaller (mark ``j`` of a uniformly scaled formation is the old mark ``j``)."""
    formations = {f.name: f for f in show.formations}
    out: dict[int, dict[str, int]] = {}
    for i, s in enumerate(show.segments):
        if s.type != "boundary" or len(s.to) != 1 or s.to[0][0] is not None or s.to[0][1] not in formations:
            continue
        f_end = int(plan.measure_frame[min(s.last, len(plan.measure_frame) - 1)])
        f_in = max(f_end - 1, int(plan.measure_frame[s.first - 1]))
        cols = np.flatnonzero(plan.segment[f_in] == i)
        exits: set[str] = set()
        for e in s.exits:
            exits |= next((_all_members(g) for g in show.all_groups() if g.id == e), {e})
        cols = np.array([c for c in cols if plan.dancers[c] not in exits], dtype=int)
        if len(cols) == 0:
            continue
        try:
            marks = layout(formations[s.to[0][1]], len(cols), radius).positions
        except StageError:
            continue
        d = np.hypot(*(plan.positions[f_end, cols][:, None, :] - marks[None, :, :]).transpose(2, 0, 1))
        j = d.argmin(axis=1)
        if len(set(j.tolist())) != len(cols) or d.min(axis=1).max() > 0.05:
            continue  # the plan did not end on the marks (a pin to a point, a steering detour): leave it
        out[i] = {plan.dancers[c]: int(m) + 1 for c, m in zip(cols, j, strict=True)}
    return out


def _all_members(g: Group) -> set[str]:
    """Every dancer of group ``g``, its subgroups' included."""
    out = set(g.members)
    for s in g.subgroups:
        out |= _all_members(s)
    return out


# -- placing one formation -------------------------------------------------------------------------------


def _fit_formation(f: Formation, counts: set[int], stage_map: _Affine, s: float, min_sep: float, venue: Venue,
                   radius: float) -> tuple[Formation, FormationFit]:
    """Formation ``f`` scaled and placed on the new stage for every dancer count in ``counts``, and the fit."""
    marks = [layout(f, c, radius).positions for c in sorted(counts)]
    allpts = np.vstack(marks)
    was = min(_closest(m) for m in marks)
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    c0 = (lo + hi) / 2
    c1 = np.array(stage_map(c0))
    # spacing first: never closer than the show's own minimum; proportions second: the stage's ratio
    k_min = min(1.0, min_sep / was) if np.isfinite(was) and was > 0 else s
    k = max(s, k_min)
    st = venue.stage
    box_lo = np.array([-st.width / 2 + radius, radius])
    box_hi = np.array([st.width / 2 - radius, st.depth - radius])
    room = box_hi - box_lo
    half = (hi - lo) / 2
    note = ""
    for _ in range(60):
        place = _place(allpts - c0, k, c1, box_lo, box_hi, venue, radius)
        if place is not None:
            break
        k *= 0.97  # it does not fit anywhere at this size: shrink it, proportions kept
    else:
        place = np.clip(c1, box_lo, box_hi)
        note = "no place on this stage is clear of the obstacles"
    if np.any(2 * half * k > room + 1e-9):
        note = note or "too large for the stage"
    t = _Affine((k, k), (float(place[0] - k * c0[0]), float(place[1] - k * c0[1])))
    spacing = was * k
    fits = spacing >= min_sep - 1e-6 and not note.startswith("no place")
    if spacing < min_sep - 1e-6:
        need = 2 * half * k_min + 2 * radius
        note = (f"needs {need[0]:.1f} m x {need[1]:.1f} m at {min_sep:.2f} m spacing; shrunk to "
                f"{spacing:.2f} m" + (f"; {note}" if note else ""))
    moved = float(np.hypot(*(place - c1)))
    return _formation(f, t), FormationFit(f.name, round(k, 4), round(moved, 3), round(spacing, 3), round(was, 3),
                                          fits, note)


def _fitted_formations(show: Show, plan: Plan, stage_map: _Affine, s: float, min_sep: float, venue: Venue,
                       radius: float) -> tuple[list[Formation], list[FormationFit]]:
    """The show's formations on the new stage (scaled by ``s`` at most, never under ``min_sep`` metres apart)
    and how each on the timeline of ``plan`` was fitted; the ones it does not use are kept as they are."""
    counts = _formation_counts(show, plan)
    formations, fits = [], []
    for f in show.formations:
        if f.name not in counts:  # not on the timeline: nothing to fit it to
            formations.append(f)
            continue
        nf, fit = _fit_formation(f, counts[f.name], stage_map, s, min_sep, venue, radius)
        formations.append(nf)
        fits.append(fit)
    return formations, fits


def _place(rel: np.ndarray, k: float, want: np.ndarray, box_lo: np.ndarray, box_hi: np.ndarray, venue: Venue,
           radius: float) -> np.ndarray | None:
    """The centre nearest ``want`` at which the marks ``rel`` (relative to the centre) scaled by ``k`` are all
    on the stage and clear of the obstacles; None when there is none within reach."""
    pts = rel * k
    lo_c, hi_c = box_lo - pts.min(axis=0), box_hi - pts.max(axis=0)
    if np.any(lo_c > hi_c + 1e-9):
        return None
    first = np.clip(want, lo_c, hi_c)
    if not venue.obstacles or not venue.blocked(pts + first, radius).any():
        return first
    r = np.arange(-_SEARCH_REACH, _SEARCH_REACH + 1e-9, _SEARCH_STEP)
    gx, gy = np.meshgrid(r, r, indexing="ij")
    cand = np.clip(first + np.stack([gx.ravel(), gy.ravel()], axis=1), lo_c, hi_c)
    cand = cand[np.argsort(np.hypot(*(cand - want).T), kind="stable")]
    blocked = venue.blocked(cand[:, None, :] + pts[None, :, :], radius).any(axis=1)
    free = np.flatnonzero(~blocked)
    return cand[free[0]] if len(free) else None


# -- segments -----------------------------------------------------------------------------------------------


def _nearest_wing(p: tuple[float, float], venue: Venue) -> str:
    ws = venue.stage.wings
    if not ws:
        raise StageError("the new venue has no wings, and the show's dancers enter and leave through them")
    return min(ws, key=lambda w: (w.x - p[0]) ** 2 + (w.y - p[1]) ** 2).name


def _clamp(p: tuple[float, float], margin: tuple[float, float], venue: Venue) -> tuple[float, float]:
    st = venue.stage
    mx = min(margin[0], st.width / 2)
    my = min(margin[1], st.depth / 2)
    return (float(np.clip(p[0], -st.width / 2 + mx, st.width / 2 - mx)), float(np.clip(p[1], my, st.depth - my)))


def _segment(sg: Segment, stage_map: _Affine, old_wings: dict[str, Wing], venue: Venue,
             spread: tuple[float, float], wings: list[tuple[str, str, str]], marks: dict[str, int]) -> Segment:
    """``sg`` on the new stage: pins (``marks`` when it has none), its named wing, sketched path (kept
    ``spread`` metres off the edges), rule points and facing point mapped; a remapped wing is added to
    ``wings``."""
    kw: dict[str, Any] = {}
    if sg.type == "boundary":
        pins = {d: (stage_map(v) if isinstance(v, tuple) else v) for d, v in sg.pins.items()}
        if not pins:  # the choreographer's own pins decide; otherwise everyone keeps their old mark
            pins = dict(marks)
        kw["pins"] = pins
        if sg.wing != "nearest" and sg.wing in old_wings:
            w = old_wings[sg.wing]
            new = _nearest_wing(stage_map((w.x, w.y)), venue)
            if new != sg.wing or new not in {x.name for x in venue.stage.wings}:
                wings.append((sg.id, sg.wing, new))
            kw["wing"] = new
    if sg.type == "sketch":
        kw["path"] = tuple(_clamp(stage_map(p), spread, venue) for p in sg.path)
    if sg.type == "procedural":
        kw["rules"] = tuple(dataclasses.replace(
            r, point=_clamp(stage_map(r.point), (0.0, 0.0), venue),
            axis=None if r.axis is None else (stage_map(r.axis[0]), stage_map(r.axis[1]))) for r in sg.rules)
    if isinstance(sg.facing, dict):
        kw["facing"] = _facing(sg.facing, stage_map)
    return dataclasses.replace(sg, **kw) if kw else sg


def _group_spread(show: Show, plan: Plan, sg: Segment, s: float, radius: float) -> tuple[float, float]:
    """Half the width and depth (m) of the group at the start of ``sg`` in the original plan, scaled by ``s``,
    plus a body: how far a path's points must stay from the edges."""
    f = int(plan.measure_frame[sg.first - 1])
    col = {d: i for i, d in enumerate(plan.dancers)}
    members: set[str] = set()
    for g in show.all_groups():
        if g.id == sg.group:
            members = _all_members(g)
    members = members or {sg.group}
    idx = [col[d] for d in members if d in col]
    p = plan.positions[f, idx]
    half = (p.max(axis=0) - p.min(axis=0)) / 2 * s if len(idx) else np.zeros(2)
    return float(half[0] + radius), float(half[1] + radius)


# -- the refit -----------------------------------------------------------------------------------------------


def refit(show: Show, venue: Venue, fps: float = 30.0, limits: Limits | None = None,
          progress: Callable[[int, int], None] | None = None) -> tuple[Show, RefitReport]:
    """``show`` re-fitted to ``venue``, and what could not be kept (see the module doc).

    ``fps``: plan samples a second (both plans); ``limits``: the feasibility limits (metres, m/s);
    ``progress(done, total)`` is called around the two plans.  StageError when the re-fitted show cannot be
    planned (the message names the segment).
    """
    limits = limits or Limits()
    total = 2
    if progress:
        progress(0, total)
    before = evaluate(show, fps=fps, limits=limits)
    if progress:
        progress(1, total)
    old = show.stage
    sx, sy = venue.stage.width / old.width, venue.stage.depth / old.depth
    stage_map = _Affine((sx, sy))
    s = min(sx, sy)  # a formation keeps its proportions: one scale, the tighter of the two
    min_sep = min((d for *_, d in _measure_end_separation(before)), default=float("inf"))
    radius = float(before.radius.max()) if len(before.radius) else limits.radius
    formations, fits = _fitted_formations(show, before, stage_map, s, min_sep, venue, radius)
    old_wings = {w.name: w for w in old.wings}
    wings: list[tuple[str, str, str]] = []
    keep = _original_marks(show, before, radius)
    segments = [_segment(sg, stage_map, old_wings, venue, _group_spread(show, before, sg, s, radius), wings,
                         keep.get(i, {})) for i, sg in enumerate(show.segments)]
    stage = dataclasses.replace(venue.stage, wings=list(venue.stage.wings))
    out = dataclasses.replace(show, stage=stage, formations=formations, segments=segments, plan=None)
    report = RefitReport(venue, (old.width, old.depth), min_sep, fits, wings)
    try:
        after = evaluate(out, fps=fps, limits=limits)
    except StageError as exc:  # e.g. more marks than the stage has room for: said, with what did fit
        report.unplanned = str(exc)
        return out, report
    finally:
        if progress:
            progress(2, total)
    out = dataclasses.replace(out, plan=stored_plan(after))
    report.too_close = [x for x in _measure_end_separation(after) if x[3] < min_sep - SEPARATION_SLACK]
    seen = {(w.kind, w.dancer, w.measure) for w in before.warnings}
    report.new_warnings = [w for w in after.warnings if (w.kind, w.dancer, w.measure) not in seen]
    report.blocked = _obstacle_hits(after, venue, radius)
    report.dancers = _summaries(before, after, stage_map, show, out)
    return out, report


def _obstacle_hits(plan: Plan, venue: Venue, radius: float) -> list[str]:
    """One sentence per dancer and obstacle their planned path enters (first measure)."""
    out: list[str] = []
    if not venue.obstacles:
        return out
    measure = np.clip(np.searchsorted(plan.times[plan.measure_frame], plan.times, side="left"), 1, None)
    for o in venue.obstacles:
        hit = o.contains(plan.positions, radius * 0.5) & plan.onstage
        for i in np.flatnonzero(hit.any(axis=0)):
            f = int(np.argmax(hit[:, i]))
            out.append(f"{plan.dancers[i]} comes within half a body of {o.name!r} in measure {int(measure[f])}")
    return out


def _entrances(plan: Plan, wings: list[Wing]) -> list[tuple[str, ...]]:
    """Per dancer, the wings they enter the stage from, in order ("?" for an entrance from nowhere known)."""
    out = []
    for i in range(len(plan.dancers)):
        on = plan.onstage[:, i]
        ins = np.flatnonzero(on[1:] & ~on[:-1])
        names = []
        for f in ins:
            p = plan.positions[f, i]
            inside = [w.name for w in wings if in_wings(p[None], [w])[0]]
            names.append(inside[0] if inside else "?")
        out.append(tuple(names))
    return out


def _summaries(before: Plan, after: Plan, stage_map: _Affine, old_show: Show, new_show: Show) -> list[DancerSummary]:
    def speeds(p: Plan) -> tuple[np.ndarray, np.ndarray]:
        step = np.hypot(*np.diff(p.positions, axis=0).transpose(2, 0, 1))
        dt = np.maximum(np.diff(p.times), 1e-4)[:, None]
        seen = p.onstage[1:] | p.onstage[:-1]
        return np.where(seen, step / dt, 0.0).max(axis=0, initial=0.0), np.where(seen, step, 0.0).sum(axis=0)

    (v0, d0), (v1, d1) = speeds(before), speeds(after)
    mf0, mf1 = before.measure_frame, after.measure_frame
    p0 = before.positions[mf0]
    mapped = np.stack([stage_map.offset[0] + stage_map.scale[0] * p0[..., 0],
                       stage_map.offset[1] + stage_map.scale[1] * p0[..., 1]], axis=-1)
    off = np.hypot(*(after.positions[mf1] - mapped).transpose(2, 0, 1))
    on = before.onstage[mf0] & after.onstage[mf1]
    e0, e1 = _entrances(before, old_show.stage.wings), _entrances(after, new_show.stage.wings)
    out = []
    for i, d in enumerate(before.dancers):
        w0 = sum(w.dancer == d for w in before.warnings)
        w1 = sum(w.dancer == d for w in after.warnings)
        mean_off = float(off[on[:, i], i].mean()) if on[:, i].any() else 0.0
        out.append(DancerSummary(d, (float(v0[i]), float(v1[i])), (float(d0[i]), float(d1[i])), mean_off, (w0, w1),
                                 (e0[i], e1[i])))
    return out


__all__ = ["DancerSummary", "FormationFit", "RefitReport", "refit"]
