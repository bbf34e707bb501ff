"""Planned versus tracked: per dancer per measure, how far from the mark and how late.

The plan's measure ends (``plan.measures``: index, time_s, positions) are the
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
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import RehearseError
from ..files import read_text
from ..show.plan import StoredPlan
from ..stage.plan import plan_from_json, sample
from .rows import SHOW_TIME_COLUMN  # the column `rehearse track` writes for show-clock rows

EDGE_S = 0.1  # how far (s) before its first or after its last sample a track still holds its position


class CompareError(RehearseError):
    """Tracked data that cannot be compared with the plan."""


@dataclass
class Track:
    """One dancer's tracked samples: ``times`` (T,) s ascending, ``xy`` (T, 2) m."""

    times: np.ndarray
    xy: np.ndarray

    def at(self, t: np.ndarray, max_gap_s: float) -> np.ndarray:
        """Positions (N, 2) m at times ``t`` (N,) s, NaN across a gap > ``max_gap_s`` or outside the track
        (by more than ``EDGE_S``, so a mark a fraction of a frame after the last one keeps its position)."""
        t = np.asarray(t, dtype=float)
        out = np.stack([np.interp(t, self.times, self.xy[:, 0]), np.interp(t, self.times, self.xy[:, 1])], -1)
        i = np.clip(np.searchsorted(self.times, t), 1, max(len(self.times) - 1, 1))
        lo, hi = self.times[i - 1], self.times[np.minimum(i, len(self.times) - 1)]
        edge = min(EDGE_S, max_gap_s)
        outside = (t < self.times[0] - edge) | (t > self.times[-1] + edge)
        inside = (t >= self.times[0]) & (t <= self.times[-1])
        across_gap = inside & ((hi - lo) > max_gap_s) & ~np.isin(t, self.times)
        out[outside | across_gap] = np.nan
        return out


MAX_TRACKED_BYTES = 1_000_000_000  # 10 dancers at 60 fps for 8 hours is ≈ 700 MB


def read_tracked_csv(path: str | Path) -> dict[str, Track]:
    """``time_s,id,x,y[,confidence]`` rows (as ``rehearse track`` writes them) grouped by id, each sorted by time.

    ``show_s`` in place of ``time_s`` is read the same way: times already on the show clock
    (:func:`tracked_on_show_clock` tells them apart)."""
    p = Path(path)
    text = read_text(p, MAX_TRACKED_BYTES, CompareError, "a tracked CSV")
    try:
        reader = csv.DictReader(io.StringIO(text, newline=""))
        fields = set(reader.fieldnames or ())
        column = SHOW_TIME_COLUMN if SHOW_TIME_COLUMN in fields and "time_s" not in fields else "time_s"
        if not {column, "id", "x", "y"} <= fields:
            raise CompareError(f"{p}: header must have time_s,id,x,y (got {reader.fieldnames})")
        by: dict[str, list[tuple[float, float, float]]] = {}
        for n, row in enumerate(reader, start=2):
            try:
                v = (float(row[column]), float(row["x"]), float(row["y"]))
            except (TypeError, ValueError):
                raise CompareError(f"{p}: line {n}: time_s, x and y must be numbers") from None
            if not all(map(np.isfinite, v)) or not row["id"]:
                raise CompareError(f"{p}: line {n}: {column}, x and y must be finite and id not empty")
            by.setdefault(row["id"], []).append(v)
    except csv.Error as exc:
        raise CompareError(f"{p}: not CSV: {exc}") from None
    out = {}
    for k, rows in by.items():
        a = np.array(sorted(rows))
        out[k] = Track(a[:, 0], a[:, 1:])
    return out


def tracked_on_show_clock(path: str | Path) -> bool:
    """Whether a tracked CSV's times are the show's (its header names ``show_s``: tracked from footage that a
    cue run stamped on the show clock), rather than the video's own from its start."""
    try:
        with open(path, encoding="utf-8", newline="") as f:
            header = next(csv.reader([f.readline()]), [])
    except (OSError, UnicodeDecodeError):
        return False  # read_tracked_csv names the problem
    return SHOW_TIME_COLUMN in header and "time_s" not in header


