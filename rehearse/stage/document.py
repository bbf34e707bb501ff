"""Formations and motion segments of a show: the typed model lives in :mod:`rehearse.show.model`.

The show document owns the types (:class:`~rehearse.show.model.Formation`,
:class:`~rehearse.show.model.Segment`), their JSON and its checks, so every part of rehearse reads
``show.formations`` and ``show.segments`` as they are.  What is left here is what the stage adds:
checking a segment against the song's length, and making a formation from where dancers stand.
"""

from __future__ import annotations

from typing import Any

from ..show.model import Formation, Segment, Shape
from .errors import StageError

__all__ = ["Formation", "Segment", "check_span", "formation_from_json", "formation_from_positions",
           "formation_to_json"]


def formation_from_json(d: Any, path: str = "$.formations[0]") -> Formation:
    """A :class:`Formation` from its JSON object (:meth:`Formation.from_json`); errors name the JSON path."""
    return Formation.from_json(d, path)


def formation_to_json(f: Formation) -> dict:
    """The JSON object of a formation (:meth:`Formation.to_json`)."""
    return f.to_json()


def check_span(segment: Segment, measure_count: int) -> None:
    """StageError when ``segment`` runs past the song's last measure (``measure_count``)."""
    if segment.last > measure_count:
        raise StageError(f"segments[{segment.index}].measures: segment {segment.id!r} (measures {segment.first}-"
                         f"{segment.last}): measure {segment.last} is past the song's last measure {measure_count}")


def formation_from_positions(name: str, positions: Any, facing: Any = None) -> Formation:
    """A formation of explicit points where dancers stand now (positions (n, 2) metres, rounded to mm;
    facing per mark in degrees, rounded to 0.1°), for "save this arrangement as a formation" in an editor."""
    if not name:
        raise StageError("a formation needs a name")
    pts = tuple((round(float(x), 3), round(float(y), 3)) for x, y in positions)
    facings = () if facing is None else tuple(round(float(f), 1) for f in facing)
    return Formation(name, Shape("points", points=pts), facings=facings)
