"""The cue list of a show document as typed, frozen dataclasses, built once when the show is read.

:class:`~rehearse.show.document.Show` keeps ``cues`` as a ``tuple[Cue, ...]`` in document order (the order
of ``$.cues``); :attr:`Show.cue_list <rehearse.show.document.Show.cue_list>` (or :meth:`CueList.of`) gives
the :class:`CueList` in number order that playback uses.  Edits make new cues with
:func:`dataclasses.replace` and a new tuple.

Cue JSON (``$.cues[i]`` in the show, schema ``$defs/cue``)::

    {"number": "1.5", "label": "Warm wash",
     "trigger": {"type": "go"}                          # waits for the stage manager's GO
              | {"type": "at", "measure": 5, "beat": 1}  # on the music clock
              | {"type": "follow", "wait_s": 2.0}        # after the previous cue *starts*
              | {"type": "hang", "wait_s": 0.0},         # after the previous cue *completes*
     "actions": [
       {"type": "look", "channels": {"1": 255}, "fixtures": {"wash": {"intensity": 0.8, "colour": "#ff8800"},
                                                             "mh1": {"pan": -30, "tilt": 45, "zoom": 0.5}},
        "up_s": 3, "down_s": 5, "up_delay_s": 0, "down_delay_s": 0, "output": "dmx",
        "block": false, "all_fade": false},
       {"type": "msc", "command": "GO", "cue": "12", "list": "1", "path": "", "device": 127, "format": "lighting"},
       {"type": "osc", "target": "qlab", "action": "start", "cue": "5"}
     | {"type": "osc", "target": "eos", "action": "fire", "cue": "3", "list": "1"}
     | {"type": "osc", "address": "/any/address", "args": [1, "x"], "output": "qlab"},
       {"type": "floor", "group": "all", "measure": 9},    # show group G its marks at measure M
       {"type": "follow", "head": "mh1", "dancer": "d5"}   # the follow spot mh1 takes dancer d5 ("" lets go)
     ]}

Looks track (as on ETC Eos): a fixture's entry sets only the parameters it names
(``intensity`` 0–1, ``colour``, ``pan``/``tilt`` in degrees from the centre of the
fixture's range, ``zoom``/``focus`` 0–1); the others keep the value of the last
cue that set them.  ``block`` re-asserts every value the cue holds, ``all_fade``
takes every intensity the cue does not set to zero (see :mod:`rehearse.cues.tracking`).

Numbers are strings sorted numerically ("1", "1.5", "2", "10"); a number may
carry a non-numeric suffix ("10a") that sorts after "10".  Times in seconds,
measures 1-based, beats 1-based in the meter's unit.

Round trip: every object read from JSON keeps that JSON (``source``, not compared), so ``to_json`` writes
back exactly what was read: keys in their order, numbers as written (``3`` stays ``3``), a colour's
case, ``time_s`` for equal fade times, an MSC cue given as an integer.  A field changed since (through
:func:`dataclasses.replace`) is written in its canonical form where it was, and a field not read is
written when it differs from what its absence means.  Objects made in Python (``source`` None) write
the canonical form of :func:`cue_to_json`.

What a device accepts (MSC command names and cue text, QLab/Eos actions) is a protocol fact of the
drivers, which the show layer does not import: :func:`rehearse.cues.checks.protocol_errors` checks it
before a run and in ``rehearse cues check``.  Here: structure, types and ranges.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

from ..errors import RehearseError


class CueError(RehearseError, ValueError):
    """A bad cue, cue list or playback request; the message names the JSON path or the cue number.

    Defined here, where cues are read; :mod:`rehearse.cues` re-exports the same class."""


TRIGGERS = ("go", "at", "follow", "hang")
ACTIONS = ("look", "msc", "osc", "floor", "follow")
_NUMBER = re.compile(r"^(\d{1,6})(\.\d{1,3})?([A-Za-z]{0,3})$")
_MSC_COMMAND = re.compile(r"^[A-Z_]{1,24}$")


def number_key(number: str) -> tuple[Decimal, str]:
    """Sort key of a cue number: its numeric value, then any letter suffix."""
    m = _NUMBER.match(number)
    if not m:
        raise CueError(f"cue number {number!r}: expected digits with an optional decimal part, e.g. 12 or 12.5")
    return Decimal(m.group(1) + (m.group(2) or "")), m.group(3)


def _source() -> Any:
    """The JSON object a value was read from (None: made in Python); never compared, see the module doc."""
    return field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Trigger:
    """When a cue fires: ``go``; ``at`` (measure, beat); ``follow``/``hang`` after ``wait_s`` seconds."""

    type: str = "go"
    measure: int = 0
    beat: float = 1.0
    wait_s: float = 0.0
    source: dict | None = _source()

    def to_json(self) -> dict:
        """The trigger's JSON object (as read when it was read; see the module doc)."""
        full: dict[str, Any] = {"type": self.type}
        if self.type == "at":
            full.update(measure=self.measure, beat=self.beat)
        elif self.type in ("follow", "hang"):
            full["wait_s"] = self.wait_s
        if self.source is None:
            return full
        return _as_read(self, full, {"beat": 1.0, "wait_s": 0.0})


