"""Two versions of a show: what changed between them (a measure-aligned diff) and a three-way merge.

Pure: shows (and their marks) in, dataclasses out; nothing here reads or writes a file.

**Measures are matched first.**  When the song itself changed (measures added or removed, tempo, meter,
markers), the two songs' measures are aligned (:func:`align_measures`: a sequence alignment of each
measure's meter, grouping, tempo and markers), so "two measures added to the chorus" is one song change
and every later measure is compared with the measure it was, not with the one that now has its number.
A caller holding an exact edit map (the musician's edit) passes its own :class:`MeasureMap`.

**Per dancer and per matched measure** (:func:`diff_shows`): the mark at the measure's end (moved
more than :data:`MARK_TOL_M` metres, with the facing), the facing alone (more than
:data:`FACING_TOL_DEG` degrees), the path inside the measure (more than :data:`PATH_TOL_M` metres
apart at eighths of the measure while the end mark held), the step danced there (step, foot, style and
the other constraints; added, removed or changed, one change per run of measures) and, once per
dancer, group membership.  Marks come from each show's plan (:class:`Marks`: the stored plan, or one
the caller evaluated; the diff says which).  Cues are matched by number: added, removed, moved (the
trigger, through the measure map) or changed (label, actions, notes).  Formations (by name) and motion
segments (by id, measures mapped) are listed too: they say *why* the marks moved.

**Three-way merge** (:func:`merge_shows`): every item of the document (title, stage, song, each dancer,
formation, segment, cue; each step entry; each group's name and place, and each of its members) is
taken from the side that changed it; changes of both sides to one item that differ (one side's
removal included) are a :class:`Conflict`, and so are step and segment changes of the two sides that
touch one dancer in one measure.  A conflict is never resolved silently: the merged show keeps the
base's version there, unless the caller names a side to prefer (and the conflict is still listed, as
resolved).  When one side moved the song's measures and the other edited steps, segments or cues on
the old ones, nothing is merged: that side is retimed first (:mod:`rehearse.stage.retime`).

Units: metres, degrees (bearings, 0 = towards the audience), measures 1-based (a mark "at measure m"
is where the dancer is at the end of measure m; measure 0 is the place before measure 1).
"""

from __future__ import annotations

import enum
import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, Final, Literal

import numpy as np

from ..motion.rotations import wrap_deg
from ..music.edits import align_measures as edit_alignment
from ..music.timeline import TempoMap
from .checks import check_references
from .cues import Cue, FloorAction, number_key
from .document import Group, Music, Show

if TYPE_CHECKING:
    from ..music.edits import EditMap
    from .model import StepEntry
    from .plan import StoredPlan

MARK_TOL_M = 0.05  # a mark that moved less is the same mark (stored plans keep millimetres)
FACING_TOL_DEG = 10.0
PATH_TOL_M = 0.10
PATH_SAMPLES = 8  # path compared at eighths of each measure


# -- marks --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Marks:
    """Where every dancer is: ``ends`` (M+1, n, 3) = x m, y m, facing deg at the end of measure m (row 0:
    the downbeat of measure 1); ``path`` (M, PATH_SAMPLES, n, 2) positions at eighths of each measure, or
    None (a plan stored without its samples); ``source``: "stored" (the show's plan) or "evaluated"."""

    dancers: tuple[str, ...]
    ends: np.ndarray
    path: np.ndarray | None
    source: str

    @classmethod
    def from_samples(cls, dancers: Iterable[str], times: np.ndarray, positions: np.ndarray, facing: np.ndarray,
                     measure_times: np.ndarray, source: str) -> Marks:
        """Marks from a plan's samples: ``times`` (F,) s, ``positions`` (F, n, 2) m, ``facing`` (F, n) deg,
        and the times (M+1,) s of every measure end (index 0: the downbeat of measure 1)."""
        mt = np.asarray(measure_times, dtype=float)
        times = np.asarray(times, dtype=float)
        n = positions.shape[1]

        def at(t: np.ndarray) -> np.ndarray:  # (T,) -> (T, n, 2)
            return np.stack([np.stack([np.interp(t, times, positions[:, i, k]) for k in range(2)], axis=-1)
                             for i in range(n)], axis=1)

        frac = np.arange(1, PATH_SAMPLES + 1) / PATH_SAMPLES
        t = (mt[:-1, None] + (mt[1:] - mt[:-1])[:, None] * frac[None]).ravel()
        path = at(t).reshape(len(mt) - 1, PATH_SAMPLES, n, 2) if len(mt) > 1 else np.zeros((0, PATH_SAMPLES, n, 2))
        idx = np.clip(np.searchsorted(times, mt), 0, len(times) - 1)
        exact = np.abs(times[idx] - mt) < 1e-6
        ends_xy = at(mt)
        fac = np.stack([np.interp(mt, times, np.unwrap(np.radians(facing[:, i]))) for i in range(n)], axis=1)
        fac = np.where(exact[:, None], facing[idx], np.degrees(fac))
        ends = np.concatenate([ends_xy, fac[..., None]], axis=-1)
        return cls(tuple(dancers), ends, path, source)

    def column(self, dancer: str) -> int | None:
        """The dancer's column, or None when the plan does not place them."""
        return self.dancers.index(dancer) if dancer in self.dancers else None


def _plan_marks(show: Show) -> Marks | None:
    """The marks of the show's stored plan (a :class:`~rehearse.show.plan.StoredPlan`; None: no plan stored).
    The one place this module reads a plan."""
    plan = show.plan
    if plan is None:
        return None
    ids = tuple(plan.dancers)
    ends = np.array([[m.positions[d] for d in ids] for m in plan.measures], dtype=float).reshape(-1, len(ids), 3)
    path = None
    if plan.has_samples and ids:
        _, times, positions, facing = plan.samples()
        mt = np.array([m.time_s for m in plan.measures], dtype=float)
        path = Marks.from_samples(ids, times, positions, facing, mt, "stored").path
    return Marks(ids, ends, path, "stored")


def stored_marks(show: Show) -> Marks | None:
    """The marks of ``show``'s stored plan, or None when it stores none (then evaluate one:
    :func:`rehearse.render.changesheets.show_marks`)."""
    return _plan_marks(show)


# -- cues ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _CueFacts:
    """What the diff compares of one cue: ``actions`` as JSON text, with the measure a floor action names
    given separately so it can be matched through the measure map."""

    number: str
    label: str
    trigger: tuple  # (type, measure, beat, wait_s)
    actions: tuple[str, ...]
    action_measures: tuple[int | None, ...]  # None: a measure the song no longer has (read through a map)
    notes: str
    item: Cue = field(compare=False)

    def describe(self) -> str:
        typ, m, b, w = self.trigger
        if typ == "at":
            return f"at m{m} beat {b:g}"
        if typ in ("follow", "hang"):
            return f"{typ} {w:g} s"
        return "GO"


