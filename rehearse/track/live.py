"""Live comparison on the music clock: as each measure ends, how far every dancer is from their mark.

:class:`LiveComparer` is fed the tracker's points frame by frame (video time, seconds)
and returns the lines to print: at each measure end (show time = video time +
``offset_s``) one line with every dancer's distance from the planned mark, then one line
when a dancer who was off reaches that mark late, or a note at the next measure end that
they never did.  The same rules as ``rehearse compare`` (tolerance, late after ``late_s``).
:attr:`LiveComparer.corrections` collects what the floor should show: a dancer off
their mark gets it lit (``("show", dancer, (x, y))``) until they reach it or the next
measure ends (``("clear", dancer, None)``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..show.plan import StoredPlan
from .compare import _marks


@dataclass
class LiveComparer:
    """Per-measure deltas of a running rehearsal against ``plan`` (the stored plan dict)."""

    plan: StoredPlan | dict
    offset_s: float = 0.0
    tolerance_m: float = 0.3
    late_s: float = 0.25
    ids: list[str] = field(init=False)
    _next: int | None = field(init=False, default=None)  # the next measure to report; None before the first frame
    _pending: dict = field(init=False, default_factory=dict)  # dancer -> measure position k still to reach
    _last: dict = field(init=False, default_factory=dict)  # dancer -> (x, y) last seen
    # ("show", dancer, (x, y) of its mark) or ("clear", dancer, None): what the floor should show next
    corrections: list[tuple[str, str, tuple[float, float] | None]] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        self.ids, self.times, self.marks, self.index = _marks(self.plan)

    def _clock(self, show_t: float) -> str:
        return f"{int(show_t // 60)}:{show_t % 60:05.2f}"

    def update(self, video_t: float, points: list) -> list[str]:
        """Lines to print after the frame at ``video_t`` (s) whose tracker points are ``points``."""
        t = video_t + self.offset_s
        if self._next is None:  # measures that ended before the first frame are not this rehearsal's
            self._next = int(np.searchsorted(self.times, t - 0.1))
        for p in points:
            self._last[p.id] = (p.x, p.y)
        out = []
        for d, k in list(self._pending.items()):  # late arrivals at a mark missed at its measure end
            if d in self._last and np.hypot(*(np.subtract(self._last[d], self.marks[k, self.ids.index(d)]))) \
                    <= self.tolerance_m:
                late = t - self.times[k]
                flag = "LATE" if late > self.late_s else "just late"
                out.append(f"  {d} on the m{self.index[k]} mark {late:.2f} s after its measure end ({flag})")
                del self._pending[d]
                self.corrections.append(("clear", d, None))
        while self._next < len(self.times) and t >= self.times[self._next] - 1e-9:
            k = self._next
            missed = sorted(d for d, kk in self._pending.items() if kk < k)
            for d in missed:
                del self._pending[d]
                self.corrections.append(("clear", d, None))
            cells = []
            for j, d in enumerate(self.ids):
                if d not in self._last:
                    cells.append(f"{d} —")
                    continue
                off = float(np.hypot(*(np.subtract(self._last[d], self.marks[k, j]))))
                bad = off > self.tolerance_m
                if bad:
                    self._pending[d] = k
                    self.corrections.append(("show", d, (float(self.marks[k, j, 0]), float(self.marks[k, j, 1]))))
                cells.append(f"{d} {off * 100:.0f} cm{' OFF' if bad else ''}")
            line = f"m{self.index[k]} {self._clock(self.times[k])}  " + "  ".join(cells)
            if missed:
                line += f"  | never reached their previous mark: {', '.join(missed)}"
            out.append(line)
            self._next += 1
        return out