PARAMETERS = ("intensity", "colour", "pan", "tilt", "zoom", "focus")  # a fixture's tracked parameters


@dataclass(frozen=True)
class FixtureLevel:
    """What a look sets on one fixture; None = not set by this look (the value tracks from an earlier cue).

    ``intensity`` 0–1, ``colour`` ``#rrggbb``, ``pan``/``tilt`` degrees from the centre of the
    fixture's range, ``zoom``/``focus`` 0–1 of their travel (0 = narrow / near).
    """

    intensity: float | None = None
    colour: str | None = None
    pan: float | None = None
    tilt: float | None = None
    zoom: float | None = None
    focus: float | None = None
    source: dict | None = _source()

    def values(self) -> dict[str, float | str]:
        """The parameters this look sets, by name (:data:`PARAMETERS` order)."""
        return {p: v for p in PARAMETERS if (v := getattr(self, p)) is not None}

    def to_json(self) -> dict:
        """The fixture entry's JSON object: the parameters set."""
        full = self.values()
        return full if self.source is None else _as_read(self, full, {})


@dataclass(frozen=True)
class LookAction:
    """Channel values (1-based channel -> 0–255) and/or fixture levels, with separate up/down times and delays (s).

    ``block``: the cue re-asserts every value it holds, tracked ones too; ``all_fade``: the intensity of
    every fixture and raw channel the cue does not set goes to zero (colour, position and beam track).
    """

    channels: dict[int, int] = field(default_factory=dict)
    fixtures: dict[str, FixtureLevel] = field(default_factory=dict)
    up_s: float = 0.0
    down_s: float = 0.0
    up_delay_s: float = 0.0
    down_delay_s: float = 0.0
    output: str = ""
    block: bool = False
    all_fade: bool = False
    source: dict | None = _source()

    @property
    def duration_s(self) -> float:
        return max(self.up_delay_s + self.up_s, self.down_delay_s + self.down_s)

    def to_json(self) -> dict:
        """The action's JSON object (``{"type": "look", ...}``)."""
        full: dict[str, Any] = {"type": "look"}
        if self.channels or self.source is not None:
            full["channels"] = {str(k): v for k, v in sorted(self.channels.items())}
        if self.fixtures or self.source is not None:
            full["fixtures"] = {n: f.to_json() for n, f in self.fixtures.items()}
        full.update(up_s=self.up_s, down_s=self.down_s, up_delay_s=self.up_delay_s, down_delay_s=self.down_delay_s)
        if self.source is None:
            full.update({k: True for k in ("block", "all_fade") if getattr(self, k)})
            return _with_output(full, self.output)
        full.update(output=self.output, block=self.block, all_fade=self.all_fade)
        absent = {"channels": {}, "fixtures": {}, "up_s": 0.0, "down_s": self.up_s, "up_delay_s": 0.0,
                  "down_delay_s": 0.0, "output": "", "block": False, "all_fade": False}
        return _as_read(self, full, absent, {"time_s": ("up_s", "down_s")})