def _cues(show: Show) -> list[_CueFacts]:
    """The show's cues (typed :class:`~rehearse.show.cues.Cue`) as the diff and merge compare them.  The one
    place this module reads cues."""
    out = []
    for c in show.cues:
        t = c.trigger
        trig = (t.type, t.measure if t.type == "at" else 0, float(t.beat) if t.type == "at" else 0.0,
                float(t.wait_s) if t.type in ("follow", "hang") else 0.0)
        acts, measures = [], []
        for a in c.actions:
            d = a.to_json()
            if isinstance(a, FloorAction):  # the measure it shows marks for follows the song's measures
                measures.append(a.measure)
                d.pop("measure", None)
            acts.append(json.dumps(d, sort_keys=True, default=str))
        out.append(_CueFacts(c.number, c.label, trig, tuple(acts), tuple(measures), c.notes, c))
    return out


def _cue_id(number: str) -> str:
    """A cue number as one spelling for numerically equal numbers: "5.0" and "5" are both "5"."""
    value, suffix = number_key(number)
    return format(value.normalize(), "f") + suffix


# -- the song: measures matched ------------------------------------------------------------------------


@dataclass(frozen=True)
class MeasureMap:
    """Which measure of the new song each old measure became: ``new_of_old[m - 1]`` (None: cut), and
    ``old_of_new[m - 1]`` (None: added); ``scale[m - 1]`` new beats per old beat in old measure m (1 unless
    re-metered); ``how`` as :class:`rehearse.music.edits.EditMap` says ("identity", "edits", "aligned").
    Measures are 1-based."""

    new_of_old: tuple[int | None, ...]
    old_of_new: tuple[int | None, ...]
    scale: tuple[float, ...] = ()
    how: str = "identity"

    @classmethod
    def identity(cls, measures: int) -> MeasureMap:
        """The map of a song to itself."""
        ms = tuple(range(1, measures + 1))
        return cls(ms, ms, (1.0,) * measures, "identity")

    @classmethod
    def from_edit_map(cls, em: EditMap) -> MeasureMap:
        """The map an :class:`~rehearse.music.edits.EditMap` gives (the musician's edits, or an alignment)."""
        old_of_new: list[int | None] = [None] * em.new_count
        for o, n in enumerate(em.target, start=1):
            if n is not None and 1 <= n <= em.new_count and old_of_new[n - 1] is None:
                old_of_new[n - 1] = o
        return cls(tuple(em.target), tuple(old_of_new), tuple(em.scale), em.how)

    def new(self, old: int) -> int | None:
        """The new measure of old measure ``old`` (0 stays 0: the place before the song; None: cut or
        outside the old song)."""
        if old == 0:
            return 0
        return self.new_of_old[old - 1] if 1 <= old <= len(self.new_of_old) else None

    def old(self, new: int) -> int | None:
        """The old measure new measure ``new`` was (None: added)."""
        if new == 0:
            return 0
        return self.old_of_new[new - 1] if 1 <= new <= len(self.old_of_new) else None

    def beat(self, old: int, beat: float) -> float:
        """The new beat of ``beat`` in old measure ``old`` (re-metered measures scale their beats)."""
        k = self.scale[old - 1] if 1 <= old <= len(self.scale) else 1.0
        return 1.0 + (beat - 1.0) * k

    def pairs(self) -> list[tuple[int, int]]:
        """(old, new) of every matched measure, in order."""
        return [(o, n) for n, o in enumerate(self.old_of_new, start=1) if o is not None]

    @property
    def is_identity(self) -> bool:
        """Whether every measure kept its number (only tempo, meter or markers may differ)."""
        return len(self.new_of_old) == len(self.old_of_new) and all(
            o == k for k, o in enumerate(self.new_of_old, start=1))


def _measure_facts(tm: TempoMap) -> list[tuple]:
    """Per measure: (numerator, denominator, grouping, bpm at its start to 0.01, markers in it)."""
    ms = tm.measures
    marks: list[list[str]] = [[] for _ in ms]
    if tm.markers:
        found, _ = tm.ticks_to_measure_beat(np.array([k.tick for k in tm.markers], dtype=float))
        for k, m in zip(tm.markers, np.atleast_1d(found), strict=True):
            if 1 <= int(m) <= len(ms):
                marks[int(m) - 1].append(k.text)
    return [(m.numerator, m.denominator, m.grouping, round(m.bpm, 2), tuple(sorted(t)))
            for m, t in zip(ms, marks, strict=True)]


def align_measures(old: TempoMap, new: TempoMap) -> MeasureMap:
    """Match the two songs' measures: identical songs measure for measure, else
    :func:`rehearse.music.edits.align_measures` (an alignment of meter, tempo and markers that puts added
    or cut measures at the end of their section, as "add N measures to section X" does)."""
    if _measure_facts(old) == _measure_facts(new):
        return MeasureMap.identity(old.measure_count)
    return MeasureMap.from_edit_map(edit_alignment(old, new))  # EditError (one line) for songs past its limit


@dataclass(frozen=True)
class SongChange:
    """One change of the song: ``kind`` "measures_added" (``measures``: the new ones), "measures_removed"
    (``old_measures``), "tempo", "meter" or "marker" (over ``measures``, new numbering), with ``old``/``new``
    values and a sentence."""

    kind: str
    measures: tuple[int, int] | None
    old_measures: tuple[int, int] | None
    old: Any
    new: Any
    text: str

    def to_json(self) -> dict:
        return {"kind": self.kind, "measures": list(self.measures) if self.measures else None,
                "old_measures": list(self.old_measures) if self.old_measures else None,
                "old": self.old, "new": self.new, "text": self.text}


def _sections(tm: TempoMap) -> list[tuple[str, int]]:
    """(marker name, measure) of every marker, in order."""
    if not tm.markers:
        return []
    ms, _ = tm.ticks_to_measure_beat(np.array([k.tick for k in tm.markers], dtype=float))
    return sorted(((k.text, int(m)) for k, m in zip(tm.markers, np.atleast_1d(ms), strict=True)
                   if k.kind == "marker"), key=lambda x: x[1])


def _section_at(tm: TempoMap, measure: int) -> str:
    name = ""
    for text, m in _sections(tm):
        if m <= measure:
            name = text
    return name


def _runs(items: list[tuple[int, Any]]) -> list[tuple[int, int, Any]]:
    """(first, last, value) of each run of consecutive measures with equal value."""
    out: list[tuple[int, int, Any]] = []
    for m, v in items:
        if out and out[-1][1] == m - 1 and out[-1][2] == v:
            out[-1] = (out[-1][0], m, v)
        else:
            out.append((m, m, v))
    return out


