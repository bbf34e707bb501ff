"""Exact step sequencing: a choreographer's step list matched on the motion graph (paper section 5.1.1).

The paper searches the graph exhaustively; here a dynamic programme over
(measure boundary in the specification x clip ending there) finds, in
O(M x E) for M measures and E edges, the walk whose clips' steps match the
specification exactly, measure for measure, with the least total transition
cost.  Each spec item may be filled by several clips of its step (a 2-measure
'basic' clip danced twice fills 4 measures) but a clip never straddles two items.

Variation constraints: ``foot`` and ``style`` hold for every clip of the item,
``start_pose`` for its first clip and ``end_pose`` for its last.

When no walk matches, the answer is not a worse motion but a message to the dancers
(paper 5.1.1): :func:`explain` finds the first place the specification breaks and
says the smallest thing that would fix it, in structural terms the dancers annotated
(lead foot, start and end pose):

* one item cannot be danced at all: no clip of that step with those variations,
  or its clips cannot fill that many measures;
* two neighbouring items cannot be joined: every way the first can end fails to
  join every way the second can start -- record one of them in the other variation.

It also gives the nearest possible sequence (fewest measures off the list).  Both live
here, beside the search they relax, so that :func:`sequence` can raise its
:class:`NoSequenceError` with the :class:`Feedback` already in it.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from ..errors import RehearseError
from ..motion.rotations import wrap_deg
from .graph import MotionGraph

# Relaxed matching (for feedback): a measure danced as another step costs this; a broken variation constraint half.
STEP_PENALTY = 1000.0
VARIATION_PENALTY = 500.0
# a turn of 180 degrees counts as much as 1 m of travel when comparing locomotion (clips' and the plan's)
TURN_METRES_PER_DEG = 1.0 / 180.0


class SpecError(RehearseError, ValueError):
    """A step specification that cannot be read or names something the library lacks."""


class NoSequenceError(RehearseError):
    """No walk on the graph matches the specification exactly; ``feedback`` says what to record."""

    def __init__(self, message: str, feedback: Feedback) -> None:
        super().__init__(message)
        self.feedback = feedback


@dataclass(frozen=True)
class SpecItem:
    """One line of the choreographer's list: ``step`` for ``measures`` measures, with optional constraints."""

    step: str
    measures: int
    foot: str | None = None
    start_pose: str | None = None
    end_pose: str | None = None
    style: str | None = None

    def describe(self) -> str:
        """The item in the dancers' words, e.g. "'basic' (2 measures, left foot, from closed)"."""
        bits = [f"{self.measures} measure{'s' if self.measures != 1 else ''}"]
        if self.foot:
            bits.append(f"{'left' if self.foot == 'L' else 'right'} foot")
        if self.start_pose:
            bits.append(f"from {self.start_pose}")
        if self.end_pose:
            bits.append(f"ending in {self.end_pose}")
        if self.style:
            bits.append(f"style {self.style}")
        return f"'{self.step}' ({', '.join(bits)})"


@dataclass
class StepSequence:
    """A matched walk: ``clips`` (index into the graph) with the spec measure each starts on (0-based).

    ``per_measure`` is the clip id danced in each measure of the specification;
    ``transition_costs`` the graph cost (metres) of each join, one fewer than clips.
    """

    clips: list[int]
    starts: list[int]
    clip_ids: list[str]
    per_measure: list[str]
    transition_costs: list[float]
    total_cost: float
    penalty: float = 0.0
    mismatches: list[int] = field(default_factory=list)


_ITEM = re.compile(r"^\s*(?P<step>[^:*x]+?)\s*(?:[x*]\s*(?P<n>\d+))?\s*(?:\[(?P<opts>[^\]]*)\])?\s*$")