@dataclass(frozen=True)
class MscAction:
    """A MIDI Show Control command (GO, STOP, SET, FIRE, ...) for ``cue`` in ``list`` to ``device`` (0x7F: all)."""

    command: str = "GO"
    cue: str = ""
    list: str = ""
    path: str = ""
    device: int = 0x7F
    format: str | int = "lighting"
    control: int = 0
    value: int = 0
    macro: int = 0
    output: str = ""
    duration_s: float = 0.0
    source: dict | None = _source()

    def to_json(self) -> dict:
        """The action's JSON object (``{"type": "msc", ...}``)."""
        full: dict[str, Any] = {"type": "msc", "command": self.command, "cue": self.cue, "list": self.list,
                                "path": self.path, "device": self.device, "format": self.format}
        if self.source is None:
            if self.command == "SET":
                full.update(control=self.control, value=self.value)
            if self.command == "FIRE":
                full["macro"] = self.macro
            return _with_output(full, self.output)
        full.update(control=self.control, value=self.value, macro=self.macro, output=self.output)
        absent = {"command": "GO", "cue": "", "list": "", "path": "", "device": 0x7F, "format": "lighting",
                  "control": 0, "value": 0, "macro": 0, "output": ""}
        return _as_read(self, full, absent)


@dataclass(frozen=True)
class OscAction:
    """QLab/Eos by ``target`` + ``action`` (+ ``cue``, ``list``), or a raw ``address`` with ``args``."""

    target: str = ""
    action: str = ""
    cue: str = ""
    list: str = "1"
    address: str = ""
    args: tuple = ()
    output: str = ""
    duration_s: float = 0.0
    source: dict | None = _source()

    def to_json(self) -> dict:
        """The action's JSON object (``{"type": "osc", ...}``)."""
        if self.source is None:
            full: dict[str, Any] = {"type": "osc", **({"address": self.address, "args": list(self.args)} if self.address else
                                    {"target": self.target, "action": self.action, "cue": self.cue, "list": self.list})}  # fmt: skip
            return _with_output(full, self.output)
        full = {"type": "osc", "target": self.target, "action": self.action, "cue": self.cue, "list": self.list,
                "address": self.address, "args": list(self.args), "output": self.output}
        absent = {"target": "", "action": "", "cue": "", "list": "1", "address": "", "args": [], "output": ""}
        return _as_read(self, full, absent)


@dataclass(frozen=True)
class FloorAction:
    """Show ``group`` its marks for ``measure`` (0 = the next measure after the cue fires)."""

    group: str = "all"
    measure: int = 0
    output: str = ""
    duration_s: float = 0.0
    source: dict | None = _source()

    def to_json(self) -> dict:
        """The action's JSON object (``{"type": "floor", ...}``)."""
        full: dict[str, Any] = {"type": "floor", "group": self.group, "measure": self.measure}
        if self.source is None:
            return _with_output(full, self.output)
        full["output"] = self.output
        return _as_read(self, full, {"group": "all", "measure": 0, "output": ""})


@dataclass(frozen=True)
class FollowAction:
    """Moving head ``head`` follows the tracked ``dancer`` from now on ("": it lets go; see
    :mod:`rehearse.cues.follow`)."""

    head: str
    dancer: str = ""
    output: str = ""
    duration_s: float = 0.0
    source: dict | None = _source()

    def to_json(self) -> dict:
        """The action's JSON object (``{"type": "follow", "head": ..., "dancer": ...}``)."""
        full: dict[str, Any] = {"type": "follow", "head": self.head, "dancer": self.dancer}
        if self.source is None:
            return _with_output(full, self.output)
        return _as_read(self, full, {"dancer": ""})


Action = LookAction | MscAction | OscAction | FloorAction | FollowAction