def _span(a: int, b: int) -> str:
    return f"measure {a}" if a == b else f"measures {a}-{b}"


def song_changes(old: TempoMap, new: TempoMap, mm: MeasureMap) -> list[SongChange]:
    """What changed in the song, each change once: runs of added or removed measures, tempo, meter and
    marker changes over runs of matched measures."""
    out: list[SongChange] = []
    fa, fb = _measure_facts(old), _measure_facts(new)
    added = [(n, None) for n in range(1, len(fb) + 1) if mm.old(n) is None]
    for a, b, _ in _runs(added):
        before = mm.old(a - 1) if a > 1 else 0
        sec = _section_at(new, a - 1 if a > 1 else a)
        where = f"after old measure {before}" if before else "at the start"
        out.append(SongChange("measures_added", (a, b), None, None, b - a + 1,
                              f"{b - a + 1} measure{'s' * (b > a)} added {where}"
                              f"{f' (end of section {sec!r})' if sec else ''}: new {_span(a, b)}; "
                              f"later measures move by {b - a + 1}"))
    removed = [(o, None) for o in range(1, len(fa) + 1) if mm.new(o) is None]
    for a, b, _ in _runs(removed):
        sec = _section_at(old, a)
        out.append(SongChange("measures_removed", None, (a, b), b - a + 1, None,
                              f"{b - a + 1} measure{'s' * (b > a)} removed: old {_span(a, b)}"
                              f"{f' (section {sec!r})' if sec else ''}"))
    for what, k in (("meter", 0), ("tempo", 3), ("marker", 4)):
        diffs = []
        for o, n in mm.pairs():
            x, y = fa[o - 1], fb[n - 1]
            vx, vy = ((f"{x[0]}/{x[1]}" + (f" ({'+'.join(map(str, x[2]))})" if x[2] != y[2] else "")),
                      (f"{y[0]}/{y[1]}" + (f" ({'+'.join(map(str, y[2]))})" if x[2] != y[2] else ""))) \
                if k == 0 else (x[k], y[k])
            same = x[:3] == y[:3] if k == 0 else x[k] == y[k]
            if not same:
                diffs.append((n, (_jsonable(vx), _jsonable(vy))))
        for a, b, (vx, vy) in _runs(diffs):
            unit = " bpm" if what == "tempo" else ""
            if what == "marker":
                text = f"markers at {_span(a, b)}: {', '.join(vx) or 'none'} -> {', '.join(vy) or 'none'}"
            else:
                text = f"{what} {_span(a, b)}: {vx}{unit} -> {vy}{unit}"
            out.append(SongChange(what, (a, b), (mm.old(a) or 0, mm.old(b) or 0), vx, vy, text))
    return sorted(out, key=lambda c: c.measures[0] if c.measures else c.old_measures[0] if c.old_measures else 0)


def _jsonable(v: Any) -> Any:
    return list(v) if isinstance(v, tuple) else v


# -- per dancer ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Change:
    """One change for one dancer: ``kind`` "mark", "facing", "path", "step", "group" or "dancer" (name, colour,
    attributes such as ``radius_m``); ``measure`` in the new show (``old_measure`` in the old one; None for
    "group" and "dancer", which hold for the whole show); ``data`` the kind's fields (JSON-ready); ``text``
    a sentence for the dancer."""

    kind: str
    measure: int | None
    old_measure: int | None
    text: str
    data: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"measure": self.measure, "old_measure": self.old_measure, "kind": self.kind, "text": self.text,
                **self.data}


@dataclass(frozen=True)
class DancerDiff:
    """A dancer's changes; ``status`` "same", "added" (only in the new show) or "removed".  ``in_added``:
    what they do in measures the song gained (kind "added_measures", one per run: the marks they hold or
    reach, the step they dance) -- the song's change seen from this dancer, not a change of their own."""

    dancer: str
    name: str
    status: str
    changes: tuple[Change, ...]
    in_added: tuple[Change, ...] = ()

    @property
    def changed(self) -> bool:
        return self.status != "same" or bool(self.changes)

    def to_json(self) -> dict:
        return {"name": self.name, "status": self.status, "changes": [c.to_json() for c in self.changes],
                "in_added_measures": [c.to_json() for c in self.in_added]}


def _in_added(new: Show, dancer: str, mm: MeasureMap, nm: Marks | None) -> list[Change]:
    """What ``dancer`` does in each run of measures the song gained: where they are at its end, what they dance."""
    added = [(n, 0) for n in range(1, len(mm.old_of_new) + 1) if mm.old(n) is None]
    steps = _steps_by_measure(new, dancer)
    j = nm.column(dancer) if nm is not None else None
    out = []
    for a, b, _ in _runs(added):
        dance = sorted({_step_words(steps[m - 1]) for m in range(a, b + 1) if m <= len(steps)})
        data: dict[str, Any] = {"measures": [a, b], "steps": dance}
        words = f"new {_span(a, b)}: {', '.join(dance) or 'no step (hold)'}"
        if nm is not None and j is not None and b < len(nm.ends):
            start, end = nm.ends[a - 1, j], nm.ends[b, j]
            data["start"], data["end"] = [round(float(v), 3) for v in start], [round(float(v), 3) for v in end]
            moved = float(np.hypot(*(end[:2] - start[:2])))
            words += (f"; hold your mark {_words_xy(*end[:2])}" if moved <= MARK_TOL_M
                      else f"; travel {moved:.2f} m {_direction(*(end[:2] - start[:2]))} to {_words_xy(*end[:2])}")
        out.append(Change("added_measures", a, None, words, data))
    return out


def _step_facts(entry: StepEntry) -> tuple:
    c = entry.constraints
    rest = {k: v for k, v in sorted(c.items()) if k not in ("foot", "style")}
    return (entry.step, c.get("foot"), c.get("style"), json.dumps(rest, sort_keys=True, default=str))


def _steps_by_measure(show: Show, dancer: str) -> list[tuple | None]:
    """Per measure (index m - 1): what the dancer dances there (step, foot, style, other constraints) or None;
    the dancer's own entries win over groups', an inner group's over an outer one's, a later entry at the
    same level over an earlier one (as synthesis reads the timeline)."""
    facts = [_step_facts(s) for s in show.steps]  # once per entry, not per measure it covers
    return [facts[i] if i >= 0 else None for i in show.step_owners(dancer, show.music.tempo_map.measure_count)]


def _step_words(f: tuple | None) -> str:
    if f is None:
        return "no step (hold)"
    step, foot, style, rest = f
    extra = [x for x in (f"{foot} foot" if foot else "", f"style {style}" if style else "") if x]
    more = json.loads(rest)
    extra += [f"{k} {v}" for k, v in more.items()]
    return f"'{step}'" + (f" ({', '.join(extra)})" if extra else "")


