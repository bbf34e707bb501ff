"""Tempo files: a song's measures written by hand, for songs that exist only as audio.

A tempo file is TOML::

    # measures of "Stormy" (the recording's first downbeat is at 0.48 s)
    offset_s = 0.48

    [[section]]
    name = "intro"          # becomes a marker at the section's first measure
    bpm = 120               # quarter notes per minute
    meter = "4/4"
    measures = 4

    [[section]]
    name = "verse"
    bpm = 96
    meter = "7/8"
    grouping = "2+2+3"      # optional: how the beats pulse
    measures = 8
    # optional: the tempo curve, one bpm per beat of the section (measures x
    # numerator values, beats counted in the meter's unit); the beat tracker
    # writes it so that rubato survives.  `bpm` stays the section's nominal tempo.
    beat_bpm = [96.0, 95.1, 94.8, 96.3, 97.0, 95.5, 96.2, ...]

Errors name the file, the line of the section (or of a top-level field) and the field;
TOML that cannot be read (syntax, nesting, integers beyond 64 bits, nan/inf) is
refused by :func:`rehearse.tomltext.parse_toml` as ``FILE:LINE:COLUMN: what``.
"""

from __future__ import annotations

import json
import os
import re
from fractions import Fraction
from typing import Any

from ..files import read_text
from ..tomltext import parse_toml
from .timeline import Marker, TempoMap, TimelineError, parse_grouping, parse_meter

MAX_TEMPO_FILE_BYTES = 4 * 1024 * 1024
MAX_MEASURES = 100_000
MAX_OFFSET_S = 24 * 3600.0  # a downbeat a day into a recording is a typo


class TempoFileError(TimelineError):
    """A tempo file that cannot be read; names file, line and field."""


def _section_lines(text: str) -> list[int]:
    return [i + 1 for i, line in enumerate(text.splitlines()) if re.match(r"\s*\[\[\s*section\s*\]\]", line)]


def _field_at(name: str, text: str, key: str) -> str:
    """``NAME:LINE`` of the top-level ``key = ...`` line (before the first table), or ``NAME``."""
    for i, line in enumerate(text.splitlines()):
        if line.lstrip().startswith("["):
            break
        if re.match(rf"\s*[\"']?{re.escape(key)}[\"']?\s*=", line):
            return f"{name}:{i + 1}"
    return name


def tempo_map_from_toml(text: str, name: str = "<tempo file>", ticks_per_beat: int = 960) -> TempoMap:
    """Build a TempoMap from tempo-file text; see the module docstring for the format."""
    doc = parse_toml(text, name, TempoFileError)
    lines = _section_lines(text)
    known = {"offset_s", "section", "ticks_per_beat", "title"}
    for key in doc:
        if key not in known:
            raise TempoFileError(f"{_field_at(name, text, key)}: unknown field {key!r} "
                                 "(expected offset_s, ticks_per_beat, title, [[section]])")
    offset = doc.get("offset_s", 0.0)
    if not isinstance(offset, (int, float)) or isinstance(offset, bool) or not -MAX_OFFSET_S <= offset <= MAX_OFFSET_S:
        raise TempoFileError(f"{_field_at(name, text, 'offset_s')}: offset_s: expected seconds as a number, "
                             f"-{MAX_OFFSET_S:.0f}..{MAX_OFFSET_S:.0f}, got {offset!r}")
    tpb = doc.get("ticks_per_beat", ticks_per_beat)
    if not isinstance(tpb, int) or isinstance(tpb, bool) or not 1 <= tpb <= 32767:
        raise TempoFileError(f"{_field_at(name, text, 'ticks_per_beat')}: ticks_per_beat: expected an integer "
                             f"1..32767, got {tpb!r}")
    sections = doc.get("section")
    if not isinstance(sections, list) or not sections:
        raise TempoFileError(f"{name}: no [[section]] tables: a tempo file needs at least one section")
    return tempo_map_from_sections(sections, float(offset), tpb, name, lines)


def tempo_map_from_sections(sections: list[dict[str, Any]], offset_s: float = 0.0, ticks_per_beat: int = 960,
                            name: str = "<sections>", lines: list[int] | None = None) -> TempoMap:
    """Build a map from section dicts (name, bpm, meter, measures, grouping)."""
    tempos: list[tuple[int, float]] = []
    meters: list[tuple[int, int, int, tuple[int, ...]]] = []
    markers: list[Marker] = []
    tick = Fraction(0)
    total = 0
    for i, sec in enumerate(sections):
        where = f"{name}: section {i + 1}" + (f" (line {lines[i]})" if lines and i < len(lines) else "")
        bpm, meas = _section_pace(sec, where)
        total += meas
        if total > MAX_MEASURES:
            raise TempoFileError(f"{where}: measures: more than {MAX_MEASURES} measures in all")
        meter_text, num, den, grouping = _section_meter(sec, where)
        itick = int(tick)
        if tick != itick:
            raise TempoFileError(f"{where}: meter {meter_text} does not fit a whole number of ticks; "
                                 "raise ticks_per_beat")
        tempos.extend(_section_tempos(sec, where, itick, bpm, meas, (num, den), ticks_per_beat))
        meters.append((itick, num, den, grouping))
        label = sec.get("name")
        if label is not None:
            markers.append(Marker("marker", str(label), itick))
        tick += Fraction(4 * ticks_per_beat * num, den) * meas
    if tick != int(tick):
        raise TempoFileError(f"{name}: the sections do not end on a whole tick; raise ticks_per_beat")
    try:
        return TempoMap.from_events(ticks_per_beat, tempos, meters, markers, int(tick), offset_s, source=name)
    except TimelineError as exc:
        raise TempoFileError(f"{name}: {exc}") from None