@dataclass(frozen=True)
class Cue:
    """One cue: its ``number`` (a string, sorted numerically), label, :class:`Trigger`, actions and notes."""

    number: str
    label: str = ""
    trigger: Trigger = field(default_factory=Trigger)
    actions: tuple[Action, ...] = ()
    notes: str = ""
    source: dict | None = _source()

    @property
    def key(self) -> tuple[Decimal, str]:
        return number_key(self.number)

    @property
    def duration_s(self) -> float:
        """Seconds from firing until every fade of the cue is complete (at rate 100 %)."""
        return max((a.duration_s for a in self.actions), default=0.0)

    def describe_trigger(self) -> str:
        """The trigger as the cue list shows it: ``GO``, ``at 9.1`` (measure.beat), ``follow 2 s``."""
        t = self.trigger
        if t.type == "at":
            return f"at {t.measure}.{t.beat:g}"
        if t.type in ("follow", "hang"):
            return f"{t.type} {t.wait_s:g} s"
        return "GO"

    def to_json(self) -> dict:
        """The cue's JSON object: as read when it was read (see the module doc), else :func:`cue_to_json`'s form."""
        full: dict[str, Any] = {"number": self.number, "label": self.label, "trigger": self.trigger.to_json(),
                                "actions": [a.to_json() for a in self.actions]}
        if self.source is None:
            return full | ({"notes": self.notes} if self.notes else {})
        full["notes"] = self.notes
        return _as_read(self, full, {"label": "", "trigger": {"type": "go"}, "actions": [], "notes": ""})


def _with_output(d: dict, output: str) -> dict:
    if output:
        d["output"] = output
    return d


def _as_read(obj: Any, full: dict[str, Any], absent: dict[str, Any],
             covers: dict[str, tuple[str, ...]] | None = None) -> dict[str, Any]:
    """``obj``'s JSON written as it was read (``obj.source``): each key read whose field(s) still mean what was
    read keeps its text (``covers``: a key that sets other fields, ``time_s`` -> up_s and down_s); a changed
    one takes its value from ``full`` (every key, canonical values); then every key of ``full`` not read and
    not covered, when it differs from what its absence means (``absent``)."""
    src: dict = obj.source
    covers = covers or {}
    was = _parse_like(obj, src)  # what the source means: the fields compared with obj's own

    def fields(k: str) -> tuple[str, ...]:
        return covers.get(k, (k,) if k != "type" or hasattr(obj, "type") else ())

    out: dict[str, Any] = {}
    covered: set[str] = set()
    for k, raw in src.items():
        if all(getattr(was, f) == getattr(obj, f) for f in fields(k)):
            out[k] = copy.deepcopy(raw)
        elif k in full:
            out[k] = full[k]
        else:
            continue
        covered.update(fields(k))
    for k, v in full.items():
        if k not in out and not (fields(k) and set(fields(k)) <= covered) and not (k in absent and absent[k] == v):
            out[k] = v
    return out


def _parse_like(obj: Any, src: dict) -> Any:
    """``src`` read again as what ``obj`` is (it was read once, so it reads)."""
    if isinstance(obj, Cue):
        return parse_cue(src, "$")
    if isinstance(obj, Trigger):
        return _trigger(src, "$")
    if isinstance(obj, FixtureLevel):
        return _fixture(src, "$")
    return _action(src, "$")


# -- parsing -----------------------------------------------------------------------


