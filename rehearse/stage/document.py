"""Formations and motion segments as they live in the show's JSON, to dataclasses and back.

Formation (``show.formations[i]``)::

    {"name": "wedge", "shape": {"kind": "v", "apex": [0, 2], "arm": 3, "opening_deg": 70},
     "pattern": "even", "spacing": 1.0, "mirror": [[0, 0], [0, 8]], "facing": "audience"}

Segment (``show.segments[i]``), ``measures`` = [first, last] inclusive::

    {"id": "in", "type": "fixed", "group": "all", "measures": [1, 4], "formation": "line"}
    {"type": "boundary", "group": "all", "measures": [5, 8], "to": "wedge",
     "matching": "min_total" | "equal" | "bottleneck", "pins": {"d1": [0, 2]},
     "facing": "path" | "interpolate" | "audience" | 30 | {"towards": [0, 4]},
     "exits": ["d8"], "wing": "nearest" | "SL1"}
    {"type": "boundary", ..., "to": [{"group": "left", "formation": "f1"}, {"group": "right", "formation": "f2"}]}
    {"type": "sketch", "group": "all", "measures": [9, 12], "path": [[0, 4], [3, 5]],
     "spline": true, "orient": "translate" | "rotate", "facing": "keep" | "path" | ...}
    {"type": "procedural", "group": "all", "measures": [13, 16], "seed": 1, "max_speed": 1.5,
     "rules": [{"kind": "attract", "point": [0, 4], "strength": 1.0, "falloff": 2.0}]}

Every segment may carry ``speed_limit`` (m/s) for the feasibility check.  Errors
name the JSON path (``segments[2].to``) and the segment with its measures.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .errors import StageError
from .formations import PATTERNS, SHAPES, Formation, Shape
from .matching import MODES
from .rules import KINDS, Rule

SEGMENT_TYPES = ("fixed", "boundary", "sketch", "procedural")


@dataclass(frozen=True)
class Segment:
    """One motion segment on the group-motion timeline (see the module docstring for the fields)."""

    index: int
    id: str
    type: str
    group: str
    first: int
    last: int
    formation: str | None = None
    to: tuple[tuple[str | None, str], ...] = ()
    matching: str = "min_total"
    pins: dict[str, Any] = field(default_factory=dict)
    facing: Any = None
    exits: tuple[str, ...] = ()
    wing: str = "nearest"
    path: tuple[tuple[float, float], ...] = ()
    spline: bool = False
    orient: str = "translate"
    rules: tuple[Rule, ...] = ()
    seed: int = 0
    max_speed: float = 1.5
    speed_limit: float | None = None

    @property
    def label(self) -> str:
        """How messages name it: ``segment 'in' (segments[0], measures 1-4)``."""
        span = f"measure {self.first}" if self.first == self.last else f"measures {self.first}-{self.last}"
        return f"segment {self.id!r} (segments[{self.index}], {span})"


def _err(path: str, msg: str) -> StageError:
    return StageError(f"{path}: {msg}")


def _number(v: Any, path: str, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _err(path, f"expected a number, got {v!r}")
    if positive and not v > 0:
        raise _err(path, f"must be positive, got {v}")
    return float(v)


def _point(v: Any, path: str) -> tuple[float, float]:
    if not (isinstance(v, (list, tuple)) and len(v) == 2):
        raise _err(path, f"expected a point [x, y] in metres, got {v!r}")
    return (_number(v[0], f"{path}[0]"), _number(v[1], f"{path}[1]"))


def _points(v: Any, path: str, least: int = 1) -> tuple[tuple[float, float], ...]:
    if not isinstance(v, (list, tuple)) or len(v) < least:
        raise _err(path, f"expected a list of at least {least} points [x, y]")
    return tuple(_point(p, f"{path}[{i}]") for i, p in enumerate(v))


def _facing(v: Any, path: str, allowed: tuple[str, ...]) -> Any:
    if v is None or (isinstance(v, str) and v in allowed):
        return v
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    if isinstance(v, dict) and set(v) == {"towards"}:
        return {"towards": list(_point(v["towards"], f"{path}.towards"))}
    raise _err(path, f"facing {v!r}; expected one of {', '.join(allowed)}, a bearing in degrees or "
                     "{'towards': [x, y]}")


def formation_from_json(d: Any, path: str = "formations[0]") -> Formation:
    """A :class:`Formation` from its JSON object; errors name the JSON path."""
    if not isinstance(d, dict):
        raise _err(path, "expected an object")
    name = d.get("name")
    if not isinstance(name, str) or not name:
        raise _err(f"{path}.name", "every formation needs a name")
    sh = d.get("shape")
    if not isinstance(sh, dict):
        raise _err(f"{path}.shape", "expected an object with a 'kind'")
    kind = sh.get("kind")
    sp = f"{path}.shape"
    if kind not in SHAPES:
        raise _err(f"{sp}.kind", f"unknown shape {kind!r}; expected one of {', '.join(SHAPES)}")
    kw: dict[str, Any] = {}
    if kind in ("points", "polyline", "polygon"):
        kw["points"] = _points(sh.get("points"), f"{sp}.points", {"points": 1, "polyline": 2, "polygon": 3}[kind])
    elif kind == "line":
        kw["points"] = (_point(sh.get("from"), f"{sp}.from"), _point(sh.get("to"), f"{sp}.to"))
    elif kind == "v":
        kw["points"] = (_point(sh.get("apex"), f"{sp}.apex"),)
    for key in ("centre",):
        if key in sh:
            kw[key] = _point(sh[key], f"{sp}.{key}")
    for key in ("radius", "arm", "width", "depth"):
        if key in sh:
            kw[key] = _number(sh[key], f"{sp}.{key}", positive=True)
    for key in ("start_deg", "end_deg", "opening_deg", "pointing_deg", "rotation_deg"):
        if key in sh:
            kw[key] = _number(sh[key], f"{sp}.{key}")
    if kind in ("circle", "arc", "block") and "centre" not in sh:
        raise _err(f"{sp}.centre", f"a {kind} needs a centre [x, y]")
    pattern = d.get("pattern", "even")
    if pattern not in PATTERNS:
        raise _err(f"{path}.pattern", f"unknown pattern {pattern!r}; expected one of {', '.join(PATTERNS)}")
    mirror = None
    if d.get("mirror") is not None:
        a, b = _points(d["mirror"], f"{path}.mirror", 2)[:2]
        if a == b:
            raise _err(f"{path}.mirror", "the two points of a mirror line must differ")
        mirror = (a, b)
    facings = ()
    if "facings" in d:
        if kind != "points":
            raise _err(f"{path}.facings", "per-mark facings are for explicit points")
        facings = tuple(_number(x, f"{path}.facings[{i}]") for i, x in enumerate(d["facings"]))
    return Formation(
        name=name,
        shape=Shape(kind, **kw),
        pattern=pattern,
        spacing=_number(d["spacing"], f"{path}.spacing", True) if d.get("spacing") is not None else None,
        density=_number(d["density"], f"{path}.density", True) if d.get("density") is not None else None,
        mirror=mirror,
        facing=_facing(d.get("facing", "audience"), f"{path}.facing", ("audience", "centre", "along")),
        seed=int(d.get("seed", 0)),
        facings=facings,
    )


def formation_to_json(f: Formation) -> dict:
    """The JSON object of a formation (inverse of :func:`formation_from_json`)."""
    s = f.shape
    shape: dict[str, Any] = {"kind": s.kind}
    if s.kind in ("points", "polyline", "polygon"):
        shape["points"] = [list(p) for p in s.points]
    elif s.kind == "line":
        shape["from"], shape["to"] = list(s.points[0]), list(s.points[1])
    elif s.kind == "v":
        shape.update(apex=list(s.points[0]), arm=s.arm, opening_deg=s.opening_deg, pointing_deg=s.pointing_deg)
    elif s.kind == "circle":
        shape.update(centre=list(s.centre), radius=s.radius)
    elif s.kind == "arc":
        shape.update(centre=list(s.centre), radius=s.radius, start_deg=s.start_deg, end_deg=s.end_deg)
    elif s.kind == "block":
        shape.update(centre=list(s.centre), width=s.width, depth=s.depth, rotation_deg=s.rotation_deg)
    out: dict[str, Any] = {"name": f.name, "shape": shape, "pattern": f.pattern, "facing": f.facing}
    if f.spacing is not None:
        out["spacing"] = f.spacing
    if f.density is not None:
        out["density"] = f.density
    if f.mirror is not None:
        out["mirror"] = [list(f.mirror[0]), list(f.mirror[1])]
    if f.seed:
        out["seed"] = f.seed
    if f.facings:
        out["facings"] = list(f.facings)
    return out


def formations_from_show(items: list[dict]) -> dict[str, Formation]:
    """The show's formations by name; a repeated name is an error."""
    out: dict[str, Formation] = {}
    for i, d in enumerate(items or []):
        f = formation_from_json(d, f"formations[{i}]")
        if f.name in out:
            raise _err(f"formations[{i}].name", f"formation {f.name!r} is defined twice")
        out[f.name] = f
    return out


