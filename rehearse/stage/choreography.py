"""The demo's group motion: eight dancers, three formations, every kind of evolution.

:func:`demo_group_motion` writes formations and motion segments into a show:
an entrance from the wings into a line (minimal-total matching), a hold, the line
opening into a ring (equal distances), the ring travelling along a sketched
spline, its two halves crossing over through each other, a mirrored wedge
(bottleneck matching), an attractor pulling everyone upstage, and a return to the
line for the bow.  The spans scale to the song's measures.
"""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

from ..show.model import formations_from_json, segments_from_json
from .errors import StageError

if TYPE_CHECKING:
    from ..show.document import Show

FORMATIONS: list[dict] = [
    {"name": "line", "description": "a line across downstage, facing out",
     "shape": {"kind": "line", "from": [-4.2, 2.0], "to": [4.2, 2.0]}, "pattern": "even", "facing": "audience"},
    {"name": "ring", "description": "a ring centre stage, everyone facing in",
     "shape": {"kind": "circle", "centre": [0.0, 4.6], "radius": 2.2}, "pattern": "even", "facing": "centre"},
    {"name": "wedge", "description": "a V pointing at the audience, mirrored on the centre line",
     "shape": {"kind": "v", "apex": [0.0, 2.4], "arm": 4.4, "opening_deg": 110, "pointing_deg": 0},
     "pattern": "even", "mirror": [[0.0, 0.0], [0.0, 8.0]], "facing": "audience"},
]

# (id, weight in measures of a 32-measure song, segment body)
_PLAN: list[tuple[str, int, dict]] = [
    ("entrance", 4, {"type": "boundary", "to": "line", "matching": "min_total", "facing": "path"}),
    ("hold the line", 2, {"type": "fixed", "formation": "line"}),
    ("open to the ring", 4, {"type": "boundary", "to": "ring", "matching": "equal", "facing": "path"}),
    ("the ring travels", 4, {"type": "sketch", "path": [[0.0, 4.6], [1.0, 5.0], [1.8, 4.7], [2.4, 4.4]],
                             "spline": True, "orient": "rotate", "facing": "keep"}),
    ("cross-over", 4, {"type": "procedural", "rules": [{"kind": "cross_over"}]}),
    ("into the wedge", 4, {"type": "boundary", "to": "wedge", "matching": "bottleneck", "facing": "interpolate"}),
    ("drawn upstage", 4, {"type": "procedural", "seed": 7, "max_speed": 1.2,
                          "rules": [{"kind": "attract", "point": [0.0, 5.4], "strength": 1.5, "falloff": 3.0},
                                    {"kind": "separation", "radius": 1.6, "strength": 1.5}]}),
    ("back to the line", 4, {"type": "boundary", "to": "line", "matching": "min_total", "facing": "path"}),
    ("bow", 2, {"type": "fixed", "formation": "line"}),
]


def demo_group_motion(show: Show, group: str | None = None, first: int = 1, last: int | None = None) -> Show:
    """Write the demo formations and segments into ``show`` (in place) and return it.

    ``group`` (default: the first top-level group) is laid out for eight dancers; the
    segments fill measures ``first``..``last`` (default: the song's last measure),
    scaled from the 32-measure layout, and need at least 16 measures.  Existing
    formations of the same names and all existing segments are replaced.
    """
    if group is None:
        if not show.groups:
            raise StageError("demo group motion: the show has no groups")
        group = show.groups[0].id
    g = next((x for x in show.all_groups() if x.id == group), None)
    if g is None:
        raise StageError(f"demo group motion: unknown group {group!r}")
    last = show.music.tempo_map.measure_count if last is None else last
    span = last - first + 1
    if span < 16:
        raise StageError(f"demo group motion: measures {first}-{last} are {span}; the demo needs at least 16")
    weights = [w for _, w, _ in _PLAN]
    # Cumulative rounding keeps every span at least one measure and the total exact.
    total = sum(weights)
    edges = [first + round(sum(weights[:i]) * span / total) for i in range(len(weights) + 1)]
    segments = []
    for (sid, _, body), a, b in zip(_PLAN, edges[:-1], edges[1:], strict=True):
        seg = {"id": sid, "group": group, "measures": [a, max(a, b - 1)]}
        seg.update(copy.deepcopy(body))
        segments.append(seg)
    names = {f["name"] for f in FORMATIONS}
    show.formations = [f for f in show.formations if f.name not in names] + formations_from_json(FORMATIONS)
    show.segments = segments_from_json(segments)
    return show