class _P:
    """Reads one JSON object, naming the JSON path in every error."""

    def __init__(self, obj: Any, path: str, allowed: tuple[str, ...]) -> None:
        if not isinstance(obj, dict):
            raise CueError(f"{path}: expected an object, got {_show(obj)}")
        for k in obj:
            if k not in allowed:
                raise CueError(f"{path}.{k}: unknown field (expected one of {', '.join(allowed)})")
        self.obj, self.path = obj, path

    def get(self, key: str, kind, default: Any = None, *, lo: float | None = None, hi: float | None = None):
        if key not in self.obj:
            if default is _REQUIRED:
                raise CueError(f"{self.path}.{key}: is missing (required)")
            return default
        v = self.obj[key]
        where = f"{self.path}.{key}"
        if kind is float:
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise CueError(f"{where}: expected a finite number, got {_show(v)}")  # NaN/inf: JSON readers take them
            v = float(v)
        elif kind is int:
            if isinstance(v, bool) or not isinstance(v, int):
                raise CueError(f"{where}: expected an integer, got {_show(v)}")
        elif kind is str:
            if not isinstance(v, str):
                raise CueError(f"{where}: expected a string, got {_show(v)}")
        elif not isinstance(v, kind):
            raise CueError(f"{where}: expected {kind.__name__ if isinstance(kind, type) else 'a value'}, got {_show(v)}")
        if lo is not None and v < lo or hi is not None and v > hi:
            if lo is None:
                raise CueError(f"{where}: {v} is above {hi:g}")
            raise CueError(f"{where}: {v} is outside {lo:g}..{hi:g}" if hi is not None else f"{where}: {v} is below {lo:g}")
        return v


_REQUIRED = object()


def _show(v: Any) -> str:
    text = repr(v)
    return f"{type(v).__name__} {text[:40]}"


def _trigger(obj: Any, path: str) -> Trigger:
    p = _P(obj, path, ("type", "measure", "beat", "wait_s"))
    kind = p.get("type", str, _REQUIRED)
    src = copy.deepcopy(obj)
    if kind not in TRIGGERS:
        raise CueError(f"{path}.type: expected one of {list(TRIGGERS)}, got {kind!r}")
    if kind == "at":
        return Trigger("at", measure=p.get("measure", int, _REQUIRED, lo=1, hi=100000),
                       beat=p.get("beat", float, 1.0, lo=1, hi=64), source=src)
    if kind in ("follow", "hang"):
        return Trigger(kind, wait_s=p.get("wait_s", float, 0.0, lo=-3600 if kind == "hang" else 0, hi=3600), source=src)
    return Trigger("go", source=src)


def _colour(v: Any, path: str) -> str:
    if not isinstance(v, str) or not re.fullmatch(r"#[0-9a-fA-F]{6}", v):
        raise CueError(f"{path}: expected a colour like #ff8800, got {_show(v)}")
    return v.lower()


def _fixture(fv: Any, path: str) -> FixtureLevel:
    fp = _P(fv, path, PARAMETERS)
    col = fv.get("colour")
    return FixtureLevel(
        fp.get("intensity", float, None, lo=0, hi=1), None if col is None else _colour(col, f"{fp.path}.colour"),
        fp.get("pan", float, None, lo=-360, hi=360), fp.get("tilt", float, None, lo=-180, hi=180),
        fp.get("zoom", float, None, lo=0, hi=1), fp.get("focus", float, None, lo=0, hi=1), source=copy.deepcopy(fv),
    )


def _action(obj: Any, path: str) -> Action:
    """One action from its JSON object (structure, types and ranges; protocols: the module doc)."""
    if not isinstance(obj, dict):
        raise CueError(f"{path}: expected an object, got {_show(obj)}")
    kind = obj.get("type")
    if kind not in ACTIONS:
        raise CueError(f"{path}.type: expected one of {list(ACTIONS)}, got {_show(kind)}")
    return _ACTION_READERS[kind](obj, path, copy.deepcopy(obj))