def _step_json(f: tuple | None) -> dict | None:
    if f is None:
        return None
    step, foot, style, rest = f
    return {"step": step, "foot": foot, "style": style, "constraints": json.loads(rest)}


def _memberships(show: Show, dancer: str) -> set[str]:
    return {g.id for g in show.all_groups() if dancer in g.members}


def _words_xy(x: float, y: float) -> str:
    side = "CL" if abs(x) < 0.005 else f"{abs(x):.2f} {'SL' if x > 0 else 'SR'}"
    return f"({side}, {y:.2f} from the front)"


def _direction(dx: float, dy: float) -> str:
    ang = math.degrees(math.atan2(dy, dx))
    return ["to SL", "upstage-left", "upstage", "upstage-right", "to SR", "downstage-right", "downstage",
            "downstage-left"][int(round(ang / 45.0)) % 8]


def _dancer_changes(old: Show, new: Show, dancer: str, mm: MeasureMap, om: Marks | None, nm: Marks | None) -> list[Change]:
    out: list[Change] = []
    pairs = [(0, 0)] + mm.pairs()
    io = om.column(dancer) if om is not None else None
    jn = nm.column(dancer) if nm is not None else None
    if om is not None and nm is not None and io is not None and jn is not None:
        for o, n in pairs:
            if o >= len(om.ends) or n >= len(nm.ends):
                continue
            a, b = om.ends[o, io], nm.ends[n, jn]
            dist = float(np.hypot(*(b[:2] - a[:2])))
            turn = abs(float(wrap_deg(float(b[2]) - float(a[2]))))
            data: dict[str, Any] = {"old": [round(float(v), 3) for v in a], "new": [round(float(v), 3) for v in b]}
            if dist > MARK_TOL_M:
                data["moved_m"] = round(dist, 3)
                out.append(Change("mark", n, o, f"mark moved {dist:.2f} m {_direction(*(b[:2] - a[:2]))}: "
                                                f"{_words_xy(*a[:2])} -> {_words_xy(*b[:2])}", data))
            elif turn > FACING_TOL_DEG:
                data["turned_deg"] = round(turn, 1)
                out.append(Change("facing", n, o, f"same mark, facing {a[2]:.0f}° -> {b[2]:.0f}°", data))
            elif n >= 1 and om.path is not None and nm.path is not None and o <= len(om.path) and n <= len(nm.path):
                dev = float(np.hypot(*(nm.path[n - 1, :, jn] - om.path[o - 1, :, io]).T).max())
                if dev > PATH_TOL_M:
                    out.append(Change("path", n, o, f"same mark, another way there (up to {dev:.2f} m apart)",
                                      {**data, "apart_m": round(dev, 3)}))
    so = _steps_by_measure(old, dancer)
    sn = _steps_by_measure(new, dancer)
    diffs = [(n, (so[o - 1], sn[n - 1])) for o, n in mm.pairs()
             if o <= len(so) and n <= len(sn) and so[o - 1] != sn[n - 1]]
    for a, b, (x, y) in _runs(diffs):
        what = "added" if x is None else "removed" if y is None else "changed"
        text = {"added": f"new step {_step_words(y)}", "removed": f"step {_step_words(x)} removed (hold)",
                "changed": f"step {_step_words(x)} -> {_step_words(y)}"}[what]
        out.append(Change("step", a, mm.old(a), f"{_span(a, b)}: {text}",
                          {"measures": [a, b], "change": what, "old_step": _step_json(x), "new_step": _step_json(y)}))
    a, b = old.dancer(dancer), new.dancer(dancer)
    fields = [f"{k} {u!r} -> {v!r}" for k, u, v in (("name", a.name, b.name), ("colour", a.colour, b.colour)) if u != v]
    fields += [f"{k} {a.attributes.get(k)!r} -> {b.attributes.get(k)!r}"
               for k in sorted(set(a.attributes) | set(b.attributes)) if a.attributes.get(k) != b.attributes.get(k)]
    if fields:
        out.append(Change("dancer", None, None, "; ".join(fields), {"fields": fields}))
    go, gn = _memberships(old, dancer), _memberships(new, dancer)
    if go != gn:
        joined, left = sorted(gn - go), sorted(go - gn)
        words = "; ".join(x for x in (f"joins {', '.join(joined)}" if joined else "",
                                      f"leaves {', '.join(left)}" if left else "") if x)
        out.append(Change("group", None, None, f"groups: {words}", {"joined": joined, "left": left}))
    order = {"dancer": 0, "group": 0, "mark": 1, "facing": 1, "path": 1, "step": 2}
    return sorted(out, key=lambda c: (c.measure if c.measure is not None else -1, order[c.kind]))


# -- cues, formations, segments ----------------------------------------------------------------------------


@dataclass(frozen=True)
class CueChange:
    """A cue ``number`` "added", "removed", "moved" (its trigger) or "changed" (label, actions, notes);
    ``measure``: where it fires in the new show (an ``at`` trigger), else None."""

    number: str
    kind: str
    label: str
    measure: int | None
    old: str | None
    new: str | None
    text: str
    what: tuple[str, ...] = ()

    def to_json(self) -> dict:
        return {"number": self.number, "kind": self.kind, "label": self.label, "measure": self.measure,
                "old": self.old, "new": self.new, "what": list(self.what), "text": self.text}


def _mapped_cue(c: _CueFacts, mm: MeasureMap) -> _CueFacts:
    typ, m, b, w = c.trigger
    trig = (typ, mm.new(m), round(mm.beat(m, b), 6), w) if typ == "at" else c.trigger
    return replace(c, trigger=trig, action_measures=tuple(mm.new(x) if x else x for x in c.action_measures))


def cue_changes(old: Show, new: Show, mm: MeasureMap) -> list[CueChange]:
    """Cue by cue (matched by number), what changed, the old cue read through the measure map."""
    a = {number_key(c.number): c for c in _cues(old)}
    b = {number_key(c.number): c for c in _cues(new)}
    out = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if y is None:  # then x is not: the key is one of theirs
            if x is not None:
                out.append(CueChange(x.number, "removed", x.label, None, x.describe(), None,
                                     f"cue {x.number} '{x.label}' removed (was {x.describe()})"))
            continue
        at = y.trigger[1] if y.trigger[0] == "at" else None
        if x is None:
            out.append(CueChange(y.number, "added", y.label, at, None, y.describe(),
                                 f"cue {y.number} '{y.label}' added ({y.describe()})"))
            continue
        xm = _mapped_cue(x, mm)
        if xm.trigger != y.trigger:
            where = "its measure was cut from the song" if x.trigger[0] == "at" and xm.trigger[1] is None else ""
            out.append(CueChange(y.number, "moved", y.label, at, x.describe(), y.describe(),
                                 f"cue {y.number} '{y.label}' moved: {x.describe()} -> {y.describe()}"
                                 + (f" ({where})" if where else "")))
        what = tuple(k for k, u, v in (("label", xm.label, y.label), ("actions", (xm.actions, xm.action_measures),
                                                                              (y.actions, y.action_measures)),
                                       ("notes", xm.notes, y.notes)) if u != v)  # fmt: skip
        if what:
            out.append(CueChange(y.number, "changed", y.label, at, None, None,
                                 f"cue {y.number} '{y.label}': {', '.join(what)} changed", what))
    return out


