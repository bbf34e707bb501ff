"""Feedback to dancers: why a step list cannot be danced from the library, and what to record (paper 5.1.1).

The paper's answer to a missing join is not a worse motion but a message to the
dancers.  :func:`explain` finds the first place the specification breaks and says
the smallest thing that would fix it, in structural terms the dancers annotated
(lead foot, start and end pose):

* one item cannot be danced at all: no clip of that step with those variations,
  or its clips cannot fill that many measures;
* two neighbouring items cannot be joined: every way the first can end fails to
  join every way the second can start -- record one of them in the other variation.

It also gives the nearest possible sequence (fewest measures off the list).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .graph import MotionGraph
from .sequencing import SpecItem, StepSequence, nearest, placement_penalty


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
            end_idx, start_idx = list(np.flatnonzero(ends)), list(np.flatnonzero(starts))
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