def _section_pace(sec: object, where: str) -> tuple[float, int]:
    """A section table's ``bpm`` (quarter notes a minute) and ``measures``, checked with its field names."""
    if not isinstance(sec, dict):
        raise TempoFileError(f"{where}: expected a table")
    unknown = set(sec) - {"name", "bpm", "meter", "measures", "grouping", "beat_bpm"}
    if unknown:
        raise TempoFileError(f"{where}: unknown field {sorted(unknown)[0]!r} "
                             "(expected name, bpm, meter, measures, grouping, beat_bpm)")
    bpm = sec.get("bpm")
    if not isinstance(bpm, (int, float)) or isinstance(bpm, bool) or not 1 <= bpm <= 1000:
        raise TempoFileError(f"{where}: bpm: expected quarter notes per minute, 1..1000, got {bpm!r}")
    meas = sec.get("measures")
    if not isinstance(meas, int) or isinstance(meas, bool) or meas < 1:
        raise TempoFileError(f"{where}: measures: expected a whole number of measures, at least 1, got {meas!r}")
    return bpm, meas


def _section_meter(sec: dict[str, Any], where: str) -> tuple[str, int, int, tuple[int, ...]]:
    """A section's ``meter`` (default 4/4) as (its text, numerator, denominator, ``grouping`` or ())."""
    meter_text = sec.get("meter", "4/4")
    if not isinstance(meter_text, str):
        raise TempoFileError(f"{where}: meter: expected text such as \"7/8\", got {meter_text!r}")
    try:
        num, den = parse_meter(meter_text)
        grouping = parse_grouping(str(sec["grouping"]), num) if "grouping" in sec else ()
    except TimelineError as exc:
        raise TempoFileError(f"{where}: {exc}") from None
    return meter_text, num, den, grouping


def _section_tempos(sec: dict[str, Any], where: str, itick: int, bpm: float, meas: int, meter: tuple[int, int],
                    ticks_per_beat: int) -> list[tuple[int, float]]:
    """The (tick, microseconds per quarter) tempos of a section starting at ``itick``: its ``bpm``, or one per
    beat from its ``beat_bpm`` list."""
    num, den = meter
    beat_bpm = sec.get("beat_bpm")
    if beat_bpm is None:
        return [(itick, 60e6 / bpm)]
    if (not isinstance(beat_bpm, list) or len(beat_bpm) != meas * num
            or not all(isinstance(b, (int, float)) and not isinstance(b, bool) and 1 <= b <= 1000
                       for b in beat_bpm)):
        raise TempoFileError(f"{where}: beat_bpm: expected {meas * num} numbers 1..1000 "
                             f"(one per beat: {meas} measures of {num})")
    beat = Fraction(4 * ticks_per_beat, den)
    if beat != int(beat):
        raise TempoFileError(f"{where}: beats of {sec.get('meter', '4/4')} do not fit whole ticks; "
                             "raise ticks_per_beat")
    return [(itick + k * int(beat), 60e6 / b) for k, b in enumerate(beat_bpm)]


def read_tempo_file(path: str | os.PathLike) -> TempoMap:
    """Read a tempo file from disk."""
    return tempo_map_from_toml(read_text(path, MAX_TEMPO_FILE_BYTES, TempoFileError, "a tempo file"), str(path))


def tempo_file_text(sections: list[dict[str, Any]], offset_s: float = 0.0, title: str = "",
                    comment: str = "", ticks_per_beat: int = 960) -> str:
    """Tempo-file TOML for ``sections`` (dicts as :func:`tempo_map_from_sections` takes).

    Floats are written with ``repr`` so that the file reads back to the same map.
    """
    out = [f"# {line}" for line in comment.splitlines()]
    if title:
        out.append(f"title = {_toml_str(title)}")
    out.append(f"offset_s = {float(offset_s)!r}")
    if ticks_per_beat != 960:
        out.append(f"ticks_per_beat = {int(ticks_per_beat)}")
    for sec in sections:
        out.append("")
        out.append("[[section]]")
        if sec.get("name") is not None:
            out.append(f"name = {_toml_str(str(sec['name']))}")
        out.append(f"bpm = {float(sec['bpm'])!r}")
        out.append(f"meter = {_toml_str(str(sec.get('meter', '4/4')))}")
        if sec.get("grouping"):
            out.append(f"grouping = {_toml_str(str(sec['grouping']))}")
        out.append(f"measures = {int(sec['measures'])}")
        if sec.get("beat_bpm") is not None:
            vals = [f"{float(b)!r}" for b in sec["beat_bpm"]]
            rows = [", ".join(vals[i:i + 8]) for i in range(0, len(vals), 8)]
            out.append("beat_bpm = [\n    " + ",\n    ".join(rows) + ",\n]")
    return "\n".join(out) + "\n"


def _toml_str(text: str) -> str:
    """A TOML basic string (JSON's escaping is a subset TOML accepts)."""
    return json.dumps(text, ensure_ascii=False)