def _look_action(obj: dict, path: str, src: dict) -> Action:
    """A ``look``: DMX channel levels and fixture parameters with their fades (s)."""
    p = _P(obj, path, ("type", "channels", "fixtures", "up_s", "down_s", "up_delay_s", "down_delay_s", "time_s", "output",
                       "block", "all_fade"))  # fmt: skip
    channels: dict[int, int] = {}
    raw = p.get("channels", dict, {})
    for k, v in raw.items():
        where = f"{path}.channels.{k}"
        if not (isinstance(k, str) and k.isdigit() and 1 <= int(k) <= 512):
            raise CueError(f"{where}: channel must be 1..512")
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 255:
            raise CueError(f"{where}: expected a DMX value 0..255, got {_show(v)}")
        channels[int(k)] = v
    fixtures = {name: _fixture(fv, f"{path}.fixtures.{name}") for name, fv in p.get("fixtures", dict, {}).items()}
    both = p.get("time_s", float, None, lo=0, hi=3600)
    up = p.get("up_s", float, both if both is not None else 0.0, lo=0, hi=3600)
    down = p.get("down_s", float, both if both is not None else up, lo=0, hi=3600)
    return LookAction(
        channels, fixtures, up, down,
        p.get("up_delay_s", float, 0.0, lo=0, hi=3600), p.get("down_delay_s", float, 0.0, lo=0, hi=3600),
        p.get("output", str, ""), p.get("block", bool, False), p.get("all_fade", bool, False), source=src,
    )  # fmt: skip


def _msc_action(obj: dict, path: str, src: dict) -> Action:
    """An ``msc`` action: a MIDI Show Control command."""
    p = _P(obj, path, ("type", "command", "cue", "list", "path", "device", "format", "control", "value", "macro", "output"))
    cmd = p.get("command", str, "GO").upper()
    if not _MSC_COMMAND.match(cmd):
        raise CueError(f"{path}.command: expected an MSC command name such as GO, got {cmd!r}")
    fmt = obj.get("format", "lighting")
    if isinstance(fmt, str):
        fmt = p.get("format", str, "lighting")
    else:
        fmt = p.get("format", int, 1, lo=1, hi=127)
    return MscAction(
        cmd, _cue_text(p, "cue"), _cue_text(p, "list"), _cue_text(p, "path"),
        p.get("device", int, 0x7F, lo=0, hi=0x7F), fmt,
        p.get("control", int, 0, lo=0, hi=16383), p.get("value", int, 0, lo=0, hi=16383),
        p.get("macro", int, 0, lo=0, hi=127), p.get("output", str, ""), source=src,
    )  # fmt: skip


def _osc_action(obj: dict, path: str, src: dict) -> Action:
    """An ``osc`` action: a QLab or Eos command, or a raw address with arguments."""
    p = _P(obj, path, ("type", "target", "action", "cue", "list", "address", "args", "output"))
    target = p.get("target", str, "")
    address = p.get("address", str, "")
    args = p.get("args", list, [])
    for i, a in enumerate(args):
        if not isinstance(a, int | float | str | bool) and a is not None:
            raise CueError(f"{path}.args[{i}]: expected a number, string, boolean or null, got {_show(a)}")
    if address:
        if target:
            raise CueError(f"{path}: give either target+action or address, not both")
        if not address.startswith("/") or " " in address:
            raise CueError(f"{path}.address: expected an OSC address starting with '/', got {address!r}")
    elif target not in ("qlab", "eos"):
        raise CueError(f"{path}.target: expected 'qlab' or 'eos' (or give an address), got {target!r}")
    return OscAction(target, p.get("action", str, ""), _cue_text(p, "cue"), _cue_text(p, "list") or "1",
                     address, tuple(args), p.get("output", str, ""), source=src)  # fmt: skip


def _follow_action(obj: dict, path: str, src: dict) -> Action:
    """A ``follow`` action: a moving head follows a dancer."""
    p = _P(obj, path, ("type", "head", "dancer"))
    return FollowAction(p.get("head", str, _REQUIRED), p.get("dancer", str, ""), source=src)


def _floor_action(obj: dict, path: str, src: dict) -> Action:
    """A ``floor`` action: a group's marks of a measure shown on the floor."""
    p = _P(obj, path, ("type", "group", "measure", "output"))
    return FloorAction(p.get("group", str, "all"), p.get("measure", int, 0, lo=0, hi=100000), p.get("output", str, ""),
                       source=src)


_ACTION_READERS: dict[str, Callable[[dict, str, dict], Action]] = {
    "look": _look_action, "msc": _msc_action, "osc": _osc_action, "follow": _follow_action, "floor": _floor_action,
}


