"""Timeline evaluation: the show's motion segments over measures become the plan.

The plan is, per dancer, x, y (metres) and facing (degrees, bearing convention of
:mod:`rehearse.stage`) at a fixed rate and at every measure end.  It is derived:
:func:`evaluate` rebuilds it from the formations and segments at any time.

Rules of the timeline
---------------------
* A segment covers its group's dancers from the downbeat of its first measure to
  the end of its last.  A subgroup's (or a single dancer's) segment overrides its
  parent's for its members in the measures they overlap; two segments claiming
  one dancer in one measure otherwise is an error naming both.
* Segments run in time order and start from where their dancers are.  Between
  segments dancers hold their last position; before their first segment they
  stand where it starts (a preset) -- except a first *transition*, which brings
  them on from a wing.  A dancer never placed waits in the first wing.
* ``fixed``: marks of the formation, given to the dancers by the minimal-total
  matching from where they stand (so a repeated formation keeps everyone's mark).
  ``boundary``: matching (three modes, pins, sub-formations, entrances and exits
  through wings), then collision-free paths that arrive on the last measure's end.
  ``sketch``: the group's current formation follows the sketched path.
  ``procedural``: steering rules, or a cross-over.
* Transitions and procedural rules steer around every dancer already planned over
  their span; when that still leaves collisions (someone standing preset whose first
  segment comes later), a second pass steers around the first pass's whole plan.
* Speed limits: the configured one, a segment's ``speed_limit``, and a step's
  ``constraints.max_speed`` on the step timeline (the lowest applies).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ..motion.rotations import wrap_deg
from ..show.plan import StoredPlan
from .avoidance import Steering, steer
from .document import Segment, check_span
from .errors import StageError
from .feasibility import Limits, Warning, check, in_wings, on_stage
from .formations import Formation, Marks, layout, vector_to_bearing
from .matching import Assignment, distance_matrix, match
from .rules import simulate
from .trajectories import fixed_facing, group_along_path, interpolate_facing, travel_facing

if TYPE_CHECKING:
    from ..music.timeline import TempoMap
    from ..show.document import Group, Show

_TYPE_ORDER = {"fixed": 0, "sketch": 1, "procedural": 2, "boundary": 3}  # transitions steer around the rest


@dataclass
class Plan:
    """A derived plan: samples at ``times`` (F,) seconds for ``dancers`` (n).

    ``positions`` (F, n, 2) metres, ``facing`` (F, n) degrees; ``measure_frame[m]`` is the
    sample at the end of measure ``m`` (0 = the downbeat of measure 1); ``grid_frame``
    are the samples of the fixed ``fps`` grid; ``segment`` (F, n) the index of the segment
    driving each dancer (-1: holding).
    """

    dancers: list[str]
    times: np.ndarray
    positions: np.ndarray
    facing: np.ndarray
    measure_frame: np.ndarray
    grid_frame: np.ndarray
    fps: float
    segment: np.ndarray
    onstage: np.ndarray
    radius: np.ndarray
    warnings: list[Warning] = field(default_factory=list)

    def at_measure_end(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 2) and facing (n,) at the end of measure ``m`` (0 = start of measure 1)."""
        f = self.measure_frame[m]
        return self.positions[f], self.facing[f]

    def at(self, seconds: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Positions (T, n, 2) m and facing (T, n) deg at any times (T,) s, linearly interpolated.

        Facing is interpolated the short way round; times outside the plan hold its ends.
        """
        return sample(self.times, self.positions, self.facing, seconds)


def sample(times: np.ndarray, positions: np.ndarray, facing: np.ndarray,
           seconds: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate samples (F,), (F, n, 2), (F, n) at ``seconds`` (T,): positions (T, n, 2), facing (T, n)."""
    t = np.atleast_1d(np.asarray(seconds, dtype=float))
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2) if len(times) > 1 else np.zeros(
        len(t), dtype=int)
    if len(times) < 2:
        return np.repeat(positions[:1], len(t), axis=0), np.repeat(facing[:1], len(t), axis=0)
    span = np.maximum(times[i + 1] - times[i], 1e-12)
    u = np.clip((t - times[i]) / span, 0.0, 1.0)[:, None]
    pos = positions[i] + (positions[i + 1] - positions[i]) * u[..., None]
    fac = wrap_deg(facing[i] + wrap_deg(facing[i + 1] - facing[i]) * u)
    return pos, fac


