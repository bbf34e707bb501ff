"""Taps on the downbeats: a person's grid for a recording (`rehearse timeline fix SONG --tap`).

Musicians set a DAW's grid by tapping the downbeats of a few measures (read from the
terminal by :mod:`rehearse.record.taps`).  The taps give the measure's length
(the median interval, with a skipped measure counted as two) and the first downbeat
(a least-squares line through the taps, which averages a person's +-30 ms); the
analysis's tatum gives the number of eighths in that measure, and so the meter,
unless the person names it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RehearseError
from .beats import METERS, analyse_file

MIN_TAPS = 3  # two intervals: a measure length that is not one stray interval


class TapError(RehearseError):
    """Taps that do not make a grid (too few, not a steady measure)."""


@dataclass(frozen=True)
class TappedGrid:
    """What the taps say: meter, quarter notes per minute and the first downbeat (s into the song)."""

    meter: str
    bpm: float
    downbeat_s: float
    measure_s: float

    @property
    def text(self) -> str:
        return f"{self.meter} at {self.bpm:.1f} bpm, a downbeat at {self.downbeat_s:.3f} s (measure {self.measure_s:.3f} s)"


def measure_from_taps(taps: list[float]) -> tuple[float, float]:
    """(first downbeat s, measure length s) from downbeat taps; a skipped measure counts as two."""
    t = np.sort(np.asarray(taps, dtype=float))
    if len(t) < MIN_TAPS:
        raise TapError(f"{len(t)} taps: tap at least {MIN_TAPS} downbeats")
    iv = np.diff(t)
    if np.any(iv < 0.2):
        raise TapError("two taps less than 0.2 s apart: tap only the downbeats, once each")
    period = float(np.min(iv)) if len(iv) < 3 else float(np.median(iv))
    n = np.round((t - t[0]) / period)
    if np.any(np.abs((t - t[0]) / period - n) > 0.25):
        raise TapError("the taps are not a steady measure: tap the downbeats of consecutive measures")
    slope, intercept = np.polyfit(n, t, 1)
    return float(intercept), float(slope)


def reading_from_taps(taps: list[float], meter: str | None = None, song: str | None = None) -> TappedGrid:
    """Meter, tempo and first downbeat from downbeat taps.

    With ``meter`` the tempo is its beats over the tapped measure; without it the
    song's analysed tatum (an eighth) says how many eighths the measure holds, and the
    meter of that length the analysis scores best is taken.
    """
    downbeat, measure = measure_from_taps(taps)
    if meter is None:
        if song is None:
            raise TapError("taps alone do not say the meter: give --meter A/B")
        res = analyse_file(song)
        eighths = int(round(measure * res.tatum_bpm / 60.0))
        same = [name for name in METERS if METERS[name][0] == eighths and " " not in name]
        if not same:
            raise TapError(f"the tapped measure ({measure:.2f} s) holds about {eighths} eighths at the song's "
                           f"{res.tatum_bpm:.0f} per minute, no meter we know: give --meter A/B")
        scored: dict[str, float] = {}
        for r in res.readings:  # a meter may be read at two levels: its best
            scored[r.meter] = max(scored.get(r.meter, 0.0), r.probability)
        meter = max(same, key=lambda name: (scored.get(name, 0.0), name == res.meter, -same.index(name)))
    if meter not in METERS:
        raise TapError(f"meter {meter}: taps know {', '.join(k for k in METERS if ' ' not in k)}")
    _, num, den, _, _ = METERS[meter]
    quarters = num * 4.0 / den
    return TappedGrid(meter, 60.0 * quarters / measure, max(0.0, downbeat), measure)