def parse_spec(text: str) -> list[SpecItem]:
    """``"basic x2 [foot:L,start:closed]; turn x1; basic x2"`` as spec items (a missing ``xN`` is 1 measure)."""
    items: list[SpecItem] = []
    keys = {"foot": "foot", "start": "start_pose", "end": "end_pose", "style": "style",
            "start_pose": "start_pose", "end_pose": "end_pose"}
    for part in (p for p in text.split(";") if p.strip()):
        m = _ITEM.match(part)
        if not m:
            raise SpecError(f"expected 'STEP xMEASURES [foot:L,start:POSE,end:POSE,style:S]', got {part.strip()!r}")
        kw: dict[str, str] = {}
        for opt in (o for o in (m.group("opts") or "").split(",") if o.strip()):
            k, colon, v = opt.partition(":")
            if not colon or k.strip().lower() not in keys:
                raise SpecError(f"in {part.strip()!r}: expected foot:, start:, end: or style:, got {opt.strip()!r}")
            kw[keys[k.strip().lower()]] = v.strip()
        if "foot" in kw:
            kw["foot"] = kw["foot"].upper()
            if kw["foot"] not in ("L", "R"):
                raise SpecError(f"in {part.strip()!r}: foot must be L or R")
        items.append(SpecItem(m.group("step"), int(m.group("n") or 1), **kw))
    return items


def check_spec(graph: MotionGraph, spec: Iterable[SpecItem], song_measures: int | None = None) -> list[SpecItem]:
    """The spec as a list, or SpecError naming an unknown step (and the nearest known names) or the
    measure where the song runs out (``song_measures``: the song's whole measures)."""
    spec = list(spec)
    if not graph.clips:
        raise SpecError("the library is empty; fill it with 'rehearse library import DIR TAKE.bvh --song SONG "
                        "--annotate \"1-2=step:NAME,...\"'")
    if not spec:
        raise SpecError("the specification is empty; give at least one 'STEP xMEASURES'")
    known = sorted({c.step for c in graph.clips if c.step})
    for item in spec:
        if item.measures < 1:
            raise SpecError(f"{item.describe()}: a step lasts at least 1 measure")
        if item.step not in known:
            near = difflib.get_close_matches(item.step, known, n=3, cutoff=0.0)
            hint = f"; nearest: {', '.join(repr(n) for n in near)}" if near else "; the library has no annotated steps"
            raise SpecError(f"no step {item.step!r} in the library{hint}")
    if song_measures is not None:
        at = 0
        for item in spec:
            if at + item.measures > song_measures:
                raise SpecError(f"the song has {song_measures} measures but {item.describe()} starts at measure "
                                f"{at + 1} and runs out at measure {song_measures + 1}")
            at += item.measures
    return spec


def placement_penalty(graph: MotionGraph, spec: list[SpecItem], *, exact: bool) -> np.ndarray:
    """(M + 1) x N: the penalty of clip c starting at spec measure t (inf where it cannot; row M unused).

    Exact: 0 where every measure of the clip is inside one item of its step and the
    constraints hold, inf otherwise.  Relaxed: STEP_PENALTY per measure danced as
    another step, VARIATION_PENALTY per broken constraint, inf only past the end.
    """
    clips = graph.clips
    n, total = len(clips), sum(i.measures for i in spec)
    length = np.array([c.last_measure - c.first_measure + 1 for c in clips])
    item_of = np.repeat(np.arange(len(spec)), [i.measures for i in spec])  # per spec measure
    item_start = np.concatenate([[0], np.cumsum([i.measures for i in spec])])
    t = np.arange(total + 1)[:, None]
    end = t + length[None, :]  # exclusive end measure of the clip if started at t
    fits = end <= total
    t_c = np.minimum(t, total - 1)
    last = np.clip(end - 1, 0, total - 1)
    same_item = item_of[t_c] == item_of[last]

    def matches(attr: str, per_item: list[str | None]) -> np.ndarray:
        """Per (item, clip): does the clip satisfy the item's constraint on ``attr`` (None: anything does)."""
        codes, table = graph.codes(attr)
        want = np.array([-2 if v is None else table.get(v, -1) for v in per_item])  # -1: a value no clip has
        return (want[:, None] == -2) | (want[:, None] == codes[None, :])

    step_ok = matches("step", [i.step for i in spec])
    foot_ok = matches("foot", [i.foot for i in spec])
    style_ok = matches("style", [i.style for i in spec])
    start_ok = matches("start_pose", [i.start_pose for i in spec])
    end_ok = matches("end_pose", [i.end_pose for i in spec])
    first_item, last_item = item_of[t_c], item_of[last]
    at_item_start = item_start[first_item] == t
    at_item_end = item_start[last_item + 1] == end
    cols = np.arange(n)[None, :]
    violations = ((~foot_ok[first_item, cols]).astype(float) + (~style_ok[first_item, cols])
                  + (at_item_start & ~start_ok[first_item, cols]) + (at_item_end & ~end_ok[last_item, cols]))
    if exact:
        ok = fits & same_item & step_ok[first_item, cols] & (violations == 0)
        return np.where(ok, 0.0, np.inf)
    # per measure step mismatch, summed over the clip's measures with a cumulative sum along t
    miss = (~step_ok[item_of]).astype(float)  # total x N
    cum = np.vstack([np.zeros((1, n)), np.cumsum(miss, axis=0)])
    steps_missed = cum[np.minimum(end, total), cols] - cum[t_c, cols]
    pen = STEP_PENALTY * steps_missed + VARIATION_PENALTY * violations
    return np.where(fits, pen, np.inf)


