"""What a show document refers to that it does not have, found before the planner or a run trips on it.

The schema and :func:`rehearse.show.document.validate` check the document's shape
and its groups' members; they stop at the first error and do not read the
sections other parts of rehearse own.  :func:`check_references` reads the
motion segments and formations as :mod:`rehearse.stage.document` does and
reports, one :class:`~rehearse.cues.checks.Problem` each: a segment's group,
formation, sub-formation (``"to": "circel"``), exits, pins or wing that does
not exist (with the near matches), and NaN or infinity anywhere a person wrote
a number.  Pure: nothing is written.  :class:`Problem` is the one-line report the cue checks
(:mod:`rehearse.cues.checks`) give too.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any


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


def non_finite_paths(obj: Any, path: str) -> list[str]:
    """JSON paths of every NaN or infinity inside ``obj`` (Python's JSON reader accepts them)."""
    if isinstance(obj, float):
        return [] if math.isfinite(obj) else [path]
    if isinstance(obj, dict):
        return [p for k, v in obj.items() for p in non_finite_paths(v, f"{path}.{k}")]
    if isinstance(obj, list):
        return [p for i, v in enumerate(obj) for p in non_finite_paths(v, f"{path}[{i}]")]
    return []


def _ids(show) -> tuple[list[str], list[str]]:
    return [d.id for d in show.dancers], [g.id for g in show.all_groups()]


def check_references(show) -> list[Problem]:
    """Every missing formation, group, dancer or wing a show's segments name, every formation or segment
    that does not parse, and every NaN/infinity outside the derived plan."""
    from ..errors import RehearseError
    from ..stage.document import formation_from_json, segment_from_json

    problems: list[Problem] = []
    data = show.to_json()
    for section in ("stage", "dancers", "groups", "steps", "formations", "segments", "cues", "music"):
        for path in non_finite_paths(data.get(section), f"$.{section}"):
            if section != "cues":  # the cue check names these with their cue
                problems.append(Problem("", path, "NaN or infinity is not a number",
                                        "give a finite number (NaN and infinity are not values)"))
    formations: list[str] = []
    for i, f in enumerate(show.formations):
        try:
            formations.append(formation_from_json(f, f"$.formations[{i}]").name)
        except RehearseError as exc:
            problems.append(_from_error(str(exc), f"$.formations[{i}]"))
            if isinstance(f, dict) and isinstance(f.get("name"), str):
                formations.append(f["name"])  # known by name, so segments naming it are not also wrong
    dancers, groups = _ids(show)
    targets = groups + dancers
    wings = [w.name for w in show.stage.wings]
    count = show.music.tempo_map.measure_count
    for i, seg in enumerate(show.segments):
        path = f"$.segments[{i}]"
        try:
            s = segment_from_json(seg, i, count)
        except RehearseError as exc:
            problems.append(_from_error(str(exc).replace(f"segments[{i}]", path, 1), path))
            continue
        label = f"segment {s.id or i + 1} (measures {s.first}-{s.last})"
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


def _from_error(message: str, path: str) -> Problem:
    head, sep, rest = message.partition(": ")
    field = head if sep and head.startswith("$") else path
    text = rest if sep and head.startswith("$") else message
    return Problem("", field, text, "correct it as the message says (rehearse/stage/document.py documents the fields)")