@dataclass(frozen=True)
class ItemChange:
    """A formation (by name) or a motion segment (by id) "added", "removed" or "changed"; ``measures``: a
    segment's span in the new show (the old one's when removed)."""

    what: str
    name: str
    kind: str
    measures: tuple[int, int] | None
    text: str

    def to_json(self) -> dict:
        return {"name": self.name, "kind": self.kind, "measures": list(self.measures) if self.measures else None,
                "text": self.text}


def _formation_changes(old: Show, new: Show) -> list[ItemChange]:
    a = {f.name: f for f in old.formations}
    b = {f.name: f for f in new.formations}
    out = []
    for name in list(a) + [n for n in b if n not in a]:
        x, y = a.get(name), b.get(name)
        if x == y:
            continue
        if x is None or y is None:
            kind = "added" if x is None else "removed"
            out.append(ItemChange("formation", name, kind, None, f"formation '{name}' {kind}"))
            continue
        words = "changed"
        if x.shape.kind == y.shape.kind and replace(x, shape=y.shape) == y:
            d = y.shape.centroid() - x.shape.centroid()
            words = f"moved {float(np.hypot(*d)):.2f} m {_direction(*d)}" if np.hypot(*d) > 1e-6 else "reshaped"
        out.append(ItemChange("formation", name, "changed", None, f"formation '{name}' {words}"))
    return out


def _segment_changes(old: Show, new: Show, mm: MeasureMap) -> list[ItemChange]:
    a = {s.id: s for s in old.segments}
    b = {s.id: s for s in new.segments}
    out = []
    for sid in list(a) + [n for n in b if n not in a]:
        x, y = a.get(sid), b.get(sid)
        if y is None:  # then x is not: the id is one of theirs
            if x is not None:
                out.append(ItemChange("segment", sid, "removed", x.measures,
                                      f"segment '{sid}' ({_span(*x.measures)}) removed"))
            continue
        if x is None:
            out.append(ItemChange("segment", sid, "added", y.measures, f"segment '{sid}' ({_span(*y.measures)}) added"))
            continue
        span = _map_span(x.first, x.last, mm)
        moved = span != (y.first, y.last)
        same_body = replace(x, first=y.first, last=y.last, index=y.index) == y
        if same_body and not moved:
            continue
        words = []
        if moved:
            words.append(f"now {_span(y.first, y.last)} (was {_span(x.first, x.last)})")
        if not same_body:
            words.append("its motion changed")
        out.append(ItemChange("segment", sid, "changed", y.measures, f"segment '{sid}': {'; '.join(words)}"))
    return out


def _map_span(first: int, last: int, mm: MeasureMap) -> tuple[int, int] | None:
    """An old span of measures in the new song: from its first surviving measure to its last (None: all cut)."""
    kept = [n for m in range(first, last + 1) if (n := mm.new(m)) is not None]
    return (kept[0], kept[-1]) if kept else None


# -- the whole diff ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ShowDiff:
    """Everything that changed from ``old`` to ``new`` (see the module doc)."""

    measure_map: MeasureMap
    song: tuple[SongChange, ...]
    dancers: dict[str, DancerDiff]
    cues: tuple[CueChange, ...]
    formations: tuple[ItemChange, ...]
    segments: tuple[ItemChange, ...]
    marks: dict[str, str]  # "old"/"new" -> "stored", "evaluated" or "none"
    other: tuple[str, ...] = ()  # title, stage: sentences

    @property
    def empty(self) -> bool:
        """True when nothing changed at all."""
        return not (self.song or self.cues or self.formations or self.segments or self.other
                    or any(d.changed for d in self.dancers.values()))

    def to_json(self) -> dict:
        """The ``rehearse show diff --json`` contract (see :mod:`rehearse.commands.show`)."""
        mm = self.measure_map
        return {
            "same": self.empty,
            "marks": dict(self.marks),
            "song": {"measures": {"old": len(mm.new_of_old), "new": len(mm.old_of_new)},
                     "changes": [c.to_json() for c in self.song],
                     "matched_by": mm.how, "measure_map": list(mm.new_of_old)},
            "dancers": {k: d.to_json() for k, d in self.dancers.items()},
            "cues": [c.to_json() for c in self.cues],
            "formations": [c.to_json() for c in self.formations],
            "segments": [c.to_json() for c in self.segments],
            "other": list(self.other),
        }

    def lines(self) -> list[str]:
        """The diff as lines for a person: the song, then each dancer's changes, then the cues."""
        out = [f"marks: old show's {self.marks['old']} plan, new show's {self.marks['new']} plan"]
        out += [f"show: {t}" for t in self.other]
        out += [f"song: {c.text}" for c in self.song]
        out += [f"{c.what}: {c.text.removeprefix(c.what + ' ')}" for c in self.formations + self.segments]
        for d in self.dancers.values():
            if d.status != "same":
                out.append(f"{d.dancer}: {'new dancer' if d.status == 'added' else 'no longer in the show'}")
            elif not d.changes:
                out.append(f"{d.dancer}: no change")
            for c in d.changes:
                at = f"m{c.measure}" if c.measure is not None else "show"
                out.append(f"{d.dancer} {at} {c.kind}: {c.text}")
        out += [f"cue {c.number}: {c.text}" for c in self.cues]
        changed = [d for d in self.dancers.values() if d.changed]
        out.append("no change" if self.empty else
                   f"in all: {len(changed)} of {len(self.dancers)} dancers changed "
                   f"({sum(len(d.changes) for d in changed)} changes), {len(self.cues)} cue changes, "
                   f"{len(self.song)} song changes")
        return out