def plan_from_json(d: dict) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """The fixed-rate samples of a plan's JSON (as :func:`plan_json` with ``stored=True`` writes it): dancers,
    times (F,) s, positions (F, n, 2), facing (F, n).

    For plan JSON outside a show; a show's plan is typed (``show.plan.samples()``,
    :class:`~rehearse.show.plan.StoredPlan`).
    """
    if not isinstance(d, dict) or "frames" not in d or "fps" not in d:
        raise StageError("plan: no fixed-rate samples stored; run `rehearse plan SHOW.json --write` first")
    ids = list(d["dancers"])
    arr = np.array([d["frames"][k] for k in ids], dtype=float).reshape(len(ids), -1, 3)  # (n, F, 3)
    times = float(d.get("t0_s", 0.0)) + np.arange(arr.shape[1]) / float(d["fps"])
    return ids, times, arr[:, :, :2].transpose(1, 0, 2), arr[:, :, 2].T


@dataclass(frozen=True)
class _Group:
    members: tuple[str, ...]
    ancestors: frozenset[str]
    depth: int


def _group_table(show: Show) -> dict[str, _Group]:
    order = {d.id: i for i, d in enumerate(show.dancers)}
    table: dict[str, _Group] = {}

    def members_of(g: Group) -> set[str]:
        """Every dancer of a group, its subgroups' included."""
        out = set(g.members)
        for s in g.subgroups:
            out |= members_of(s)
        return out

    def walk(g: Group, ancestors: frozenset[str], depth: int) -> None:
        """Record a group with its ancestors and depth, then its subgroups."""
        ms = tuple(sorted(members_of(g), key=lambda d: order.get(d, 1 << 30)))
        table[g.id] = _Group(ms, ancestors, depth)
        for s in g.subgroups:
            walk(s, ancestors | {g.id}, depth + 1)

    for g in show.groups:
        walk(g, frozenset(), 0)
    for d in show.dancers:  # a single dancer is the deepest group of all
        if d.id not in table:
            table[d.id] = _Group((d.id,), frozenset(k for k, g in table.items() if d.id in g.members), 1 << 20)
    return table


