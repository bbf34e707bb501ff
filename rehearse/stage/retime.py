"""A show moved onto a new version of its song: everything addressed in measures follows the edit map.

The musician adds two measures to the chorus, cuts the intro short, re-meters a bridge; the show's
steps, motion segments (and with them the formations they reach at their boundaries), cues (their
``at`` trigger and a floor action's measure) and the song's markers follow an
:class:`~rehearse.music.edits.EditMap` from the old measures to the new.  The map comes from the edit
list when it is known (exact) or from aligning the two songs' measures
(:func:`~rehearse.music.edits.align_measures`).

What cannot simply move is reported, never silently changed: a step or segment that loses measures
to a cut is shortened *and* named with the measures it lost; one that loses all of them is dropped
and named; a cue on a cut measure moves to the next measure that is kept and is named; a span with
measures inserted inside it is stretched and named.  The plan is then re-derived
(:func:`rehearse.stage.plan.evaluate`) and the feasibility warnings the old plan did not have (at
the same musical place) are listed.

Pure: :func:`retime` returns a new :class:`~rehearse.show.document.Show` and a :class:`RetimeReport`;
nothing is read or written.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from ..music.edits import EditMap, align_measures, apply_edits_mapped
from ..music.timeline import TempoMap
from ..show.cues import Cue, FloorAction
from ..show.document import Music, Show, ShowError
from ..show.model import Segment, StepEntry
from .plan import evaluate, stored_plan

if TYPE_CHECKING:
    from .feasibility import Warning


@dataclass(frozen=True)
class Change:
    """One thing the retime moved or could not keep.

    ``kind``: "step" | "segment" | "cue" | "marker"; ``name``: how a person calls it (``step 'salsa
    basic' (left)``); ``old``/``new``: (first, last) measures, or (measure, beat) for a cue or marker
    (``new`` None: dropped); ``status``: "moved" | "shortened" | "stretched" | "dropped" | "moved off a
    cut" | "kept" | "differs"; ``detail``: the sentence to print.
    """

    kind: str
    name: str
    old: tuple[float, float]
    new: tuple[float, float] | None
    status: str
    detail: str

    def to_json(self) -> dict:
        """The change as a JSON object (measures as numbers, ``new`` null when dropped)."""
        return {"kind": self.kind, "name": self.name, "old": list(self.old),
                "new": None if self.new is None else list(self.new), "status": self.status, "detail": self.detail}


@dataclass
class RetimeReport:
    """What :func:`retime` did: the map it used, every change, and the feasibility warnings that are new.

    ``how``: "edits" (the map came from the edit list) or "aligned" (from aligning the two songs);
    ``notes``: the musician's change list when edits were applied; ``changes``: one :class:`Change` per
    item that moved or could not be kept (items that stay where they were are not listed);
    ``new_warnings``: warnings of the re-derived plan with no warning of the same kind for the same
    dancer at the same (mapped) measure in the old plan; ``planned``: whether the plan was re-derived.
    """

    how: str
    map: EditMap
    notes: list[str] = field(default_factory=list)
    changes: list[Change] = field(default_factory=list)
    new_warnings: list[Warning] = field(default_factory=list)
    planned: bool = False

    @property
    def problems(self) -> list[Change]:
        """The changes a person must look at: anything shortened, stretched, dropped or moved off a cut."""
        return [c for c in self.changes if c.status not in ("moved", "kept")]

    def lines(self) -> list[str]:
        """The report as lines for a terminal."""
        m = self.map
        how = ("from the edit list" if self.how == "edits" else
               "by aligning the two songs' measures (meter, tempo and markers of each)")
        out = [f"edit map {how}: {m.old_count} -> {m.new_count} measures"
               + (f"; added {_ranges(m.inserted())}" if m.inserted() else "")
               + (f"; cut old {_ranges(m.cut())}" if m.cut() else "")]
        out += [f"  song: {n}" for n in self.notes]
        moved = [c for c in self.changes if c.status == "moved"]
        if moved:
            kinds = sorted({c.kind for c in moved})
            out.append(f"moved {len(moved)} item(s) with the music ({', '.join(kinds)})")
        for c in self.problems:
            out.append(f"  {c.status.upper()}: {c.detail}")
        if self.planned:
            if self.new_warnings:
                out.append(f"{len(self.new_warnings)} feasibility warning(s) the old plan did not have:")
                out += [f"  {w.kind}: {w.message}" for w in self.new_warnings]
            else:
                out.append("plan re-derived: no feasibility warning the old plan did not have")
        return out

    def to_json(self) -> dict:
        """``{"how", "map": EditMap.to_json(), "notes", "changes": [...], "new_warnings": [...], "planned"}``."""
        return {"how": self.how, "map": self.map.to_json(), "notes": list(self.notes),
                "changes": [c.to_json() for c in self.changes],
                "new_warnings": [w.to_json() for w in self.new_warnings], "planned": self.planned}


def _ranges(ms: list[int]) -> str:
    """``[3, 4, 5, 9]`` -> ``measures 3-5, 9``."""
    parts: list[str] = []
    i = 0
    while i < len(ms):
        j = i
        while j + 1 < len(ms) and ms[j + 1] == ms[j] + 1:
            j += 1
        parts.append(f"{ms[i]}" if i == j else f"{ms[i]}-{ms[j]}")
        i = j + 1
    return ("measure " if len(ms) == 1 else "measures ") + ", ".join(parts)


def _span(a: int, b: int) -> str:
    return f"measure {a}" if a == b else f"measures {a}-{b}"


@dataclass(frozen=True)
class _Span:
    """Where an old span ``first..last`` lands: None when all of it was cut."""

    new: tuple[int, int] | None
    cut: list[int]  # old measures of the span that were cut
    inserted: list[int]  # new measures inside the new span that no old measure of it lands on


def _map_span(first: int, last: int, emap: EditMap) -> _Span:
    kept = [(m, t) for m in range(first, last + 1) if (t := emap.measure(m)) is not None]
    cut = [m for m in range(first, last + 1) if emap.measure(m) is None]
    if not kept:
        return _Span(None, cut, [])
    a, b = kept[0][1], kept[-1][1]
    landed = {t for _, t in kept}
    return _Span((a, b), cut, [m for m in range(a, b + 1) if m not in landed])


def _move_span(kind: str, name: str, first: int, last: int, emap: EditMap) -> tuple[_Span, Change | None]:
    """The new span of an item and the change to report (None when it stays where it was)."""
    sp = _map_span(first, last, emap)
    old = (first, last)
    if sp.new is None:
        return sp, Change(kind, name, old, None, "dropped",
                          f"{name}, old {_span(first, last)}: every measure of it was cut; it is left out")
    a, b = sp.new
    if sp.cut:
        return sp, Change(kind, name, old, (a, b), "shortened",
                          f"{name}, old {_span(first, last)}: lost old {_ranges(sp.cut)} to a cut; now "
                          f"{_span(a, b)} ({b - a + 1} of {last - first + 1} measures)")
    if sp.inserted:
        return sp, Change(kind, name, old, (a, b), "stretched",
                          f"{name}, old {_span(first, last)}: {_ranges(sp.inserted)} were added inside it; now "
                          f"{_span(a, b)} ({b - a + 1} measures)")
    if (a, b) == old:
        return sp, None
    return sp, Change(kind, name, old, (a, b), "moved", f"{name}: {_span(first, last)} -> {_span(a, b)}")


# -- cues: read and written through this one pair -----------------------------------------------------------


@dataclass(frozen=True)
class _CueTimes:
    """What of a cue lives on the song's measures: its ``at`` trigger (measure, beat) and its floor actions'
    measures (0 = "the next measure", not a place on the song)."""

    number: str
    label: str
    at: tuple[int, float] | None
    floors: tuple[int, ...]


def _read_cues(show: Show) -> list[_CueTimes]:
    """The measure-addressed parts of the show's cues (:class:`~rehearse.show.cues.Cue`), in document order."""
    out = []
    for c in show.cues:
        t = c.trigger
        at = (int(t.measure), float(t.beat)) if t.type == "at" else None
        floors = tuple(int(a.measure) for a in c.actions if isinstance(a, FloorAction))
        out.append(_CueTimes(c.number, c.label, at, floors))
    return out


def _write_cues(show: Show, times: list[_CueTimes]) -> tuple[Cue, ...]:
    """The show's cues with the measures of ``times`` (same order as :func:`_read_cues`), made with
    :func:`dataclasses.replace` so everything else of each cue is written back as it was read."""
    out = []
    for c, ct in zip(show.cues, times, strict=True):
        trig = c.trigger if ct.at is None else dataclasses.replace(c.trigger, measure=ct.at[0], beat=_beat(ct.at[1]))
        floors = iter(ct.floors)
        actions = tuple(dataclasses.replace(a, measure=next(floors)) if isinstance(a, FloorAction) else a
                        for a in c.actions)
        out.append(c if (trig == c.trigger and actions == c.actions)
                   else dataclasses.replace(c, trigger=trig, actions=actions))
    return tuple(out)


def _beat(b: float) -> float:
    """A beat as the show writes it: a whole beat stays a whole number (1, not 1.0)."""
    return int(b) if float(b).is_integer() else round(b, 6)


def _move_cues(show: Show, emap: EditMap, changes: list[Change]) -> tuple[Cue, ...]:
    moved = []
    last = emap.new_count
    for ct in _read_cues(show):
        name = f"cue {ct.number}" + (f" '{ct.label}'" if ct.label else "")
        at = ct.at
        if at is not None:
            pos = emap.position(*at)
            if pos is None:  # its measure was cut: it fires on the downbeat of what comes next
                nxt = emap.next_kept(at[0])
                pos = (nxt if nxt is not None else last, 1.0)
                changes.append(Change("cue", name, at, pos, "moved off a cut",
                                      f"{name} at measure {at[0]} beat {at[1]:g}: that measure was cut; now at "
                                      f"measure {pos[0]} beat 1"))
            elif pos != at:
                changes.append(Change("cue", name, at, pos, "moved",
                                      f"{name}: measure {at[0]} beat {at[1]:g} -> measure {pos[0]} beat {pos[1]:g}"))
            at = (int(pos[0]), float(pos[1]))
        floors = []
        for f in ct.floors:
            if f <= 0:
                floors.append(f)
                continue
            new = emap.measure(f)
            if new is None:
                new = emap.next_kept(f) or last
                changes.append(Change("cue", f"{name} floor marks", (f, 1.0), (new, 1.0), "moved off a cut",
                                      f"{name} shows the marks of measure {f}, which was cut; now measure {new}"))
            floors.append(new)
        moved.append(dataclasses.replace(ct, at=at, floors=tuple(floors)))
    return _write_cues(show, moved)


# -- the plan ---------------------------------------------------------------------------------------------


def _new_warnings(old: list[Warning], new: list[Warning], emap: EditMap) -> list[Warning]:
    """Warnings of ``new`` with none of the same kind for the same dancer at the same musical place in ``old``."""
    seen = set()
    for w in old:
        m = emap.measure(w.measure)
        seen.add((w.kind, w.dancer, m if m is not None else emap.next_kept(w.measure)))
    return [w for w in new if (w.kind, w.dancer, w.measure) not in seen]


# -- the retime ----------------------------------------------------------------------------------------------


def retime(show: Show, new_map: TempoMap, emap: EditMap, song_path: str | None = None, replan: bool = True,
           fps: float = 30.0, notes: list[str] | None = None,
           progress: Callable[[int, int], None] | None = None) -> tuple[Show, RetimeReport]:
    """``show`` moved onto the song ``new_map`` through ``emap`` (old measures -> new), and what that did.

    ``song_path``: the new song's file as the show should name it (default: the old one).  ``replan``:
    re-derive the plan at ``fps`` samples a second and list the feasibility warnings that are new (the
    old plan is evaluated for the comparison; ``progress(done, total)`` is called around the two plans).
    StageError when the moved segments cannot be planned.
    """
    if emap.old_count != show.music.tempo_map.measure_count:
        raise ShowError(f"the edit map is for a song of {emap.old_count} measures; the show's has "
                        f"{show.music.tempo_map.measure_count}")
    if emap.new_count != new_map.measure_count:
        raise ShowError(f"the edit map leads to {emap.new_count} measures; the new song has {new_map.measure_count}")
    changes: list[Change] = []
    steps = _move_steps(show, emap, changes)
    segments = _move_segments(show, emap, changes)
    cues = _move_cues(show, emap, changes)
    changes += _marker_changes(show.music.tempo_map, new_map, emap)
    out = dataclasses.replace(show, music=Music(song_path if song_path is not None else show.music.path, new_map),
                              steps=steps, segments=segments, cues=cues, plan=None)
    report = RetimeReport(emap.how, emap, list(notes or []), changes)
    if replan and (show.segments or show.plan):
        if progress:
            progress(0, 2)
        before = evaluate(show, fps=fps).warnings if show.segments else []
        if progress:
            progress(1, 2)
        plan = evaluate(out, fps=fps)
        if progress:
            progress(2, 2)
        out = dataclasses.replace(out, plan=stored_plan(plan))
        report.new_warnings = _new_warnings(before, plan.warnings, emap)
        report.planned = True
    return out, report


def _move_steps(show: Show, emap: EditMap, changes: list[Change]) -> list[StepEntry]:
    """The show's steps on the new song (a step wholly cut is dropped); what moved is added to ``changes``."""
    steps = []
    for st in show.steps:
        name = f"step {st.step!r} ({st.group})"
        sp, ch = _move_span("step", name, st.start_measure, st.last_measure, emap)
        if ch:
            changes.append(ch)
        if sp.new is not None:
            a, b = sp.new
            steps.append(dataclasses.replace(st, start_measure=a, measures=b - a + 1))
    return steps


def _move_segments(show: Show, emap: EditMap, changes: list[Change]) -> list[Segment]:
    """The show's motion segments on the new song, renumbered (a segment wholly cut is dropped); what moved
    is added to ``changes``."""
    segments: list[Segment] = []
    for sg in show.segments:
        name = f"segment {sg.id!r} ({sg.type}, {sg.group})"
        sp, ch = _move_span("segment", name, sg.first, sg.last, emap)
        if ch:
            changes.append(ch)
        if sp.new is not None:
            segments.append(dataclasses.replace(sg, first=sp.new[0], last=sp.new[1], index=len(segments)))
    return segments


def _marker_changes(old: TempoMap, new: TempoMap, emap: EditMap) -> list[Change]:
    """Each marker of the old song: where the map takes it against where the new song has it."""
    out = []
    new_at: dict[str, list[tuple[int, float]]] = {}
    for k in new.markers:
        m, b = new.ticks_to_measure_beat(k.tick)
        new_at.setdefault(k.text, []).append((int(m), round(float(b), 6)))
    for k in old.markers:
        m, b = old.ticks_to_measure_beat(k.tick)
        at = (int(m), round(float(b), 6))
        name = f"{k.kind} '{k.text}'"
        pos = emap.position(*at)
        there = new_at.get(k.text, [])
        if pos is not None:
            pos = (int(pos[0]), round(pos[1], 6))
        if pos is not None and pos in there:
            if pos != at:
                out.append(Change("marker", name, at, pos, "moved",
                                  f"{name}: measure {at[0]} beat {at[1]:g} -> measure {pos[0]} beat {pos[1]:g}"))
            continue
        where = (", ".join(f"measure {a} beat {b:g}" for a, b in there) if there else "nowhere")
        mapped = f"measure {pos[0]} beat {pos[1]:g}" if pos else "a cut measure"
        out.append(Change("marker", name, at, there[0] if there else None, "differs",
                          f"{name}: the map takes it from measure {at[0]} beat {at[1]:g} to {mapped}; the new song has "
                          f"it at {where}"))
    return out


def retime_with_edits(show: Show, edits: list[str], song_path: str | None = None, replan: bool = True,
                      fps: float = 30.0, progress: Callable[[int, int], None] | None = None
                      ) -> tuple[Show, RetimeReport]:
    """Apply ``edits`` (the :mod:`rehearse.music.edits` language) to the show's song and retime the show onto it."""
    new, notes, emap = apply_edits_mapped(show.music.tempo_map, edits)
    return retime(show, new, emap, song_path, replan, fps, notes, progress)


def retime_to_song(show: Show, new_map: TempoMap, song_path: str | None = None, replan: bool = True,
                   fps: float = 30.0, progress: Callable[[int, int], None] | None = None
                   ) -> tuple[Show, RetimeReport]:
    """Retime the show onto another version of its song, the map found by aligning the two songs' measures
    (for the interface's File menu and ``rehearse show retime --song``)."""
    return retime(show, new_map, align_measures(show.music.tempo_map, new_map), song_path, replan, fps,
                  progress=progress)


__all__ = ["Change", "RetimeReport", "retime", "retime_to_song", "retime_with_edits"]