def _walk(graph: MotionGraph, penalty: np.ndarray, total: int) -> tuple[float, float, list[int], list[int]] | None:
    """The least (penalty + cost) walk covering measures 0..total, or None.

    best[t, c] is the least score of a walk whose last clip c ends at measure t.
    A clip c' placed at t ends at t + len(c'), so every cell is reached from one
    row only and the rows can be filled in increasing t, each with one vectorised
    pass over the edges out of clips that end at t.
    """
    clips = graph.clips
    n = len(clips)
    length = np.array([c.last_measure - c.first_measure + 1 for c in clips])
    best = np.full((total + 1, n), np.inf)
    back = np.full((total + 1, n), -1, dtype=np.int64)
    first = penalty[0]
    okf = np.isfinite(first) & (length <= total)
    best[length[okf], np.flatnonzero(okf)] = first[okf]
    for t in range(1, total):
        _extend(graph, penalty, length, best, back, t)
    last = int(np.argmin(best[total]))
    if not np.isfinite(best[total, last]):
        return None
    seq, starts, t, c = [], [], total, last
    while c >= 0:
        seq.append(c)
        t -= int(length[c])
        starts.append(t)
        c = int(back[t + length[c], c])
    seq.reverse()
    starts.reverse()
    pen = float(sum(penalty[s, c] for s, c in zip(starts, seq, strict=True)))
    return float(best[total, last]), pen, seq, starts


def _extend(graph: MotionGraph, penalty: np.ndarray, length: np.ndarray, best: np.ndarray, back: np.ndarray,
            t: int) -> None:
    """One row of :func:`_walk`: every walk ending at measure ``t`` extended by each clip an edge leads to,
    improving ``best`` (and ``back``, the predecessor) where that clip then ends."""
    src, dst, w = graph.edges()
    indptr = graph.out_edges()
    row = best[t]
    ending = np.flatnonzero(np.isfinite(row))
    if ending.size == 0:
        return
    # only the out-edges of clips that end at t: gather their CSR ranges in one go
    lo, hi = indptr[ending], indptr[ending + 1]
    count = hi - lo
    if count.sum() == 0:
        return
    e = np.repeat(lo - np.cumsum(count) + count, count) + np.arange(count.sum())
    score = row[src[e]] + w[e] + penalty[t, dst[e]]
    live = np.isfinite(score)
    if not live.any():
        return
    s, d, v = src[e][live], dst[e][live], score[live]
    order = np.lexsort((v, d))  # per destination, the cheapest predecessor first
    d_sorted = d[order]
    head = np.ones(len(order), dtype=bool)
    head[1:] = d_sorted[1:] != d_sorted[:-1]
    pick = order[head]
    dd, tt = d[pick], t + length[d[pick]]
    better = v[pick] < best[tt, dd]
    best[tt[better], dd[better]] = v[pick][better]
    back[tt[better], dd[better]] = s[pick][better]


