"""Storyboard pages and spike sheets of a plan, drawn with matplotlib (PDF or PNG).

A cover page with the running order (every section on a measure timeline), then
a storyboard page per section (motion segment): the stage from above with the
audience at the bottom (so stage left is on the right, as the house sees it),
wings, the centre line and a 1 m spike grid; dancers as coloured circles at true
size with a facing triangle; where they started as faint rings; their paths with
a dot on every count and the measure number on every downbeat.

A spike sheet per dancer: every mark they hit, numbered, with the measure and
count, the distance from the centre line (SL/SR) and from the downstage edge,
the facing, and where they go next.

Everything here is drawing; the numbers come from :class:`rehearse.stage.plan.Plan`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..show.model import Segment
from ..stage.feasibility import in_wings
from ..stage.formations import bearing_to_vector
from ..stage.plan import Plan
from ..stage.trajectories import catmull_rom

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from ..show.document import Show

PAGE = (11.69, 8.27)  # inches: A4 landscape
FLOOR = "#f3ede2"
GRID = "#d8cfbf"
INK = "#2b2b2b"
MUTED = "#8a8273"
WARN = "#b3261e"

TYPE_WORDS = {"fixed": "hold a formation", "boundary": "transition", "sketch": "sketched path",
              "procedural": "procedural rules"}
MATCH_WORDS = {"min_total": "shortest total travel", "equal": "equal distances", "bottleneck": "shortest longest path"}


@dataclass(frozen=True)
class Mark:
    """A place a dancer stops: ``number`` on their sheet, arrival (measure, count), position m, facing deg."""

    number: int
    measure: int
    count: int
    x: float
    y: float
    facing: float
    leave: tuple[int, int] | None
    onstage: bool
    wing: str | None
    label: str


def side_text(x: float) -> str:
    """Distance from the centre line with its side: ``2.40 SL``, ``1.10 SR`` or ``CL``."""
    if abs(x) < 0.005:
        return "CL"
    return f"{abs(x):.2f} {'SL' if x > 0 else 'SR'}"


def facing_text(deg: float) -> str:
    """A facing in stage words (eight directions) from a bearing in degrees."""
    names = ["front", "DSL corner", "SL", "USL corner", "back", "USR corner", "SR", "DSR corner"]
    return names[int(np.round((deg % 360) / 45.0)) % 8]


def direction_text(dx: float, dy: float) -> str:
    """Travel direction in stage shorthand: ``to USL`` (upstage-left), ``DS`` (downstage), ``to SR`` ..."""
    if np.hypot(dx, dy) < 0.05:
        return "stay"
    ang = np.degrees(np.arctan2(dy, dx))  # 0 = +x (stage left), 90 = upstage
    names = ["to SL", "to USL", "US", "to USR", "to SR", "to DSR", "DS", "to DSL"]
    return names[int(np.round(ang / 45.0)) % 8]


def _counts(show: Show, m: int) -> int:
    return int(show.music.tempo_map.meter_at_measure(m).numerator)


def _mmss(t: float) -> str:
    return f"{int(t // 60)}:{t % 60:04.1f}"


def _at_times(plan: Plan, t: np.ndarray, i: int) -> np.ndarray:
    """Positions (T, 2) m of dancer ``i`` at times ``t`` (T,) s, between the plan's samples."""
    return np.stack([np.interp(t, plan.times, plan.positions[:, i, 0]),
                     np.interp(t, plan.times, plan.positions[:, i, 1])], axis=1)