def dancer_lags(plan: StoredPlan | dict, tracked: dict[str, Track], max_lag_s: float = 1.0, step_s: float = 0.01,
                min_change_m: float = 0.05) -> dict[str, float | None]:
    """How far (s) each dancer runs behind the plan: the delay that lays their track (on show time) best over
    their planned path, searched over ±``max_lag_s`` at ``step_s`` and refined by a parabola (positive = late).

    None for a dancer without tracking inside the plan, or whose best and worst delays lay the track over
    the plan less than ``min_change_m`` (m) apart (standing still: no timing to see).
    """
    ids, t, pos, fac = _samples(plan)
    lags = np.arange(-max_lag_s, max_lag_s + step_s / 2, step_s)
    out: dict[str, float | None] = {}
    for j, d in enumerate(ids):
        tr = tracked.get(d)
        if tr is None:
            out[d] = None
            continue
        inside = (tr.times >= t[0]) & (tr.times <= t[-1])
        if inside.sum() < 3:
            out[d] = None
            continue
        k = np.nonzero(inside)[0]
        k = k[np.linspace(0, len(k) - 1, min(400, len(k))).round().astype(int)]
        q = tr.times[k][None, :] - lags[:, None]  # (L, S): the plan time each sample is at, for each delay
        planned = sample(t, pos[:, j:j + 1], fac[:, j:j + 1], q.ravel())[0].reshape(len(lags), len(k), 2)
        score = np.linalg.norm(planned - tr.xy[k][None], axis=2).mean(axis=1)
        if np.ptp(score) < min_change_m:
            out[d] = None
            continue
        b = int(np.argmin(score))
        frac = 0.0
        if 0 < b < len(lags) - 1:
            y0, y1, y2 = score[b - 1:b + 2]
            den = y0 - 2 * y1 + y2
            frac = float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5)) if den > 0 else 0.0
        out[d] = round(float(lags[b] + frac * step_s), 4) + 0.0
    return out


def _samples(plan: StoredPlan | dict) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """A plan's fixed-rate samples (dancers, times (F,) s, positions (F, n, 2) m, facing (F, n) deg): a show's
    typed plan, or plan JSON as :func:`rehearse.stage.plan.plan_json` writes it (a file, a test's plan)."""
    if isinstance(plan, StoredPlan):
        return plan.samples()
    return plan_from_json(plan)


def _marks(plan: StoredPlan | dict) -> tuple[list[str], np.ndarray, np.ndarray, list[int]]:
    """Dancers, measure-end times (M,) s, planned positions (M, n, 2) m and measure indices from a plan (a show's
    typed plan or plan JSON)."""
    if isinstance(plan, StoredPlan):
        if not plan.measures:
            raise CompareError("plan: no measures stored; run `rehearse plan SHOW.json --write` first")
        ids = list(plan.dancers)
        times = np.array([m.time_s for m in plan.measures], dtype=float)
        pos = np.array([[m.positions[d][:2] for d in ids] for m in plan.measures], dtype=float)
        return ids, times, pos, [m.index for m in plan.measures]
    if not isinstance(plan, dict) or not plan.get("measures"):
        raise CompareError("plan: no measures stored; run `rehearse plan SHOW.json --write` first")
    ids = list(plan["dancers"])
    ms = plan["measures"]
    times = np.array([m["time_s"] for m in ms], dtype=float)
    pos = np.array([[m["positions"][d][:2] for d in ids] for m in ms], dtype=float)
    return ids, times, pos, [int(m["index"]) for m in ms]


def timeline(plan: StoredPlan | dict, tracked: dict[str, Track], max_gap_s: float = 0.5
             ) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """Planned and tracked positions on the plan's own frame times (show time) where any tracking exists.

    Returns dancers, times (F,) s, planned (F, n, 2) m and tracked (F, n, 2) m (NaN where a dancer is untracked).
    ``tracked`` is already on show time.
    """
    ids, t, pos, _ = _samples(plan)
    spans = [(v.times[0], v.times[-1]) for k, v in tracked.items() if k in ids and len(v.times)]
    if not spans:
        return ids, t[:0], pos[:0], pos[:0]
    keep = (t >= min(s[0] for s in spans)) & (t <= max(s[1] for s in spans))
    t, pos = t[keep], pos[keep]
    tr = np.full(pos.shape, np.nan)
    for j, d in enumerate(ids):
        if d in tracked and len(tracked[d].times):
            tr[:, j] = tracked[d].at(t, max_gap_s)
    return ids, t, pos, tr