def _result(graph: MotionGraph, walk: tuple[float, float, list[int], list[int]], spec: list[SpecItem]) -> StepSequence:
    """The walk as a :class:`StepSequence`: clip ids, the clip of each measure, join costs and measures off the spec."""
    _, pen, seq, starts = walk
    costs = [float(graph.cost[a, b]) for a, b in zip(seq, seq[1:], strict=False)]
    per: list[str] = []
    for c in seq:
        clip = graph.clips[c]
        per.extend([clip.id] * (clip.last_measure - clip.first_measure + 1))
    want = np.repeat([i.step for i in spec], [i.measures for i in spec])
    got = [graph.clips[c].step for c in seq for _ in range(graph.clips[c].last_measure - graph.clips[c].first_measure + 1)]
    mismatches = [k for k, (a, b) in enumerate(zip(want, got, strict=True)) if a != b]
    return StepSequence(seq, starts, [graph.clips[c].id for c in seq], per, costs, float(sum(costs)), pen, mismatches)


def locomotion_array(locomotion: list) -> np.ndarray:
    """A clip's per-measure locomotion (:class:`~rehearse.library.locomotion.MeasureLocomotion` list) as M x 3:
    forward metres, leftward metres, turn degrees."""
    return np.array([[m.forward_m, m.left_m, m.turn_deg] for m in locomotion], dtype=np.float64).reshape(-1, 3)


def locomotion_costs(graph: MotionGraph, wanted: np.ndarray, *,
                     metres_per_deg: float = TURN_METRES_PER_DEG) -> np.ndarray:
    """(M + 1) x N: how far clip c's own travel, started at spec measure t, is from the ``wanted`` one (metres).

    ``wanted`` is M x 3 per measure (forward m, leftward m, turn degrees, as
    :class:`~rehearse.library.locomotion.MeasureLocomotion`); per measure of the clip the
    cost is the distance of the ground displacements plus ``metres_per_deg`` x the turn
    difference.  A clip without locomotion costs 0; placements past the end cost inf.
    """
    wanted = np.asarray(wanted, dtype=np.float64).reshape(-1, 3)
    total, clips = len(wanted), graph.clips
    out = np.full((total + 1, len(clips)), np.inf)
    length = np.array([c.last_measure - c.first_measure + 1 for c in clips])
    for n in np.unique(length):  # one vectorised pass per clip length (a library has a handful)
        idx = np.flatnonzero(length == n)
        if n > total:
            continue
        loco = np.zeros((idx.size, n, 3))
        for i, c in enumerate(idx):
            rows = locomotion_array(clips[c].locomotion)[:n]
            loco[i, : len(rows)] = rows
        starts = np.arange(total - n + 1)
        win = wanted[starts[:, None] + np.arange(n)[None, :]]  # T x n x 3
        d = win[:, None] - loco[None]  # T x C x n x 3
        cost = np.linalg.norm(d[..., :2], axis=-1) + metres_per_deg * np.abs(wrap_deg(d[..., 2]))
        has = np.array([bool(clips[c].locomotion) for c in idx])
        out[np.ix_(starts, idx)] = np.where(has[None, :], cost.sum(axis=2), 0.0)
    return out


