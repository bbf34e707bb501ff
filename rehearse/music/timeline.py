"""The song's musical time: tempo changes, meter changes, markers and measures.

A :class:`TempoMap` converts between seconds, MIDI ticks, beats (quarter notes)
and (measure, beat).  Everything a person authors in rehearse is addressed in
measures and beats; seconds only appear at the edges.

Conventions
-----------
* ``ticks`` count MIDI ticks from the start of the song (tick 0), as floats so
  that positions between ticks can be expressed.
* ``beats`` (in :meth:`TempoMap.beats_to_seconds`) are quarter notes, as in MIDI.
* ``measure`` is 1-based; ``beat`` inside a measure is 1-based and counted in
  the meter's own unit (eighth notes in 6/8), with a fractional part.
* Times before the song (count-in) and after its last measure are extrapolated
  with the first and last tempo and meter, so measure 0 is the measure before
  measure 1.
* ``offset_s`` is the time of tick 0 on the clock (0 for MIDI files; the
  position of the first downbeat for songs that exist only as audio).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import overload

import numpy as np

from ..errors import RehearseError

DEFAULT_US_PER_QUARTER = 500_000.0  # 120 bpm, the SMF default
DEFAULT_METER = (4, 4)
MAX_MEASURES = 100_000  # four hours of 4/4 at 120 bpm is 7,200; a larger count is damage, not music


class TimelineError(RehearseError, ValueError):
    """A tempo map that cannot be built, or a position outside what it can express."""


def default_grouping(numerator: int, denominator: int) -> tuple[int, ...]:
    """How the beats of a measure group into pulses when nobody says otherwise.

    Compound meters (6/8, 9/8, 12/8: numerator a multiple of 3 above 3) pulse in
    threes; 5 and 7 eighths take the common 2+3 and 2+2+3; everything else has
    a pulse on every beat.
    """
    if numerator > 3 and numerator % 3 == 0:
        return (3,) * (numerator // 3)
    if denominator >= 8 and numerator == 5:
        return (2, 3)
    if denominator >= 8 and numerator == 7:
        return (2, 2, 3)
    return (1,) * numerator


def parse_meter(text: str) -> tuple[int, int]:
    """Parse ``"7/8"`` into ``(7, 8)``; the denominator must be a power of two."""
    try:
        num_s, den_s = text.strip().split("/")
        num, den = int(num_s), int(den_s)
    except ValueError:
        raise TimelineError(f"meter {text!r}: expected NUMERATOR/DENOMINATOR such as 4/4 or 7/8") from None
    if not 1 <= num <= 255:
        raise TimelineError(f"meter {text!r}: numerator must be 1..255")
    if den < 1 or den > 256 or den & (den - 1):
        raise TimelineError(f"meter {text!r}: denominator must be a power of two (1..256)")
    return num, den


def parse_grouping(text: str, numerator: int | None = None) -> tuple[int, ...]:
    """Parse ``"2+2+3"``; when ``numerator`` is given the groups must add up to it."""
    try:
        groups = tuple(int(g) for g in text.strip().split("+"))
    except ValueError:
        raise TimelineError(f"grouping {text!r}: expected beats per pulse joined by '+', such as 2+2+3") from None
    if not groups or any(g < 1 for g in groups):
        raise TimelineError(f"grouping {text!r}: every group needs at least one beat")
    if numerator is not None and sum(groups) != numerator:
        raise TimelineError(f"grouping {text!r} adds up to {sum(groups)} beats, the meter has {numerator}")
    return groups


MAX_OFFSET_S = 1e10
"""The largest offset (s) a tempo map takes: any Unix time in seconds until 2286, at 2 µs resolution."""


@dataclass(frozen=True)
class Tempo:
    """A tempo change at ``tick``: microseconds per quarter note (MIDI FF 51)."""

    tick: int
    us_per_quarter: float

    @property
    def bpm(self) -> float:
        return 60_000_000.0 / self.us_per_quarter


@dataclass(frozen=True)
class Meter:
    """A meter (time signature, MIDI FF 58) starting a new measure at ``tick``."""

    tick: int
    numerator: int
    denominator: int
    grouping: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if not self.grouping:
            object.__setattr__(self, "grouping", default_grouping(self.numerator, self.denominator))
        elif sum(self.grouping) != self.numerator:
            raise TimelineError(
                f"meter {self.numerator}/{self.denominator} at tick {self.tick}: grouping "
                f"{'+'.join(map(str, self.grouping))} does not add up to {self.numerator}"
            )

    @property
    def text(self) -> str:
        return f"{self.numerator}/{self.denominator}"


@dataclass(frozen=True)
class Marker:
    """A control signal of the song: a marker (FF 06) or cue point (FF 07)."""

    kind: str  # "marker" | "cue"
    text: str
    tick: int


@dataclass(frozen=True)
class Measure:
    """One measure: ``index`` is 1-based; times in seconds; ``bpm`` at its start."""

    index: int
    start_tick: float
    length_ticks: float
    start_s: float
    duration_s: float
    numerator: int
    denominator: int
    grouping: tuple[int, ...]
    bpm: float
    short: bool = False  # a meter change closed it before its full length


class SegmentIndex:
    """``searchsorted(knots, x, 'right') - 1`` clipped to ``[0, n-1]``, for many queries at once.

    A uniform bucket table over the knots' range gives each query its segment in
    a few vectorised passes instead of a binary search per element, which is
    what makes a million conversions cheap.  NaN queries land in segment 0.
    """

    def __init__(self, knots: np.ndarray) -> None:
        self.knots = np.asarray(knots, dtype=np.float64)
        self.n = len(self.knots)
        self.lo = float(self.knots[0]) if self.n else 0.0
        span = float(self.knots[-1] - self.knots[0]) if self.n > 1 else 0.0
        self.table: np.ndarray | None = None
        if self.n < 2 or not np.isfinite(span) or span <= 0:
            return
        buckets = max(64, 4 * self.n)
        while True:
            scale = buckets / span
            edges = self.lo + np.arange(buckets + 1) / scale
            table = np.clip(np.searchsorted(self.knots, edges, side="right") - 1, 0, self.n - 1)
            # Count to the last knot itself: float error can put the last edge just short of it.
            steps = int(np.max(np.diff(np.append(table[:-1], self.n - 1))))
            if steps <= 2 or buckets >= 1 << 20:
                break
            buckets = min(buckets * 4, 1 << 20)  # exactly the cap: 4 x 15,360 knots' worth went to 3.9 M (~120 MB)
        self.table, self.scale, self.buckets, self.steps = table[:-1], scale, buckets, max(1, steps)
        self.knots_pad = np.append(self.knots, np.inf)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.table is None:
            return np.zeros(np.shape(x), dtype=np.intp)
        shape = np.shape(x)
        x = np.atleast_1d(x)
        b = np.subtract(x, self.lo)
        b *= self.scale
        np.fmax(b, 0.0, out=b)
        np.fmin(b, self.buckets - 1, out=b)
        idx = self.table[b.astype(np.intp)]
        for _ in range(self.steps):
            # knots_pad ends in +inf, so idx + 1 is always a valid place to look
            idx += self.knots_pad[idx + 1] <= x
        # a bucket's edge is computed in floating point, so a query just below it may sit in the bucket while
        # knots between it and the edge (a cluster of tiny knots near 0) lie above it: step back past those
        back = (idx > 0) & (self.knots[idx] > x)
        while back.any():
            idx -= back
            back = (idx > 0) & (self.knots[idx] > x)
        return idx.reshape(shape)


def _as_array(x: float | Sequence[float] | np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64)


def _unwrap(result: np.ndarray, like: float | Sequence[float] | np.ndarray) -> np.ndarray | float:
    if np.ndim(like) == 0:
        return float(result)
    return result


@dataclass(frozen=True, eq=False)
class TempoMap:
    """Tempo, meter and markers of one song, and conversions between its clocks.

    Build one with :meth:`from_events` (which applies the SMF defaults and
    resolves conflicts), :meth:`constant`, or the readers in
    :mod:`rehearse.music.midifile` and :mod:`rehearse.music.tempofile`.
    """

    ticks_per_beat: int
    tempos: tuple[Tempo, ...]
    meters: tuple[Meter, ...]
    markers: tuple[Marker, ...] = ()
    end_tick: int = 0
    offset_s: float = 0.0
    source: str = ""
    warnings: tuple[str, ...] = field(default=(), compare=False)

    # Lookup tables derived from the fields above, built once in __post_init__ (set with
    # object.__setattr__ because the map is frozen). Declared so that the type checker knows them;
    # init=False/repr=False/compare=False keeps them out of the constructor, the repr and equality.
    # Ticks, seconds and seconds per tick at each tempo change, and the indexes that find the segment:
    _tempo_ticks: np.ndarray = field(init=False, repr=False, compare=False)
    _tempo_secs: np.ndarray = field(init=False, repr=False, compare=False)
    _sec_per_tick: np.ndarray = field(init=False, repr=False, compare=False)
    _by_tick: SegmentIndex = field(init=False, repr=False, compare=False)
    _by_sec: SegmentIndex = field(init=False, repr=False, compare=False)
    # Per measure: start tick, length and full (metered) length in ticks, meter index, ticks per beat:
    _m_start: np.ndarray = field(init=False, repr=False, compare=False)
    _m_index: SegmentIndex = field(init=False, repr=False, compare=False)
    _m_len: np.ndarray = field(init=False, repr=False, compare=False)
    _m_full: np.ndarray = field(init=False, repr=False, compare=False)
    _m_meter: np.ndarray = field(init=False, repr=False, compare=False)
    _m_beat: np.ndarray = field(init=False, repr=False, compare=False)
    # Seconds -> (measure, beat) table: knots in seconds, measure and beat at each knot, beats per second:
    _mb_index: SegmentIndex = field(init=False, repr=False, compare=False)
    _mb_secs: np.ndarray = field(init=False, repr=False, compare=False)
    _mb_measure: np.ndarray = field(init=False, repr=False, compare=False)
    _mb_beat0: np.ndarray = field(init=False, repr=False, compare=False)
    _mb_rate: np.ndarray = field(init=False, repr=False, compare=False)
    _mb_range: tuple[float, float] = field(init=False, repr=False, compare=False)

    # -- construction -------------------------------------------------------------

    def __post_init__(self) -> None:
        if self.ticks_per_beat <= 0:
            raise TimelineError(f"ticks per beat must be positive, got {self.ticks_per_beat}")
        if not self.tempos or self.tempos[0].tick != 0:
            raise TimelineError("a tempo map needs a tempo at tick 0 (use TempoMap.from_events for defaults)")
        if not self.meters or self.meters[0].tick != 0:
            raise TimelineError("a tempo map needs a meter at tick 0 (use TempoMap.from_events for defaults)")
        for a, b in zip(self.tempos, self.tempos[1:]):
            if b.tick <= a.tick:
                raise TimelineError(f"tempo changes must have increasing ticks (tick {b.tick} after {a.tick})")
        for ma, mb in zip(self.meters, self.meters[1:]):
            if mb.tick <= ma.tick:
                raise TimelineError(f"meter changes must have increasing ticks (tick {mb.tick} after {ma.tick})")
        for t in self.tempos:
            if not (np.isfinite(t.us_per_quarter) and 1.0 <= t.us_per_quarter <= 2**24):
                raise TimelineError(f"tempo at tick {t.tick}: {t.us_per_quarter} µs per quarter is out of range")
        if not (np.isfinite(self.offset_s) and abs(self.offset_s) <= MAX_OFFSET_S):
            # beyond this the song's seconds overflow or lose their milliseconds; Unix times still fit
            raise TimelineError(f"offset must be a finite number of seconds within ±{MAX_OFFSET_S:.0e}, "
                                f"got {self.offset_s!r}")
        self._build_tempo_arrays()
        self._build_measure_arrays()

    @classmethod
    def from_events(
        cls,
        ticks_per_beat: int,
        tempos: Iterable[tuple[int, float]] = (),
        meters: Iterable[tuple[int, int, int] | tuple[int, int, int, tuple[int, ...]]] = (),
        markers: Iterable[Marker] = (),
        end_tick: int = 0,
        offset_s: float = 0.0,
        source: str = "",
        warnings: Iterable[str] = (),
    ) -> TempoMap:
        """Build a map from raw events in file order, as a MIDI file holds them.

        120 bpm and 4/4 apply until the first event.  Two *different* events of
        one kind at one tick: the last one wins, with a warning.  A repeated
        identical meter that falls on a measure boundary is dropped (it changes
        nothing); one that falls inside a measure still starts a new measure.
        """
        if int(ticks_per_beat) <= 0:  # the meters' measure length below divides by it (found by the take log fuzzer)
            raise TimelineError(f"ticks per beat must be positive, got {ticks_per_beat}")
        notes = list(warnings)
        tempo_list = _tempo_changes(tempos, notes)
        meter_list = _meter_changes(meters, int(ticks_per_beat), notes)
        marker_list = sorted(markers, key=lambda mk: mk.tick)
        last = max([end_tick, *(t.tick for t in tempo_list), *(m.tick for m in meter_list), *(k.tick for k in marker_list)])
        return cls(
            ticks_per_beat=int(ticks_per_beat),
            tempos=tuple(tempo_list),
            meters=tuple(meter_list),
            markers=tuple(marker_list),
            end_tick=int(last),
            offset_s=float(offset_s),
            source=source,
            warnings=tuple(notes),
        )

    @classmethod
    def constant(
        cls,
        bpm: float,
        meter: tuple[int, int] = DEFAULT_METER,
        measures: int = 16,
        offset_s: float = 0.0,
        grouping: tuple[int, ...] = (),
        ticks_per_beat: int = 960,
        source: str = "",
    ) -> TempoMap:
        """A map of ``measures`` measures at one tempo and meter.

        ``bpm`` counts quarter notes per minute, as MIDI does.
        """
        if not (np.isfinite(bpm) and bpm > 0):
            raise TimelineError(f"bpm must be a positive number, got {bpm}")
        if measures < 1:
            raise TimelineError(f"a song needs at least one measure, got {measures}")
        num, den = meter
        length = Fraction(4 * ticks_per_beat * num, den)
        return cls.from_events(
            ticks_per_beat,
            tempos=[(0, 60e6 / bpm)],
            meters=[(0, num, den, grouping)],
            end_tick=int(length * measures),
            offset_s=offset_s,
            source=source,
        )

    # -- derived arrays -----------------------------------------------------------

    def _build_tempo_arrays(self) -> None:
        ticks = np.array([t.tick for t in self.tempos], dtype=np.float64)
        spt = np.array([t.us_per_quarter for t in self.tempos], dtype=np.float64) / (1e6 * self.ticks_per_beat)
        secs = np.empty_like(ticks)
        secs[0] = self.offset_s
        if len(ticks) > 1:
            secs[1:] = self.offset_s + np.cumsum(np.diff(ticks) * spt[:-1])
        object.__setattr__(self, "_tempo_ticks", ticks)
        object.__setattr__(self, "_tempo_secs", secs)
        object.__setattr__(self, "_sec_per_tick", spt)
        object.__setattr__(self, "_by_tick", SegmentIndex(ticks))
        object.__setattr__(self, "_by_sec", SegmentIndex(secs))

    def _build_measure_arrays(self) -> None:
        tpb = self.ticks_per_beat
        lengths_full = np.array([4.0 * tpb * m.numerator / m.denominator for m in self.meters])
        seg_start = np.array([float(m.tick) for m in self.meters])
        seg_stop = np.append(seg_start[1:], max(float(self.end_tick), seg_start[-1] + 1.0))
        # Measures per meter segment; the last segment runs to the song's end (at least one measure).
        counts_f = np.maximum(1, np.ceil((seg_stop - seg_start) / lengths_full - 1e-9))
        total_f = float(counts_f.sum())  # checked as a float: a huge count cast to int64 wraps negative
        if not total_f <= MAX_MEASURES:
            shown = f"{total_f:.0f}" if total_f < 1e18 else f"{total_f:.3g}" if np.isfinite(total_f) else "endless"
            end = f"{self.end_tick}" if abs(self.end_tick) < 1e18 else f"{self.end_tick:.3g}"
            raise TimelineError(f"the song would have {shown} measures (it lasts to tick {end}); "
                                f"more than {MAX_MEASURES} is no song")
        counts = counts_f.astype(np.int64)
        total = int(counts.sum())
        meter_idx = np.repeat(np.arange(len(self.meters)), counts)
        first = np.cumsum(counts) - counts
        k = np.arange(total) - np.repeat(first, counts)
        full = lengths_full[meter_idx]
        starts = seg_start[meter_idx] + k * full
        ends = np.minimum(starts + full, np.repeat(seg_stop, counts))
        ends[-1] = starts[-1] + full[-1]  # the last measure is whole, past the song's last event
        lengths = ends - starts
        notes = list(self.warnings)
        for i in np.flatnonzero(lengths[:-1] < full[:-1] - 1e-9)[:20]:
            m = self.meters[int(meter_idx[i])]
            nxt = self.meters[int(meter_idx[i]) + 1]
            notes.append(
                f"meter change to {nxt.text} at tick {nxt.tick} falls inside measure {i + 1}: that measure closes "
                f"short ({lengths[i] / (4.0 * tpb / m.denominator):g} of {m.numerator} beats)"
            )
        num = np.array([m.numerator for m in self.meters], dtype=np.float64)[meter_idx]
        object.__setattr__(self, "_m_start", starts)
        object.__setattr__(self, "_m_index", SegmentIndex(starts))
        object.__setattr__(self, "_m_len", lengths)
        object.__setattr__(self, "_m_full", full)
        object.__setattr__(self, "_m_meter", meter_idx.astype(np.int64))
        object.__setattr__(self, "_m_beat", full / num)
        object.__setattr__(self, "warnings", tuple(notes))
        self._build_measure_beat_table()

    def _build_measure_beat_table(self) -> None:
        """Between consecutive tempo changes and bar lines, beat is linear in seconds: tabulate it."""
        end = self._m_start[-1] + self._m_len[-1]
        kt = np.union1d(self._tempo_ticks[self._tempo_ticks < end], self._m_start)
        ks = np.asarray(self.ticks_to_seconds(kt))
        m_idx = self._m_index(kt)
        spt = self._sec_per_tick[self._by_tick(kt)]
        bt = self._m_beat[m_idx]
        object.__setattr__(self, "_mb_index", SegmentIndex(ks))
        object.__setattr__(self, "_mb_secs", ks)
        object.__setattr__(self, "_mb_measure", (m_idx + 1).astype(np.int64))
        object.__setattr__(self, "_mb_beat0", 1.0 + (kt - self._m_start[m_idx]) / bt)
        object.__setattr__(self, "_mb_rate", 1.0 / (spt * bt))
        object.__setattr__(self, "_mb_range", (float(ks[0]), float(self.ticks_to_seconds(end))))

    # -- basic conversions -------------------------------------------------------

    def ticks_to_seconds(self, ticks: float | Sequence[float] | np.ndarray) -> np.ndarray | float:
        """Seconds on the clock at the given ticks (vectorised)."""
        tk = _as_array(ticks)
        idx = self._by_tick(tk)
        out = self._tempo_secs[idx] + (tk - self._tempo_ticks[idx]) * self._sec_per_tick[idx]
        return _unwrap(out, ticks)

    def seconds_to_ticks(self, seconds: float | Sequence[float] | np.ndarray) -> np.ndarray | float:
        """Ticks (fractional) at the given seconds on the clock (vectorised)."""
        s = _as_array(seconds)
        idx = self._by_sec(s)
        out = self._tempo_ticks[idx] + (s - self._tempo_secs[idx]) / self._sec_per_tick[idx]
        return _unwrap(out, seconds)

    def beats_to_seconds(self, beats: float | Sequence[float] | np.ndarray) -> np.ndarray | float:
        """Seconds at positions counted in quarter notes from tick 0."""
        return _unwrap(np.asarray(self.ticks_to_seconds(_as_array(beats) * self.ticks_per_beat)), beats)

    def seconds_to_beats(self, seconds: float | Sequence[float] | np.ndarray) -> np.ndarray | float:
        """Quarter notes from tick 0 at the given seconds."""
        return _unwrap(np.asarray(self.seconds_to_ticks(seconds)) / self.ticks_per_beat, seconds)

    # -- measures ---------------------------------------------------------------

    @property
    def measure_count(self) -> int:
        """Number of measures of the song (to the end of its last event)."""
        return len(self._m_start)

    @overload
    def ticks_to_measure_beat(self, ticks: float) -> tuple[int, float]: ...
    @overload
    def ticks_to_measure_beat(self, ticks: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def ticks_to_measure_beat(
        self, ticks: float | Sequence[float] | np.ndarray
    ) -> tuple[int, float] | tuple[np.ndarray, np.ndarray]:
        """(measure, beat) at ``ticks``: measure 1-based int, beat 1-based float in the meter's unit."""
        tk = np.atleast_1d(_as_array(ticks))
        starts = self._m_start
        n = len(starts)
        idx = self._m_index(tk)
        start = starts[idx]
        measure = (idx + 1).astype(np.int64)
        beat_ticks = self._m_beat[idx]
        before = tk < 0
        if np.any(before):  # a count-in: whole measures of the first meter before tick 0
            full0 = self._m_full[0]
            k = np.floor(tk[before] / full0)
            start[before] = k * full0
            measure[before] = (1 + k).astype(np.int64)
        last = (idx == n - 1) & ~before
        if np.any(last):  # at or after the last measure: the last meter goes on
            full_l = self._m_full[-1]
            k = np.floor((tk[last] - starts[-1]) / full_l)
            start[last] = starts[-1] + k * full_l
            measure[last] = (n + k).astype(np.int64)
        beat = 1.0 + (tk - start) / beat_ticks
        if np.ndim(ticks) == 0:
            return int(measure[0]), float(beat[0])
        return measure, beat

    def measure_beat_to_ticks(
        self, measure: int | Sequence[int] | np.ndarray, beat: float | Sequence[float] | np.ndarray = 1.0
    ) -> np.ndarray | float:
        """Ticks at (measure, beat); measures outside the song are extrapolated."""
        m = np.asarray(measure, dtype=np.int64)
        b = _as_array(beat)
        n = len(self._m_start)
        idx = np.clip(m - 1, 0, n - 1)
        start = self._m_start[idx].astype(np.float64)
        start = np.where(m < 1, (m - 1) * self._m_full[0], start)
        start = np.where(m > n, self._m_start[-1] + (m - n) * self._m_full[-1], start)
        beat_ticks = np.where(m < 1, self._m_beat[0], np.where(m > n, self._m_beat[-1], self._m_beat[idx]))
        out = start + (b - 1.0) * beat_ticks
        return _unwrap(out, measure if np.ndim(measure) else beat)

    @overload
    def seconds_to_measure_beat(self, seconds: float) -> tuple[int, float]: ...
    @overload
    def seconds_to_measure_beat(self, seconds: Sequence[float] | np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def seconds_to_measure_beat(
        self, seconds: float | Sequence[float] | np.ndarray
    ) -> tuple[int, float] | tuple[np.ndarray, np.ndarray]:
        """(measure, beat) at the given seconds on the clock (vectorised)."""
        s = np.atleast_1d(_as_array(seconds))
        idx = self._mb_index(s)
        measure = self._mb_measure[idx]
        beat = self._mb_beat0[idx] + self._mb_rate[idx] * (s - self._mb_secs[idx])
        lo, hi = self._mb_range
        outside = (s < lo) | (s >= hi)
        if outside.any():  # count-in or past the last measure: extrapolate through ticks
            m2, b2 = self.ticks_to_measure_beat(np.asarray(self.seconds_to_ticks(s[outside])))
            measure[outside] = m2
            beat[outside] = b2
        if np.ndim(seconds) == 0:
            return int(measure[0]), float(beat[0])
        return measure, beat

    def measure_beat_to_seconds(
        self, measure: int | Sequence[int] | np.ndarray, beat: float | Sequence[float] | np.ndarray = 1.0
    ) -> np.ndarray | float:
        """Seconds on the clock at (measure, beat)."""
        return self.ticks_to_seconds(self.measure_beat_to_ticks(measure, beat))

    def measure_start_s(self, measure: int | Sequence[int] | np.ndarray) -> np.ndarray | float:
        """Start time in seconds of 1-based measure(s); measure ``count+1`` is the song's end."""
        return self.measure_beat_to_seconds(measure, 1.0)

    def bpm_at_tick(self, ticks: float | Sequence[float] | np.ndarray) -> np.ndarray | float:
        """Quarter-note tempo in effect at ``ticks``."""
        tk = _as_array(ticks)
        idx = np.clip(np.searchsorted(self._tempo_ticks, tk, side="right") - 1, 0, None)
        out = 60.0 / (self._sec_per_tick[idx] * self.ticks_per_beat)
        return _unwrap(out, ticks)

    def meter_at_measure(self, measure: int) -> Meter:
        """The meter in effect for a 1-based measure (extrapolated outside the song)."""
        idx = min(max(measure - 1, 0), self.measure_count - 1)
        return self.meters[int(self._m_meter[idx])]

    @property
    def measures(self) -> list[Measure]:
        """Every measure of the song, in order."""
        starts = self._m_start
        ends = starts + self._m_len
        start_s = np.asarray(self.ticks_to_seconds(starts))
        end_s = np.asarray(self.ticks_to_seconds(ends))
        bpm = np.asarray(self.bpm_at_tick(starts))
        out = []
        for i in range(len(starts)):
            m = self.meters[int(self._m_meter[i])]
            out.append(
                Measure(
                    index=i + 1,
                    start_tick=float(starts[i]),
                    length_ticks=float(self._m_len[i]),
                    start_s=float(start_s[i]),
                    duration_s=float(end_s[i] - start_s[i]),
                    numerator=m.numerator,
                    denominator=m.denominator,
                    grouping=m.grouping,
                    bpm=float(bpm[i]),
                    short=bool(self._m_len[i] < self._m_full[i] - 1e-9),
                )
            )
        return out

    def measure_is_short(self, measure: int) -> bool:
        """True when a meter change closed the 1-based measure before its full length."""
        i = measure - 1
        return bool(self._m_len[i] < self._m_full[i] - 1e-9)

    @property
    def duration_s(self) -> float:
        """Seconds from tick 0 to the end of the song (its last event)."""
        return float(self.ticks_to_seconds(self.end_tick)) - self.offset_s

    @property
    def end_of_measures_tick(self) -> float:
        """Tick where the last measure ends (at or after the song's last event)."""
        return float(self._m_start[-1] + self._m_len[-1])

    # -- beat grids -------------------------------------------------------------

    def grid(self, first_measure: int = 1, last_measure: int | None = None, subdivide: int = 1) -> BeatGrid:
        """Every beat (and subdivision) from ``first_measure`` to ``last_measure`` inclusive.

        Measures before 1 (a count-in) and past the end are extrapolated.  Each
        point carries its level: 0 downbeat, 1 start of a pulse (per the meter's
        grouping), 2 other beat, 3 subdivision.
        """
        if subdivide < 1:
            raise TimelineError(f"subdivide must be at least 1, got {subdivide}")
        last = self.measure_count if last_measure is None else last_measure
        ticks: list[np.ndarray] = []
        levels: list[np.ndarray] = []
        measures: list[np.ndarray] = []
        for m in range(first_measure, last + 1):
            meter = self.meter_at_measure(m)
            start = float(self.measure_beat_to_ticks(m, 1.0))
            end = float(self.measure_beat_to_ticks(m + 1, 1.0)) if m < self.measure_count else None
            beat_ticks = 4.0 * self.ticks_per_beat / meter.denominator
            n_beats = meter.numerator
            if end is not None and 1 <= m <= self.measure_count:
                n_beats = int(np.ceil((end - start) / beat_ticks - 1e-9))
            k = np.arange(n_beats * subdivide)
            t = start + k * beat_ticks / subdivide
            beat_idx = k // subdivide
            pulse_starts = np.cumsum((0,) + meter.grouping[:-1])
            level = np.where(k % subdivide != 0, 3, np.where(np.isin(beat_idx, pulse_starts), 1, 2))
            level[0] = 0
            ticks.append(t)
            levels.append(level)
            measures.append(np.full(len(t), m))
        tk = np.concatenate(ticks) if ticks else np.zeros(0)
        return BeatGrid(
            ticks=tk,
            seconds=np.asarray(self.ticks_to_seconds(tk)),
            level=np.concatenate(levels).astype(np.int8) if levels else np.zeros(0, np.int8),
            measure=np.concatenate(measures).astype(np.int64) if measures else np.zeros(0, np.int64),
        )

    # -- comparison and JSON ------------------------------------------------------

    def same_timeline(self, other: TempoMap) -> bool:
        """True when both maps hold the same tempo, meter, markers, length and offset."""
        return (
            self.ticks_per_beat == other.ticks_per_beat
            and self.tempos == other.tempos
            and self.meters == other.meters
            and sorted(self.markers, key=lambda m: (m.tick, m.kind, m.text))
            == sorted(other.markers, key=lambda m: (m.tick, m.kind, m.text))
            and self.end_tick == other.end_tick
            and self.offset_s == other.offset_s
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, TempoMap) and self.same_timeline(other)

    __hash__ = None  # type: ignore[assignment]  # unhashable on purpose (equality compares arrays); typeshed types __hash__ as a method

    def to_json(self) -> dict:
        """The timeline as the ``rehearse timeline --json`` contract (plus exact fields).

        Beyond the contract's keys it carries ``end_tick``, ``offset_s``,
        ``us_per_quarter`` per tempo and ``grouping`` per meter, so that
        :func:`from_json` rebuilds the identical map.
        """
        return {
            "source": self.source,
            "ticks_per_beat": self.ticks_per_beat,
            "duration_s": self.duration_s,
            "offset_s": self.offset_s,
            "end_tick": self.end_tick,
            "tempos": self._tempos_json(),
            "meters": self._meters_json(),
            "markers": self._markers_json(),
            "measures": [
                {"index": m.index, "start_s": m.start_s, "duration_s": m.duration_s, "numerator": m.numerator,
                 "denominator": m.denominator, "bpm": m.bpm}
                for m in self.measures
            ],
        }

    def _tempos_json(self) -> list[dict]:
        ticks = np.array([t.tick for t in self.tempos], dtype=np.float64)
        return [{"tick": t.tick, "time_s": float(s), "bpm": t.bpm, "us_per_quarter": t.us_per_quarter}
                for t, s in zip(self.tempos, np.atleast_1d(self.ticks_to_seconds(ticks)))]

    def _meters_json(self) -> list[dict]:
        ticks = np.array([m.tick for m in self.meters], dtype=np.float64)
        measures, _ = self.ticks_to_measure_beat(ticks)
        return [{"tick": m.tick, "time_s": float(s), "measure": int(mm), "numerator": m.numerator,
                 "denominator": m.denominator, "grouping": list(m.grouping)}
                for m, s, mm in zip(self.meters, np.atleast_1d(self.ticks_to_seconds(ticks)), measures)]

    def _markers_json(self) -> list[dict]:
        ticks = np.array([m.tick for m in self.markers], dtype=np.float64)
        measures, beats = self.ticks_to_measure_beat(ticks)
        return [{"kind": k.kind, "text": k.text, "tick": k.tick, "time_s": float(s), "measure": int(mm),
                 "beat": float(bb)}
                for k, s, mm, bb in zip(self.markers, np.atleast_1d(self.ticks_to_seconds(ticks)), measures, beats)]

    @classmethod
    def from_json(cls, data: dict, where: str = "tempo map") -> TempoMap:
        """Rebuild a map written by :meth:`to_json` (``where`` names it in errors)."""
        try:
            tpb = int(data["ticks_per_beat"])
            tempos = [
                (int(t["tick"]), float(t["us_per_quarter"]) if "us_per_quarter" in t else 60e6 / float(t["bpm"]))
                for t in data["tempos"]
            ]
            meters = [
                (int(m["tick"]), int(m["numerator"]), int(m["denominator"]), tuple(int(g) for g in m.get("grouping", ())))
                for m in data["meters"]
            ]
            markers = [Marker(str(k["kind"]), str(k["text"]), int(k["tick"])) for k in data.get("markers", [])]
            end_tick = int(data.get("end_tick", 0))
            offset = float(data.get("offset_s", 0.0))
        except (KeyError, TypeError, ValueError) as exc:
            raise TimelineError(f"{where}: not a tempo map ({type(exc).__name__}: {exc})") from None
        return cls.from_events(tpb, tempos, meters, markers, end_tick, offset, str(data.get("source", "")))


@dataclass(frozen=True)
class BeatGrid:
    """Beat positions: ticks, seconds, level (0 downbeat, 1 pulse, 2 beat, 3 subdivision), measure."""

    ticks: np.ndarray
    seconds: np.ndarray
    level: np.ndarray
    measure: np.ndarray


def _tempo_changes(tempos: Iterable[tuple[int, float]], notes: list[str]) -> list[Tempo]:
    """The tempo changes of raw (tick, microseconds per quarter) events in file order: 120 bpm until the first,
    the last of two different tempos at one tick (said in ``notes``), a repeated tempo dropped."""
    by_tick: dict[int, float] = {}
    for tick, us in tempos:
        tick = int(tick)
        if tick < 0:
            raise TimelineError(f"tempo at negative tick {tick}")
        if tick in by_tick and by_tick[tick] != us:
            notes.append(
                f"two tempos at tick {tick} ({60e6 / by_tick[tick]:.3f} and {60e6 / us:.3f} bpm): "
                f"the last one, {60e6 / us:.3f} bpm, wins"
            )
        by_tick[tick] = float(us)
    by_tick.setdefault(0, DEFAULT_US_PER_QUARTER)
    tempo_list: list[Tempo] = []
    for tick in sorted(by_tick):
        if tempo_list and tempo_list[-1].us_per_quarter == by_tick[tick]:
            continue  # a repeated tempo changes nothing
        tempo_list.append(Tempo(tick, by_tick[tick]))
    return tempo_list


def _meter_changes(meters: Iterable[tuple[int, int, int] | tuple[int, int, int, tuple[int, ...]]],
                   ticks_per_beat: int, notes: list[str]) -> list[Meter]:
    """The meter changes of raw (tick, numerator, denominator[, grouping]) events in file order: 4/4 until the
    first, the last of two different meters at one tick (said in ``notes``), and a repeated meter dropped when
    it falls on a measure boundary (inside a measure it still starts a new one)."""
    meter_by_tick: dict[int, Meter] = {}
    for m in meters:
        tick, num, den = int(m[0]), int(m[1]), int(m[2])
        grouping = tuple(m[3]) if len(m) > 3 else ()
        if tick < 0:
            raise TimelineError(f"meter at negative tick {tick}")
        if num < 1 or den < 1:
            raise TimelineError(f"meter {num}/{den} at tick {tick} is not a meter")
        new = Meter(tick, num, den, grouping)
        old = meter_by_tick.get(tick)
        if old is not None and (old.numerator, old.denominator, old.grouping) != (num, den, new.grouping):
            notes.append(f"two meters at tick {tick} ({old.text} and {new.text}): the last one, {new.text}, wins")
        meter_by_tick[tick] = new
    meter_by_tick.setdefault(0, Meter(0, *DEFAULT_METER))
    meter_list: list[Meter] = []
    for tick in sorted(meter_by_tick):
        meter = meter_by_tick[tick]
        if meter_list:
            prev = meter_list[-1]
            same = ((prev.numerator, prev.denominator, prev.grouping)
                    == (meter.numerator, meter.denominator, meter.grouping))
            full = Fraction(4 * ticks_per_beat * prev.numerator, prev.denominator)
            if same and (tick - prev.tick) % full == 0:
                continue
        meter_list.append(meter)
    return meter_list