def draw_stage(ax: Axes, show: Show, labels: bool = True) -> None:
    """The stage from above: floor, 1 m spike grid, centre line, wings, edge labels (metres)."""
    from matplotlib.patches import Rectangle  # lazy: as in running_order

    st = show.stage
    hw, d = st.width / 2, st.depth
    ax.add_patch(Rectangle((-hw, 0), st.width, d, facecolor=FLOOR, edgecolor=INK, lw=1.6, zorder=0))
    for x in np.arange(np.ceil(-hw), np.floor(hw) + 1):
        ax.plot([x, x], [0, d], color=GRID, lw=0.6 if x else 0, zorder=1)
    for y in np.arange(1, np.floor(d) + 1):
        ax.plot([-hw, hw], [y, y], color=GRID, lw=0.6, zorder=1)
    ax.plot([0, 0], [0, d], color=INK, lw=1.0, ls=(0, (6, 4)), zorder=1)
    for w in st.wings:
        ax.add_patch(Rectangle((w.x - w.width / 2, w.y - w.depth / 2), w.width, w.depth, facecolor="#e2ddd3",
                               edgecolor=MUTED, lw=0.8, hatch="////", zorder=0))
        if labels:
            ax.text(w.x, w.y, w.name, ha="center", va="center", fontsize=7, color=INK, zorder=2,
                    bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8})
    margin = max((abs(w.x) + w.width / 2 for w in st.wings), default=hw) - hw
    ax.set_xlim(-hw - margin - 0.3, hw + margin + 0.3)
    ax.set_ylim(-0.95, d + 0.6)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    # Spike-grid numbers on the floor's own edges: metres from the centre line and from downstage.
    for x in np.arange(np.ceil(-hw), np.floor(hw) + 1):
        ax.text(x, -0.2, "CL" if x == 0 else f"{abs(int(x))}", ha="center", va="center", fontsize=6.5, color=MUTED)
    for y in np.arange(1, np.floor(d) + 1):
        ax.text(-hw + 0.12, y, f"{int(y)}", ha="left", va="bottom", fontsize=6.5, color=MUTED)
        ax.text(hw - 0.12, y, f"{int(y)}", ha="right", va="bottom", fontsize=6.5, color=MUTED)
    for s in ax.spines.values():
        s.set_visible(False)
    if labels:
        ax.text(0, -0.7, "AUDIENCE", ha="center", va="center", fontsize=9, color=MUTED, weight="bold")
        ax.text(-hw, -0.7, "◀ stage right (SR)", ha="left", va="center", fontsize=7, color=MUTED)
        ax.text(hw, -0.7, "stage left (SL) ▶", ha="right", va="center", fontsize=7, color=MUTED)
        ax.text(0, d + 0.35, "UPSTAGE", ha="center", va="center", fontsize=8, color=MUTED)


def draw_dancer(ax: Axes, x: float, y: float, facing: float, colour: str, label: str, r: float = 0.35,
                ghost: bool = False, z: int = 5) -> None:
    """A dancer as a circle of radius ``r`` m with a triangle on its rim pointing the way it faces."""
    from matplotlib.patches import Circle, Polygon  # lazy: as in running_order

    if ghost:
        ax.add_patch(Circle((x, y), r, facecolor="none", edgecolor=colour, lw=1.0, ls=(0, (2, 2)), alpha=0.8,
                            zorder=z - 2))
        return
    ax.add_patch(Circle((x, y), r, facecolor=colour, edgecolor=INK, lw=0.9, zorder=z))
    f = bearing_to_vector(facing)
    side = np.array([-f[1], f[0]])
    tip = np.array([x, y]) + f * (r + 0.22)
    base = np.array([x, y]) + f * (r - 0.02)
    ax.add_patch(Polygon([tip, base + side * 0.16, base - side * 0.16], closed=True, facecolor=INK,
                         edgecolor=INK, lw=0.5, zorder=z + 1))
    ax.text(x, y, label, ha="center", va="center", fontsize=6.5, color=_text_on(colour), weight="bold", zorder=z + 2)


def _text_on(colour: str) -> str:
    """The text colour readable on ``colour``: ink on light colours, white on dark ones."""
    from matplotlib.colors import to_rgb  # lazy: as in running_order

    r, g, b = to_rgb(colour)
    return INK if 0.299 * r + 0.587 * g + 0.114 * b > 0.6 else "white"


def _short(show: Show, i: int) -> str:
    """Dancer ``i``'s id as it fits in a circle (three characters)."""
    d = show.dancers[i]
    return d.id if len(d.id) <= 3 else d.id[:3]