def sequence(graph: MotionGraph, spec: Iterable[SpecItem], *, song_measures: int | None = None,
             placement_cost: np.ndarray | None = None) -> StepSequence:
    """The exact match of ``spec`` on ``graph`` with the least total transition cost.

    ``placement_cost`` ((M + 1) x N, e.g. :func:`locomotion_costs`) is added for clip c
    starting at spec measure t: among exact matches, the walk whose locomotion
    variations best follow a planned path.  SpecError for an unknown step, an empty
    library or a spec longer than ``song_measures``; NoSequenceError, carrying
    :class:`Feedback`, when no walk matches exactly.
    """
    spec = check_spec(graph, spec, song_measures)
    total = sum(i.measures for i in spec)
    penalty = placement_penalty(graph, spec, exact=True)
    if placement_cost is not None:
        penalty = penalty + placement_cost
    walk = _walk(graph, penalty, total)
    if walk is None:
        fb = explain(graph, spec)
        raise NoSequenceError(fb.summary, fb)
    return _result(graph, walk, spec)


def nearest(graph: MotionGraph, spec: Iterable[SpecItem]) -> StepSequence | None:
    """The walk with the fewest measures off the specification (then fewest broken constraints, then cost)."""
    spec = check_spec(graph, spec)
    total = sum(i.measures for i in spec)
    walk = _walk(graph, placement_penalty(graph, spec, exact=False), total)
    return None if walk is None else _result(graph, walk, spec)


# -- feedback: why a list cannot be danced, and what to record ----------------------------------------------------


@dataclass
class Feedback:
    """``summary`` (one line), the ``problems`` found, ``suggestions`` (what to record) and ``nearest`` sequences."""

    summary: str
    problems: list[str] = field(default_factory=list)
    suggestions: list[str] = field(default_factory=list)
    nearest: list[StepSequence] = field(default_factory=list)

    def to_record_list(self) -> str:
        """The feedback as a Markdown to-record list for the dancers."""
        lines = ["# To record", "", *[f"- [ ] {s}" for s in self.suggestions], "", "## Why", "",
                 *[f"- {p}" for p in self.problems]]
        if self.nearest:
            lines += ["", "## Nearest possible now", ""]
            for s in self.nearest:
                lines.append(f"- {' → '.join(s.clip_ids)} (off the list in measures "
                             f"{', '.join(str(m + 1) for m in s.mismatches) or 'none'})")
        return "\n".join(lines) + "\n"


def _feet(feet: set[str | None]) -> str:
    """"right foot", "left or right foot" ... for a set of lead feet."""
    names = sorted({"L": "left", "R": "right"}[f] for f in feet if f)
    return f"{' or '.join(names)} foot" if names else ""


def _by_pose(graph: MotionGraph, idx: list[int], attr: str) -> dict[str, set[str | None]]:
    """Pose (or clip id where the pose is not annotated) -> the lead feet of clips ``idx`` with it, in order."""
    out: dict[str, set[str | None]] = {}
    for c in idx:
        clip = graph.clips[c]
        out.setdefault(getattr(clip, attr) or f"as clip {clip.id}", set()).add(clip.foot)
    return out


def _ways(graph: MotionGraph, idx: list[int], attr: str, word: str) -> str:
    """E.g. "ending in fourth (right foot)" or "from plié (left or right foot)"."""
    parts = []
    for pose, feet in _by_pose(graph, idx, attr).items():
        f = _feet(feet)
        parts.append((pose if pose.startswith("as clip") else f"{word} {pose}") + (f" ({f})" if f else ""))
    return " or ".join(parts)


def _poses(graph: MotionGraph, idx: list[int], attr: str, word: str) -> str:
    """The poses alone, e.g. "in plié or sous-sus" (a fix names what to dance, the feet follow the step)."""
    return " or ".join(p if p.startswith("as clip") else f"{word} {p}" for p in _by_pose(graph, idx, attr))


def _len(graph: MotionGraph) -> np.ndarray:
    return np.array([c.last_measure - c.first_measure + 1 for c in graph.clips])