def find_swaps(ids: list[str], planned: np.ndarray, tracked: np.ndarray, index: list[int],
               tolerance_m: float) -> list[dict]:
    """Pairs of dancers standing on each other's marks at a measure end: ``[{"measure", "dancers": [a, b]}]``.

    ``planned`` and ``tracked`` are (M, n, 2) m at the measure ends; both must be off their own mark
    and within ``tolerance_m`` of the other's.
    """
    d = np.linalg.norm(tracked[:, :, None, :] - planned[:, None, :, :], axis=3)  # (M, n tracked, n marks)
    own = np.diagonal(d, axis1=1, axis2=2)  # (M, n)
    off = own > tolerance_m
    hit = (d <= tolerance_m) & (np.swapaxes(d, 1, 2) <= tolerance_m) & off[:, :, None] & off[:, None, :]
    m, a, b = np.nonzero(np.triu(hit, k=1))
    return [{"measure": index[mm], "dancers": [ids[aa], ids[bb]]} for mm, aa, bb in zip(m, a, b, strict=True)]


def find_near_misses(ids: list[str], times: np.ndarray, planned: np.ndarray, tracked: np.ndarray,
                     measure_times: np.ndarray, index: list[int], near_m: float) -> list[dict]:
    """Moments two tracked dancers came closer than ``near_m`` (m) where the plan keeps them at least that far apart.

    One event per contiguous run of frames: ``{"dancers", "measure", "start_s", "end_s", "min_distance_m"}``
    (``measure``: the measure whose end last passed at ``start_s``, or the first measure).
    """
    n = len(ids)
    if len(times) == 0 or n < 2:
        return []
    a, b = np.triu_indices(n, k=1)
    dt = np.linalg.norm(tracked[:, a] - tracked[:, b], axis=2)  # (F, pairs), NaN when either is untracked
    dp = np.linalg.norm(planned[:, a] - planned[:, b], axis=2)
    close = np.nan_to_num(dt, nan=np.inf) < near_m
    close &= dp >= near_m
    pad = np.zeros((1, close.shape[1]), bool)
    edges = np.diff(np.concatenate([pad, close, pad]).astype(np.int8), axis=0)
    out = []
    for s, p in zip(*np.nonzero(edges == 1), strict=True):  # one iteration per event, not per frame
        e = s + int(np.argmax(edges[s:, p] == -1))
        m = max(int(np.searchsorted(measure_times, times[s], side="right")) - 1, 0)
        out.append({"dancers": [ids[a[p]], ids[b[p]]], "measure": index[m],
                    "start_s": round(float(times[s]), 4), "end_s": round(float(times[e - 1]), 4),
                    "min_distance_m": round(float(np.min(dt[s:e, p])), 4)})
    return sorted(out, key=lambda ev: (ev["start_s"], ev["dancers"]))


def shift(tracked: dict[str, Track], offset_s: float) -> dict[str, Track]:
    """Tracks moved onto show time: tracked time 0 is show time ``offset_s``."""
    return {k: Track(v.times + offset_s, v.xy) for k, v in tracked.items()}


def compare(plan: StoredPlan | dict, tracked: dict[str, Track], offset_s: float = 0.0, tolerance_m: float = 0.3,
            late_s: float = 0.25, max_gap_s: float = 0.5, near_m: float = 0.5, timing: str = "offset") -> dict:
    """The comparison as ``compare.json`` data; see :func:`compare_with_timeline`."""
    return compare_with_timeline(plan, tracked, offset_s, tolerance_m, late_s, max_gap_s, near_m, timing)[0]