def diff_shows(old: Show, new: Show, old_marks: Marks | None = None, new_marks: Marks | None = None,
               measure_map: MeasureMap | None = None) -> ShowDiff:
    """What changed from ``old`` to ``new``, measure-aligned (see the module doc).

    ``old_marks``/``new_marks``: each show's marks (default: its stored plan; without one, marks are
    not compared and the diff says so); ``measure_map``: how the measures match (default:
    :func:`align_measures` of the two songs)."""
    mm = measure_map or align_measures(old.music.tempo_map, new.music.tempo_map)
    om = old_marks if old_marks is not None else _plan_marks(old)
    nm = new_marks if new_marks is not None else _plan_marks(new)
    dancers: dict[str, DancerDiff] = {}
    old_ids = set(old.dancer_ids)
    for d in new.dancers:
        if d.id not in old_ids:
            dancers[d.id] = DancerDiff(d.id, d.name, "added", ())
        else:
            dancers[d.id] = DancerDiff(d.id, d.name, "same", tuple(_dancer_changes(old, new, d.id, mm, om, nm)),
                                       tuple(_in_added(new, d.id, mm, nm)))
    for d in old.dancers:
        if d.id not in dancers:
            dancers[d.id] = DancerDiff(d.id, d.name, "removed", ())
    other = []
    if old.title != new.title:
        other.append(f"title {old.title!r} -> {new.title!r}")
    if (old.stage.width, old.stage.depth) != (new.stage.width, new.stage.depth):
        other.append(f"stage {old.stage.width:g} x {old.stage.depth:g} m -> {new.stage.width:g} x {new.stage.depth:g} m")
    elif old.stage != new.stage:
        other.append("wings changed")
    return ShowDiff(mm, tuple(song_changes(old.music.tempo_map, new.music.tempo_map, mm)), dancers,
                    tuple(cue_changes(old, new, mm)), tuple(_formation_changes(old, new)),
                    tuple(_segment_changes(old, new, mm)),
                    {"old": om.source if om is not None else "none", "new": nm.source if nm is not None else "none"},
                    tuple(other))


# -- three-way merge ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Conflict:
    """Both sides changed one thing differently: ``what`` ("title", "stage", "song", "dancer", "group",
    "formation", "segment", "cue", "step"), its ``name``, the ``dancers`` and ``measures`` (first, last;
    base numbering) it touches, what each side made of it, and ``resolved``: "" (the merged show keeps
    the base's version), "mine" or "theirs" (the caller chose that side for every conflict)."""

    what: str
    name: str
    dancers: tuple[str, ...]
    measures: tuple[int, int] | None
    mine: str
    theirs: str
    resolved: str = ""

    @property
    def text(self) -> str:
        at = ", ".join(x for x in (f"dancer{'s' * (len(self.dancers) > 1)} {', '.join(self.dancers)}"
                                   if self.dancers else "", _span(*self.measures) if self.measures else "") if x)
        where = (f"{self.what} {self.name}" if self.name else self.what) + (f" ({at})" if at else "")
        keep = {"": "kept the base's", "mine": "took mine", "theirs": "took theirs"}[self.resolved]
        return f"{where}: mine {self.mine}; theirs {self.theirs} ({keep})"

    def to_json(self) -> dict:
        return {"what": self.what, "name": self.name, "dancers": list(self.dancers),
                "measures": list(self.measures) if self.measures else None, "mine": self.mine,
                "theirs": self.theirs, "resolved": self.resolved or None, "text": self.text}


@dataclass(frozen=True)
class MergeResult:
    """The merged show, the conflicts (unresolved ones keep the base's version), what came from each side
    (sentences), where its plan came from ("mine", "theirs", "base" or "none": to be re-derived) and the
    problems :func:`rehearse.show.checks.check_references` finds in it (one line each)."""

    show: Show
    conflicts: tuple[Conflict, ...]
    taken: tuple[str, ...]
    plan: str
    problems: tuple[str, ...] = ()

    @property
    def unresolved(self) -> list[Conflict]:
        return [c for c in self.conflicts if not c.resolved]

    def to_json(self) -> dict:
        return {"conflicts": [c.to_json() for c in self.conflicts], "unresolved": len(self.unresolved),
                "taken": list(self.taken), "plan": self.plan, "problems": list(self.problems)}


class _Absent(enum.Enum):
    """Not in that version of the show (a sentinel typed apart from every item)."""

    ABSENT = "absent"


_ABSENT: Final = _Absent.ABSENT
_GroupFacts = tuple[str, "str | None", tuple[str, ...]]  # name, parent id or None, members


def _describe(item: Any, base: Any) -> str:
    if item is _ABSENT:
        return "removed it"
    if base is _ABSENT:
        return "added it"
    return "changed it"


class _Merger:
    """One merge: collects conflicts and what was taken from which side."""

    def __init__(self, base: Show, mine: Show, theirs: Show, prefer: str) -> None:
        self.base, self.mine, self.theirs, self.prefer = base, mine, theirs, prefer
        self.conflicts: list[Conflict] = []
        self.taken: list[str] = []

    def pick(self, what: str, name: str, b: Any, m: Any, t: Any, dancers: tuple[str, ...] = (),
             measures: tuple[int, int] | None = None, eq: Callable[[Any, Any], bool] | None = None,
             say: Callable[[Any], str] | None = None) -> Any:
        """The merged value of one item (``_ABSENT``: not in that version); ``say`` words a version."""
        same = eq or (lambda x, y: x == y)
        label = f"{what} {name}" if name else what

        def told(v: Any) -> str:
            words = _describe(v, b)
            return f"{words.removesuffix(' it')}: {say(v)}" if say and v is not _ABSENT else words

        if same(m, t):
            if not same(m, b):
                self.taken.append(f"{label}: both sides {_describe(m, b).replace(' it', '')} it alike")
            return m
        if same(m, b):
            self.taken.append(f"{label}: theirs {_describe(t, b)}")
            return t
        if same(t, b):
            self.taken.append(f"{label}: mine {_describe(m, b)}")
            return m
        self.conflicts.append(Conflict(what, name, dancers, measures, told(m), told(t), self.prefer))
        return {"mine": m, "theirs": t}.get(self.prefer, b)

    def keyed(self, what: str, key: Callable[[Any], Any], b: list, m: list, t: list,
              where: Callable[[Any], tuple[tuple[str, ...], tuple[int, int] | None]] | None = None,
              say: Callable[[Any], str] | None = None) -> list:
        """Items matched by ``key`` merged one by one; order: mine's, then theirs' additions."""
        bd, md, td = ({key(x): x for x in v} for v in (b, m, t))
        order = list(dict.fromkeys([*md, *td, *bd]))  # every key: one side's removal is a change to weigh too
        out = []
        for k in order:
            x, y, z = bd.get(k, _ABSENT), md.get(k, _ABSENT), td.get(k, _ABSENT)
            probe = next(v for v in (y, z, x) if v is not _ABSENT)
            dancers, measures = where(probe) if where else ((), None)
            v = self.pick(what, str(k), x, y, z, dancers, measures, say=say)
            if v is not _ABSENT:
                out.append(v)
        return out


def _flat_groups(show: Show) -> dict[str, _GroupFacts]:
    """Every group at any depth: id -> (name, parent id or None, members)."""
    out: dict[str, _GroupFacts] = {}

    def walk(g: Group, parent: str | None) -> None:
        out[g.id] = (g.name, parent, tuple(g.members))
        for sg in g.subgroups:
            walk(sg, g.id)

    for g in show.groups:
        walk(g, None)
    return out


