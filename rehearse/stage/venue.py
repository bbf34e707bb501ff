"""A venue: the stage's size, its wings (entrances) and what stands in the way (a pit edge, a set piece).

Read from a TOML file a stage manager writes, or from ``--stage 10x6 --wings 2`` on the command line.
Metres, the stage's own coordinates (origin centre stage on the front edge, x to stage left, y
upstage; see ``config/default.toml``)::

    name = "Town hall"

    [stage]
    width = 10.0            # metres, stage right to stage left
    depth = 6.0             # metres, downstage edge to the back
    wings_per_side = 2      # evenly spaced entrances off each side, when no [[wing]] is given
    wing_width = 1.2        # metres each of those wings reaches offstage

    [[wing]]                # or name every entrance: a rectangle by its centre and size
    name = "SL1"
    x = 5.6
    y = 1.5
    width = 1.2
    depth = 1.0

    [[obstacle]]            # somewhere a dancer cannot stand
    name = "pit edge"
    kind = "rect"           # "rect": centre x, y and width, depth;  "circle": centre x, y and radius
    x = 0.0
    y = 0.2
    width = 10.0
    depth = 0.4

Every mistake is one line naming the file, the line and the field (``venue.toml:7: stage.depth:
expected a positive number of metres, got "six"``), never a traceback: a :class:`VenueError`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RehearseError
from ..files import read_text
from ..show.document import Stage, Wing
from ..tomltext import parse_toml

MAX_METRES = 1000.0  # a stage, wing or obstacle larger than a kilometre is a typo
MAX_VENUE_BYTES = 1 << 20
_TOP = ("name", "stage", "wing", "obstacle")
_STAGE = ("width", "depth", "wings_per_side", "wing_width")
_WING = ("name", "x", "y", "width", "depth")
_OBSTACLE = ("name", "kind", "x", "y", "width", "depth", "radius")
OBSTACLE_KINDS = ("rect", "circle")


class VenueError(RehearseError, ValueError):
    """A venue that cannot be read: ``FILE:LINE: FIELD: what was expected``."""


@dataclass(frozen=True)
class Obstacle:
    """Floor a dancer cannot use: a ``rect`` (centre ``x``, ``y``; ``width``, ``depth``) or a ``circle``
    (centre, ``radius``), metres."""

    name: str
    kind: str
    x: float
    y: float
    width: float = 0.0
    depth: float = 0.0
    radius: float = 0.0

    def contains(self, pts: np.ndarray, clearance: float = 0.0) -> np.ndarray:
        """Whether points (..., 2) m come within ``clearance`` metres of the obstacle (a body's radius)."""
        p = np.asarray(pts, dtype=float)
        dx, dy = p[..., 0] - self.x, p[..., 1] - self.y
        if self.kind == "circle":
            return np.hypot(dx, dy) < self.radius + clearance
        ox = np.maximum(np.abs(dx) - self.width / 2, 0.0)
        oy = np.maximum(np.abs(dy) - self.depth / 2, 0.0)
        return np.hypot(ox, oy) < clearance + 1e-9 if clearance > 0 else (ox <= 0) & (oy <= 0)


@dataclass(frozen=True)
class Venue:
    """A stage (size and wings, as a show holds it) and its obstacles."""

    stage: Stage
    obstacles: tuple[Obstacle, ...] = ()
    name: str = ""

    def blocked(self, pts: np.ndarray, clearance: float = 0.0) -> np.ndarray:
        """Whether points (..., 2) m come within ``clearance`` of any obstacle."""
        p = np.asarray(pts, dtype=float)
        out = np.zeros(p.shape[:-1], dtype=bool)
        for o in self.obstacles:
            out |= o.contains(p, clearance)
        return out

    def describe(self) -> str:
        """One line: size, wings and obstacles."""
        st = self.stage
        obs = f", {len(self.obstacles)} obstacle(s): {', '.join(o.name for o in self.obstacles)}" if self.obstacles else ""
        return (f"{self.name + ': ' if self.name else ''}{st.width:g} m x {st.depth:g} m, {len(st.wings)} wing(s)"
                + (f" ({', '.join(w.name for w in st.wings)})" if st.wings else "") + obs)


# -- reading --------------------------------------------------------------------------------------------------


_HEADER = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.\-]+)\s*\]\]?\s*(?:#.*)?$")


def _line_of(text: str, table: str | None, index: int, key: str | None) -> int | None:
    """The 1-based line of ``key`` in the ``index``-th ``[table]``/``[[table]]`` (None: the top level); the
    table's header when the key is not written there (a missing field)."""
    current, seen, header = None, -1, None
    key_re = re.compile(rf"^\s*{re.escape(key)}\s*=") if key else None
    for n, line in enumerate(text.splitlines(), 1):
        m = _HEADER.match(line)
        if m:
            current = m.group(2)
            if current == table:
                seen += 1
                if seen == index:
                    header = n
            continue
        here = (table is None and current is None) or (current == table and seen == index)
        if here and key_re is not None and key_re.match(line):
            return n
    return header


class _Reader:
    """Field checks that name the file, line and field of what is wrong."""

    def __init__(self, text: str, name: str) -> None:
        self.text, self.name = text, name

    def fail(self, table: str | None, index: int, key: str | None, what: str) -> VenueError:
        line = _line_of(self.text, table, index, key)
        place = f"{self.name}:{line}" if line else self.name
        label = ".".join(p for p in ((f"{table}[{index}]" if table in ("wing", "obstacle") else table), key) if p)
        return VenueError(f"{place}: {label + ': ' if label else ''}{what}")

    def metres(self, d: dict, table: str, index: int, key: str, *, positive: bool = True,
               default: float | None = None) -> float:
        v = d.get(key, default)
        if v is None:
            raise self.fail(table, index, key, "missing (a number of metres)")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(table, index, key, f"expected a number of metres, got {_shown(v)}")
        if positive and not 0 < v <= MAX_METRES:
            raise self.fail(table, index, key, f"expected a positive number of metres up to {MAX_METRES:g}, got {v:g}")
        if not positive and abs(v) > MAX_METRES:
            raise self.fail(table, index, key, f"expected metres within +-{MAX_METRES:g}, got {v:g}")
        return float(v)

    def known(self, d: dict, table: str | None, index: int, allowed: tuple[str, ...]) -> None:
        for k in d:
            if k not in allowed:
                raise self.fail(table, index, k, f"unknown field {k!r}; expected {', '.join(allowed)}")

    def text_field(self, d: dict, table: str | None, index: int, key: str, default: str | None = None) -> str:
        v = d.get(key, default)
        if v is None:
            raise self.fail(table, index, key, "missing (a name)")
        if not isinstance(v, str) or not v.strip() or len(v) > 200:
            raise self.fail(table, index, key, f"expected a name (text, up to 200 characters), got {_shown(v)}")
        return v

    def table_list(self, doc: dict, key: str) -> list[dict]:
        v = doc.get(key, [])
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.fail(None, 0, key, f"expected [[{key}]] tables")
        return v


def _shown(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 40 else s[:37] + "..."


def venue_from_text(text: str, name: str = "venue.toml") -> Venue:
    """The venue in TOML ``text`` (see the module doc); :class:`VenueError` naming ``name``, line and field."""
    doc = parse_toml(text, name, VenueError)
    r = _Reader(text, name)
    r.known(doc, None, 0, _TOP)
    title = r.text_field(doc, None, 0, "name", "") if doc.get("name", "") != "" else ""
    st = doc.get("stage")
    if not isinstance(st, dict):
        raise r.fail(None, 0, "stage", "missing [stage] table (width and depth in metres)")
    r.known(st, "stage", 0, _STAGE)
    width = r.metres(st, "stage", 0, "width")
    depth = r.metres(st, "stage", 0, "depth")
    wings_doc = r.table_list(doc, "wing")
    wings: list[Wing] = []
    seen: set[str] = set()
    for i, w in enumerate(wings_doc):
        r.known(w, "wing", i, _WING)
        wname = r.text_field(w, "wing", i, "name")
        if wname in seen:
            raise r.fail("wing", i, "name", f"a second wing called {wname!r}")
        seen.add(wname)
        wings.append(Wing(wname, r.metres(w, "wing", i, "x", positive=False), r.metres(w, "wing", i, "y", positive=False),
                          r.metres(w, "wing", i, "width"), r.metres(w, "wing", i, "depth")))
    if not wings:
        per_side = st.get("wings_per_side", 3)
        if isinstance(per_side, bool) or not isinstance(per_side, int) or not 0 <= per_side <= 20:
            raise r.fail("stage", 0, "wings_per_side", f"expected a whole number 0..20, got {_shown(per_side)}")
        wing_width = r.metres(st, "stage", 0, "wing_width", default=1.5)
        wings = Stage.default(width, depth, per_side, wing_width).wings if per_side else []
    obstacles = []
    for i, o in enumerate(r.table_list(doc, "obstacle")):
        r.known(o, "obstacle", i, _OBSTACLE)
        oname = r.text_field(o, "obstacle", i, "name", f"obstacle {i + 1}")
        kind = o.get("kind", "rect")
        if kind not in OBSTACLE_KINDS:
            raise r.fail("obstacle", i, "kind", f"expected one of {', '.join(OBSTACLE_KINDS)}, got {_shown(kind)}")
        x, y = r.metres(o, "obstacle", i, "x", positive=False), r.metres(o, "obstacle", i, "y", positive=False)
        if kind == "circle":
            obstacles.append(Obstacle(oname, kind, x, y, radius=r.metres(o, "obstacle", i, "radius")))
        else:
            obstacles.append(Obstacle(oname, kind, x, y, r.metres(o, "obstacle", i, "width"),
                                      r.metres(o, "obstacle", i, "depth")))
    return Venue(Stage(width, depth, wings), tuple(obstacles), title)


def load_venue(path: str | Path) -> Venue:
    """Read a venue TOML file (:class:`VenueError` naming the file for anything wrong with it)."""
    return venue_from_text(read_text(path, MAX_VENUE_BYTES, VenueError, "a venue file"), str(path))


_SIZE = re.compile(r"^\s*(\d+(?:\.\d+)?)\s*[x×X*]\s*(\d+(?:\.\d+)?)\s*(?:m)?\s*$")


def venue_from_size(size: str, wings_per_side: int = 3, wing_width: float = 1.5) -> Venue:
    """A plain venue from ``"10x6"`` (width x depth, metres) with ``wings_per_side`` evenly spaced wings."""
    m = _SIZE.match(size or "")
    if not m:
        raise VenueError(f"--stage {size!r}: expected WIDTHxDEPTH in metres, e.g. 10x6 or 9.5x7")
    width, depth = float(m.group(1)), float(m.group(2))
    if not (0 < width <= MAX_METRES and 0 < depth <= MAX_METRES):
        raise VenueError(f"--stage {size!r}: width and depth must be positive metres up to {MAX_METRES:g}")
    if not 0 <= wings_per_side <= 20:
        raise VenueError(f"--wings {wings_per_side}: expected 0..20 wings a side")
    if not 0 < wing_width <= MAX_METRES:
        raise VenueError(f"--wing-width {wing_width:g}: expected a positive number of metres")
    return Venue(Stage.default(width, depth, wings_per_side, wing_width) if wings_per_side else Stage(width, depth, []))


__all__ = ["Obstacle", "Venue", "VenueError", "load_venue", "venue_from_size", "venue_from_text"]
