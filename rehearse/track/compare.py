"""Planned versus tracked: per dancer per measure, how far from the mark and how late.

The plan's measure ends (``plan["measures"]``: index, time_s, positions) are the
marks.  A dancer's tracked position at a measure end is interpolated from their
track (none when the track has a gap of more than ``max_gap_s`` there).  The
*offset* is its distance from the planned position (m).  *Lateness* is how long
after the measure end the dancer first came within ``tolerance_m`` of the mark
(0 when already there, ``None`` when not reached before the next measure end);
a measure is *late* for a dancer when lateness exceeds ``late_s`` or the mark
was missed.  Tracked time 0 is show time ``offset_s``.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RehearseError


class CompareError(RehearseError):
    """Tracked data that cannot be compared with the plan."""


@dataclass
class Track:
    """One dancer's tracked samples: ``times`` (T,) s ascending, ``xy`` (T, 2) m."""

    times: np.ndarray
    xy: np.ndarray

    def at(self, t: np.ndarray, max_gap_s: float) -> np.ndarray:
        """Positions (N, 2) m at times ``t`` (N,) s, NaN outside the track or across a gap > ``max_gap_s``."""
        t = np.asarray(t, dtype=float)
        out = np.stack([np.interp(t, self.times, self.xy[:, 0]), np.interp(t, self.times, self.xy[:, 1])], -1)
        i = np.clip(np.searchsorted(self.times, t), 1, max(len(self.times) - 1, 1))
        lo, hi = self.times[i - 1], self.times[np.minimum(i, len(self.times) - 1)]
        bad = (t < self.times[0]) | (t > self.times[-1]) | ((hi - lo) > max_gap_s)
        exact = np.isin(t, self.times)
        out[bad & ~exact] = np.nan
        return out


def read_tracked_csv(path: str | Path) -> dict[str, Track]:
    """``time_s,id,x,y,confidence`` rows (as ``rehearse track`` writes them) grouped by id."""
    p = Path(path)
    try:
        with p.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            need = {"time_s", "id", "x", "y"}
            if not reader.fieldnames or not need <= set(reader.fieldnames):
                raise CompareError(f"{p}: header must have time_s,id,x,y (got {reader.fieldnames})")
            by: dict[str, list[tuple[float, float, float]]] = {}
            for n, row in enumerate(reader, start=2):
                try:
                    by.setdefault(row["id"], []).append((float(row["time_s"]), float(row["x"]), float(row["y"])))
                except (TypeError, ValueError):
                    raise CompareError(f"{p}: line {n}: time_s, x and y must be numbers") from None
    except OSError as exc:
        raise CompareError(f"{p}: cannot read: {exc.strerror or exc}") from None
    out = {}
    for k, rows in by.items():
        a = np.array(sorted(rows))
        out[k] = Track(a[:, 0], a[:, 1:])
    return out


def _marks(plan: dict) -> tuple[list[str], np.ndarray, np.ndarray, list[int]]:
    """Dancers, measure-end times (M,) s, planned positions (M, n, 2) m and measure indices from a plan dict."""
    if not isinstance(plan, dict) or not plan.get("measures"):
        raise CompareError("plan: no measures stored; run `rehearse plan SHOW.json` first")
    ids = list(plan["dancers"])
    ms = plan["measures"]
    times = np.array([m["time_s"] for m in ms], dtype=float)
    pos = np.array([[m["positions"][d][:2] for d in ids] for m in ms], dtype=float)
    return ids, times, pos, [int(m["index"]) for m in ms]


def compare(plan: dict, tracked: dict[str, Track], offset_s: float = 0.0, tolerance_m: float = 0.3,
            late_s: float = 0.25, max_gap_s: float = 0.5) -> dict:
    """The comparison as ``compare.json`` data: ``{"dancers": {id: {...}}, "measures": [{"index", "errors"}]}``.

    Per dancer: ``mean_error_m``, ``max_error_m`` (over measure ends with tracking), ``late_measures``
    (indices), ``lateness_s`` (per measure, ``None`` = not reached) and ``tracked_measures``.
    """
    ids, mt, mpos, index = _marks(plan)
    shifted = {k: Track(v.times + offset_s, v.xy) for k, v in tracked.items()}
    spans = [(v.times[0], v.times[-1]) for v in shifted.values() if len(v.times)]
    if not spans or max(s[1] for s in spans) < mt[0] or min(s[0] for s in spans) > mt[-1]:
        lo = min((s[0] for s in spans), default=float("nan"))
        hi = max((s[1] for s in spans), default=float("nan"))
        raise CompareError(f"tracked times {lo:.2f}..{hi:.2f} s (show time) do not overlap the show's "
                           f"measures {mt[0]:.2f}..{mt[-1]:.2f} s; use the offset between video and show")
    M = len(mt)
    err = np.full((M, len(ids)), np.nan)
    late: np.ndarray = np.full((M, len(ids)), np.nan)
    reached = np.zeros((M, len(ids)), bool)
    ends = np.append(mt[1:], mt[-1] + (mt[-1] - mt[-2] if M > 1 else 1.0))
    for j, d in enumerate(ids):
        tr = shifted.get(d)
        if tr is None or len(tr.times) == 0:
            continue
        err[:, j] = np.linalg.norm(tr.at(mt, max_gap_s) - mpos[:, j], axis=1)
        # first sample at or after each measure end within tolerance of its mark, before the next measure end
        dist = np.linalg.norm(tr.xy[None, :, :] - mpos[:, j, None, :], axis=2)  # (M, T)
        window = (tr.times[None, :] >= mt[:, None] - 1e-9) & (tr.times[None, :] < ends[:, None])
        hit = window & (dist <= tolerance_m)
        first = np.where(hit.any(axis=1), tr.times[np.argmax(hit, axis=1)], np.nan)
        on_mark = err[:, j] <= tolerance_m
        late[:, j] = np.where(on_mark, 0.0, first - mt)
        reached[:, j] = on_mark | hit.any(axis=1)
        late[~window.any(axis=1), j] = np.nan  # no tracking over that measure: unknown, not late

    def num(v: float) -> float | None:
        return None if not np.isfinite(v) else round(float(v), 4)

    dancers = {}
    for j, d in enumerate(ids):
        e = err[:, j]
        known = np.isfinite(e)
        tracked_j = d in shifted
        late_idx = [index[m] for m in range(M) if tracked_j and np.isfinite(e[m])
                    and (not reached[m, j] or late[m, j] > late_s)]
        dancers[d] = {"mean_error_m": num(np.nanmean(e)) if known.any() else None,
                      "max_error_m": num(np.nanmax(e)) if known.any() else None,
                      "late_measures": late_idx,
                      "lateness_s": [num(v) if reached[m, j] else None for m, v in enumerate(late[:, j])],
                      "tracked_measures": int(known.sum())}
    measures = [{"index": index[m], "time_s": round(float(mt[m]), 6),
                 "errors": {d: num(err[m, j]) for j, d in enumerate(ids)}} for m in range(M)]
    return {"dancers": dancers, "measures": measures,
            "settings": {"offset_s": offset_s, "tolerance_m": tolerance_m, "late_s": late_s}}
