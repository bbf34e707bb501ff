"""The 2D plan animated (paper Fig. 8): frames drawn with OpenCV, written as MP4.

The stage is drawn as the house sees it (audience at the bottom, stage left on
the right), with wings, the centre line and the 1 m spike grid; dancers are
coloured circles at true size with a facing triangle and a one-second trail;
pairs passing closer than the near-miss clearance are linked in orange (red: touching).
The caption gives the clock, the measure and count, and the segment running.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..stage.formations import bearing_to_vector
from ..stage.plan import Plan
from ..video import Mp4Writer

if TYPE_CHECKING:
    from ..show.document import Show


def _bgr(colour: str) -> tuple[int, int, int]:
    """OpenCV's (blue, green, red) of "#rrggbb" (grey for anything else)."""
    c = colour.lstrip("#")
    if len(c) != 6:
        return (128, 128, 128)
    r, g, b = (int(c[i:i + 2], 16) for i in (0, 2, 4))
    return (b, g, r)


class StageCanvas:
    """Metres to pixels for a stage (``scale`` px per metre) and the static background image."""

    def __init__(self, show: Show, scale: float = 60.0) -> None:
        import cv2  # lazy: as in frames

        st = show.stage
        self.show, self.scale = show, scale
        reach = max([st.width / 2] + [abs(w.x) + w.width / 2 for w in st.wings]) + 0.3
        self.x0, self.y_top = -reach, st.depth + 0.6
        self.w = int(round(2 * reach * scale)) // 2 * 2
        self.h = int(round((st.depth + 0.6 + 1.6) * scale)) // 2 * 2  # codecs like even sizes
        img = np.full((self.h, self.w, 3), 250, np.uint8)
        hw = st.width / 2
        cv2.rectangle(img, self.px(-hw, st.depth), self.px(hw, 0), (226, 237, 243), -1)
        for x in np.arange(np.ceil(-hw), np.floor(hw) + 1):
            cv2.line(img, self.px(x, 0), self.px(x, st.depth), (191, 207, 216), 1)
        for y in np.arange(1, np.floor(st.depth) + 1):
            cv2.line(img, self.px(-hw, y), self.px(hw, y), (191, 207, 216), 1)
        for y in np.arange(0, st.depth, 0.3):
            cv2.line(img, self.px(0, y), self.px(0, min(y + 0.18, st.depth)), (43, 43, 43), 1)
        cv2.rectangle(img, self.px(-hw, st.depth), self.px(hw, 0), (43, 43, 43), 2)
        for wg in st.wings:
            a, b = self.px(wg.x - wg.width / 2, wg.y + wg.depth / 2), self.px(wg.x + wg.width / 2, wg.y - wg.depth / 2)
            cv2.rectangle(img, a, b, (211, 221, 226), -1)
            cv2.rectangle(img, a, b, (115, 130, 138), 1)
            cv2.putText(img, wg.name, (a[0] + 4, b[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (43, 43, 43), 1, cv2.LINE_AA)
        cx, _ = self.px(0, 0)
        cv2.putText(img, "AUDIENCE", (cx - 40, self.px(0, -0.45)[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                    (115, 130, 138), 1, cv2.LINE_AA)
        self.background = img

    def px(self, x: float, y: float) -> tuple[int, int]:
        """Pixel (column, row) of stage point (x, y) metres."""
        return int(round((x - self.x0) * self.scale)), int(round((self.y_top - y) * self.scale))


def frames(show: Show, plan: Plan, scale: float = 60.0, trail_s: float = 1.0,
           near_miss: float = 0.6) -> Iterator[np.ndarray]:
    """Yield BGR frames (h, w, 3) uint8 of the plan at its fixed rate.

    Dancers closer than ``near_miss`` metres of clearance are linked in orange, touching
    ones in red, so a rehearsal director sees the tight spots while it plays.
    """
    import cv2  # lazy: cv2 costs 0.3 s at import; only the video draws with it

    contact = plan.radius[:, None] + plan.radius[None, :]
    canvas = StageCanvas(show, scale)
    tm = show.music.tempo_map
    colours = [_bgr(d.colour) for d in show.dancers]
    names = {i: s.id for i, s in enumerate(show.segments)}
    grid = plan.grid_frame
    trail = max(1, int(round(trail_s * plan.fps)))
    m_all, b_all = tm.seconds_to_measure_beat(plan.times[grid])
    for k, f in enumerate(grid):
        img = canvas.background.copy()
        _draw_trails(img, canvas, plan, grid[max(0, k - trail):k + 1], colours)
        _draw_tight_pairs(img, canvas, plan, f, contact, near_miss)
        for i in range(len(plan.dancers)):
            _draw_dancer(img, canvas, plan, f, i, colours[i])
        t = float(plan.times[f])
        running = {int(s) for s in plan.segment[f] if s >= 0}
        caption = (f"{show.title}   {int(t // 60)}:{t % 60:05.2f}   measure {int(m_all[k])} count "
                   f"{int(np.floor(b_all[k]))}   " + ", ".join(names[s] for s in sorted(running)))
        cv2.putText(img, caption, (10, canvas.h - 12), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (43, 43, 43), 1, cv2.LINE_AA)
        yield img


def _draw_trails(img: np.ndarray, canvas: StageCanvas, plan: Plan, samples: np.ndarray,
                 colours: list[tuple[int, int, int]]) -> None:
    """Every dancer's path over the plan ``samples`` (the last second), in their colour."""
    import cv2  # lazy: as in frames

    for i in range(len(plan.dancers)):
        pts = np.array([canvas.px(*p) for p in plan.positions[samples, i]], np.int32)
        if len(pts) > 1:
            cv2.polylines(img, [pts], False, colours[i], 2, cv2.LINE_AA)


def _draw_tight_pairs(img: np.ndarray, canvas: StageCanvas, plan: Plan, f: int, contact: np.ndarray,
                      near_miss: float) -> None:
    """Pairs on stage at sample ``f`` closer than ``near_miss`` m of clearance get an orange link, touching
    ones (closer than ``contact``, their two radii) red."""
    import cv2  # lazy: as in frames

    p = plan.positions[f]
    gap = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1]) - contact
    on = plan.onstage[f]
    for a, b in zip(*np.nonzero(np.triu(gap < near_miss, 1) & on[:, None] & on[None, :]), strict=True):
        colour = (40, 40, 200) if gap[a, b] < 0 else (40, 140, 245)
        cv2.line(img, canvas.px(*p[a]), canvas.px(*p[b]), colour, 2, cv2.LINE_AA)


def _draw_dancer(img: np.ndarray, canvas: StageCanvas, plan: Plan, f: int, i: int,
                 colour: tuple[int, int, int]) -> None:
    """Dancer ``i`` at sample ``f``: a circle at true size, the facing triangle and the id's first letters."""
    import cv2  # lazy: as in frames

    x, y = plan.positions[f, i]
    c = canvas.px(x, y)
    r = max(2, int(round(plan.radius[i] * canvas.scale)))
    cv2.circle(img, c, r, colour, -1, cv2.LINE_AA)
    cv2.circle(img, c, r, (43, 43, 43), 1, cv2.LINE_AA)
    v = bearing_to_vector(plan.facing[f, i])
    side = np.array([-v[1], v[0]])
    tip = np.array([x, y]) + v * (plan.radius[i] + 0.22)
    base = np.array([x, y]) + v * (plan.radius[i] - 0.02)
    tri = np.array([canvas.px(*tip), canvas.px(*(base + side * 0.16)), canvas.px(*(base - side * 0.16))],
                   np.int32)
    cv2.fillConvexPoly(img, tri, (43, 43, 43), cv2.LINE_AA)
    label = plan.dancers[i][:3]
    (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.38, 1)
    cv2.putText(img, label, (c[0] - tw // 2, c[1] + th // 2), cv2.FONT_HERSHEY_SIMPLEX, 0.38,
                (255, 255, 255), 1, cv2.LINE_AA)


def write_video(show: Show, plan: Plan, output: str | Path, scale: float = 60.0,
                progress: Callable[[int, int], None] | None = None) -> int:
    """Write the animated plan to ``output`` (MP4, the plan's fps); returns the number of frames.

    ``progress(frames done, frames)`` is called every 30 frames and at the end.
    """
    out = Path(output)
    canvas = StageCanvas(show, scale)
    writer = Mp4Writer(out, plan.fps, (canvas.w, canvas.h))
    n = 0
    try:
        for img in frames(show, plan, scale):
            writer.write(img)
            n += 1
            if progress is not None and n % 30 == 0:
                progress(n, len(plan.grid_frame))
    except BaseException:
        writer.abandon()
        raise
    writer.close()  # every frame on disk, or OutputError (a full disk)
    if progress is not None:
        progress(n, n)
    return n