def _segment_word(seg: Segment) -> str:
    """What a segment does, in words ("transition to 'ring', shortest total travel")."""
    kind = seg.type
    words = TYPE_WORDS.get(kind, kind)
    if kind == "boundary":
        whole = len(seg.to) == 1 and seg.to[0][0] is None
        words += f" to '{seg.to[0][1] if whole else 'sub-formations'}', {MATCH_WORDS.get(seg.matching, '')}"
        if seg.exits:
            words += f"; exits: {', '.join(seg.exits)}"
    elif kind == "fixed":
        words += f" '{seg.formation}'"
    elif kind == "sketch":
        words += " (formation " + ("turning with the path" if seg.orient == "rotate" else "kept square") + ")"
    elif kind == "procedural":
        words += ": " + ", ".join(r.kind.replace("_", "-") for r in seg.rules)
    return words


def section_page(show: Show, plan: Plan, k: int, total: int, seg: Segment) -> Figure:
    """One storyboard page (a matplotlib Figure) for the segment ``seg``, page ``k`` of ``total``."""
    import matplotlib.pyplot as plt  # lazy: as in running_order

    tm = show.music.tempo_map
    first, last = seg.first, seg.last
    f0, f1 = int(plan.measure_frame[first - 1]), int(plan.measure_frame[last])
    t0, t1 = plan.times[f0], plan.times[f1]
    fig = plt.figure(figsize=PAGE)
    ax = fig.add_axes((0.03, 0.2, 0.74, 0.68))
    draw_stage(ax, show)
    idx = [i for i in range(len(plan.dancers)) if (plan.segment[f0:f1 + 1, i] == _seg_index(show, seg)).any()]
    moving = seg.type != "fixed"
    label_every = max(1, int(np.ceil((last - first + 1) / 6)))
    for i in range(len(plan.dancers)):
        colour = show.dancers[i].colour
        p0, p1 = plan.positions[f0, i], plan.positions[f1, i]
        if i in idx and moving:
            draw_dancer(ax, p0[0], p0[1], plan.facing[f0, i], colour, "", plan.radius[i], ghost=True)
            path = plan.positions[f0:f1 + 1, i]
            ax.plot(path[:, 0], path[:, 1], color=colour, lw=2.0, alpha=0.9, zorder=3, solid_capstyle="round")
            for m in range(first, last + 1):
                n = _counts(show, m)
                beats = np.asarray(tm.measure_beat_to_seconds(np.full(n, m), np.arange(1, n + 1)), dtype=float)
                pts = _at_times(plan, beats, i)
                ax.scatter(pts[1:, 0], pts[1:, 1], s=5, color=colour, edgecolors=INK, linewidths=0.3, zorder=4)
                ax.scatter(pts[:1, 0], pts[:1, 1], s=22, color="white", edgecolors=colour, linewidths=1.2, zorder=4)
                if (m - first) % label_every == 0:  # long sections: a number on every other downbeat or so
                    ax.annotate(str(m), pts[0], xytext=(4, 4), textcoords="offset points", fontsize=6, color=INK,
                                zorder=6)
        draw_dancer(ax, p1[0], p1[1], plan.facing[f1, i], colour if i in idx else "#cfcac0", _short(show, i),
                    plan.radius[i])
    _draw_intent(ax, show, seg, plan, f0)
    name = seg.id
    fig.text(0.04, 0.955, show.title, fontsize=15, weight="bold", color=INK)
    fig.text(0.04, 0.918, f"{k}/{total}  ·  {name}  ·  measures {first}–{last}  ({_mmss(t0)}–{_mmss(t1)})",
             fontsize=11, color=INK)
    fig.text(0.04, 0.89, f"{_segment_word(seg)}; group '{seg.group}'", fontsize=9, color=MUTED)
    _legend(fig, show, plan, idx)
    warns = [w for w in plan.warnings if first <= w.measure <= last]
    y = 0.17
    fig.text(0.04, y, ("Warnings" if warns else "No warnings in these measures") + "  (rings: where they start; "
             "dots: every count; numbers: the downbeat of each measure)", fontsize=8, color=WARN if warns else MUTED)
    for w in warns[:6]:
        y -= 0.018
        fig.text(0.05, y, f"m{w.measure}  {w.kind.replace('_', '-')}: {w.message}", fontsize=7.5, color=WARN)
    if len(warns) > 6:
        fig.text(0.05, y - 0.018, f"... and {len(warns) - 6} more (rehearse plan SHOW.json lists them all)",
                 fontsize=7.5, color=WARN)
    return fig


