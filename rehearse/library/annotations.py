"""The ``--annotate`` mini-language: ``"1-2=step:pas de bourree,foot:L,start:plie,end:sous-sus; 3-4=step:..."``.

Measure numbers are the song's, 1-based, as on the dancer's count sheet.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from ..errors import RehearseError


class AnnotationError(RehearseError, ValueError):
    """An annotation that cannot be read; the message quotes the bad part."""


# key in the mini-language -> catalogue field
KEYS = {"step": "step", "style": "style", "foot": "foot", "start": "start_pose", "end": "end_pose",
        "start_pose": "start_pose", "end_pose": "end_pose"}
_SPAN = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+))?\s*=(.*)$", re.S)


@dataclass(frozen=True)
class Annotation:
    """Measures ``first``..``last`` (inclusive, 1-based) and their fields (step, style, foot, start_pose, end_pose)."""

    first: int
    last: int
    fields: dict[str, str]


def check_foot(foot: str | None) -> str | None:
    """``"L"``/``"R"`` (case-insensitive) or None; AnnotationError otherwise."""
    if foot is None:
        return None
    f = foot.strip().upper()
    if f not in ("L", "R"):
        raise AnnotationError(f"foot must be L or R, got {foot!r}")
    return f


def parse_annotations(text: str) -> list[Annotation]:
    """Parse the ``--annotate`` text into spans; spans must not overlap."""
    out: list[Annotation] = []
    for part in (p for p in text.split(";") if p.strip()):
        m = _SPAN.match(part)
        if not m:
            raise AnnotationError(f"expected 'FIRST-LAST=key:value,...', got {part.strip()!r}")
        first = int(m.group(1))
        last = int(m.group(2) or first)
        if first < 1 or last < first:
            raise AnnotationError(f"measures {first}-{last}: measures count from 1 and the span must not run backwards")
        fields: dict[str, str] = {}
        for item in (i for i in m.group(3).split(",") if i.strip()):
            key, colon, value = item.partition(":")
            key = key.strip().lower()
            if not colon or key not in KEYS:
                raise AnnotationError(f"in {part.strip()!r}: expected one of step:, style:, foot:, start:, end:; "
                                      f"got {item.strip()!r}")
            fields[KEYS[key]] = value.strip()
        if "foot" in fields:
            fields["foot"] = check_foot(fields["foot"]) or ""
        for other in out:
            if first <= other.last and other.first <= last:
                raise AnnotationError(f"measures {first}-{last} overlap {other.first}-{other.last}")
        out.append(Annotation(first, last, fields))
    return out