def _merge_groups(mg: _Merger) -> list[Group]:
    """Groups merged per group (at any depth) and per member: a dancer one side added to a group or took
    out of it is merged as a change of its own, so two people regrouping different dancers do not conflict;
    a group's name or parent changed differently by both is a conflict."""
    b, m, t = (_flat_groups(s) for s in (mg.base, mg.mine, mg.theirs))
    order = list(dict.fromkeys([*m, *t, *b]))
    merged: dict[str, tuple[str, str | None, list[str]]] = {}
    for gid in order:
        x: _GroupFacts | Literal[_Absent.ABSENT] = b.get(gid, _ABSENT)
        y: _GroupFacts | Literal[_Absent.ABSENT] = m.get(gid, _ABSENT)
        z: _GroupFacts | Literal[_Absent.ABSENT] = t.get(gid, _ABSENT)
        gone = [side for side, v in (("mine", y), ("theirs", z)) if v is _ABSENT and x is not _ABSENT]
        kept = [v for v in (y, z) if v is not _ABSENT]
        if x is not _ABSENT and len(gone) == 1 and kept and kept[0] != x:  # one side removed it, the other changed it
            other = "theirs" if gone[0] == "mine" else "mine"
            words = {gone[0]: "removed it", other: "changed it"}
            mg.conflicts.append(Conflict("group", gid, tuple(x[2]), None, words["mine"], words["theirs"], mg.prefer))
            keep = {"": x, other: kept[0]}.get(mg.prefer, _ABSENT)
            if keep is not _ABSENT:
                merged[gid] = (keep[0], keep[1], list(keep[2]))
            continue
        hx, hy, hz = (v if v is _ABSENT else v[:2] for v in (x, y, z))
        head = mg.pick("group", gid, hx, hy, hz)
        if head is _ABSENT:
            continue
        base_m = set(x[2]) if x is not _ABSENT else set()
        mine_m = set(y[2]) if y is not _ABSENT else base_m
        theirs_m = set(z[2]) if z is not _ABSENT else base_m
        members = (base_m - (base_m - mine_m) - (base_m - theirs_m)) | (mine_m - base_m) | (theirs_m - base_m)
        written = [d for v in (y, z, x) if v is not _ABSENT for d in v[2]]
        for side, got in (("mine", mine_m), ("theirs", theirs_m)):
            if got != base_m and (y is not _ABSENT and z is not _ABSENT):
                mg.taken.append(f"group {gid}: {side} " + "; ".join(
                    w for w in (f"added {', '.join(sorted(got - base_m))}" if got - base_m else "",
                                f"took out {', '.join(sorted(base_m - got))}" if base_m - got else "") if w))
        merged[gid] = (head[0], head[1], [d for d in dict.fromkeys(written) if d in members])

    def build(gid: str) -> Group:
        name, _, members = merged[gid]
        return Group(gid, members, name, [build(k) for k, v in merged.items() if v[1] == gid])

    return [build(k) for k, v in merged.items() if v[1] is None or v[1] not in merged]


def _members(show: Show, target: str) -> set[str]:
    if target in show.dancer_ids:
        return {target}
    return next((set(g.members) for g in show.all_groups() if g.id == target), set())


def _touch(show: Show, target: str, first: int, last: int) -> set[tuple[str, int]]:
    """(dancer, measure) pairs a step or segment for ``target`` over ``first..last`` touches."""
    return {(d, m) for d in _members(show, target) for m in range(first, last + 1)}


def _step_key(s: StepEntry) -> str:
    return json.dumps(s.to_json(), sort_keys=True, default=str)


def _timed_changes(base: Show, other: Show) -> bool:
    """Whether ``other`` changed anything addressed in measures (steps, segments, cues) from ``base``."""
    return ({_step_key(s) for s in base.steps} != {_step_key(s) for s in other.steps}
            or base.segments != other.segments or _cues(base) != _cues(other))


def _overlap_runs(pairs: set[tuple[str, int]]) -> list[tuple[tuple[str, ...], tuple[int, int]]]:
    """Touched (dancer, measure) pairs as (dancers, span) runs, dancers grouped by equal spans."""
    by_dancer: dict[str, list[int]] = {}
    for d, m in sorted(pairs):
        by_dancer.setdefault(d, []).append(m)
    spans: dict[tuple[int, int], list[str]] = {}
    for d, ms in by_dancer.items():
        for a, b, _ in _runs([(m, 0) for m in ms]):
            spans.setdefault((a, b), []).append(d)
    return [(tuple(ds), span) for span, ds in sorted(spans.items())]


def _merge_timed(mg: _Merger, what: str, key: Callable[[Any], Any], items: Callable[[Show], list],
                 span: Callable[[Any], tuple[str, int, int]], name: Callable[[Any], str]) -> list:
    """Steps or segments: set differences per side; a change of mine and one of theirs that touch one dancer
    in one measure conflict (unless identical); the rest merge."""
    b, m, t = ({key(x): x for x in items(s)} for s in (mg.base, mg.mine, mg.theirs))
    ch_m = {k for k in set(b) | set(m) if b.get(k, _ABSENT) != m.get(k, _ABSENT)}
    ch_t = {k for k in set(b) | set(t) if b.get(k, _ABSENT) != t.get(k, _ABSENT)}
    alike = {k for k in ch_m & ch_t if m.get(k, _ABSENT) == t.get(k, _ABSENT)}

    def touched(show_items: dict, k: Any, show: Show) -> set[tuple[str, int]]:
        out: set[tuple[str, int]] = set()
        for src, sh in ((b, mg.base), (show_items, show)):
            if k in src:
                g, a, z = span(src[k])
                out |= _touch(sh, g, a, z)
        return out

    tm = {k: touched(m, k, mg.mine) for k in ch_m - alike}
    tt = {k: touched(t, k, mg.theirs) for k in ch_t - alike}
    bad_m, bad_t = _overlapping_changes(mg, what, name, b, m, t, tm, tt)
    apply_m = set(ch_m) - (bad_m if mg.prefer != "mine" else set())
    apply_t = set(ch_t) - (bad_t if mg.prefer != "theirs" else set())
    if mg.prefer == "mine":
        apply_t -= bad_t
    if mg.prefer == "theirs":
        apply_m -= bad_m
    result = dict(b)
    for side, changed, src in (("mine", apply_m, m), ("theirs", apply_t, t)):
        for k in changed:
            if k in src:
                result[k] = src[k]
            else:
                result.pop(k, None)
            if k not in alike or side == "mine":
                label = name(src.get(k, b.get(k)))
                mg.taken.append(f"{what} {label}: {'both sides' if k in alike else side} "
                                f"{_describe(src.get(k, _ABSENT), b.get(k, _ABSENT))}")
    order = [k for k in list(m) + list(t) + list(b) if k in result]
    return [result[k] for k in dict.fromkeys(order)]