def compare_with_timeline(plan: StoredPlan | dict, tracked: dict[str, Track], offset_s: float = 0.0, tolerance_m: float = 0.3,
                          late_s: float = 0.25, max_gap_s: float = 0.5, near_m: float = 0.5, timing: str = "offset"
                          ) -> tuple[dict, tuple[list[str], np.ndarray, np.ndarray, np.ndarray]]:
    """The comparison as ``compare.json`` data: ``{"dancers": {id: {...}}, "measures": [{"index", "errors"}]}``.

    Per dancer: ``mean_error_m``, ``max_error_m`` (over measure ends with tracking), ``late_measures``
    (indices), ``lateness_s`` (per measure, ``None`` = not reached), ``tracked_measures``, ``swaps`` and
    ``near_misses`` (counts), ``lag_s`` (how far behind the plan they ran, :func:`dancer_lags`; None when it
    cannot be seen).  ``timing`` (``"stamps"``: the tracks came on show time from the video's show-clock
    stamps; ``"offset"``: ``offset_s`` was given; ``"auto"``: it was estimated) is kept in the settings.
    Top level also: ``swaps`` (see :func:`find_swaps`) and ``near_misses``
    (:func:`find_near_misses`, closer than ``near_m``).  Also returns the :func:`timeline` (on show time) the
    near-misses were found on, for the report's pictures.
    """
    ids, mt, mpos, index = _marks(plan)
    shifted = shift(tracked, offset_s)
    _check_overlap(ids, tracked, shifted, mt)
    at_marks = np.stack([shifted[d].at(mt, max_gap_s) if d in shifted and len(shifted[d].times)
                         else np.full((len(mt), 2), np.nan) for d in ids], axis=1)  # (M, n, 2), NaN untracked
    err = np.linalg.norm(at_marks - mpos, axis=2)  # (M, n)
    late, reached = _lateness(ids, shifted, mt, mpos, err, tolerance_m)
    dancers = {d: _dancer_summary(err[:, j], late[:, j], reached[:, j], d in shifted, index, late_s)
               for j, d in enumerate(ids)}
    swaps = find_swaps(ids, mpos, at_marks, index, tolerance_m)
    line = timeline(plan, shifted, max_gap_s)
    near = find_near_misses(ids, *line[1:], mt, index, near_m)
    lags = dancer_lags(plan, shifted)
    for d in ids:
        dancers[d]["lag_s"] = lags.get(d)
        dancers[d]["swaps"] = sum(d in s["dancers"] for s in swaps)
        dancers[d]["near_misses"] = sum(d in e["dancers"] for e in near)
    measures = [{"index": index[m], "time_s": round(float(mt[m]), 6),
                 "errors": {d: _num(err[m, j]) for j, d in enumerate(ids)},
                 "late": [d for d in ids if index[m] in dancers[d]["late_measures"]]} for m in range(len(mt))]
    return {"dancers": dancers, "measures": measures, "swaps": swaps, "near_misses": near,
            "settings": {"offset_s": offset_s, "timing": timing, "tolerance_m": tolerance_m, "late_s": late_s, "near_m": near_m}}, line


def _check_overlap(ids: list[str], tracked: dict[str, Track], shifted: dict[str, Track], mt: np.ndarray) -> None:
    """Tracks that name no dancer, or lie wholly outside the measures (show time): nothing to compare."""
    if tracked and not set(ids) & set(tracked):
        raise CompareError(f"tracked ids {', '.join(sorted(tracked)[:6])} name none of the show's dancers "
                           f"({', '.join(ids[:6])}); track with --show so tracks take the dancers' ids")
    spans = [(v.times[0], v.times[-1]) for v in shifted.values() if len(v.times)]
    if not spans or max(s[1] for s in spans) < mt[0] or min(s[0] for s in spans) > mt[-1]:
        lo = min((s[0] for s in spans), default=float("nan"))
        hi = max((s[1] for s in spans), default=float("nan"))
        raise CompareError(f"tracked times {lo:.2f}..{hi:.2f} s (show time) do not overlap the show's "
                           f"measures {mt[0]:.2f}..{mt[-1]:.2f} s; give the show time of the video's start (--offset S)")


