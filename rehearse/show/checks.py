"""What a show document refers to that it does not have, found before the planner or a run trips on it.

The schema, :func:`rehearse.show.document.validate` and the typed model
(:mod:`rehearse.show.model`) check the document's shape, its groups' members and
each formation and segment when it is read; they stop at the first error.
:func:`check_references` reads the typed segments and reports every problem,
one :class:`~rehearse.cues.checks.Problem` each: a segment's group,
formation, sub-formation (``"to": "circel"``), exits, pins or wing that does
not exist (with the near matches), a segment past the song's end, and NaN or infinity anywhere a person wrote
a number.  Pure: nothing is written.  :class:`Problem` is the one-line report the cue checks
(:mod:`rehearse.cues.checks`) give too.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .document import non_finite_paths

if TYPE_CHECKING:
    from .document import Show


@dataclass(frozen=True)
class Problem:
    """One thing a run would drop or get wrong: the cue's number ("" for the show itself), the JSON path of
    the field, what is wrong and how to fix it."""

    cue: str
    field: str
    problem: str
    fix: str

    def line(self) -> str:
        """One line for the console: ``cue 3: $.cues[2].actions[0].fixtures.wash9: ...; fix: ...``."""
        head = f"cue {self.cue}: " if self.cue else ""
        return f"{head}{self.field}: {self.problem}; fix: {self.fix}"

    def to_json(self) -> dict:
        return {"cue": self.cue, "field": self.field, "problem": self.problem, "fix": self.fix}


def did_you_mean(name: str, known: list[str] | tuple[str, ...]) -> str:
    """``"did you mean 'circle'? "`` for the near matches of ``name`` among ``known`` (empty if none)."""
    near = difflib.get_close_matches(name, list(known), n=3)
    return f"did you mean {' or '.join(repr(n) for n in near)}? " if near else ""


def _ids(show) -> tuple[list[str], list[str]]:
    return [d.id for d in show.dancers], [g.id for g in show.all_groups()]


def check_references(show: Show) -> list[Problem]:
    """Every missing formation, group, dancer or wing a show's segments name (the document's own checks
    have passed when it was read), and every NaN/infinity outside the derived plan."""
    problems: list[Problem] = []
    data = show.to_json()
    for section in ("stage", "dancers", "groups", "steps", "formations", "segments", "cues", "music"):
        for path in non_finite_paths(data.get(section), f"$.{section}"):
            if section != "cues":  # the cue check names these with their cue
                problems.append(Problem("", path, "NaN or infinity is not a number",
                                        "give a finite number (NaN and infinity are not values)"))
    formations = [f.name for f in show.formations]
    dancers, groups = _ids(show)
    targets = groups + dancers
    wings = [w.name for w in show.stage.wings]
    count = show.music.tempo_map.measure_count
    for i, s in enumerate(show.segments):
        path = f"$.segments[{i}]"
        label = f"segment {s.id or i + 1} (measures {s.first}-{s.last})"
        if s.last > count:
            problems.append(Problem("", f"{path}.measures", f"{label}: measure {s.last} is past the song's last "
                                    f"measure {count}", "end the segment within the song"))
        if s.group not in targets:
            problems.append(_missing(f"{path}.group", label, "group or dancer", s.group, targets))
        if s.formation is not None and s.formation not in formations:
            problems.append(_missing(f"{path}.formation", label, "formation", s.formation, formations))
        for k, (group, name) in enumerate(s.to):
            where = f"{path}.to" if group is None else f"{path}.to[{k}]"
            if name not in formations:
                problems.append(_missing(where if group is None else f"{where}.formation", label, "formation",
                                         name, formations))
            if group is not None and group not in targets:
                problems.append(_missing(f"{where}.group", label, "group or dancer", group, targets))
        for k, e in enumerate(s.exits):
            if e not in targets:
                problems.append(_missing(f"{path}.exits[{k}]", label, "group or dancer", e, targets))
        for d in s.pins:
            if d not in dancers:
                problems.append(_missing(f"{path}.pins.{d}", label, "dancer", d, dancers))
        if s.type == "boundary" and s.wing != "nearest" and s.wing not in wings:
            problems.append(_missing(f"{path}.wing", label, "wing", s.wing, [*wings, "nearest"]))
    return problems


def _missing(field: str, label: str, what: str, name: str, known: list[str]) -> Problem:
    shown = ", ".join(known[:10]) + (" ..." if len(known) > 10 else "") if known else "none"
    return Problem("", field, f"{label}: no {what} {name!r} in the show ({what}s: {shown})",
                   f"{did_you_mean(name, known)}name one that exists, or add {name!r} to the show")