def _draw_intent(ax: Axes, show: Show, seg: Segment, plan: Plan, f0: int) -> None:
    """What the choreographer drew: a sketched path, attractors and repellers, a cross-over axis."""
    if seg.type == "sketch" and seg.path:
        pts = np.asarray(seg.path, dtype=float).reshape(-1, 2)
        curve = catmull_rom(pts) if seg.spline else pts
        ax.plot(curve[:, 0], curve[:, 1], color=INK, lw=1.2, ls=(0, (5, 3)), alpha=0.7, zorder=2)
        ax.scatter(pts[:, 0], pts[:, 1], s=14, marker="s", color=INK, alpha=0.7, zorder=2)
        ax.annotate("sketched path", curve[-1], xytext=(6, -10), textcoords="offset points", fontsize=7,
                    color=INK, alpha=0.8)
    for r in seg.rules if seg.type == "procedural" else ():
        kind = r.kind
        if kind in ("attract", "repel", "seek", "flee"):
            x, y = r.point
            ax.scatter([x], [y], s=160, marker="*" if kind in ("attract", "seek") else "X", color="#f2b705",
                       edgecolors=INK, linewidths=0.8, zorder=7)
            ax.annotate(kind, (x, y), xytext=(8, 6), textcoords="offset points", fontsize=7.5, color=INK, zorder=7)
        elif kind == "cross_over":
            if r.axis:
                (ax0, ay0), (ax1, ay1) = r.axis
            else:
                cx = float(np.nanmean(plan.positions[f0, :, 0]))
                ax0, ay0, ax1, ay1 = cx, 0.0, cx, 1.0
            d = np.array([ax1 - ax0, ay1 - ay0]) / max(np.hypot(ax1 - ax0, ay1 - ay0), 1e-9)
            line = np.array([ax0, ay0]) + np.linspace(-30, 30, 6001)[:, None] * d
            w, dep = show.stage.width, show.stage.depth
            keep = (np.abs(line[:, 0]) <= w / 2) & (line[:, 1] >= 0) & (line[:, 1] <= dep)  # on the floor only
            if keep.any():
                seg_ = line[keep]
                ax.plot(seg_[[0, -1], 0], seg_[[0, -1], 1], color="#f2b705", lw=1.5, ls=(0, (2, 2)), zorder=2)
                ax.annotate("cross-over axis", seg_[-1], xytext=(4, -10), textcoords="offset points", fontsize=7,
                            color=INK)


def _seg_index(show: Show, seg: Segment) -> int:
    """The place of ``seg`` among the show's segments (the plan numbers them so)."""
    for i, s in enumerate(show.segments):
        if s is seg:
            return i
    return show.segments.index(seg)


def _legend(fig: Figure, show: Show, plan: Plan, active: list[int]) -> None:
    """The dancers' key beside the stage, the ``active`` ones (indices) in their colours."""
    ax = fig.add_axes((0.79, 0.17, 0.19, 0.72))
    ax.axis("off")
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.text(0, 0.98, "Dancers", fontsize=10, weight="bold", color=INK, va="top")
    step = min(0.06, 0.9 / max(len(show.dancers), 1))
    for j, d in enumerate(show.dancers):
        y = 0.92 - j * step
        colour = d.colour if j in active else "#cfcac0"
        ax.scatter([0.05], [y], s=110, color=colour, edgecolors=INK, linewidths=0.8)
        ax.text(0.05, y, _short(show, j), ha="center", va="center", fontsize=5.5, color=_text_on(colour),
                weight="bold")
        ax.text(0.13, y, d.name, va="center", fontsize=8, color=INK if j in active else MUTED)


