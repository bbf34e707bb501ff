"""The typed parts of a show document: steps, formations (with their shapes) and motion segments (with rules).

:class:`~rehearse.show.document.Show` holds these, built once by ``Show.from_json`` and written back by
``Show.to_json``; every consumer (the planner, the storyboard, the editor, synthesis) reads them as they
are, and edits make new ones with :func:`dataclasses.replace`.

Units: positions in metres on the stage floor (origin centre stage on the front edge, x to stage left,
y upstage), bearings and facing in degrees (0 = towards the audience, i.e. -y; 90 = stage left, +x),
speeds in m/s, time in 1-based measures of the song (a span ``first..last`` is inclusive).

JSON, as the schema ``show.schema.json`` has it::

    step        {"group": "left", "step": "salsa basic", "start_measure": 5, "measures": 4,
                 "constraints": {"foot": "L", "max_speed": 0.8}}
    formation   {"name": "wedge", "shape": {"kind": "v", "apex": [0, 2], "arm": 3, "opening_deg": 70},
                 "pattern": "even", "spacing": 1.0, "mirror": [[0, 0], [0, 8]], "facing": "audience"}
    segments    {"id": "in", "type": "fixed", "group": "all", "measures": [1, 4], "formation": "line"}
                {"type": "boundary", "group": "all", "measures": [5, 8], "to": "wedge",
                 "matching": "min_total" | "equal" | "bottleneck", "pins": {"d1": [0, 2]} | {"d1": 3},
                 "facing": "path" | "interpolate" | "audience" | 30 | {"towards": [0, 4]},
                 "exits": ["d8"], "wing": "nearest" | "SL1"}
                {"type": "boundary", ..., "to": [{"group": "left", "formation": "f1"}, ...]}
                {"type": "sketch", "group": "all", "measures": [9, 12], "path": [[0, 4], [3, 5]],
                 "spline": true, "orient": "translate" | "rotate", "facing": "keep" | "path" | ...}
                {"type": "procedural", "group": "all", "measures": [13, 16], "seed": 1, "max_speed": 1.5,
                 "rules": [{"kind": "attract", "point": [0, 4], "strength": 1.0, "falloff": 2.0}]}

Every segment may carry ``speed_limit`` (m/s) for the feasibility check.

Round trip: numbers keep the type they were read with (``1`` stays ``1``, ``1.0`` stays ``1.0``), and
each object remembers the keys it was read with, in their order (``json_keys``, not compared; the
{group, formation} parts of a boundary's ``to`` are written in that order), so
``to_json`` writes back exactly what was read; a field not read is written when it differs from what
its absence means.  Objects made in Python (``json_keys`` empty) write their required fields and
every field that is not the default.  Parse errors are :class:`ShowError` naming the JSON path
(``$.segments[2].to: ...``) and the segment with its measures.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import RehearseError

Point = tuple[float, float]
# A facing: a named rule ("audience", "centre", "along", "path", "keep", "interpolate"), a bearing in
# degrees, or {"towards": [x, y]} (metres).
Facing = str | float | dict

SHAPES = ("points", "line", "polyline", "polygon", "circle", "arc", "v", "block")
PATTERNS = ("even", "grid", "diagonal", "poisson")
AREA_SHAPES = ("polygon", "circle", "block")
SEGMENT_TYPES = ("fixed", "boundary", "sketch", "procedural")
_DEFAULT_FACING = {"boundary": "path", "sketch": "keep"}  # a segment type's facing when none is given
_SEGMENT_COMMON = ("id", "name", "description", "type", "group", "measures", "speed_limit")
_SEGMENT_FIELDS = {  # the JSON fields each type of segment reads
    "fixed": _SEGMENT_COMMON + ("formation",),
    "boundary": _SEGMENT_COMMON + ("to", "matching", "pins", "facing", "exits", "wing"),
    "sketch": _SEGMENT_COMMON + ("path", "spline", "orient", "facing"),
    "procedural": _SEGMENT_COMMON + ("rules", "seed", "max_speed"),
}
MATCHING = ("min_total", "equal", "bottleneck")  # how a boundary segment gives dancers their marks
FORCES = ("attract", "repel", "spread", "separation", "cohesion", "alignment", "wander", "seek", "flee")
RULE_KINDS = FORCES + ("cross_over",)


class ModelError(RehearseError, ValueError):
    """A part of the show that does not parse; the message starts with its JSON path."""


def _keys() -> Any:
    return field(default=(), compare=False, repr=False)


def _emit(full: dict[str, Any], absent: dict[str, Any], keys: tuple[str, ...]) -> dict[str, Any]:
    """``full`` (every field, canonical order) as written: the keys read, in their order, then every other
    field that is required (not in ``absent``) or differs from what its absence means."""
    names = [k for k in keys if k in full]
    names += [k for k in full if k not in keys and (k not in absent or full[k] != absent[k])]
    return {k: full[k] for k in names}


def _err(path: str, msg: str) -> ModelError:
    return ModelError(f"{path}: {msg}")


def _number(v: Any, path: str, positive: bool = False) -> float:
    """A JSON number as read (an int stays an int, so it is written back the same)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(path, f"expected a number, got {v!r}")
    if positive and not v > 0:
        raise _err(path, f"must be positive, got {v}")
    return v