def _cue_text(p: _P, key: str) -> str:
    v = p.obj.get(key, "")
    if isinstance(v, int) and not isinstance(v, bool):
        v = str(v)
    if not isinstance(v, str) or len(v) > 16:
        raise CueError(f"{p.path}.{key}: expected a cue number string, got {_show(v)}")
    return v


def parse_cue(obj: Any, path: str = "$.cues[0]") -> Cue:
    """One cue from its JSON object; :class:`CueError` names the path of the first problem."""
    p = _P(obj, path, ("number", "label", "trigger", "actions", "notes"))
    number = p.get("number", str, _REQUIRED)
    try:
        number_key(number)
    except CueError as exc:
        raise CueError(f"{path}.number: {exc}") from None
    actions = p.get("actions", list, [])
    return Cue(
        number,
        p.get("label", str, ""),
        _trigger(obj.get("trigger", {"type": "go"}), f"{path}.trigger"),
        tuple(_action(a, f"{path}.actions[{i}]") for i, a in enumerate(actions)),
        p.get("notes", str, ""),
        source=copy.deepcopy(obj),
    )


@dataclass(frozen=True)
class CueList:
    """Cues in number order (numbers are never rewritten): what playback steps through."""

    cues: tuple[Cue, ...]

    @classmethod
    def of(cls, cues: Iterable[Cue], where: str = "$.cues") -> CueList:
        """The cues (in document order, as :attr:`Show.cues <rehearse.show.document.Show.cues>` holds them)
        in number order; numerically equal numbers are a CueError naming both positions (``where[i]``)."""
        cues = _no_duplicates(tuple(cues), where)
        return cls(tuple(sorted(cues, key=lambda c: c.key)))

    def index(self, number: str) -> int:
        """The position of cue ``number`` ("5" finds "5.0"); CueError if the list has no such cue."""
        for i, c in enumerate(self.cues):
            if c.number == number:
                return i
        try:
            want = number_key(number)
        except CueError:
            want = None
        for i, c in enumerate(self.cues):  # "5" finds "5.0"
            if want is not None and c.key == want:
                return i
        raise CueError(f"no cue {number!r} in the cue list")

    def __len__(self) -> int:
        return len(self.cues)

    def __iter__(self) -> Iterator[Cue]:
        return iter(self.cues)

    def __getitem__(self, i: int) -> Cue:
        return self.cues[i]


def cues_from_json(objs: Any, where: str = "$.cues") -> tuple[Cue, ...]:
    """A show's cue list from its JSON, in document order (what ``Show.cues`` holds); duplicate numbers
    (numerically equal) are a CueError naming both JSON paths, as every other problem names its path."""
    if not isinstance(objs, list):
        raise CueError(f"{where}: expected a list of cues, got {_show(objs)}")
    return _no_duplicates(tuple(parse_cue(o, f"{where}[{i}]") for i, o in enumerate(objs)), where)


def _no_duplicates(cues: tuple[Cue, ...], where: str) -> tuple[Cue, ...]:
    """``cues`` (document order), or a CueError naming both positions of numerically equal numbers."""
    seen: dict[tuple, int] = {}
    for i, c in enumerate(cues):
        if c.key in seen:
            raise CueError(f"{where}[{i}].number: cue {c.number!r} duplicates {where}[{seen[c.key]}]")
        seen[c.key] = i
    return cues


def parse_cues(objs: Any, where: str = "$.cues") -> CueList:
    """The whole cue list from its JSON, in number order (:func:`cues_from_json`, then :meth:`CueList.of`)."""
    return CueList.of(cues_from_json(objs, where), where)


def cue_to_json(cue: Cue) -> dict:
    """The JSON object of a cue (the inverse of :func:`parse_cue`; :meth:`Cue.to_json`)."""
    return cue.to_json()


def cues_to_json(cues: Iterable[Cue]) -> list[dict]:
    """The JSON list of cues in their order (``Show.to_json``'s ``cues``)."""
    return [c.to_json() for c in cues]