def _end_clips(graph: MotionGraph, pen: np.ndarray, total: int) -> np.ndarray | None:
    """Bool N: clips that end some exact walk at ``total`` (a forward reachability pass over the edges)."""
    n = len(graph.clips)
    length = _len(graph)
    src, dst, _ = graph.edges()
    reach = np.zeros((total + 1, n), dtype=bool)
    ok0 = np.isfinite(pen[0]) & (length <= total)
    reach[length[ok0], np.flatnonzero(ok0)] = True
    for t in range(1, total):
        live = reach[t, src] & np.isfinite(pen[t, dst])
        d = dst[live]
        reach[t + length[d], d] = True
    return reach[total] if reach[total].any() else None


def _start_clips(graph: MotionGraph, item: SpecItem) -> np.ndarray:
    """Bool N: clips that can begin an exact fill of ``item`` on its own."""
    pen = placement_penalty(graph, [item], exact=True)
    cand = np.flatnonzero(np.isfinite(pen[0]))
    out = np.zeros(len(graph.clips), dtype=bool)
    for c in cand:
        only = np.zeros(len(graph.clips), dtype=bool)
        only[c] = True
        p = pen.copy()
        p[0, ~only] = np.inf
        if _end_clips(graph, p, item.measures) is not None:
            out[c] = True
    return out


def _item_alone(graph: MotionGraph, item: SpecItem) -> tuple[str, list[str]] | None:
    """Why ``item`` cannot be danced even on its own, and what to record; None if it can."""
    if _end_clips(graph, placement_penalty(graph, [item], exact=True), item.measures) is not None:
        return None
    of_step = [c for c in graph.clips if c.step == item.step]
    fitting = [c for c in of_step
               if (item.foot in (None, c.foot)) and (item.style in (None, c.style))]
    if not fitting:
        return (f"no {item.describe()} in the library: its clips are on the "
                f"{_feet({c.foot for c in of_step}) or 'no annotated foot'}",
                [f"record {item.describe()}"])
    lengths = sorted({c.last_measure - c.first_measure + 1 for c in fitting})
    return (f"the {item.describe()} clips ({', '.join(map(str, lengths))} measures long, with their start and "
            f"end poses) cannot be joined to fill {item.measures} measures",
            [f"record {item.describe()} in one take"])


def explain(graph: MotionGraph, spec: list[SpecItem]) -> Feedback:
    """What stops ``spec`` from being danced exactly, the smallest set of recordings that fixes it, and the nearest walk."""
    problems: list[str] = []
    suggestions: list[str] = []
    for item in spec:
        why = _item_alone(graph, item)
        if why is not None:
            problems.append(why[0])
            suggestions.extend(s for s in why[1] if s not in suggestions)
    if not problems:
        # every item can be danced alone: the break is a join, at the first prefix that fails
        for k in range(1, len(spec)):
            ends = _end_clips(graph, placement_penalty(graph, spec[:k], exact=True), sum(i.measures for i in spec[:k]))
            if ends is None:  # cannot happen for k == 1 (item alone is possible); a later join broke
                continue
            a, b = spec[k - 1], spec[k]
            starts = _start_clips(graph, b)
            cost = graph.cost[np.ix_(ends, starts)]
            if np.isfinite(cost).any():
                continue
            end_idx, start_idx = np.flatnonzero(ends).tolist(), np.flatnonzero(starts).tolist()
            problems.append(f"no way from '{a.step}' {_ways(graph, end_idx, 'end_pose', 'ending in')} "
                            f"into '{b.step}' {_ways(graph, start_idx, 'start_pose', 'from')}")
            # the smallest fix is one recording: either step in the variation that meets the other
            suggestions.append(f"record '{a.step}' ending {_poses(graph, start_idx, 'start_pose', 'in')}, "
                               f"or '{b.step}' starting {_poses(graph, end_idx, 'end_pose', 'from')}")
            break
    near = nearest(graph, spec)
    if not problems:  # not reached when the checks above are complete; kept so the message is never empty
        problems.append("the steps can each be danced, but no chain of recorded joins links them in this order")
        suggestions.append("record the whole sequence once in one take")
    summary = problems[0] + (": " + suggestions[0] if suggestions else "")
    return Feedback(summary, problems, suggestions, [near] if near is not None else [])