def marks_of(show: Show, plan: Plan, i: int) -> list[Mark]:
    """The marks dancer ``i`` hits: where they are at the start and at the end of each of their segments."""

    ends = sorted({0} | {s.last for k, s in enumerate(show.segments) if (plan.segment[:, i] == k).any()})
    moves = sorted({s.first for k, s in enumerate(show.segments)
                    if (plan.segment[:, i] == k).any() and s.type != "fixed"})
    out: list[Mark] = []
    for m in ends:
        f = int(plan.measure_frame[m])
        x, y = plan.positions[f, i]
        if out and np.hypot(x - out[-1].x, y - out[-1].y) < 0.05:
            continue  # held: the same mark
        wing = None
        on = bool(plan.onstage[f, i])
        if not on:
            for w in show.stage.wings:
                if bool(in_wings(np.array([x, y]), [w])):
                    wing = w.name
        # Arriving at the end of measure m is the downbeat of m + 1 (past the song's end: "end").
        out.append(Mark(len(out) + 1, m + 1, 1, float(x), float(y), float(plan.facing[f, i]), None, on, wing, ""))
    # When they leave each mark: the first moving segment starting after they arrive.
    final: list[Mark] = []
    for j, mk in enumerate(out):
        nxt = out[j + 1] if j + 1 < len(out) else None
        leave = next((m for m in moves if m >= mk.measure), None) if nxt else None
        if nxt is None:
            label = "end of the piece"
        else:
            dx, dy = nxt.x - mk.x, nxt.y - mk.y
            label = f"to mark {nxt.number}: {np.hypot(dx, dy):.1f} m {direction_text(dx, dy)}"
        final.append(Mark(mk.number, mk.measure, mk.count, mk.x, mk.y, mk.facing,
                          (leave, 1) if leave else None, mk.onstage, mk.wing, label))
    return final


def _leave_text(mk: Mark) -> str:
    """When the dancer leaves mark ``mk`` ("m5 ct1", "no stop", or nothing at the end)."""
    if not mk.leave:
        return ""
    if mk.leave[0] == mk.measure and mk.number > 1:
        return "no stop"
    return f"m{mk.leave[0]} ct{mk.leave[1]}"


def spike_sheet(show: Show, plan: Plan, i: int) -> Figure:
    """A dancer's spike sheet (a matplotlib Figure): their marks on the stage and as a table."""
    import matplotlib.pyplot as plt  # lazy: as in running_order

    d = show.dancers[i]
    marks = marks_of(show, plan, i)
    fig = plt.figure(figsize=PAGE)
    fig.text(0.04, 0.955, f"Spike sheet — {d.name} ({d.id})", fontsize=15, weight="bold", color=INK)
    fig.text(0.04, 0.918, f"{show.title}  ·  x from the centre line (SL = stage left, SR = stage right), "
                          "y from the downstage edge, metres", fontsize=9, color=MUTED)
    ax = fig.add_axes((0.03, 0.30, 0.5, 0.58))
    draw_stage(ax, show, labels=True)
    path = plan.positions[:, i]
    ax.plot(path[:, 0], path[:, 1], color=d.colour, lw=1.0, alpha=0.45, zorder=2)
    for mk in marks:
        ax.scatter([mk.x], [mk.y], s=150, color=d.colour, edgecolors=INK, linewidths=0.9, zorder=5)
        ax.text(mk.x, mk.y, str(mk.number), ha="center", va="center", fontsize=7, weight="bold",
                color=_text_on(d.colour), zorder=6)
    tab = fig.add_axes((0.55, 0.06, 0.43, 0.83))
    tab.axis("off")
    tab.set_xlim(0, 1)
    tab.set_ylim(0, 1)
    cols = [(0.0, "#"), (0.05, "hit by"), (0.18, "x"), (0.3, "y"), (0.39, "facing"), (0.55, "leave"),
            (0.68, "next")]
    for x, h in cols:
        tab.text(x, 0.98, h, fontsize=9, weight="bold", color=INK, va="top")
    row = min(0.05, 0.9 / max(len(marks), 1))
    for j, mk in enumerate(marks):
        y = 0.93 - j * row
        where = side_text(mk.x) if mk.onstage else f"wing {mk.wing or '—'}"
        last_m = len(plan.measure_frame) - 1
        hit = "start" if mk.number == 1 else (f"m{mk.measure} ct{mk.count}" if mk.measure <= last_m
                                              else f"end m{last_m}")
        cells = [str(mk.number), hit,
                 where, f"{mk.y:.2f}" if mk.onstage else "", facing_text(mk.facing) if mk.onstage else "",
                 _leave_text(mk), mk.label]
        for (x, _), c in zip(cols, cells, strict=True):
            tab.text(x, y, c, fontsize=8 if x < 0.6 else 7.5, color=INK, va="top")
        tab.plot([0, 1], [y - row * 0.8, y - row * 0.8], color=GRID, lw=0.5)
    mine = [w for w in plan.warnings if w.dancer == d.id or f" {d.id} " in f" {w.message} "]
    y = 0.25
    fig.text(0.04, y, "Watch out" if mine else "No warnings for this dancer", fontsize=9, weight="bold",
             color=WARN if mine else MUTED)
    for w in mine[:9]:
        y -= 0.02
        fig.text(0.05, y, f"m{w.measure}  {w.message}", fontsize=7.5, color=WARN)
    if len(mine) > 9:
        fig.text(0.05, y - 0.02, f"... and {len(mine) - 9} more", fontsize=7.5, color=WARN)
    return fig