def _point(v: Any, path: str) -> Point:
    if not (isinstance(v, (list, tuple)) and len(v) == 2):
        raise _err(path, f"expected a point [x, y] in metres, got {v!r}")
    return (_number(v[0], f"{path}[0]"), _number(v[1], f"{path}[1]"))


def _points(v: Any, path: str, least: int = 1) -> tuple[Point, ...]:
    if not isinstance(v, (list, tuple)) or len(v) < least:
        raise _err(path, f"expected a list of at least {least} points [x, y]")
    return tuple(_point(p, f"{path}[{i}]") for i, p in enumerate(v))


def _facing(v: Any, path: str, allowed: tuple[str, ...]) -> Facing:
    if isinstance(v, str) and v in allowed:
        return v
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return v
    if isinstance(v, dict) and set(v) == {"towards"}:
        return {"towards": list(_point(v["towards"], f"{path}.towards"))}
    raise _err(path, f"facing {v!r}; expected one of {', '.join(allowed)}, a bearing in degrees or "
                     "{'towards': [x, y]}")


def _facing_json(v: Facing | None) -> Any:
    return {"towards": list(v["towards"])} if isinstance(v, dict) else v


def _pts_json(points: tuple[Point, ...]) -> list[list[float]]:
    return [list(p) for p in points]


# -- bearings and shapes ----------------------------------------------------------------------


def bearing_to_vector(deg: np.ndarray | float) -> np.ndarray:
    """Unit floor vector(s) (..., 2) of bearing(s) in degrees (0 = audience, 90 = stage left)."""
    r = np.radians(np.asarray(deg, dtype=float))
    return np.stack([np.sin(r), -np.cos(r)], axis=-1)


def rotation(deg: float) -> np.ndarray:
    """Counter-clockwise (seen from above) rotation matrix: the same sense as bearings."""
    r = np.radians(deg)
    return np.array([[np.cos(r), -np.sin(r)], [np.sin(r), np.cos(r)]])


