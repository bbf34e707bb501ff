"""The show document: one versioned JSON file holding a whole dance show.

The model is plain dataclasses.  :func:`load_show` validates against the JSON
Schema shipped beside this module (``show.schema.json``) and then checks what a
schema cannot (unique ids, members that exist, subgroups inside their parent);
every error names the file, the JSON path and what was expected, e.g.
``show.json: $.dancers[3].id: duplicate id "d4"``.  :func:`save_show` writes
atomically and keeps the previous file as ``<name>.bak``.

Loading is bounded against hostile files: numbers must be finite (``NaN``,
``Infinity`` and floats that overflow, such as ``1e400``, are refused), integers
have at most :data:`MAX_INT_DIGITS` digits, and arrays/objects nest at most
:data:`MAX_JSON_DEPTH` deep (groups about 30 subgroup levels); each is a
:class:`ShowError` naming the file, line and column.

Steps, formations and motion segments (:mod:`rehearse.show.model`) and the cue list
(:mod:`rehearse.show.cues`) are typed, built and checked once by :meth:`Show.from_json` and written back
byte for byte by :meth:`Show.to_json`, and so is the derived plan (:mod:`rehearse.show.plan`).
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import os
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import RehearseError
from ..files import read_text, write_atomic
from ..music.timeline import TempoMap, TimelineError
from .cues import Cue, CueError, CueList, cues_from_json, cues_to_json
from .model import Formation, ModelError, Segment, StepEntry, formations_from_json, segments_from_json, steps_from_json
from .plan import PlanError, StoredPlan

SHOW_VERSION = 2  # 2: looks track (a fixture entry without "intensity" no longer means 1.0)
MAX_SHOW_BYTES = 256 * 1024 * 1024
MAX_INT_DIGITS = 20  # a 64-bit seed fits; a 4,301-digit integer made int() raise an uncaught ValueError
MAX_JSON_DEPTH = 64  # arrays and objects; a real show nests about 8, and 400 subgroups overflowed the stack
SCHEMA_PATH = Path(__file__).with_name("show.schema.json")

# Colours a person can tell apart on a stage plot (Kelly/Tol-style), cycled for dancer N.
PALETTE = (
    "#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#9a6324",
    "#469990", "#800000", "#808000", "#000075", "#bfef45", "#fabed4", "#dcbeff", "#aaffc3",
)


class ShowError(RehearseError, ValueError):
    """A show document that cannot be read or is not valid; the message names file and JSON path."""


class CueListError(ShowError):
    """A show whose only problem is its cue list (the message names the first bad cue's JSON path).

    ``show`` is the rest of the document, read and valid, with no cues; ``cue_json`` the cue list as written,
    so a checker (``rehearse cues check``) can name every problem of it, not only the first."""

    def __init__(self, message: str, show: Show, cue_json: Any) -> None:
        super().__init__(message)
        self.show, self.cue_json = show, cue_json


# Migrations from older document versions: MIGRATIONS[n] turns a version-n dict into version n+1.
Migration = Callable[[dict], dict]
MIGRATIONS: dict[int, Migration] = {}


def register_migration(from_version: int) -> Callable[[Migration], Migration]:
    """Decorator: register the function that upgrades a ``from_version`` document by one version."""

    def deco(fn: Migration) -> Migration:
        MIGRATIONS[from_version] = fn
        return fn

    return deco


@register_migration(1)
def _looks_track(data: dict) -> dict:
    """Version 1 -> 2: in version 1 a look's fixture entry without ``intensity`` meant intensity 1.0; from 2
    on, looks track (an unset parameter keeps the last cue's value), so the 1.0 is written out."""
    cues = data.get("cues")
    for cue in cues if isinstance(cues, list) else ():
        actions = cue.get("actions") if isinstance(cue, dict) else None
        for a in actions if isinstance(actions, list) else ():
            fixtures = a.get("fixtures") if isinstance(a, dict) and a.get("type") == "look" else None
            for level in fixtures.values() if isinstance(fixtures, dict) else ():
                if isinstance(level, dict) and "intensity" not in level:
                    level["intensity"] = 1.0
    return data


@dataclass
class Wing:
    """An entrance beside the stage: a rectangle by its centre (x, y) and size, metres."""

    name: str
    x: float
    y: float
    width: float
    depth: float

    def contains(self, x: float, y: float) -> bool:
        return abs(x - self.x) <= self.width / 2 and abs(y - self.y) <= self.depth / 2


@dataclass
class Stage:
    """The performing area: x in [-width/2, width/2], y in [0, depth] metres (origin centre front)."""

    width: float = 12.0
    depth: float = 8.0
    wings: list[Wing] = field(default_factory=list)

    @classmethod
    def default(cls, width: float = 12.0, depth: float = 8.0, wings_per_side: int = 3, wing_width: float = 1.5) -> Stage:
        """A stage with ``wings_per_side`` evenly spaced wings off each side."""
        wings = []
        for side, sign in (("SL", 1.0), ("SR", -1.0)):
            for k in range(wings_per_side):
                y = depth * (k + 0.5) / wings_per_side
                wings.append(Wing(f"{side}{k + 1}", sign * (width / 2 + wing_width / 2), y, wing_width,
                                  depth / wings_per_side * 0.6))
        return cls(width, depth, wings)

    def contains(self, x: float, y: float) -> bool:
        return abs(x) <= self.width / 2 and 0.0 <= y <= self.depth


@dataclass
class Dancer:
    """One dancer: ``id`` (used everywhere in the show), display name, ``#rrggbb`` colour and free attributes
    (e.g. ``radius_m``: the body's radius in metres for collision checks)."""

    id: str
    name: str
    colour: str = "#808080"
    attributes: dict[str, Any] = field(default_factory=dict)


@dataclass
class Group:
    """A named set of dancers; subgroups hold subsets of their parent's members."""

    id: str
    members: list[str]
    name: str = ""
    subgroups: list[Group] = field(default_factory=list)

    def walk(self) -> Iterator[Group]:
        yield self
        for g in self.subgroups:
            yield from g.walk()


@dataclass
class Music:
    """The song: its file (relative to the show, may be missing) and a snapshot of its TempoMap."""

    path: str | None
    tempo_map: TempoMap


@dataclass
class Show:
    """A whole dance show, as one versioned JSON document (see the module doc).

    Read with :func:`load_show`, make with :func:`new_show`, write with :func:`save_show`.
    ``steps`` (:class:`~rehearse.show.model.StepEntry`: the step timeline per group, in measures),
    ``formations`` (:class:`~rehearse.show.model.Formation`) and ``segments``
    (:class:`~rehearse.show.model.Segment`: group motion over measure spans) are typed; edit them with
    :func:`dataclasses.replace`.  ``cues`` is a tuple of :class:`~rehearse.show.cues.Cue` in document
    order (edit: a new tuple of :func:`dataclasses.replace`-d cues); :attr:`cue_list` is the
    :class:`~rehearse.show.cues.CueList` in number order that playback uses.  ``plan`` is the derived plan, a
    :class:`~rehearse.show.plan.StoredPlan` (per measure end ``(x m, y m, facing deg)`` per dancer, and
    the fixed-rate samples: :meth:`StoredPlan.samples <rehearse.show.plan.StoredPlan.samples>`) or None;
    :func:`rehearse.stage.plan.stored_plan` makes one from an evaluated plan.
    """

    title: str
    music: Music
    stage: Stage
    dancers: list[Dancer] = field(default_factory=list)
    groups: list[Group] = field(default_factory=list)
    steps: list[StepEntry] = field(default_factory=list)
    formations: list[Formation] = field(default_factory=list)
    segments: list[Segment] = field(default_factory=list)
    cues: tuple[Cue, ...] = ()
    plan: StoredPlan | None = None

    @property
    def cue_list(self) -> CueList:
        """The cues in number order (what playback steps through); CueError for numerically equal numbers."""
        return CueList.of(self.cues)

    @property
    def dancer_ids(self) -> list[str]:
        """The dancers' ids in document order."""
        return [d.id for d in self.dancers]

    def all_groups(self) -> Iterator[Group]:
        """Every group at every depth, parents before their subgroups."""
        for g in self.groups:
            yield from g.walk()

    def group_depths(self) -> dict[str, tuple[int, set[str]]]:
        """Group id -> (its nesting depth, 0 for a top-level group; its members): an inner group's entry wins
        over an outer one's where both give a dancer a step (synthesis and `show diff` read the timeline so)."""
        out: dict[str, tuple[int, set[str]]] = {}

        def walk(g: Group, depth: int) -> None:
            out[g.id] = (depth, set(g.members))
            for s in g.subgroups:
                walk(s, depth + 1)

        for g in self.groups:
            walk(g, 0)
        return out

    def step_owners(self, dancer: str, measures: int) -> np.ndarray:
        """Per measure 1..``measures`` (index m - 1): the index in ``steps`` of the entry ``dancer`` dances there
        (-1: none).  The dancer's own entries win over their groups', an inner group's over an outer one's
        (:meth:`group_depths`), a later entry over an earlier one at the same level; entries are cut at
        ``measures``."""
        depths = self.group_depths()
        owner = np.full(measures, -1, dtype=np.int64)
        level = np.full(measures, -1, dtype=np.int64)
        for i, s in enumerate(self.steps):
            if s.group == dancer:
                lv = 1 << 20  # the dancer's own entries win over any group's
            elif s.group in depths and dancer in depths[s.group][1]:
                lv = depths[s.group][0]
            else:
                continue
            span = slice(s.start_measure - 1, min(measures, s.start_measure - 1 + s.measures))
            take = level[span] <= lv  # same level: the later entry wins
            owner[span] = np.where(take, i, owner[span])
            level[span] = np.where(take, lv, level[span])
        return owner

    def group(self, group_id: str) -> Group:
        """The group with this id at any depth (ShowError naming near matches if there is none)."""
        for g in self.all_groups():
            if g.id == group_id:
                return g
        near = difflib.get_close_matches(group_id, [g.id for g in self.all_groups()], n=3)
        hint = f"; did you mean {', '.join(repr(n) for n in near)}?" if near else ""
        raise ShowError(f"unknown group {group_id!r}{hint}")

    def dancer(self, dancer_id: str) -> Dancer:
        """The dancer with this id (ShowError if there is none)."""
        for d in self.dancers:
            if d.id == dancer_id:
                return d
        raise ShowError(f"unknown dancer {dancer_id!r}")

    # -- JSON ---------------------------------------------------------------------

    def to_json(self) -> dict:
        """The document as a JSON-ready dict (version :data:`SHOW_VERSION`)."""
        return {
            "version": SHOW_VERSION,
            "title": self.title,
            "music": {"path": self.music.path, "tempo_map": self.music.tempo_map.to_json()},
            "stage": {
                "width": self.stage.width,
                "depth": self.stage.depth,
                "wings": [vars(w).copy() for w in self.stage.wings],
            },
            "dancers": [
                {"id": d.id, "name": d.name, "colour": d.colour, "attributes": copy.deepcopy(d.attributes)}
                for d in self.dancers
            ],
            "groups": [_group_json(g) for g in self.groups],
            "steps": [s.to_json() for s in self.steps],
            "formations": [f.to_json() for f in self.formations],
            "segments": [s.to_json() for s in self.segments],
            "cues": cues_to_json(self.cues),
            "plan": None if self.plan is None else self.plan.to_json(),
        }

    @classmethod
    def from_json(cls, data: Any, where: str = "show") -> Show:
        """Validate and build a show from parsed JSON; errors name ``where`` and the JSON path."""
        data = migrate(data, where)
        validate(data, where)
        try:
            tm = TempoMap.from_json(data["music"]["tempo_map"], where=f"{where}: $.music.tempo_map")
        except TimelineError as exc:
            raise ShowError(f"{where}: $.music.tempo_map: {exc}") from None
        st = data["stage"]
        stage = Stage(float(st["width"]), float(st["depth"]),
                      [Wing(w["name"], float(w["x"]), float(w["y"]), float(w["width"]), float(w["depth"]))
                       for w in st.get("wings", [])])
        dancers = [Dancer(d["id"], d["name"], d.get("colour", "#808080"), dict(d.get("attributes", {})))
                   for d in data["dancers"]]
        try:
            steps = steps_from_json(data.get("steps", []))
            formations = formations_from_json(data.get("formations", []))
            segments = segments_from_json(data.get("segments", []))
            plan = None if data.get("plan") is None else StoredPlan.from_json(data["plan"])
        except (ModelError, PlanError) as exc:
            raise ShowError(f"{where}: {exc}") from None
        show = cls(
            title=data["title"],
            music=Music(data["music"]["path"], tm),
            stage=stage,
            dancers=dancers,
            groups=[_group_from(g) for g in data["groups"]],
            steps=steps,
            formations=formations,
            segments=segments,
            plan=plan,
        )
        try:
            show.cues = cues_from_json(data.get("cues", []))
        except CueError as exc:
            raise CueListError(f"{where}: {exc}", show, data.get("cues", [])) from None
        return show


def _group_json(g: Group) -> dict:
    return {"id": g.id, "name": g.name, "members": list(g.members), "subgroups": [_group_json(s) for s in g.subgroups]}


def _group_from(d: dict) -> Group:
    return Group(d["id"], list(d["members"]), d.get("name", ""), [_group_from(s) for s in d.get("subgroups", [])])


# -- validation --------------------------------------------------------------------


@lru_cache(maxsize=1)
def _validator():
    # lazy: jsonschema costs ~0.1 s at import (tests/test_api.py counts it heavy), paid on the first check
    import jsonschema  # type: ignore[import-untyped]  # (no stubs in the venv; types-jsonschema is not a dependency)

    schema = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    # the schema itself is checked by tests/show/test_document.py, not on every open (0.3 s of the GUI's 2 s)
    return jsonschema.validators.validator_for(schema)(schema)


def _describe(error) -> str:
    """A person's sentence for one jsonschema error."""
    v = error.validator
    if v == "required":
        return error.message.replace("is a required property", "is missing (required)")
    if v == "additionalProperties":
        return error.message.replace("Additional properties are not allowed", "unknown field")
    if v == "type":
        return f"expected {error.validator_value}, got {json.dumps(error.instance)[:60]}"
    if v in ("const", "enum"):
        allowed = error.validator_value if v == "enum" else [error.validator_value]
        return f"expected one of {allowed}, got {json.dumps(error.instance)[:60]}"
    return error.message[:200]


def validate(data: Any, where: str = "show") -> None:
    """Raise :class:`ShowError` for the first problem in a current-version document."""
    if not isinstance(data, dict):
        raise ShowError(f"{where}: $: expected a JSON object, got {type(data).__name__}")
    errors = sorted(_validator().iter_errors(data), key=lambda e: (len(e.absolute_path), list(map(str, e.absolute_path))))
    if errors:
        e = errors[0]
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ShowError(f"{where}: {e.json_path}: {_describe(e)}{more}")
    _check_references(data, where)


def _check_references(data: dict, where: str) -> None:
    seen: dict[str, str] = {}
    for i, d in enumerate(data["dancers"]):
        if d["id"] in seen:
            raise ShowError(f'{where}: $.dancers[{i}].id: duplicate id "{d["id"]}" (first at {seen[d["id"]]})')
        seen[d["id"]] = f"$.dancers[{i}]"
    dancers = set(seen)
    group_ids: dict[str, str] = {}

    def check(g: dict, path: str, parent: set[str] | None) -> None:
        if g["id"] in group_ids or g["id"] in dancers:
            first = group_ids.get(g["id"], "a dancer")
            raise ShowError(f'{where}: {path}.id: duplicate id "{g["id"]}" (already used by {first})')
        group_ids[g["id"]] = path
        members = set()
        for j, m in enumerate(g["members"]):
            if m not in dancers:
                raise ShowError(f'{where}: {path}.members[{j}]: unknown dancer "{m}"')
            if m in members:
                raise ShowError(f'{where}: {path}.members[{j}]: dancer "{m}" listed twice')
            if parent is not None and m not in parent:
                raise ShowError(f'{where}: {path}.members[{j}]: dancer "{m}" is not in the parent group')
            members.add(m)
        for k, s in enumerate(g.get("subgroups", [])):
            check(s, f"{path}.subgroups[{k}]", members)

    for i, g in enumerate(data["groups"]):
        check(g, f"$.groups[{i}]", None)
    targets = dancers | set(group_ids)
    for i, s in enumerate(data.get("steps", [])):
        if s["group"] not in targets:
            raise ShowError(f'{where}: $.steps[{i}].group: unknown group or dancer "{s["group"]}"')


def migrate(data: Any, where: str = "show") -> Any:
    """Upgrade an older document to the current version through :data:`MIGRATIONS`."""
    if not isinstance(data, dict):
        return data
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise ShowError(f"{where}: $.version: expected an integer version number, got {json.dumps(version)}")
    if version > SHOW_VERSION:
        raise ShowError(f"{where}: $.version: version {version} was written by a newer rehearse "
                        f"(this one reads up to {SHOW_VERSION})")
    while version < SHOW_VERSION:
        step = MIGRATIONS.get(version)
        if step is None:
            raise ShowError(f"{where}: $.version: no migration from version {version}")
        data = step(copy.deepcopy(data))
        data["version"] = version = version + 1
    return data


# -- files ---------------------------------------------------------------------------


def load_show(path: str | os.PathLike) -> Show:
    """Read, migrate to the current version and validate a show file (ShowError naming the file and JSON path)."""
    return loads_show(read_text(path, MAX_SHOW_BYTES, ShowError, "a show document"), str(path))


class _Refused(Exception):
    """A JSON literal the show format refuses: raised by the parse hooks, placed in the text by loads_show."""

    def __init__(self, literal: str, reason: str) -> None:
        super().__init__(reason)
        self.literal, self.reason = literal, reason


def _refuse_constant(name: str) -> float:
    raise _Refused(name, f"{name} is not a number a show can hold (only finite numbers)")


def _finite_float(literal: str) -> float:
    value = float(literal)
    if not math.isfinite(value):  # 1e400 overflows to infinity
        raise _Refused(literal, f"{_short(literal)} is out of range (only finite numbers)")
    return value


def _bounded_int(literal: str) -> int:
    if len(literal.lstrip("-")) > MAX_INT_DIGITS:
        raise _Refused(literal, f"an integer of {len(literal.lstrip('-')):,} digits (at most {MAX_INT_DIGITS})")
    return int(literal)


def _short(literal: str) -> str:
    return literal if len(literal) <= 24 else literal[:21] + "..."


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_STRING_OR_BRACKET = re.compile(r'"(?:[^"\\]|\\.)*"|[\[\]{}]')
_NOT_BRACKET = str.maketrans({c: None for c in map(chr, range(128)) if c not in "[]{}"})
_NON_ASCII = bytes(range(128, 256))
# where a number could overflow a float (an exponent of 3 digits, 309+ digits) or be a big integer
_LONG_NUMBER = re.compile(r"[eE][+]?\d{3,}|\d{" + str(MAX_INT_DIGITS + 1) + ",}")


def _too_deep(text: str) -> int | None:
    """Offset of the first bracket that opens level :data:`MAX_JSON_DEPTH` + 1 (outside strings), or None."""
    if text.count("[") + text.count("{") <= MAX_JSON_DEPTH:
        return None
    # the depth from the brackets alone, strings removed, in C (~15 ms a MB); the place only when too deep
    brackets = _STRING.sub("", text).translate(_NOT_BRACKET).encode("utf-8", "surrogatepass").translate(None, _NON_ASCII)
    steps = np.frombuffer(brackets, np.uint8)
    if int(np.cumsum(np.where((steps == 91) | (steps == 123), 1, -1), dtype=np.int64).max()) <= MAX_JSON_DEPTH:
        return None
    depth = 0
    for m in _STRING_OR_BRACKET.finditer(text):
        c = m.group()
        if c in "[{":
            depth += 1
            if depth > MAX_JSON_DEPTH:
                return m.start()
        elif c in "]}":
            depth -= 1
    return None


def _offset_of(text: str, literal: str) -> int | None:
    """Offset of the first ``literal`` outside strings that stands alone as a JSON value (None if not found)."""
    pattern = re.compile(r'"(?:[^"\\]|\\.)*"|(?<![\w.+-])(' + re.escape(literal) + r')(?![\w.+-])')
    for m in pattern.finditer(text):
        if m.group(1) is not None:
            return m.start(1)
    return None


def _line_column(text: str, offset: int) -> str:
    line, line_start = text.count("\n", 0, offset) + 1, text.rfind("\n", 0, offset) + 1
    return f"line {line}, column {offset - line_start + 1}"


def loads_show(text: str, where: str = "show") -> Show:
    """Parse and validate show JSON text; ``where`` names it in errors.

    ShowError (with line and column) for text that is not JSON, for numbers that are not finite
    (``NaN``, ``Infinity``, ``1e400``), integers beyond :data:`MAX_INT_DIGITS` digits and nesting
    beyond :data:`MAX_JSON_DEPTH`; then the schema's and the references' errors with their JSON path."""
    deep = _too_deep(text)
    if deep is not None:  # before parsing: the validators recurse per level and would overflow the stack
        raise ShowError(f"{where}: {_line_column(text, deep)}: JSON nested more than {MAX_JSON_DEPTH} deep")
    # the number hooks cost a Python call a number: only for a text that holds a long one
    hooks: dict[str, Any] = {"parse_float": _finite_float, "parse_int": _bounded_int} if _LONG_NUMBER.search(text) else {}
    try:
        data = json.loads(text, parse_constant=_refuse_constant, **hooks)
    except json.JSONDecodeError as exc:
        raise ShowError(f"{where}: line {exc.lineno}, column {exc.colno}: not valid JSON: {exc.msg}") from None
    except _Refused as exc:
        at = _offset_of(text, exc.literal)
        place = _line_column(text, at) if at is not None else "$"
        raise ShowError(f"{where}: {place}: {exc.reason}") from None
    except RecursionError:  # not reached after _too_deep; kept so no input can give a traceback
        raise ShowError(f"{where}: JSON nested too deeply") from None
    return Show.from_json(data, where)


def dumps_show(show: Show) -> str:
    """The show as JSON text (indented, UTF-8, a final newline), as :func:`save_show` writes it."""
    return json.dumps(show.to_json(), indent=2, ensure_ascii=False) + "\n"


def non_finite_paths(obj: Any, path: str) -> list[str]:
    """JSON paths of every NaN or infinity inside ``obj`` (Python's JSON reader accepts them)."""
    if isinstance(obj, float):
        return [] if math.isfinite(obj) else [path]
    if isinstance(obj, dict):
        return [p for k, v in obj.items() for p in non_finite_paths(v, f"{path}.{k}")]
    if isinstance(obj, list):
        return [p for i, v in enumerate(obj) for p in non_finite_paths(v, f"{path}[{i}]")]
    return []


def save_show(show: Show, path: str | os.PathLike) -> Path:
    """Write ``show`` atomically (temporary file, fsync, rename); the old file becomes ``.bak``.

    The document is validated before anything touches the disk, so an invalid
    show never replaces a good file.
    """
    p = Path(path)
    text = dumps_show(show)
    data = json.loads(text)
    bad = non_finite_paths(data, "$")
    if bad:  # Python's JSON writer writes NaN, which no JSON reader (ours included) takes back
        raise ShowError(f"{p}: {bad[0]}: NaN or infinity cannot be saved (a show holds finite numbers only)")
    validate(data, str(p))
    write_atomic(p, text.encode("utf-8"), keep_backup=True)
    return p


def new_show(tempo_map: TempoMap, dancers: int = 8, title: str = "Untitled show", song_path: str | None = None,
             stage: Stage | None = None) -> Show:
    """A fresh show on ``tempo_map``: ``dancers`` dancers d1..dN in one group ``all``, the default stage
    (12 m wide, 8 m deep, three wings a side); ``song_path`` is stored as the show's music file."""
    if dancers < 0 or dancers > 10_000:
        raise ShowError(f"dancers: expected 0..10000, got {dancers}")
    ds = [Dancer(f"d{i + 1}", f"Dancer {i + 1}", PALETTE[i % len(PALETTE)]) for i in range(dancers)]
    return Show(
        title=title,
        music=Music(song_path, tempo_map),
        stage=stage or Stage.default(),
        dancers=ds,
        groups=[Group("all", [d.id for d in ds], "Everyone")],
    )