def _overlapping_changes(mg: _Merger, what: str, name: Callable[[Any], str], b: dict, m: dict, t: dict,
                         tm: dict[Any, set[tuple[str, int]]],
                         tt: dict[Any, set[tuple[str, int]]]) -> tuple[set[Any], set[Any]]:
    """The keys of mine's and of theirs' changes (``tm``, ``tt``: the (dancer, measure) pairs each touches)
    that touch one dancer in one measure; a conflict is listed for every run of such pairs."""
    bad_m: set[Any] = set()
    bad_t: set[Any] = set()
    for km, pm in tm.items():
        for kt, pt in tt.items():
            both = pm & pt
            if not both:
                continue
            bad_m.add(km)
            bad_t.add(kt)
            for dancers, measures in _overlap_runs(both):
                probe_m = m.get(km, b.get(km))
                probe_t = t.get(kt, b.get(kt))
                mg.conflicts.append(Conflict(
                    what, name(probe_m) if name(probe_m) == name(probe_t) else f"{name(probe_m)} / {name(probe_t)}",
                    dancers, measures, _describe(m.get(km, _ABSENT), b.get(km, _ABSENT)).replace("it", name(probe_m)),
                    _describe(t.get(kt, _ABSENT), b.get(kt, _ABSENT)).replace("it", name(probe_t)), mg.prefer))
    return bad_m, bad_t


def merge_shows(base: Show, mine: Show, theirs: Show, prefer: str = "") -> MergeResult:
    """Three-way merge of two people's edits (``mine``, ``theirs``) of ``base`` (see the module doc).

    ``prefer`` "" leaves every conflict at the base's version (and lists it), "mine" or "theirs" takes
    that side's version of each conflict (still listed, as resolved).  The merged show is checked
    through ``Show.from_json`` (a ShowError if it is not a valid show) and ``check_references``."""
    if prefer not in ("", "mine", "theirs"):
        raise ValueError(f"prefer: expected '', 'mine' or 'theirs', got {prefer!r}")
    mg = _Merger(base, mine, theirs, prefer)
    title = mg.pick("title", "", base.title, mine.title, theirs.title)
    stage = mg.pick("stage", "", base.stage, mine.stage, theirs.stage)
    btm, mtm, ttm = base.music.tempo_map, mine.music.tempo_map, theirs.music.tempo_map
    tempo_map = mg.pick("song", "", btm, mtm, ttm, eq=lambda x, y: x.same_timeline(y))
    unmerged = _edited_under_moved_song(base, mine, theirs)
    if unmerged is not None:
        return unmerged
    path = mine.music.path if mine.music.path != base.music.path else theirs.music.path
    dancers = mg.keyed("dancer", lambda d: d.id, base.dancers, mine.dancers, theirs.dancers,
                       lambda d: ((d.id,), None))
    groups = _merge_groups(mg)
    formations = mg.keyed("formation", lambda f: f.name, base.formations, mine.formations, theirs.formations)
    segments = _merge_timed(mg, "segment", lambda s: s.id, lambda s: list(s.segments),
                            lambda s: (s.group, s.first, s.last), lambda s: repr(s.id))
    steps = _merge_timed(mg, "step", _step_key, lambda s: list(s.steps),
                         lambda s: (s.group, s.start_measure, s.last_measure),
                         lambda s: f"'{s.step}' for {s.group} at {_span(s.start_measure, s.last_measure)}")
    cue_where = lambda c: ((), (c.trigger[1], c.trigger[1]) if c.trigger[0] == "at" and c.trigger[1] else None)  # noqa: E731
    facts = {id(c.item): c for s in (base, mine, theirs) for c in _cues(s)}
    cues = mg.keyed("cue", lambda c: _cue_id(c.number), list(base.cues), list(mine.cues),
                    list(theirs.cues), lambda c: cue_where(facts[id(c)]),
                    lambda c: f"'{facts[id(c)].label}' {facts[id(c)].describe()}")
    merged = Show(title=title, music=Music(path, tempo_map), stage=stage, dancers=dancers, groups=groups,
                  steps=steps, formations=formations, segments=[replace(s, index=i) for i, s in enumerate(segments)],
                  cues=tuple(cues), plan=None)
    merged.plan, source = _plan_for(merged, {"mine": mine, "theirs": theirs, "base": base})
    checked = Show.from_json(merged.to_json(), "merged show")  # the result must be a show any reader takes
    problems = tuple(p.line() for p in check_references(checked))
    return MergeResult(checked, tuple(mg.conflicts), tuple(mg.taken), source, problems)



def _edited_under_moved_song(base: Show, mine: Show, theirs: Show) -> MergeResult | None:
    """The refused merge (the base, one conflict and what to do) when one side moved the song's measures and
    the other edited steps, segments or cues on the old ones; None when the merge can go ahead."""
    btm, mtm, ttm = base.music.tempo_map, mine.music.tempo_map, theirs.music.tempo_map
    song_m, song_t = not mtm.same_timeline(btm), not ttm.same_timeline(btm)
    for side, other, changed, tmx in (("mine", theirs, song_m, mtm), ("theirs", mine, song_t, ttm)):
        moved = changed and not (song_m and song_t) and not align_measures(btm, tmx).is_identity
        if moved and _timed_changes(base, other):
            # the other side's steps, segments and cues are on the old measures: no merge is right until they
            # follow the new song, so nothing is merged (whichever side is preferred)
            other_side = "theirs" if side == "mine" else "mine"
            words = ("changed the song's measures", "edited steps, segments or cues on the old measures")
            conflict = Conflict("song", "", (), None, *(words if side == "mine" else words[::-1]))
            note = (f"nothing merged: {side} moved the song's measures while {other_side} edited on the old ones; "
                    f"retime {other_side}'s show onto the new song (rehearse show retime) and merge again")
            checked = Show.from_json(base.to_json(), "merged show")
            return MergeResult(checked, (conflict,), (note,), "base" if base.plan else "none")
    return None


def _plan_for(merged: Show, versions: dict[str, Show]) -> tuple[StoredPlan | None, str]:
    """The stored plan of the first of ``versions`` (by name) that is the merged show but for its plan, and
    that name; (None, "none") when none is: the plan is to be re-derived."""
    body = _without_plan(merged)
    for name, version in versions.items():
        if version.plan and _without_plan(version) == body:
            return version.plan, name  # a StoredPlan is immutable: shared, not copied
    return None, "none"


def _without_plan(show: Show) -> dict:
    d = show.to_json()
    d.pop("plan", None)
    return d