def _rule(d: Any, path: str) -> Rule:
    if not isinstance(d, dict) or d.get("kind") not in KINDS:
        kind = d.get("kind") if isinstance(d, dict) else d
        raise _err(f"{path}.kind", f"unknown rule {kind!r}; expected one of {', '.join(KINDS)}")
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
    return Rule(**kw)


def segment_from_json(d: Any, index: int, measure_count: int | None = None) -> Segment:
    """A :class:`Segment` from ``show.segments[index]``; errors name the JSON path and the measures."""
    path = f"segments[{index}]"
    if not isinstance(d, dict):
        raise _err(path, "expected an object")
    sid = str(d.get("id", d.get("name", f"#{index + 1}")))
    ms = d.get("measures")
    if not (isinstance(ms, (list, tuple)) and len(ms) == 2 and all(isinstance(m, int) and not isinstance(m, bool)
                                                                     for m in ms)):
        raise _err(f"{path}.measures", f"segment {sid!r}: expected [first, last] measure numbers, got {ms!r}")
    first, last = ms
    if first < 1 or last < first:
        raise _err(f"{path}.measures", f"segment {sid!r}: measures {first}-{last} are not a span (1-based, "
                                        "first <= last)")
    if measure_count is not None and last > measure_count:
        raise _err(f"{path}.measures", f"segment {sid!r} (measures {first}-{last}): measure {last} is past the "
                                        f"song's last measure {measure_count}")
    where = f"{path} segment {sid!r} (measures {first}-{last})"
    typ = d.get("type")
    if typ not in SEGMENT_TYPES:
        raise _err(f"{path}.type", f"segment {sid!r}: unknown type {typ!r}; expected one of "
                                    f"{', '.join(SEGMENT_TYPES)}")
    group = d.get("group")
    if not isinstance(group, str) or not group:
        raise _err(f"{path}.group", f"segment {sid!r}: needs a group (or dancer) id")
    kw: dict[str, Any] = dict(index=index, id=sid, type=typ, group=group, first=first, last=last)
    if d.get("speed_limit") is not None:
        kw["speed_limit"] = _number(d["speed_limit"], f"{path}.speed_limit", True)
    if typ == "fixed":
        if not isinstance(d.get("formation"), str):
            raise _err(f"{path}.formation", f"{where}: a fixed segment names a formation")
        kw["formation"] = d["formation"]
    elif typ == "boundary":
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
            raise _err(f"{path}.to", f"{where}: expected a formation name or a list of "
                                      "{group, formation} sub-formations")
        matching = d.get("matching", "min_total")
        if matching not in MODES:
            raise _err(f"{path}.matching", f"{where}: unknown matching {matching!r}; expected one of "
                                            f"{', '.join(MODES)}")
        kw["matching"] = matching
        pins = d.get("pins", {})
        if not isinstance(pins, dict):
            raise _err(f"{path}.pins", f"{where}: expected an object dancer -> [x, y] or mark number")
        for k, v in pins.items():
            if not (isinstance(v, int) and not isinstance(v, bool)):
                _point(v, f"{path}.pins.{k}")
        kw["pins"] = dict(pins)
        kw["facing"] = _facing(d.get("facing", "path"), f"{path}.facing", ("path", "interpolate", "audience"))
        exits = d.get("exits", [])
        if not (isinstance(exits, list) and all(isinstance(e, str) for e in exits)):
            raise _err(f"{path}.exits", f"{where}: expected a list of dancer or group ids")
        kw["exits"] = tuple(exits)
        kw["wing"] = str(d.get("wing", "nearest"))
    elif typ == "sketch":
        kw["path"] = _points(d.get("path"), f"{path}.path", 1)
        kw["spline"] = bool(d.get("spline", False))
        orient = d.get("orient", "translate")
        if orient not in ("translate", "rotate"):
            raise _err(f"{path}.orient", f"{where}: orient {orient!r}; expected 'translate' or 'rotate'")
        kw["orient"] = orient
        kw["facing"] = _facing(d.get("facing", "keep"), f"{path}.facing", ("keep", "path", "audience"))
    else:
        rules = d.get("rules")
        if not isinstance(rules, list) or not rules:
            raise _err(f"{path}.rules", f"{where}: a procedural segment needs a list of rules")
        kw["rules"] = tuple(_rule(r, f"{path}.rules[{i}]") for i, r in enumerate(rules))
        kw["seed"] = int(d.get("seed", 0))
        if "max_speed" in d:
            kw["max_speed"] = _number(d["max_speed"], f"{path}.max_speed", True)
    return Segment(**kw)


def segments_from_show(items: list[dict], measure_count: int | None = None) -> list[Segment]:
    """Every segment of the show, in document order."""
    return [segment_from_json(d, i, measure_count) for i, d in enumerate(items or [])]


def formation_from_positions(name: str, positions: Any, facing: Any = None) -> dict:
    """A formation's JSON from where dancers stand now (explicit points; facing per mark in degrees).

    For "save this arrangement as a formation" in an editor: positions (n, 2) metres.
    """
    pts = [[round(float(x), 3), round(float(y), 3)] for x, y in positions]
    if not name:
        raise StageError("a formation needs a name")
    out: dict[str, Any] = {"name": name, "shape": {"kind": "points", "points": pts}, "pattern": "even"}
    if facing is not None:
        out["facings"] = [round(float(f), 1) for f in facing]
    return out