def _time_grid(tm: TempoMap, fps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample times: the fps grid merged with every measure boundary; their indices."""
    M = tm.measure_count
    tb = np.asarray(tm.measure_start_s(np.arange(1, M + 2)), dtype=float)
    count = int(np.floor((tb[-1] - tb[0]) * fps + 1e-9)) + 1
    grid = tb[0] + np.arange(count) / fps
    times = np.unique(np.concatenate([grid, tb]))
    # Merge samples closer than a microsecond, keeping the measure boundary itself.
    keep = np.concatenate([[True], np.diff(times) > 1e-6])
    times = times[keep]
    mf = np.searchsorted(times, tb - 1e-6)
    times[mf] = tb
    gf = np.searchsorted(times, grid - 1e-6)
    return times, mf, gf


def evaluate(show: Show, fps: float = 30.0, limits: Limits | None = None, steering: Steering | None = None) -> Plan:
    """Build the plan of ``show`` (a :class:`rehearse.show.document.Show`) at ``fps`` samples per second.

    Every formation and motion segment of the show is evaluated over the song's measures; the
    :class:`Plan` holds positions in metres, facing in degrees at times in seconds, and the
    feasibility warnings (speed, collision, near miss, off stage) against ``limits`` (metres, m/s).
    ``steering`` tunes collision avoidance in transitions.  The show is not changed: store the
    result with ``show.plan = stored_plan(plan)``.  StageError for a bad segment.
    """
    limits = limits or Limits()
    steering = steering or Steering()
    if not fps > 0:
        raise StageError(f"fps must be positive, got {fps}")
    tm = show.music.tempo_map
    M = tm.measure_count
    dancers = [d.id for d in show.dancers]
    col = {d: i for i, d in enumerate(dancers)}
    formations = {f.name: f for f in show.formations}
    groups = _group_table(show)
    segments = _checked_segments(show, groups, M)
    times, mf, gf = _time_grid(tm, fps)
    frame_measure = np.clip(np.searchsorted(times[mf], times, side="left"), 1, M)
    radius = _radii(show, limits)
    owner = _ownership(segments, groups, col, M, len(dancers))
    order = sorted(segments, key=lambda s: (s.first, groups[s.group].depth, _TYPE_ORDER[s.type], s.index))
    seg_limit = np.array([s.speed_limit or limits.speed_limit for s in segments] + [limits.speed_limit])

    def one_pass(prior: np.ndarray | None) -> tuple[_Context, list[Warning], np.ndarray]:
        ctx = _Context(show, times, mf, radius, steering, formations, groups, col, prior)
        for s in order:
            ctx.run(s, owner)
        ctx.fill()
        speed_limit = seg_limit[ctx.segment]  # -1 (holding) picks the default at the end
        _step_limits(show, groups, col, frame_measure, speed_limit)
        warnings = check(dancers, times, ctx.pos, frame_measure, show.stage.width, show.stage.depth,
                         list(show.stage.wings), radius, speed_limit, limits)
        return ctx, warnings, speed_limit

    ctx, warnings, _ = one_pass(None)
    hits = sum(w.kind == "collision" for w in warnings)
    if hits:
        # Segments run in time order, so a transition cannot see dancers whose first segment
        # comes later (standing preset).  A second pass steers around the first pass's plan.
        ctx2, warnings2, _ = one_pass(ctx.pos)
        if sum(w.kind == "collision" for w in warnings2) < hits:
            ctx, warnings = ctx2, warnings2
    onstage = on_stage(ctx.pos, show.stage.width, show.stage.depth)
    return Plan(dancers, times, ctx.pos, ctx.fac, mf, gf, float(fps), ctx.segment, onstage, radius, warnings)


def _checked_segments(show: Show, groups: dict[str, _Group], measure_count: int) -> list[Segment]:
    """The show's segments, each numbered by its place (for messages), within the song and of a known group."""
    segments = [s if s.index == i else replace(s, index=i) for i, s in enumerate(show.segments)]
    for s in segments:
        check_span(s, measure_count)
    for s in segments:
        if s.group not in groups:
            raise StageError(f"{s.label}: unknown group {s.group!r}")
    return segments


def _radii(show: Show, limits: Limits) -> np.ndarray:
    """Body radius (n,) m of every dancer: its ``radius_m`` attribute, else the configured one."""
    return np.array([float(d.attributes.get("radius_m", limits.radius)) if isinstance(d.attributes, dict)
                     else limits.radius for d in show.dancers])


def _step_limits(show: Show, groups: dict[str, _Group], col: dict[str, int], frame_measure: np.ndarray,
                 speed_limit: np.ndarray) -> None:
    """Lower the speed limit where a step on the timeline says how fast it can travel.

    A step entry's ``constraints.max_speed`` (m/s) applies to its group's dancers over
    its measures (``start_measure`` for ``measures``); unknown groups are the show
    document's business, not the plan's, and are skipped.
    """
    for st in show.steps:
        lim = st.constraints.get("max_speed")
        if not isinstance(lim, (int, float)) or isinstance(lim, bool) or lim <= 0 or st.group not in groups:
            continue
        a, b = st.start_measure, st.last_measure
        idx = np.array([col[d] for d in groups[st.group].members if d in col], dtype=int)
        rows = (frame_measure >= a) & (frame_measure <= b)
        block = speed_limit[np.ix_(rows, idx)]
        speed_limit[np.ix_(rows, idx)] = np.minimum(block, float(lim))


def _ownership(segments: list[Segment], groups: dict[str, _Group], col: dict[str, int], M: int, n: int) -> np.ndarray:
    """owner[m-1, i]: the segment driving dancer i in measure m (-1 none); overlap errors name both."""
    owner = np.full((M, n), -1, dtype=int)
    by_index = {s.index: s for s in segments}
    for s in sorted(segments, key=lambda s: (groups[s.group].depth, s.index)):
        idx = np.array([col[d] for d in groups[s.group].members if d in col], dtype=int)
        if len(idx) == 0:
            continue
        block = owner[s.first - 1:s.last, idx]
        taken = block >= 0
        if taken.any():
            mi, di = np.argwhere(taken)[0]
            other = by_index[int(block[mi, di])]
            if other.group not in groups[s.group].ancestors:
                dancer = next(d for d, c in col.items() if c == idx[di])
                raise StageError(f"{s.label}: dancer {dancer} is also in {other.label} at measure "
                                 f"{s.first + mi}; a dancer follows one segment at a time")
        owner[s.first - 1:s.last, idx] = s.index
    return owner


@dataclass(frozen=True)
class _Targets:
    """The marks of a transition: ``rows`` (dancer rows, one per mark, in mark order), ``marks`` (k, 2) m,
    ``facing`` (k,) deg, and ``allowed`` (k, k): which dancer may take which mark."""

    rows: list[int]
    marks: np.ndarray
    facing: np.ndarray
    allowed: np.ndarray


class _Context:
    """The plan under construction: composed samples and what each segment needs from them."""

    def __init__(self, show: Show, times: np.ndarray, mf: np.ndarray, radius: np.ndarray, steering: Steering,
                 formations: dict[str, Formation], groups: dict[str, _Group], col: dict[str, int],
                 prior: np.ndarray | None = None) -> None:
        self.show = show
        self.times, self.mf, self.radius, self.steering = times, mf, radius, steering
        self.formations, self.groups, self.col = formations, groups, col
        F, n = len(times), len(col)
        self.pos = np.full((F, n, 2), np.nan)
        self.fac = np.zeros((F, n))
        self.written = np.zeros((F, n), dtype=bool)
        self.segment = np.full((F, n), -1, dtype=int)
        st = show.stage
        self.bounds = (-st.width / 2, st.width / 2, 0.0, st.depth)
        self.wings = list(st.wings)
        self._marks: dict[tuple[str, int], Marks] = {}
        self.prior = prior  # a previous pass's positions (F, n, 2): where not-yet-planned dancers will be

    # -- reading the composed state -------------------------------------------------------

    def state(self, idx: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (k, 2) (NaN: never placed) and facing (k,) of dancers ``idx`` at sample ``f``."""
        w = self.written[: f + 1, idx][::-1]
        has = np.any(w, axis=0)
        last = f - np.argmax(w, axis=0)
        p = np.where(has[:, None], self.pos[last, idx], np.nan)
        return p, np.where(has, self.fac[last, idx], 0.0)

    def view(self, idx: np.ndarray, f0: int, f1: int) -> np.ndarray:
        """Positions (f1-f0+1, k, 2) of dancers ``idx`` over samples f0..f1, holding between segments."""
        w = self.written[: f1 + 1, idx]
        frames = np.arange(f1 + 1)[:, None]
        last = np.maximum.accumulate(np.where(w, frames, -1), axis=0)[f0:]
        p = self.pos[np.clip(last, 0, None), idx[None, :]]
        out = np.where((last >= 0)[..., None], p, np.nan)
        if self.prior is not None:
            # Not planned yet in this pass: where the previous pass put them (e.g. a preset).
            out = np.where((last >= 0)[..., None], out, self.prior[f0:f1 + 1, idx])
        return out

    # -- running segments -----------------------------------------------------------------

    def run(self, s: Segment, owner: np.ndarray) -> None:
        """Evaluate one segment from the current state and write the samples it owns."""
        members = [d for d in self.groups[s.group].members if d in self.col]
        idx = np.array([self.col[d] for d in members], dtype=int)
        own = owner[s.first - 1:s.last][:, idx] == s.index  # (measures, k)
        live = own.any(axis=0)
        idx, members = idx[live], [m for m, ok in zip(members, live, strict=True) if ok]
        own = own[:, live]
        if len(idx) == 0:
            return
        f0, f1 = int(self.mf[s.first - 1]), int(self.mf[s.last])
        t = self.times[f0:f1 + 1]
        p0, a0 = self.state(idx, f0)
        where = f"{s.label}: "
        if s.type == "fixed":
            pos, fac = self._fixed(s, members, p0, len(t), where)
        elif s.type == "boundary":
            pos, fac = self._boundary(s, idx, members, p0, a0, t, f0, f1, where)
        elif s.type == "sketch":
            self._need_positions(p0, members, s)
            pos, fac = group_along_path(p0, a0, np.asarray(s.path), t, s.orient, s.spline, s.facing, where)
            self._inside(pos, members, s, t)
        else:
            self._need_positions(p0, members, s)
            others = np.setdiff1d(np.arange(len(self.col)), idx)
            pos, fac = simulate(p0, a0, t, list(s.rules), self.radius[idx], self.bounds, s.seed, s.max_speed,
                                where=where, obstacles=self.view(others, f0, f1) if len(others) else None,
                                obstacle_radius=self.radius[others] if len(others) else 0.35)
        # Write only the samples of the measures this segment owns for each dancer.
        mask = np.zeros((len(t), len(idx)), dtype=bool)
        for k in range(own.shape[0]):
            a, b = int(self.mf[s.first - 1 + k]) - f0, int(self.mf[s.first + k]) - f0
            mask[a:b + 1] |= own[k][None, :]
        sl = self.pos[f0:f1 + 1, idx]
        self.pos[f0:f1 + 1, idx] = np.where(mask[..., None], pos, sl)
        self.fac[f0:f1 + 1, idx] = np.where(mask, fac, self.fac[f0:f1 + 1, idx])
        self.written[f0:f1 + 1, idx] |= mask
        self.segment[f0:f1 + 1, idx] = np.where(mask, s.index, self.segment[f0:f1 + 1, idx])

    def _formation(self, name: str, s: Segment) -> Formation:
        if name not in self.formations:
            known = ", ".join(sorted(self.formations)) or "none"
            raise StageError(f"{s.label}: unknown formation {name!r} (formations: {known})")
        return self.formations[name]

    def _layout(self, name: str, count: int, s: Segment, where: str) -> Marks:
        """Marks of a formation for ``count`` dancers; repeated formations are laid out once."""
        key = (name, count)
        if key not in self._marks:
            marks = layout(self._formation(name, s), count, float(self.radius.max()), where)
            off = ~on_stage(marks.positions, *self._wd())
            if off.any():
                j = int(np.argmax(off))
                x, y = marks.positions[j]
                raise StageError(f"{where}formation {name!r} puts mark {j + 1} of {count} off the stage at "
                                 f"measure {s.first} (x={x:.2f}, y={y:.2f} m)")
            self._marks[key] = marks
        return self._marks[key]

    def _need_positions(self, p0: np.ndarray, members: list[str], s: Segment) -> None:
        missing = [m for m, p in zip(members, p0, strict=True) if not np.isfinite(p).all()]
        if missing:
            raise StageError(f"{s.label}: {', '.join(missing)} not on stage yet at measure {s.first}; "
                             "start with a fixed formation or a transition")

    def _inside(self, pos: np.ndarray, members: list[str], s: Segment, t: np.ndarray) -> None:
        st = self.show.stage
        ok = on_stage(pos, st.width, st.depth)
        if not ok.all():
            f, i = np.argwhere(~ok)[0]
            m, _ = self.show.music.tempo_map.seconds_to_measure_beat(t[f])
            x, y = pos[f, i]
            raise StageError(f"{s.label}: the path takes {members[i]} off the stage at measure {int(m)} "
                             f"(x={x:.2f}, y={y:.2f} m)")

    def _fixed(self, s: Segment, members: list[str], p0: np.ndarray, F: int,
               where: str) -> tuple[np.ndarray, np.ndarray]:
        """Positions (F, k, 2) m and facing (F, k) deg of dancers standing on a formation's marks."""
        from scipy.optimize import linear_sum_assignment  # lazy: scipy.optimize costs ~0.5 s at import

        marks = self._layout(s.formation or "", len(members), s, where)
        placed = np.isfinite(p0).all(axis=1) & on_stage(np.nan_to_num(p0, nan=-1e6), *self._wd())
        goal = np.empty(len(members), dtype=int)
        free = list(range(len(members)))
        if placed.any():
            # Dancers already on stage keep the nearest marks (min total); the rest fill in by order.
            r, c = linear_sum_assignment(distance_matrix(p0[placed], marks.positions))
            goal[np.flatnonzero(placed)[r]] = c
            free = [j for j in range(len(members)) if j not in set(c.tolist())]
        for i, j in zip(np.flatnonzero(~placed), free, strict=True):
            goal[i] = j
        pos = np.repeat(marks.positions[goal][None], F, axis=0)
        fac = np.repeat(marks.facing[goal][None], F, axis=0)
        return pos, fac

    def _wd(self) -> tuple[float, float]:
        return self.show.stage.width, self.show.stage.depth

    def _expand(self, ids: tuple[str, ...], s: Segment, what: str) -> set[str]:
        out: set[str] = set()
        for e in ids:
            if e not in self.groups:
                raise StageError(f"{s.label}: unknown group or dancer {e!r} in {what}")
            out |= set(self.groups[e].members)
        return out

    def _wing_points(self, s: Segment) -> tuple[np.ndarray, list[str]]:
        if not self.wings:
            raise StageError(f"{s.label}: dancers enter or exit but the stage has no wings")
        if s.wing != "nearest":
            chosen = [w for w in self.wings if w.name == s.wing]
            if not chosen:
                names = ", ".join(w.name for w in self.wings)
                raise StageError(f"{s.label}: unknown wing {s.wing!r} (wings: {names})")
            return np.array([[chosen[0].x, chosen[0].y]]), [chosen[0].name]
        return np.array([[w.x, w.y] for w in self.wings]), [w.name for w in self.wings]

    def _slots(self, marks: np.ndarray, wpts: np.ndarray, wnames: list[str]) -> np.ndarray:
        """Places in the wings (k, 2) for dancers entering to (or leaving from) ``marks`` (k, 2).

        Every wing offers slots a body apart; a slot costs its distance to the dancer's
        mark plus 1.5 m for each dancer queued in front of it, and the slots are given
        out by a minimal-cost matching -- so a crowd spreads over neighbouring wings
        instead of queueing in one.
        """
        from scipy.optimize import linear_sum_assignment  # lazy: scipy.optimize costs ~0.5 s at import

        byname = {w.name: w for w in self.wings}
        half = self.show.stage.width / 2
        body = 2 * float(self.radius.max())
        # Queue one behind the other into the wing; side by side only with room to walk on
        # unbrushed -- unless the crowd needs the wings packed.
        room = sum(max(1, int(byname[n].width // (body + 0.05))) * max(1, int(byname[n].depth // (body + 0.6)))
                   for n in wnames)
        beside = body + (0.6 if room >= len(marks) else 0.05)
        slots, queue = [], []
        for name in wnames:
            w = byname[name]
            nx = max(1, int(w.width // (body + 0.05)))
            ny = max(1, int(w.depth // beside))
            gx = w.x + (np.arange(nx) - (nx - 1) / 2) * (w.width / nx)
            gy = w.y + (np.arange(ny) - (ny - 1) / 2) * (w.depth / ny)
            sx, sy = np.meshgrid(gx, gy, indexing="ij")
            pts = np.stack([sx.ravel(), sy.ravel()], axis=1)
            depth_in = np.abs(np.abs(pts[:, 0]) - half)
            slots.append(pts)
            queue.append(np.searchsorted(np.unique(np.round(depth_in, 6)), np.round(depth_in, 6)))
        pts = np.vstack(slots)
        q = np.concatenate(queue).astype(float)
        reps = int(np.ceil(len(marks) / len(pts)))  # more dancers than slots: they share, backstage
        pts, q = np.tile(pts, (reps, 1)), np.concatenate([q + 3.0 * r for r in range(reps)])
        cost = distance_matrix(marks, pts) + 1.5 * q[None, :]
        rows, cols = linear_sum_assignment(cost)
        out = np.empty_like(marks)
        out[rows] = pts[cols]
        return out

    def _boundary(self, s: Segment, idx: np.ndarray, members: list[str], p0: np.ndarray, a0: np.ndarray,
                  t: np.ndarray, f0: int, f1: int, where: str) -> tuple[np.ndarray, np.ndarray]:
        """Positions (F, k, 2) m and facing (F, k) deg of a transition of dancers ``idx`` (``members``) from
        ``p0``, ``a0``: matched to the target marks (or a wing, for those who exit), entering from the wings
        those not on stage yet, steered around everyone else over samples f0..f1 (times ``t`` s)."""
        exits = self._expand(s.exits, s, "exits") & set(members)
        stay = [i for i, m in enumerate(members) if m not in exits]
        leave = [i for i, m in enumerate(members) if m in exits]
        target = self._targets(s, members, stay, where)
        rows = target.rows
        start = p0[rows]
        entering = ~(np.isfinite(start).all(axis=1) & on_stage(np.nan_to_num(start, nan=-1e6), *self._wd()))
        self._pin(s, members, target, where)
        assign = self._match(s, start, entering, target, where)
        goal_stay = target.marks[assign.mark]
        if entering.any():
            wpts, wnames = self._wing_points(s)
            ent = np.flatnonzero(entering)
            start = start.copy()
            start[ent] = self._slots(goal_stay[ent], wpts, wnames)
        start_all = np.nan_to_num(p0.copy(), nan=0.0)
        goal_all = start_all.copy()
        end_fac = a0.copy()
        start_all[rows] = start
        goal_all[rows] = goal_stay
        end_fac[rows] = target.facing[assign.mark]
        if leave:
            goal_all[leave] = self._exit_slots(s, members, p0, leave, where)
        start_fac = a0.copy()
        ent_rows = np.array(rows)[entering] if entering.any() else np.zeros(0, dtype=int)
        if len(ent_rows):
            # Dancers coming on face the way they walk in.
            start_fac[ent_rows] = vector_to_bearing(goal_all[ent_rows] - start_all[ent_rows])
        pos = self._steered(idx, start_all, goal_all, t, f0, f1)
        return pos, _transition_facing(s, pos, t, start_fac, end_fac, where)

    def _targets(self, s: Segment, members: list[str], stay: list[int], where: str) -> _Targets:
        """The marks of the segment's formations for the dancers who stay (rows ``stay`` of ``members``):
        a sub-formation's marks only for its group's dancers, the whole formation for the rest."""
        parts: list[tuple[list[int], Marks]] = []
        covered: set[int] = set()
        for g, fname in s.to:
            if g is None:
                rows = stay
            else:
                gm = self._expand((g,), s, "to")
                rows = [i for i in stay if members[i] in gm and i not in covered]
            covered |= set(rows)
            parts.append((rows, self._layout(fname, len(rows), s, where)))
        uncovered = [members[i] for i in stay if i not in covered]
        if uncovered:
            raise StageError(f"{where}{', '.join(uncovered)} have no mark: no sub-formation covers them")
        marks = np.vstack([m.positions for _, m in parts]) if parts else np.zeros((0, 2))
        mark_fac = np.concatenate([m.facing for _, m in parts]) if parts else np.zeros(0)
        rows = [r for rr, _ in parts for r in rr]  # dancer row per mark block, in mark order
        allowed = np.zeros((len(rows), len(rows)), dtype=bool)
        row_pos = {r: i for i, r in enumerate(rows)}
        off = 0
        for rr, m in parts:
            for r in rr:
                allowed[row_pos[r], off:off + len(m)] = True
            off += len(m)
        return _Targets(rows, marks, mark_fac, allowed)

    def _pin(self, s: Segment, members: list[str], target: _Targets, where: str) -> None:
        """Restrict ``target.allowed`` by the segment's pins: a pinned dancer takes its mark (a number, or the
        mark nearest a point) and nobody else does."""
        allowed, k = target.allowed, len(target.rows)
        row_pos = {r: i for i, r in enumerate(target.rows)}
        for d, pin in s.pins.items():
            if d not in members or self.col.get(d) is None:
                raise StageError(f"{where}pin for {d!r}, who is not in group {s.group!r}")
            i = members.index(d)
            if i not in row_pos:
                raise StageError(f"{where}{d} is pinned but exits")
            if isinstance(pin, int):
                if not 1 <= pin <= k:
                    raise StageError(f"{where}{d} is pinned to mark {pin}; marks are 1..{k}")
                j = pin - 1
            else:
                j = int(np.argmin(np.hypot(*(target.marks - np.asarray(pin, dtype=float)).T)))
            row = allowed[row_pos[i]].copy()
            allowed[:, j] = False
            allowed[row_pos[i]] = False
            allowed[row_pos[i], j] = row[j]

    def _match(self, s: Segment, start: np.ndarray, entering: np.ndarray, target: _Targets,
               where: str) -> Assignment:
        """Who takes which mark, by the segment's matching mode; a dancer entering costs its mark's distance
        from the nearest wing."""
        cost = distance_matrix(np.nan_to_num(start, nan=0.0), target.marks)
        if entering.any():
            wpts, _ = self._wing_points(s)
            dw = distance_matrix(target.marks, wpts)  # (marks, wings)
            cost[entering] = dw.min(axis=1)[None, :]
        return match(np.nan_to_num(start, nan=0.0), target.marks, s.matching, target.allowed, cost, where)

    def _exit_slots(self, s: Segment, members: list[str], p0: np.ndarray, leave: list[int],
                    where: str) -> np.ndarray:
        """Places in the wings (k, 2) m for the dancers ``leave`` (rows of ``members``, at ``p0``) who exit."""
        wpts, wnames = self._wing_points(s)
        lp = p0[leave]
        if not np.isfinite(lp).all():
            bad = [members[i] for i, p in zip(leave, lp, strict=True) if not np.isfinite(p).all()]
            raise StageError(f"{where}{', '.join(bad)} exit but are not on stage")
        return self._slots(lp, wpts, wnames)

    def _steered(self, idx: np.ndarray, start: np.ndarray, goal: np.ndarray, t: np.ndarray, f0: int,
                 f1: int) -> np.ndarray:
        """Collision-free paths (F, k, 2) m of dancers ``idx`` from ``start`` to ``goal`` over times ``t`` s."""
        # Everyone else already planned over this span is an obstacle to steer around.
        others = np.setdiff1d(np.arange(len(self.col)), idx)
        obstacles = self.view(others, f0, f1) if len(others) else None
        regions = [self.bounds] + [(w.x - w.width / 2, w.x + w.width / 2, w.y - w.depth / 2, w.y + w.depth / 2)
                                   for w in self.wings]
        return steer(start, goal, t, self.radius[idx], obstacles,
                     self.radius[others] if len(others) else 0.35, self.bounds, self.steering, regions=regions)

    def fill(self) -> None:
        """Hold between segments; preset before the first; never-placed dancers wait in the first wing."""
        F, n = self.written.shape
        frames = np.arange(F)[:, None]
        last = np.maximum.accumulate(np.where(self.written, frames, -1), axis=0)
        nxt = np.minimum.accumulate(np.where(self.written, frames, F)[::-1], axis=0)[::-1]
        src = np.where(last >= 0, last, np.where(nxt < F, nxt, -1))
        cols = np.arange(n)[None, :].repeat(F, axis=0)
        ok = src >= 0
        pos = np.where(ok[..., None], self.pos[np.clip(src, 0, None), cols], np.nan)
        fac = np.where(ok, self.fac[np.clip(src, 0, None), cols], 0.0)
        if not ok.all():
            w = self.wings[0] if self.wings else None
            park = np.array([w.x, w.y]) if w else np.array([-self.show.stage.width / 2 - 1.0, 0.5])
            pos = np.where(np.isnan(pos), park, pos)
        self.pos, self.fac = pos, fac


def _transition_facing(s: Segment, pos: np.ndarray, t: np.ndarray, start_fac: np.ndarray, end_fac: np.ndarray,
                       where: str) -> np.ndarray:
    """Facing (F, k) deg over a transition's paths ``pos`` (F, k, 2) m at times ``t`` s, by its ``facing`` mode."""
    if s.facing == "path":
        return travel_facing(pos, t, start_fac, end_fac)
    if s.facing == "interpolate":
        return interpolate_facing(start_fac, end_fac, (t - t[0]) / max(t[-1] - t[0], 1e-9))
    return fixed_facing(s.facing, pos, where)


def plan_json(plan: Plan, stored: bool = False) -> dict:
    """The JSON contract of ``rehearse plan --json``; ``stored=True`` adds the fixed-rate samples (as a show stores
    its plan, which synthesis and the cue player read).

    ``measures[m]``: the end of measure ``m`` (0: the downbeat of measure 1) at ``time_s`` seconds, with
    ``positions[dancer] = [x m, y m, facing deg]``; ``warnings`` as :meth:`Warning.to_json`.
    """
    measures = []
    for m, f in enumerate(plan.measure_frame):
        measures.append({
            "index": m,
            "time_s": round(float(plan.times[f]), 6),
            "positions": {d: [round(float(plan.positions[f, i, 0]), 3), round(float(plan.positions[f, i, 1]), 3),
                              round(float(plan.facing[f, i]), 1)] for i, d in enumerate(plan.dancers)},
        })
    out: dict[str, Any] = {"dancers": list(plan.dancers), "measures": measures,
                           "warnings": [w.to_json() for w in plan.warnings]}
    if stored:
        g = plan.grid_frame
        out["fps"] = plan.fps
        out["t0_s"] = round(float(plan.times[g[0]]), 6) if len(g) else 0.0
        xy = np.round(plan.positions[g], 3)
        fa = np.round(plan.facing[g], 1)
        out["frames"] = {d: np.concatenate([xy[:, i], fa[:, i, None]], axis=1).tolist()
                         for i, d in enumerate(plan.dancers)}
    return out


def stored_plan(plan: Plan, samples: bool = True) -> StoredPlan:
    """The plan as a show stores it (``show.plan``): :func:`plan_json` (with the fixed-rate samples unless
    ``samples`` is False) read into a :class:`~rehearse.show.plan.StoredPlan`, so what is saved is exactly
    what :func:`plan_json` writes."""
    return StoredPlan.from_json(plan_json(plan, stored=samples))


__all__ = ["Plan", "evaluate", "plan_json", "plan_from_json", "stored_plan", "sample", "Limits", "in_wings"]