KIND_COLOURS = {"fixed": "#9aa5b1", "boundary": "#4c78a8", "sketch": "#59a14f", "procedural": "#e15759"}


def running_order(show: Show, plan: Plan) -> Figure:
    """The cover page (a matplotlib Figure): every section on a measure timeline, one row per group."""
    import matplotlib.pyplot as plt  # lazy: matplotlib costs ~1 s at import; only the pages draw

    tm = show.music.tempo_map
    M = tm.measure_count
    segs = sorted(show.segments, key=lambda s: (s.first, s.last))
    fig = plt.figure(figsize=PAGE)
    fig.text(0.04, 0.955, show.title, fontsize=18, weight="bold", color=INK)
    fig.text(0.04, 0.915, f"Group motion running order  ·  {len(show.dancers)} dancers  ·  {M} measures "
             f"({_mmss(float(tm.measure_start_s(M + 1)) - float(tm.measure_start_s(1)))})  ·  stage "
             f"{show.stage.width:g} x {show.stage.depth:g} m", fontsize=10, color=MUTED)
    h = _section_timeline(fig, segs, M)
    top = 0.86 - h - 0.12
    _section_table(fig.add_axes((0.04, 0.04, 0.92, top - 0.04)), show, plan, segs)
    return fig


def _section_timeline(fig: Figure, segs: list[Segment], M: int) -> float:
    """The sections as numbered bars over ``M`` measures, one row per group, with the legend of the kinds of
    segment; returns the height of the timeline (fraction of the page)."""
    from matplotlib.patches import Patch  # lazy: as in running_order

    groups: list[str] = []
    for sg in segs:
        if sg.group not in groups:
            groups.append(sg.group)
    h = min(0.3, 0.05 * len(groups) + 0.03)
    ax = fig.add_axes((0.1, 0.86 - h, 0.86, h))
    for k, sg in enumerate(segs, start=1):
        a, b = sg.first, sg.last
        row = groups.index(sg.group)
        ax.barh(row, b - a + 1, left=a - 0.5, height=0.6, color=KIND_COLOURS.get(sg.type, MUTED),
                edgecolor="white")
        ax.text((a + b) / 2, row, str(k), ha="center", va="center", fontsize=8, color="white", weight="bold")
    ax.set_yticks(range(len(groups)))
    ax.set_yticklabels([f"group '{g}'" for g in groups], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0.5, M + 0.5)
    step = 1 if M <= 40 else (4 if M <= 160 else 8)
    ax.set_xticks(range(1, M + 1, step))
    ax.tick_params(labelsize=7)
    ax.set_xlabel("measure", fontsize=8, color=MUTED)
    for sp in ("top", "right"):
        ax.spines[sp].set_visible(False)
    ax.legend(handles=[Patch(color=c, label=TYPE_WORDS[k]) for k, c in KIND_COLOURS.items()], fontsize=7,
              loc="upper left", bbox_to_anchor=(0.0, -0.45 / max(h / 0.08, 1.0)), ncol=4, frameon=False)
    return h