def resample(v: np.ndarray, closed: bool, count: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` points evenly spaced by arc length along a polyline (metres), and their unit tangents."""
    if closed:
        v = np.vstack([v, v[:1]])
    seg = np.diff(v, axis=0)
    length = np.hypot(seg[:, 0], seg[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(length)])
    total = cum[-1]
    if total <= 0:
        return np.repeat(v[:1], count, axis=0), np.tile([[0.0, -1.0]], (count, 1))
    s = np.linspace(0.0, total, count, endpoint=not closed) if count > 1 else np.array([total / 2])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = (s - cum[i]) / np.where(length[i] > 0, length[i], 1.0)
    pts = v[i] + seg[i] * t[:, None]
    tan = seg[i] / np.where(length[i] > 0, length[i], 1.0)[:, None]
    return pts, tan


@dataclass(frozen=True)
class Shape:
    """A sketched shape; every kind is reduced to a polyline (open) or polygon (closed).

    Parameters by kind (metres, bearings in degrees):
    ``points``/``polyline``/``polygon``: ``points``; ``line``: ``points`` = [from, to];
    ``circle``: ``centre``, ``radius``; ``arc``: ``centre``, ``radius``, ``start_deg``,
    ``end_deg`` (bearings from the centre, swept counter-clockwise from start to end);
    ``v``: ``points`` = [apex], ``arm`` (length of each arm), ``opening_deg``, ``pointing_deg`` (where
    the apex points, 0 = at the audience); ``block``: ``centre``, ``width``, ``depth``,
    ``rotation_deg``.
    """

    kind: str
    points: tuple[Point, ...] = ()
    centre: Point = (0.0, 4.0)
    radius: float = 2.0
    start_deg: float = -90.0
    end_deg: float = 90.0
    arm: float = 3.0
    opening_deg: float = 60.0
    pointing_deg: float = 0.0
    width: float = 4.0
    depth: float = 2.0
    rotation_deg: float = 0.0
    json_keys: tuple[str, ...] = _keys()

    @property
    def closed(self) -> bool:
        """Whether the shape encloses an area (polygon, circle, block)."""
        return self.kind in AREA_SHAPES

    def vertices(self) -> np.ndarray:
        """The outline as vertices (k, 2) in metres; closed shapes do not repeat the first vertex."""
        c = np.asarray(self.centre, dtype=float)
        if self.kind in ("points", "line", "polyline", "polygon"):
            return np.asarray(self.points, dtype=float).reshape(-1, 2)
        if self.kind == "circle":
            b = np.linspace(0.0, 360.0, 360, endpoint=False)
            return c + self.radius * bearing_to_vector(b)
        if self.kind == "arc":
            sweep = (self.end_deg - self.start_deg) % 360.0 or 360.0
            b = self.start_deg + np.linspace(0.0, sweep, max(8, int(sweep)) + 1)
            return c + self.radius * bearing_to_vector(b)
        if self.kind == "v":
            apex = np.asarray(self.points[0] if self.points else self.centre, dtype=float)
            back = self.pointing_deg + 180.0
            a = apex + self.arm * bearing_to_vector(back - self.opening_deg / 2)
            b = apex + self.arm * bearing_to_vector(back + self.opening_deg / 2)
            return np.stack([a, apex, b])
        if self.kind == "block":
            hw, hd = self.width / 2, self.depth / 2
            corners = np.array([[-hw, -hd], [hw, -hd], [hw, hd], [-hw, hd]])
            return c + corners @ rotation(self.rotation_deg).T
        raise ModelError(f"unknown shape {self.kind!r}; expected one of {', '.join(SHAPES)}")

    def centroid(self) -> np.ndarray:
        """The shape's centre (area centroid for closed shapes, vertex mean otherwise), metres."""
        v = self.vertices()
        if self.kind == "circle":
            return np.asarray(self.centre, dtype=float)
        if self.closed and len(v) >= 3:
            x, y = v[:, 0], v[:, 1]
            xs, ys = np.roll(x, -1), np.roll(y, -1)
            cross = x * ys - xs * y
            a = cross.sum() / 2
            if abs(a) > 1e-12:
                return np.array([((x + xs) * cross).sum() / (6 * a), ((y + ys) * cross).sum() / (6 * a)])
        if self.kind == "v":
            return v.mean(axis=0)
        return resample(v, False, 200)[0].mean(axis=0) if len(v) > 1 else v.mean(axis=0)

    def area(self) -> float:
        """Area in square metres of a closed shape (0 for open ones)."""
        if not self.closed:
            return 0.0
        v = self.vertices()
        x, y = v[:, 0], v[:, 1]
        return float(abs((x * np.roll(y, -1) - np.roll(x, -1) * y).sum()) / 2)

    def contains(self, pts: np.ndarray) -> np.ndarray:
        """Whether points (k, 2) lie inside a closed shape (even-odd rule, vectorised)."""
        v = self.vertices()
        pts = np.asarray(pts, dtype=float).reshape(-1, 2)
        x, y = pts[:, 0:1], pts[:, 1:2]
        x1, y1 = v[:, 0][None], v[:, 1][None]
        x2, y2 = np.roll(v[:, 0], -1)[None], np.roll(v[:, 1], -1)[None]
        crosses = (y1 > y) != (y2 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xint = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
        return (crosses & (x < xint)).sum(axis=1) % 2 == 1

    # -- JSON ---------------------------------------------------------------------------------

    @classmethod
    def from_json(cls, sh: Any, path: str = "$.formations[0].shape") -> Shape:
        """A shape from its JSON object (``{"kind": "circle", "centre": [0, 4], "radius": 2}``)."""
        if not isinstance(sh, dict):
            raise _err(path, "expected an object with a 'kind'")
        kind = sh.get("kind")
        if kind not in SHAPES:
            raise _err(f"{path}.kind", f"unknown shape {kind!r}; expected one of {', '.join(SHAPES)}")
        kw: dict[str, Any] = {}
        if kind in ("points", "polyline", "polygon"):
            kw["points"] = _points(sh.get("points"), f"{path}.points", {"points": 1, "polyline": 2, "polygon": 3}[kind])
        elif kind == "line":
            kw["points"] = (_point(sh.get("from"), f"{path}.from"), _point(sh.get("to"), f"{path}.to"))
        elif kind == "v":
            kw["points"] = (_point(sh.get("apex"), f"{path}.apex"),)
        if "centre" in sh:
            kw["centre"] = _point(sh["centre"], f"{path}.centre")
        for key in ("radius", "arm", "width", "depth"):
            if key in sh:
                kw[key] = _number(sh[key], f"{path}.{key}", positive=True)
        for key in ("start_deg", "end_deg", "opening_deg", "pointing_deg", "rotation_deg"):
            if key in sh:
                kw[key] = _number(sh[key], f"{path}.{key}")
        if kind in ("circle", "arc", "block") and "centre" not in sh:
            raise _err(f"{path}.centre", f"a {kind} needs a centre [x, y]")
        return cls(kind, **kw, json_keys=tuple(sh))

    def to_json(self) -> dict[str, Any]:
        """The JSON object (the inverse of :meth:`from_json`; the keys it was read with, in their order)."""
        d = Shape(self.kind)
        full: dict[str, Any] = {"kind": self.kind}
        absent: dict[str, Any] = {}
        if self.kind in ("points", "polyline", "polygon"):
            full["points"] = _pts_json(self.points)
        elif self.kind == "line":
            full["from"], full["to"] = list(self.points[0]), list(self.points[1])
        elif self.kind == "v":
            full["apex"] = list(self.points[0])
        full["centre"], absent["centre"] = list(self.centre), list(d.centre)
        if self.kind in ("circle", "arc", "block"):
            del absent["centre"]  # required for these
        for key in ("radius", "arm", "width", "depth", "start_deg", "end_deg", "opening_deg", "pointing_deg",
                    "rotation_deg"):
            full[key], absent[key] = getattr(self, key), getattr(d, key)
        return _emit(full, absent, self.json_keys)


@dataclass(frozen=True)
class Formation:
    """A named, reusable formation (see :mod:`rehearse.stage.formations` for the vocabulary).

    ``spacing`` metres between neighbours or ``density`` dancers per square metre; ``mirror`` a line
    [[x, y], [x, y]] in metres; ``facing`` "audience" | "centre" | "along" | bearing in degrees |
    ``{"towards": [x, y]}``; ``facings`` explicit per-mark bearings (degrees) for ``points``.
    """

    name: str
    shape: Shape
    pattern: str = "even"
    spacing: float | None = None
    density: float | None = None
    mirror: tuple[Point, Point] | None = None
    facing: Facing = "audience"
    seed: int = 0
    facings: tuple[float, ...] = ()
    description: str = ""
    json_keys: tuple[str, ...] = _keys()

    @classmethod
    def from_json(cls, d: Any, path: str = "$.formations[0]") -> Formation:
        """A formation from its JSON object; :class:`ModelError` names the JSON path."""
        if not isinstance(d, dict):
            raise _err(path, "expected an object")
        name = d.get("name")
        if not isinstance(name, str) or not name:
            raise _err(f"{path}.name", "every formation needs a name")
        shape = Shape.from_json(d.get("shape"), f"{path}.shape")
        pattern = d.get("pattern", "even")
        if pattern not in PATTERNS:
            raise _err(f"{path}.pattern", f"unknown pattern {pattern!r}; expected one of {', '.join(PATTERNS)}")
        mirror = None
        if d.get("mirror") is not None:
            a, b = _points(d["mirror"], f"{path}.mirror", 2)[:2]
            if a == b:
                raise _err(f"{path}.mirror", "the two points of a mirror line must differ")
            mirror = (a, b)
        facings: tuple[float, ...] = ()
        if "facings" in d:
            if shape.kind != "points":
                raise _err(f"{path}.facings", "per-mark facings are for explicit points")
            facings = tuple(_number(x, f"{path}.facings[{i}]") for i, x in enumerate(d["facings"]))
        seed = d.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise _err(f"{path}.seed", f"expected an integer, got {seed!r}")
        return cls(
            name=name,
            shape=shape,
            pattern=pattern,
            spacing=_number(d["spacing"], f"{path}.spacing", True) if d.get("spacing") is not None else None,
            density=_number(d["density"], f"{path}.density", True) if d.get("density") is not None else None,
            mirror=mirror,
            facing=_facing(d.get("facing", "audience"), f"{path}.facing", ("audience", "centre", "along")),
            seed=seed,
            facings=facings,
            description=str(d.get("description", "")),
            json_keys=tuple(d),
        )

    def to_json(self) -> dict[str, Any]:
        """The JSON object (the inverse of :meth:`from_json`)."""
        full = {"name": self.name, "description": self.description, "shape": self.shape.to_json(),
                "pattern": self.pattern, "facing": _facing_json(self.facing), "spacing": self.spacing,
                "density": self.density, "mirror": None if self.mirror is None else _pts_json(self.mirror),
                "seed": self.seed, "facings": list(self.facings)}
        absent: dict[str, Any] = {"description": "", "pattern": "even", "facing": "audience", "spacing": None,
                                  "density": None, "mirror": None, "seed": 0, "facings": []}
        return _emit(full, absent, self.json_keys)


# -- motion segments -------------------------------------------------------------------------


@dataclass(frozen=True)
class Rule:
    """One procedural rule: ``kind`` and its parameters (see :mod:`rehearse.stage.rules`; metres, m/s^2).

    ``extra`` holds kind-specific parameters (``cross_over``: ``bulge``, metres).
    """

    kind: str
    point: Point = (0.0, 4.0)
    strength: float = 1.0
    falloff: float = 2.0
    radius: float = 1.5
    axis: tuple[Point, Point] | None = None
    extra: dict = field(default_factory=dict)
    json_keys: tuple[str, ...] = _keys()

    @classmethod
    def from_json(cls, d: Any, path: str = "$.segments[0].rules[0]") -> Rule:
        """A rule from its JSON object."""
        if not isinstance(d, dict) or d.get("kind") not in RULE_KINDS:
            kind = d.get("kind") if isinstance(d, dict) else d
            raise _err(f"{path}.kind", f"unknown rule {kind!r}; expected one of {', '.join(RULE_KINDS)}")
        kw: dict[str, Any] = {"kind": d["kind"]}
        if "point" in d:
            kw["point"] = _point(d["point"], f"{path}.point")
        for key in ("strength", "falloff", "radius"):
            if key in d:
                kw[key] = _number(d[key], f"{path}.{key}", positive=key != "strength")
        if d.get("axis") is not None:
            kw["axis"] = _points(d["axis"], f"{path}.axis", 2)[:2]
        if d.get("bulge") is not None:  # cross_over: how far (m) each path bows to its right mid-way
            kw["extra"] = {"bulge": _number(d["bulge"], f"{path}.bulge")}
        return cls(**kw, json_keys=tuple(d))

    def to_json(self) -> dict[str, Any]:
        """The JSON object (the inverse of :meth:`from_json`)."""
        full = {"kind": self.kind, "point": list(self.point), "strength": self.strength, "falloff": self.falloff,
                "radius": self.radius, "axis": None if self.axis is None else _pts_json(self.axis),
                "bulge": self.extra.get("bulge")}
        absent = {"point": [0.0, 4.0], "strength": 1.0, "falloff": 2.0, "radius": 1.5, "axis": None, "bulge": None}
        return _emit(full, absent, self.json_keys)


@dataclass(frozen=True)
class Segment:
    """One motion segment on the group-motion timeline (see the module docstring for the fields).

    ``first``..``last``: the measures it spans (1-based, inclusive); ``to``: (group or None for the
    whole group, formation) parts; ``pins``: dancer -> mark number (1-based) or [x, y] metres; speeds
    in m/s; ``extra``: fields the document gives that this type does not read (a fixed segment's
    ``matching``), kept as they are; ``index``: its place in ``show.segments``, for messages (not compared).
    """

    id: str
    type: str
    group: str
    first: int
    last: int
    formation: str | None = None
    to: tuple[tuple[str | None, str], ...] = ()
    matching: str = "min_total"
    pins: dict[str, Any] = field(default_factory=dict)
    facing: Facing | None = None
    exits: tuple[str, ...] = ()
    wing: str = "nearest"
    path: tuple[Point, ...] = ()
    spline: bool = False
    orient: str = "translate"
    rules: tuple[Rule, ...] = ()
    seed: int = 0
    max_speed: float = 1.5
    speed_limit: float | None = None
    name: str = ""
    description: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    index: int = field(default=0, compare=False)
    json_keys: tuple[str, ...] = _keys()

    def __post_init__(self) -> None:
        if self.facing is None and self.type in _DEFAULT_FACING:  # what a file that leaves it out means
            object.__setattr__(self, "facing", _DEFAULT_FACING[self.type])

    @property
    def label(self) -> str:
        """How messages name it: ``segment 'in' (segments[0], measures 1-4)``."""
        span = f"measure {self.first}" if self.first == self.last else f"measures {self.first}-{self.last}"
        return f"segment {self.id!r} (segments[{self.index}], {span})"

    @property
    def measures(self) -> tuple[int, int]:
        """(first, last), 1-based and inclusive."""
        return (self.first, self.last)

    @classmethod
    def from_json(cls, d: Any, index: int = 0, path: str | None = None) -> Segment:
        """A segment from ``show.segments[index]``; errors name the JSON path and the segment's measures."""
        path = path or f"$.segments[{index}]"
        where_path = path.removeprefix("$.")
        if not isinstance(d, dict):
            raise _err(path, "expected an object")
        sid = str(d.get("id", d.get("name", f"#{index + 1}")))
        ms = d.get("measures")
        if not (isinstance(ms, (list, tuple)) and len(ms) == 2
                and all(isinstance(m, int) and not isinstance(m, bool) for m in ms)):
            raise _err(f"{path}.measures", f"segment {sid!r}: expected [first, last] measure numbers, got {ms!r}")
        first, last = ms
        if first < 1 or last < first:
            raise _err(f"{path}.measures", f"segment {sid!r}: measures {first}-{last} are not a span (1-based, "
                                            "first <= last)")
        where = f"{where_path} segment {sid!r} (measures {first}-{last})"
        typ = d.get("type")
        if typ not in SEGMENT_TYPES:
            raise _err(f"{path}.type", f"segment {sid!r}: unknown type {typ!r}; expected one of "
                                        f"{', '.join(SEGMENT_TYPES)}")
        group = d.get("group")
        if not isinstance(group, str) or not group:
            raise _err(f"{path}.group", f"segment {sid!r}: needs a group (or dancer) id")
        kw: dict[str, Any] = dict(index=index, id=sid, type=typ, group=group, first=first, last=last,
                                  name=str(d.get("name", "")), description=str(d.get("description", "")))
        if d.get("speed_limit") is not None:
            kw["speed_limit"] = _number(d["speed_limit"], f"{path}.speed_limit", True)
        kw.update(_SEGMENT_READERS[typ](d, path, where))
        kw["extra"] = {k: copy.deepcopy(v) for k, v in d.items() if k not in _SEGMENT_FIELDS[typ]}
        return cls(**kw, json_keys=tuple(d))

    def to_json(self) -> dict[str, Any]:
        """The JSON object (the inverse of :meth:`from_json`)."""
        full: dict[str, Any] = {"id": self.id, "name": self.name, "description": self.description, "type": self.type,
                                "group": self.group, "measures": [self.first, self.last],
                                "speed_limit": self.speed_limit}
        absent: dict[str, Any] = {"id": self.name or f"#{self.index + 1}", "name": "", "description": "",
                                  "speed_limit": None}
        if self.type == "fixed":
            full["formation"] = self.formation
        elif self.type == "boundary":
            whole = len(self.to) == 1 and self.to[0][0] is None
            full["to"] = self.to[0][1] if whole else [{"group": g, "formation": f} for g, f in self.to]
            full.update(matching=self.matching, pins={k: list(v) if isinstance(v, tuple) else v
                                                      for k, v in self.pins.items()},
                        facing=_facing_json(self.facing),
                        exits=list(self.exits), wing=self.wing)
            absent.update(matching="min_total", pins={}, facing="path", exits=[], wing="nearest")
        elif self.type == "sketch":
            full.update(path=_pts_json(self.path), spline=self.spline, orient=self.orient,
                        facing=_facing_json(self.facing))
            absent.update(spline=False, orient="translate", facing="keep")
        else:
            full.update(rules=[r.to_json() for r in self.rules], seed=self.seed, max_speed=self.max_speed)
            absent.update(seed=0, max_speed=1.5)
        full.update(copy.deepcopy(self.extra))
        return _emit(full, absent, self.json_keys)


def _fixed(d: dict, path: str, where: str) -> dict[str, Any]:
    """The fields of a ``fixed`` segment: the formation it stands in."""
    if not isinstance(d.get("formation"), str):
        raise _err(f"{path}.formation", f"{where}: a fixed segment names a formation")
    return {"formation": d["formation"]}


def _sketch(d: dict, path: str, where: str) -> dict[str, Any]:
    """The fields of a ``sketch`` segment: the path (metres), spline, orient and facing."""
    kw: dict[str, Any] = {"path": _points(d.get("path"), f"{path}.path", 1)}
    spline = d.get("spline", False)
    if not isinstance(spline, bool):
        raise _err(f"{path}.spline", f"{where}: expected true or false, got {spline!r}")
    kw["spline"] = spline
    orient = d.get("orient", "translate")
    if orient not in ("translate", "rotate"):
        raise _err(f"{path}.orient", f"{where}: orient {orient!r}; expected 'translate' or 'rotate'")
    kw["orient"] = orient
    kw["facing"] = _facing(d.get("facing", "keep"), f"{path}.facing", ("keep", "path", "audience"))
    return kw


def _procedural(d: dict, path: str, where: str) -> dict[str, Any]:
    """The fields of a ``procedural`` segment: its rules, seed and top speed (m/s)."""
    rules = d.get("rules")
    if not isinstance(rules, list) or not rules:
        raise _err(f"{path}.rules", f"{where}: a procedural segment needs a list of rules")
    kw: dict[str, Any] = {"rules": tuple(Rule.from_json(r, f"{path}.rules[{i}]") for i, r in enumerate(rules))}
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise _err(f"{path}.seed", f"{where}: expected an integer seed, got {seed!r}")
    kw["seed"] = seed
    if "max_speed" in d:
        kw["max_speed"] = _number(d["max_speed"], f"{path}.max_speed", True)
    return kw


def _boundary(d: dict, path: str, where: str) -> dict[str, Any]:
    """The fields of a ``boundary`` segment: target formations, matching, pins, facing, exits and wing."""
    kw: dict[str, Any] = {}
    to = d.get("to")
    if isinstance(to, str):
        kw["to"] = ((None, to),)
    elif isinstance(to, list) and to and all(isinstance(p, dict) for p in to):
        parts = []
        for i, p in enumerate(to):
            if not isinstance(p.get("group"), str) or not isinstance(p.get("formation"), str):
                raise _err(f"{path}.to[{i}]", f"{where}: each part needs a group and a formation")
            parts.append((p["group"], p["formation"]))
        kw["to"] = tuple(parts)
    else:
        raise _err(f"{path}.to", f"{where}: expected a formation name or a list of {{group, formation}} "
                                  "sub-formations")
    matching = d.get("matching", "min_total")
    if matching not in MATCHING:
        raise _err(f"{path}.matching", f"{where}: unknown matching {matching!r}; expected one of "
                                        f"{', '.join(MATCHING)}")
    kw["matching"] = matching
    pins = d.get("pins", {})
    if not isinstance(pins, dict):
        raise _err(f"{path}.pins", f"{where}: expected an object dancer -> [x, y] or mark number")
    kw["pins"] = {k: v if isinstance(v, int) and not isinstance(v, bool) else _point(v, f"{path}.pins.{k}")
                  for k, v in pins.items()}
    kw["facing"] = _facing(d.get("facing", "path"), f"{path}.facing", ("path", "interpolate", "audience"))
    exits = d.get("exits", [])
    if not (isinstance(exits, list) and all(isinstance(e, str) for e in exits)):
        raise _err(f"{path}.exits", f"{where}: expected a list of dancer or group ids")
    kw["exits"] = tuple(exits)
    wing = d.get("wing", "nearest")
    if not isinstance(wing, str):
        raise _err(f"{path}.wing", f"{where}: expected a wing name or 'nearest', got {wing!r}")
    kw["wing"] = wing
    return kw


_SEGMENT_READERS: dict[str, Callable[[dict, str, str], dict[str, Any]]] = {
    "fixed": _fixed, "boundary": _boundary, "sketch": _sketch, "procedural": _procedural,
}


# -- the step timeline -------------------------------------------------------------------------


@dataclass(frozen=True)
class StepEntry:
    """A step on the timeline: ``group`` (a group or dancer id) dances ``step`` for ``measures`` measures from
    ``start_measure`` (1-based).  ``constraints`` as synthesis and the planner read them (``foot`` "L"/"R",
    ``style``, ``upper``, ``start``/``end`` poses; ``max_speed`` m/s lowers the plan's speed limit there);
    ``extra``: any other fields the document holds, kept as they are."""

    group: str
    step: str
    start_measure: int
    measures: int
    constraints: dict[str, Any] = field(default_factory=dict)
    extra: dict[str, Any] = field(default_factory=dict)
    json_keys: tuple[str, ...] = _keys()

    @property
    def last_measure(self) -> int:
        """The last measure it dances (inclusive)."""
        return self.start_measure + self.measures - 1

    @classmethod
    def from_json(cls, d: Any, path: str = "$.steps[0]") -> StepEntry:
        """A step entry from its JSON object (the schema has checked the types)."""
        if not isinstance(d, dict):
            raise _err(path, "expected an object")
        for key in ("start_measure", "measures"):
            v = d.get(key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise _err(f"{path}.{key}", f"expected a measure count from 1, got {v!r}")
        for key in ("group", "step"):
            if not isinstance(d.get(key), str) or not d[key]:
                raise _err(f"{path}.{key}", f"expected a non-empty string, got {d.get(key)!r}")
        constraints = d.get("constraints", {})
        if not isinstance(constraints, dict):
            raise _err(f"{path}.constraints", f"expected an object, got {constraints!r}")
        known = ("group", "step", "start_measure", "measures", "constraints")
        return cls(d["group"], d["step"], d["start_measure"], d["measures"], copy.deepcopy(constraints),
                   {k: copy.deepcopy(v) for k, v in d.items() if k not in known}, tuple(d))

    def to_json(self) -> dict[str, Any]:
        """The JSON object (the inverse of :meth:`from_json`)."""
        full = {"group": self.group, "step": self.step, "start_measure": self.start_measure,
                "measures": self.measures, "constraints": copy.deepcopy(self.constraints),
                **copy.deepcopy(self.extra)}
        return _emit(full, {"constraints": {}, **{k: None for k in self.extra}}, self.json_keys)


# -- whole sections ----------------------------------------------------------------------------


def formations_from_json(items: Any, path: str = "$.formations") -> list[Formation]:
    """The show's formations in document order; a repeated name is an error."""
    out: list[Formation] = []
    seen: set[str] = set()
    for i, d in enumerate(items or []):
        f = Formation.from_json(d, f"{path}[{i}]")
        if f.name in seen:
            raise _err(f"{path}[{i}].name", f"formation {f.name!r} is defined twice")
        seen.add(f.name)
        out.append(f)
    return out


def segments_from_json(items: Any, path: str = "$.segments") -> list[Segment]:
    """The show's motion segments in document order."""
    return [Segment.from_json(d, i, f"{path}[{i}]") for i, d in enumerate(items or [])]


def steps_from_json(items: Any, path: str = "$.steps") -> list[StepEntry]:
    """The show's step timeline in document order."""
    return [StepEntry.from_json(d, f"{path}[{i}]") for i, d in enumerate(items or [])]
