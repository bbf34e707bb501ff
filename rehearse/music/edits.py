"""The musician's loop: changes a choreographer asks for in measures, applied to a TempoMap.

Choreographers speak in measures ("add 2 measures to section 'chorus'"); the
musician needs the new conductor track and a plain list of what changed.  Edits
work on a measure-level view of the map (each measure with its meter, and the
tempo changes and markers it holds at offsets inside it), so inserting or
re-metering measures carries everything after them along.

Edit language (one edit per string, case-insensitive keywords)::

    add N measures to section 'NAME'          (at the end of the section)
    remove N measures from section 'NAME'     (from the end of the section)
    make measures A-B M/N [grouping 2+2+3]    (also: make measure A M/N)
    move marker 'NAME' to measure M [beat B]
    add marker 'NAME' at measure M [beat B]
    set tempo BPM at measure M [beat B]

A section runs from its marker's measure to the measure before the next marker.

Every edit also gives an :class:`EditMap`: where each old measure (and a beat inside it) lands in
the new song, or that it was cut.  Maps compose over several edits (:meth:`EditMap.then`), and
:func:`align_measures` derives one from two versions of a song when no edit list is known
(sequence alignment over each measure's meter, tempo and markers), so whatever is addressed in
measures -- steps, motion segments, cues -- can follow the music.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass, field

import numpy as np

from .timeline import Marker, TempoMap, TimelineError, default_grouping, parse_grouping, parse_meter


class EditError(TimelineError):
    """An edit that cannot be parsed or applied; names the edit and what was expected."""


@dataclass(frozen=True)
class EditMap:
    """Old measures to new: ``target[i]`` is the new 1-based measure of old measure ``i + 1`` (None: cut);
    ``scale[i]`` the new measure's beats per old beat (1 unless the measure was re-metered), so old
    (measure m, beat b) lands on (``target[m-1]``, 1 + (b - 1) * ``scale[m-1]``).

    ``new_count`` is the new song's measure count; ``how`` says how the map was made (``"edits"``:
    from the edit list, exact; ``"aligned"``: by aligning the two songs' measures).
    """

    target: tuple[int | None, ...]
    scale: tuple[float, ...]
    new_count: int
    how: str = "edits"

    @classmethod
    def identity(cls, count: int) -> EditMap:
        """The map of a song onto itself (``count`` measures)."""
        return cls(tuple(range(1, count + 1)), (1.0,) * count, count)

    @property
    def old_count(self) -> int:
        """Measures of the old song."""
        return len(self.target)

    def measure(self, m: int) -> int | None:
        """The new measure of old measure ``m`` (None: cut).  Measures past the old song's end keep their
        distance from it (a span may end one past the last measure)."""
        if m < 1:
            return m
        if m > len(self.target):
            return self.new_count + (m - len(self.target))
        return self.target[m - 1]

    def position(self, m: int, beat: float = 1.0) -> tuple[int, float] | None:
        """The new (measure, beat) of old (``m``, ``beat``); None when the measure was cut."""
        new = self.measure(m)
        if new is None:
            return None
        k = self.scale[m - 1] if 1 <= m <= len(self.scale) else 1.0
        return new, 1.0 + (beat - 1.0) * k

    def cut(self) -> list[int]:
        """The old measures that were cut (1-based)."""
        return [i + 1 for i, t in enumerate(self.target) if t is None]

    def inserted(self) -> list[int]:
        """The new measures no old measure lands on (1-based): added ones."""
        hit = {t for t in self.target if t is not None}
        return [m for m in range(1, self.new_count + 1) if m not in hit]

    def next_kept(self, m: int) -> int | None:
        """The new measure of the first old measure from ``m`` on that was not cut (None: none is left)."""
        for k in range(m, len(self.target) + 1):
            if self.target[k - 1] is not None:
                return self.target[k - 1]
        return None

    def then(self, after: EditMap) -> EditMap:
        """This map followed by ``after`` (which maps this map's new song onward)."""
        target, scale = [], []
        for t, k in zip(self.target, self.scale, strict=True):
            if t is None or not 1 <= t <= after.old_count:
                target.append(None if t is None else after.measure(t))
                scale.append(k)
                continue
            target.append(after.target[t - 1])
            scale.append(k * after.scale[t - 1])
        how = self.how if self.how == after.how else "edits+aligned"
        return EditMap(tuple(target), tuple(scale), after.new_count, how)

    def to_json(self) -> dict:
        """``{"how", "old_measures", "new_measures", "measures": [new or null per old], "scale": [...], "cut",
        "inserted"}``."""
        return {"how": self.how, "old_measures": self.old_count, "new_measures": self.new_count,
                "measures": list(self.target), "scale": [round(k, 6) for k in self.scale],
                "cut": self.cut(), "inserted": self.inserted()}


@dataclass
class MeasureRow:
    """One measure: its meter, its length in ticks, and the events it holds (offsets in ticks)."""

    numerator: int
    denominator: int
    grouping: tuple[int, ...]
    length: int
    full: int
    tempos: list[tuple[int, float]] = field(default_factory=list)
    markers: list[tuple[int, str, str]] = field(default_factory=list)  # (offset, kind, text)
    end_offset: int | None = None  # set on the measure that holds the song's end


def measure_rows(tm: TempoMap) -> tuple[list[MeasureRow], float]:
    ms = tm.measures
    rows = []
    for m in ms:
        full = 4 * tm.ticks_per_beat * m.numerator / m.denominator
        if m.start_tick != int(m.start_tick) or m.length_ticks != int(m.length_ticks) or full != int(full):
            raise EditError("this song's measures do not fall on whole ticks; edits need a finer ticks_per_beat")
        rows.append(MeasureRow(m.numerator, m.denominator, m.grouping, int(m.length_ticks), int(full)))
    starts = np.array([m.start_tick for m in ms])

    def locate(tick: int) -> tuple[int, int]:
        i = int(np.searchsorted(starts, tick, side="right") - 1)
        i = max(0, min(i, len(rows) - 1))
        return i, int(tick - starts[i])

    initial_us = tm.tempos[0].us_per_quarter
    for t in tm.tempos[1:]:
        i, off = locate(t.tick)
        rows[i].tempos.append((off, t.us_per_quarter))
    for k in tm.markers:
        i, off = locate(k.tick)
        rows[i].markers.append((off, k.kind, k.text))
    i, off = locate(tm.end_tick)
    rows[-1].end_offset = off if i == len(rows) - 1 else rows[-1].length
    return rows, initial_us


def build_from_rows(rows: list[MeasureRow], initial_us: float, like: TempoMap) -> TempoMap:
    tempos = [(0, initial_us)]
    meters = []
    markers = []
    tick = 0
    prev: MeasureRow | None = None
    for r in rows:
        if prev is None or (prev.numerator, prev.denominator, prev.grouping) != (r.numerator, r.denominator, r.grouping) \
                or prev.length != prev.full:
            meters.append((tick, r.numerator, r.denominator, r.grouping))
        tempos += [(tick + off, us) for off, us in r.tempos]
        markers += [Marker(kind, text, tick + off) for off, kind, text in r.markers]
        prev = r
        tick += r.length
    last = rows[-1]
    end_off = last.end_offset if last.end_offset is not None else last.length
    end_tick = tick - last.length + max(1, min(end_off, last.length))
    return TempoMap.from_events(like.ticks_per_beat, tempos, meters, markers, end_tick, like.offset_s, like.source)


def _sections(rows: list[MeasureRow]) -> list[tuple[str, int, int]]:
    """(name, first row, last row) of every section, in order."""
    heads = [(i, text) for i, r in enumerate(rows) for _, kind, text in sorted(r.markers) if kind == "marker"]
    out = []
    for j, (i, text) in enumerate(heads):
        nxt = next((h for h, _ in heads[j + 1:] if h > i), len(rows))
        out.append((text, i, nxt - 1))
    return out


def _find_section(rows: list[MeasureRow], name: str, edit: str) -> tuple[int, int]:
    secs = _sections(rows)
    hits = [(a, b) for n, a, b in secs if n == name]
    if not hits:
        names = [n for n, _, _ in secs]
        near = difflib.get_close_matches(name, names, n=3)
        hint = f"; did you mean {', '.join(repr(n) for n in near)}?" if near else (
            f"; the sections are {', '.join(repr(n) for n in names)}" if names else "; the song has no markers")
        raise EditError(f"{edit!r}: no section {name!r}{hint}")
    if len(hits) > 1:
        raise EditError(f"{edit!r}: {len(hits)} sections are called {name!r} (measures "
                        f"{', '.join(str(a + 1) for a, _ in hits)}); rename one first")
    return hits[0]


def _check_measure(rows: list[MeasureRow], m: int, edit: str) -> int:
    if not 1 <= m <= len(rows):
        raise EditError(f"{edit!r}: measure {m} is outside the song (measures 1-{len(rows)})")
    return m - 1


def _beat_offset(row: MeasureRow, beat: float, edit: str, tpb: int) -> int:
    beat_ticks = 4 * tpb / row.denominator
    off = (beat - 1.0) * beat_ticks
    if not 0 <= off < row.length or off != int(off):
        raise EditError(f"{edit!r}: beat {beat:g} is not a beat of a {row.numerator}/{row.denominator} measure "
                        f"(beats 1-{row.length / beat_ticks:g})")
    return int(off)


_NAME = r"""['"‘’“”](?P<name>.+?)['"‘’“”]"""
_AT = r"(?:measure|m\.?)\s*(?P<m>\d+)(?:\s*(?:,\s*)?beat\s*(?P<b>\d+(?:\.\d+)?))?"
PATTERNS = {
    "add_measures": re.compile(rf"^add\s+(?P<n>\d+)\s+measures?\s+(?:to|at the end of)\s+(?:section\s+)?{_NAME}$", re.I),
    "remove_measures": re.compile(rf"^remove\s+(?P<n>\d+)\s+measures?\s+from\s+(?:section\s+)?{_NAME}$", re.I),
    "make_meter": re.compile(r"^make\s+measures?\s+(?P<a>\d+)(?:\s*(?:-|–|to)\s*(?P<b>\d+))?\s+(?P<meter>\d+/\d+)"
                             r"(?:\s+grouping\s+(?P<g>\d+(?:\+\d+)*))?$", re.I),
    "move_marker": re.compile(rf"^move\s+(?:marker\s+)?{_NAME}\s+to\s+{_AT}$", re.I),
    "add_marker": re.compile(rf"^add\s+(?P<kind>marker|cue)\s+{_NAME}\s+at\s+{_AT}$", re.I),
    "set_tempo": re.compile(rf"^set\s+tempo\s+(?:to\s+)?(?P<bpm>\d+(?:\.\d+)?)\s*(?:bpm)?\s+(?:at|from)\s+{_AT}$", re.I),
}


def apply_edit(tm: TempoMap, edit: str) -> tuple[TempoMap, str]:
    """Apply one edit; returns the new map and one plain-language line for the musician."""
    new, note, _ = apply_edit_mapped(tm, edit)
    return new, note


def _shifted(count: int, at: int, by: int, new_count: int) -> EditMap:
    """Old measures from index ``at`` (0-based) on move by ``by``; the rest stay."""
    return EditMap(tuple(i + 1 + (by if i >= at else 0) for i in range(count)), (1.0,) * count, new_count)


@dataclass
class _EditWork:
    """One edit being applied: the song's measure rows (changed in place) and what the notes need."""

    tm: TempoMap  # the song before the edit
    edit: str  # the edit as given, for error messages
    rows: list[MeasureRow]
    initial: float  # the tempo at the start, microseconds per quarter note
    g: dict[str, str]  # the edit's parsed fields
    old_secs: np.ndarray  # the old measures' start times (s), one past the end

    def build(self) -> TempoMap:
        return build_from_rows(self.rows, self.initial, self.tm)

    def shift_note(self, new: TempoMap, from_old_measure: int, new_measure: int) -> str:
        """How far everything from ``from_old_measure`` on moved in time (empty past the edited song's end)."""
        if from_old_measure > len(self.rows):
            return ""
        before = self.old_secs[from_old_measure - 1]
        after = float(new.measure_start_s(new_measure))
        return f" Everything from old measure {from_old_measure} now starts at measure {new_measure} ({after - before:+.2f} s)."

    def place(self) -> tuple[int, float, int]:
        """The edit's ``measure M [beat B]``: (0-based measure, beat, tick offset inside the measure)."""
        m = _check_measure(self.rows, int(self.g["m"]), self.edit)
        beat = float(self.g["b"]) if self.g.get("b") else 1.0
        return m, beat, _beat_offset(self.rows[m], beat, self.edit, self.tm.ticks_per_beat)


_Applied = tuple[TempoMap, str, EditMap]


def _add_measures(w: _EditWork) -> _Applied:
    """``add N measures to section 'NAME'``: copies of the section's last measure after it."""
    rows, g = w.rows, w.g
    n = int(g["n"])
    if not 1 <= n <= 10_000:
        raise EditError(f"{w.edit!r}: expected 1..10000 measures, got {n}")
    first, last = _find_section(rows, g["name"], w.edit)
    model = rows[last]
    new_rows = [MeasureRow(model.numerator, model.denominator, model.grouping, model.full, model.full) for _ in range(n)]
    if model.end_offset is not None:  # the section ends the song: the end moves with it
        new_rows[-1].end_offset, model.end_offset = model.full, None
    rows[last + 1:last + 1] = new_rows
    new = w.build()
    bpm = float(new.bpm_at_tick(new.measure_beat_to_ticks(last + 2)))
    note = (f"Inserted {n} measure{'s' * (n > 1)} of {model.numerator}/{model.denominator} at {bpm:.2f} bpm after "
            f"measure {last + 1}, the end of section '{g['name']}' (now measures {first + 1}-{last + 1 + n}).")
    return new, note + w.shift_note(new, last + 2, last + 2 + n), _shifted(len(rows) - n, last + 1, n, len(rows))


def _remove_measures(w: _EditWork) -> _Applied:
    """``remove N measures from section 'NAME'``: its last N measures go; their tempo and markers carry on."""
    rows, g = w.rows, w.g
    n = int(g["n"])
    first, last = _find_section(rows, g["name"], w.edit)
    if n < 1 or n >= last - first + 1:
        raise EditError(f"{w.edit!r}: section {g['name']!r} has {last - first + 1} measures; "
                        f"expected to remove 1..{last - first}")
    count = len(rows)
    emap = EditMap(tuple(None if last - n + 1 <= i <= last else i + 1 - (n if i > last else 0) for i in range(count)),
                   (1.0,) * count, count - n)
    gone = rows[last - n + 1:last + 1]
    carried = [t for r in gone for t in r.tempos]
    moved = [mk for r in gone for mk in r.markers]
    del rows[last - n + 1:last + 1]
    follow = last - n + 1
    if follow < len(rows):
        if carried and not any(off == 0 for off, _ in rows[follow].tempos):
            rows[follow].tempos.insert(0, (0, carried[-1][1]))  # keep the tempo that was in force
        rows[follow].markers = [(0, k, t) for _, k, t in moved] + rows[follow].markers
    else:
        rows[-1].end_offset = rows[-1].length
        rows[-1].markers += [(rows[-1].length - 1, k, t) for _, k, t in moved]
    new = w.build()
    note = f"Removed the last {n} measure{'s' * (n > 1)} of section '{g['name']}' (old measures {last - n + 2}-{last + 1})."
    if moved:
        note += " Moved marker(s) " + ", ".join(repr(t) for _, _, t in moved) + f" to measure {follow + 1}."
    return new, note + w.shift_note(new, last + 2, follow + 1), emap


def _new_meter(w: _EditWork) -> tuple[int, int, tuple[int, ...], int]:
    """The meter ``make measures ... M/N [grouping G]`` asks for: (numerator, denominator, grouping, ticks)."""
    g, tpb = w.g, w.tm.ticks_per_beat
    try:
        num, den = parse_meter(g["meter"])
        grouping = parse_grouping(g["g"], num) if g["g"] else default_grouping(num, den)
    except TimelineError as exc:
        raise EditError(f"{w.edit!r}: {exc}") from None
    full = 4 * tpb * num / den
    if full != int(full):
        raise EditError(f"{w.edit!r}: {num}/{den} is not a whole number of ticks at {tpb} ticks per beat")
    return num, den, grouping, int(full)


def _make_meter(w: _EditWork) -> _Applied:
    """``make measures A-B M/N [grouping G]``: re-meter measures, scaling the events inside them."""
    rows, g, tpb = w.rows, w.g, w.tm.ticks_per_beat
    a = _check_measure(rows, int(g["a"]), w.edit)
    b = _check_measure(rows, int(g["b"] or g["a"]), w.edit)
    if b < a:
        raise EditError(f"{w.edit!r}: measures {a + 1}-{b + 1} run backwards")
    num, den, grouping, full = _new_meter(w)
    was = sorted({f"{r.numerator}/{r.denominator}" for r in rows[a:b + 1]})
    # a re-metered measure's beats scale with its length (events inside it are scaled the same way)
    scale = [1.0] * len(rows)
    for i in range(a, b + 1):
        old_beats = rows[i].length / (4 * tpb / rows[i].denominator)
        scale[i] = num / old_beats if old_beats else 1.0
    emap = EditMap(tuple(range(1, len(rows) + 1)), tuple(scale), len(rows))
    for r in rows[a:b + 1]:
        stretch = full / r.length
        r.tempos = [(min(int(round(off * stretch)), full - 1), us) for off, us in r.tempos]
        r.markers = [(min(int(round(off * stretch)), full - 1), k, t) for off, k, t in r.markers]
        if r.end_offset is not None:
            r.end_offset = full
        r.numerator, r.denominator, r.grouping, r.length, r.full = num, den, grouping, full, full
    new = w.build()
    span = f"measure {a + 1}" if a == b else f"measures {a + 1}-{b + 1}"
    group_txt = f" (grouped {'+'.join(map(str, grouping))})" if g["g"] else ""
    note = f"Made {span} {num}/{den}{group_txt}; they were {' and '.join(was)}."
    return new, note + w.shift_note(new, b + 2, b + 2), emap


def _move_marker(w: _EditWork) -> _Applied:
    """``move marker 'NAME' to measure M [beat B]`` (markers move no measure)."""
    rows, g, tpb = w.rows, w.g, w.tm.ticks_per_beat
    m, beat, off = w.place()
    found = [(i, j) for i, r in enumerate(rows) for j, (_, _, t) in enumerate(r.markers) if t == g["name"]]
    if not found:
        names = [t for r in rows for _, _, t in r.markers]
        near = difflib.get_close_matches(g["name"], names, n=3)
        hint = f"; did you mean {', '.join(repr(x) for x in near)}?" if near else ""
        raise EditError(f"{w.edit!r}: no marker {g['name']!r}{hint}")
    if len(found) > 1:
        raise EditError(f"{w.edit!r}: {len(found)} markers are called {g['name']!r}; rename one first")
    i, j = found[0]
    old_off, k, t = rows[i].markers.pop(j)
    old_beat = 1 + old_off / (4 * tpb / rows[i].denominator)
    rows[m].markers.append((off, k, t))
    return w.build(), (f"Moved marker '{t}' from measure {i + 1} beat {old_beat:g} "
                       f"to measure {m + 1} beat {beat:g}."), EditMap.identity(len(rows))


def _add_marker(w: _EditWork) -> _Applied:
    """``add marker|cue 'NAME' at measure M [beat B]``."""
    m, beat, off = w.place()
    k = "cue" if w.g["kind"].lower() == "cue" else "marker"
    w.rows[m].markers.append((off, k, w.g["name"]))
    return w.build(), f"Added {k} '{w.g['name']}' at measure {m + 1} beat {beat:g}.", EditMap.identity(len(w.rows))


def _set_tempo(w: _EditWork) -> _Applied:
    """``set tempo BPM at measure M [beat B]`` (a tempo moves no measure, only their times)."""
    m, beat, off = w.place()
    bpm = float(w.g["bpm"])
    if not 1 <= bpm <= 1000:
        raise EditError(f"{w.edit!r}: tempo {bpm:g} bpm is outside 1..1000")
    us = float(round(60e6 / bpm))
    if m == 0 and off == 0:
        w.initial = us
    else:
        w.rows[m].tempos = sorted([(o, u) for o, u in w.rows[m].tempos if o != off] + [(off, us)])
    new = w.build()
    was = float(w.tm.bpm_at_tick(w.tm.measure_beat_to_ticks(m + 1, beat)))
    return new, (f"Tempo {bpm:g} bpm from measure {m + 1} beat {beat:g} (was {was:.2f})."
                 + w.shift_note(new, m + 2, m + 2)), EditMap.identity(len(w.rows))


_APPLY = {
    "add_measures": _add_measures, "remove_measures": _remove_measures, "make_meter": _make_meter,
    "move_marker": _move_marker, "add_marker": _add_marker, "set_tempo": _set_tempo,
}


def apply_edit_mapped(tm: TempoMap, edit: str) -> tuple[TempoMap, str, EditMap]:
    """Apply one edit; returns the new map, one plain-language line for the musician and the
    :class:`EditMap` from the old measures to the new."""
    text = " ".join(edit.strip().split())
    found = next(((k, m) for k, pat in PATTERNS.items() if (m := pat.match(text))), None)
    if found is None:
        raise EditError(f"{edit!r}: not an edit I know; expected one of: add N measures to section 'NAME' | "
                        "remove N measures from section 'NAME' | make measures A-B M/N | move marker 'NAME' to measure M "
                        "[beat B] | add marker 'NAME' at measure M [beat B] | set tempo BPM at measure M [beat B]")
    kind, mt = found
    rows, initial = measure_rows(tm)
    old_secs = np.asarray(tm.measure_start_s(np.arange(1, len(rows) + 2)))
    return _APPLY[kind](_EditWork(tm, edit, rows, initial, mt.groupdict(), old_secs))


def apply_edits(tm: TempoMap, edits: list[str]) -> tuple[TempoMap, list[str]]:
    """Apply edits in order; returns the new map and the change list, one line per edit."""
    tm, notes, _ = apply_edits_mapped(tm, edits)
    return tm, notes


def apply_edits_mapped(tm: TempoMap, edits: list[str]) -> tuple[TempoMap, list[str], EditMap]:
    """Apply edits in order; returns the new map, the change list and the composed :class:`EditMap`."""
    notes = []
    emap = EditMap.identity(tm.measure_count)
    for e in edits:
        tm, note, step = apply_edit_mapped(tm, e)
        notes.append(note)
        emap = emap.then(step)
    return tm, notes, emap


# Costs of the measure alignment: a measure kept with another meter costs more than one kept at
# another tempo, and a marker that no longer falls on it more than either; adding or cutting a
# measure costs 1, so two songs that share their markers align on them.
_GAP = 1.0
_METER_COST = 1.5
_TEMPO_COST = 0.3
_MARKER_COST = 2.5


def _measure_features(tm: TempoMap) -> list[tuple[int, int, float, frozenset[str]]]:
    """Per measure: numerator, denominator, bpm at its start and the texts of the markers inside it."""
    ms = tm.measures
    marks: list[set[str]] = [set() for _ in ms]
    for k in tm.markers:
        m, _ = tm.ticks_to_measure_beat(k.tick)
        if 1 <= m <= len(ms):
            marks[m - 1].add(k.text)
    return [(m.numerator, m.denominator, round(m.bpm, 1), frozenset(t)) for m, t in zip(ms, marks, strict=True)]


def _pair_costs(a: list[tuple], b: list[tuple]) -> np.ndarray:
    """(len(a), len(b)) costs of keeping measure i of ``a`` as measure j of ``b`` (:func:`_pair_cost`), vectorised."""
    meter_a = np.array([x[0] * 1000 + x[1] for x in a])[:, None]
    meter_b = np.array([y[0] * 1000 + y[1] for y in b])[None, :]
    bpm_a = np.array([x[2] for x in a])[:, None]
    bpm_b = np.array([y[2] for y in b])[None, :]
    cost = np.where(meter_a != meter_b, _METER_COST, 0.0) + np.where(np.abs(bpm_a - bpm_b) > 0.5, _TEMPO_COST, 0.0)
    marked_a = [i for i, x in enumerate(a) if x[3]]
    marked_b = [j for j, y in enumerate(b) if y[3]]
    count_a = np.array([len(x[3]) for x in a], dtype=float)[:, None]
    count_b = np.array([len(y[3]) for y in b], dtype=float)[None, :]
    cost = cost + _MARKER_COST * (count_a + count_b)  # |A ^ B| = |A| + |B| - 2 |A & B|
    for i in marked_a:
        for j in marked_b:
            cost[i, j] -= 2 * _MARKER_COST * len(a[i][3] & b[j][3])
    return cost.reshape(len(a), len(b))


def _pair_cost(a: tuple, b: tuple) -> float:
    cost = 0.0
    if a[:2] != b[:2]:
        cost += _METER_COST
    if abs(a[2] - b[2]) > 0.5:
        cost += _TEMPO_COST
    cost += _MARKER_COST * len(a[3] ^ b[3])
    return cost


def align_measures(old: TempoMap, new: TempoMap) -> EditMap:
    """The :class:`EditMap` between two versions of a song, found by aligning their measures.

    Needleman-Wunsch over each measure's meter, tempo and marker texts: a measure that has no
    counterpart is inserted (new) or cut (old).  Where several alignments cost the same the added
    or cut measures go at the end of their section (just before the next match), as "add N
    measures to section X" puts them.  ``how`` is ``"aligned"``.  O(old x new) time.
    """
    a, b = _measure_features(old), _measure_features(new)
    n, m = len(a), len(b)
    if n * m > 25_000_000:  # 5,000 x 5,000 measures: 200 MB of table
        raise EditError(f"aligning {n} measures with {m} is too large; give the edit list instead")
    # a measure holding a marker is dear to cut or to add: the marker anchors the alignment
    gap_a = [_GAP + _MARKER_COST * len(x[3]) for x in a]
    gap_b = [_GAP + _MARKER_COST * len(y[3]) for y in b]
    cost = np.zeros((n + 1, m + 1))
    cost[1:, 0] = np.cumsum(gap_a)
    cost[0, 1:] = np.cumsum(gap_b)
    pair = _pair_costs(a, b)
    # Row by row, vectorised: the diagonal and vertical moves come from the row above; the horizontal
    # move row[j] = min(c[j], row[j-1] + gap_b[j-1]) is a running minimum of c - G, G the cumulative gaps.
    g = np.concatenate([[0.0], np.cumsum(gap_b)])
    for i in range(1, n + 1):
        prev = cost[i - 1]
        c = np.empty(m + 1)
        c[0] = prev[0] + gap_a[i - 1]
        c[1:] = np.minimum(prev[:-1] + pair[i - 1], prev[1:] + gap_a[i - 1])
        cost[i] = np.minimum.accumulate(c - g) + g
    target: list[int | None] = [None] * n
    scale = [1.0] * n
    i, j = n, m
    while i > 0 or j > 0:
        # gaps first on ties: walking back from the end, the gap lands just before the next match
        here = float(cost[i, j])
        if j > 0 and abs(here - (cost[i, j - 1] + gap_b[j - 1])) <= 1e-9 * max(1.0, here):
            j -= 1
        elif i > 0 and abs(here - (cost[i - 1, j] + gap_a[i - 1])) <= 1e-9 * max(1.0, here):
            i -= 1
        else:
            target[i - 1] = j
            beats_old = a[i - 1][0]
            scale[i - 1] = b[j - 1][0] / beats_old if a[i - 1][:2] != b[j - 1][:2] and beats_old else 1.0
            i, j = i - 1, j - 1
    return EditMap(tuple(target), tuple(scale), m, "aligned")


def change_list(old: TempoMap, new: TempoMap, notes: list[str], song: str = "the song") -> str:
    """The change list for the musician, as Markdown."""
    lines = [f"# Changes to {song}", ""]
    lines += [f"{i + 1}. {n}" for i, n in enumerate(notes)]
    lines += [
        "",
        f"Before: {old.measure_count} measures, {old.duration_s:.2f} s. "
        f"After: {new.measure_count} measures, {new.duration_s:.2f} s.",
        "",
        "The attached MIDI file is the new conductor track (tempo, meter and markers); "
        "import it into the session to see the new bar lines.",
        "",
    ]
    return "\n".join(lines)