def _section_table(tab: Axes, show: Show, plan: Plan, segs: list[Segment]) -> None:
    """The running order as a table on ``tab``: each section's page, measures, time, what it is and its
    warnings, then which pages are the spike sheets."""
    tm = show.music.tempo_map
    tab.axis("off")
    tab.set_xlim(0, 1)
    tab.set_ylim(0, 1)
    heads = [(0.0, "#"), (0.03, "page"), (0.08, "section"), (0.25, "measures"), (0.34, "time"), (0.45, "what")]
    for x, head in heads:
        tab.text(x, 0.98, head, fontsize=8.5, weight="bold", color=INK, va="top")
    row = min(0.06, 0.9 / max(len(segs), 1))
    for k, sg in enumerate(segs, start=1):
        y = 0.92 - k * row + row
        a, b = sg.first, sg.last
        t0, t1 = float(tm.measure_start_s(a)), float(tm.measure_start_s(b + 1))
        n_warn = sum(a <= w.measure <= b for w in plan.warnings)
        cells = [str(k), str(k + 1), sg.id, f"{a}–{b}", f"{_mmss(t0)}–{_mmss(t1)}",
                 _segment_word(sg) + (f"   ({n_warn} warnings)" if n_warn else "")]
        for (x, _), c in zip(heads, cells, strict=True):
            tab.text(x, y, c, fontsize=7.5, color=INK, va="top")
    first = len(segs) + 2
    tab.text(0.0, 0.92 - len(segs) * row - row * 0.5,
             f"pages {first}–{first + len(show.dancers) - 1}: a spike sheet for each dancer "
             f"({', '.join(d.name for d in show.dancers[:6])}{' ...' if len(show.dancers) > 6 else ''})",
             fontsize=8, color=MUTED, va="top")


def render(show: Show, plan: Plan, output: str | Path, png: bool = False, dpi: int = 110,
           progress: Callable[[int, int], None] | None = None) -> list[Path]:
    """Write the storyboard and spike sheets; returns the files written.

    ``output`` ending in ``.pdf`` gives one multi-page PDF (plus ``<stem>-NN.png`` pages when
    ``png``); ending in ``.png`` gives only the PNG pages ``<stem>-NN.png``.  ``progress(pages
    done, pages)`` is called after each page.
    """
    import matplotlib  # lazy: as in running_order

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    out = Path(output)
    as_pdf = out.suffix.lower() == ".pdf"
    want_png = png or not as_pdf
    segs = sorted(show.segments, key=lambda s: (s.first, s.last))
    total = len(segs)
    written: list[Path] = []
    pdf = PdfPages(out) if as_pdf else None
    try:
        pages = [lambda: running_order(show, plan)]
        pages += [(lambda s=s, k=k: section_page(show, plan, k, total, s)) for k, s in enumerate(segs, start=1)]
        pages += [(lambda i=i: spike_sheet(show, plan, i)) for i in range(len(show.dancers))]
        for n, make in enumerate(pages, start=1):
            fig = make()
            if pdf is not None:
                pdf.savefig(fig)
            if want_png:
                p = out.with_name(f"{out.stem}-{n:02d}.png")
                fig.savefig(p, dpi=dpi)
                written.append(p)
            plt.close(fig)
            if progress is not None:
                progress(n, len(pages))
    finally:
        if pdf is not None:
            pdf.close()
            written.insert(0, out)
    return written