def _lateness(ids: list[str], shifted: dict[str, Track], mt: np.ndarray, mpos: np.ndarray, err: np.ndarray,
              tolerance_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Per measure end and dancer (M, n): how late (s) they came within ``tolerance_m`` of the mark (0 when on it
    at the measure end, NaN with no tracking over the measure), and whether they reached it before the next."""
    M = len(mt)
    late: np.ndarray = np.full((M, len(ids)), np.nan)
    reached = np.zeros((M, len(ids)), bool)
    ends = np.append(mt[1:], mt[-1] + (mt[-1] - mt[-2] if M > 1 else 1.0))
    for j, d in enumerate(ids):
        tr = shifted.get(d)
        if tr is None or len(tr.times) == 0:
            continue
        # first sample at or after each measure end within tolerance of its mark, before the next measure end
        dist = np.linalg.norm(tr.xy[None, :, :] - mpos[:, j, None, :], axis=2)  # (M, T)
        window = (tr.times[None, :] >= mt[:, None] - 1e-9) & (tr.times[None, :] < ends[:, None])
        hit = window & (dist <= tolerance_m)
        first = np.where(hit.any(axis=1), tr.times[np.argmax(hit, axis=1)], np.nan)
        on_mark = err[:, j] <= tolerance_m
        late[:, j] = np.where(on_mark, 0.0, first - mt)
        reached[:, j] = on_mark | hit.any(axis=1)
        late[~window.any(axis=1), j] = np.nan  # no tracking over that measure: unknown, not late
    return late, reached


def _num(v: float) -> float | None:
    """A figure for compare.json: rounded to 4 decimals, None when not finite."""
    return None if not np.isfinite(v) else round(float(v), 4)


def _dancer_summary(e: np.ndarray, late: np.ndarray, reached: np.ndarray, tracked: bool, index: list[int],
                    late_s: float) -> dict:
    """One dancer's errors (m) and lateness (s) over the measure ends: ``e``, ``late``, ``reached`` (M,)."""
    known = np.isfinite(e)
    late_idx = [index[m] for m in range(len(e)) if tracked and np.isfinite(e[m])
                and (not reached[m] or late[m] > late_s)]
    return {"mean_error_m": _num(np.nanmean(e)) if known.any() else None,
            "max_error_m": _num(np.nanmax(e)) if known.any() else None,
            "late_measures": late_idx,
            "lateness_s": [_num(v) if reached[m] else None for m, v in enumerate(late)],
            "tracked_measures": int(known.sum())}


def estimate_offset(plan: StoredPlan | dict, tracked: dict[str, Track], step_s: float | None = None) -> tuple[float, float]:
    """The show time of tracked time 0 that best lays the tracks over the plan, and the mean distance (m) there.

    Every offset that keeps some tracking inside the plan is tried at 0.1 s, then around the best at
    ``step_s`` (default: the plan's frame interval); the score is the mean distance between each dancer's
    tracked positions (up to 300 samples each) and their planned positions at the shifted times.
    """
    ids, t, pos, fac = _samples(plan)
    step_s = step_s or (t[1] - t[0] if len(t) > 1 else 0.1)
    ts, js, xy = [], [], []
    for j, d in enumerate(ids):
        tr = tracked.get(d)
        if tr is None or len(tr.times) == 0:
            continue
        k = np.linspace(0, len(tr.times) - 1, min(300, len(tr.times))).round().astype(int)
        ts.append(tr.times[k])
        js.append(np.full(len(k), j))
        xy.append(tr.xy[k])
    if not ts:
        raise CompareError(f"tracked ids name none of the show's dancers ({', '.join(ids[:6])}); cannot align")
    tt, jj, pp = np.concatenate(ts), np.concatenate(js), np.concatenate(xy)

    def score(offsets: np.ndarray) -> np.ndarray:
        q = tt[None, :] + offsets[:, None]  # (O, S) show times
        inside = (q >= t[0]) & (q <= t[-1])
        planned = np.empty(q.shape + (2,))  # (O, S, 2): each sample's own dancer only, not all n of them
        for j in np.unique(jj):
            cols = jj == j
            planned[:, cols] = sample(t, pos[:, j:j + 1], fac[:, j:j + 1], q[:, cols].ravel())[0].reshape(
                len(offsets), -1, 2)
        d = np.linalg.norm(planned - pp[None], axis=2)
        enough = inside.mean(axis=1) >= 0.5  # at least half the tracking inside the show
        return np.where(enough, np.where(inside, d, 0).sum(axis=1) / np.maximum(inside.sum(axis=1), 1), np.inf)

    coarse = np.arange(t[0] - tt.max(), t[-1] - tt.min() + 0.1, 0.1)
    s = np.concatenate([score(c) for c in np.array_split(coarse, max(1, len(coarse) // 200))])
    if not np.isfinite(s).any():
        raise CompareError("tracked times are too long for the show to lay them over it; give --offset")
    best = coarse[int(np.argmin(s))]
    fine = np.arange(best - 0.1, best + 0.1 + 1e-9, step_s)
    sf = score(fine)
    best_k = int(np.argmin(sf))
    return float(fine[best_k]) + 0.0, float(sf[best_k])  # + 0.0: no "-0.000 s"
