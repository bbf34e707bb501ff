"""Tracking, as ETC Eos documents it: a cue stores only what it changes; everything else tracks.

Each parameter of each fixture (intensity, colour, pan, tilt, zoom, focus:
:data:`~rehearse.show.cues.PARAMETERS`) and each raw DMX channel is tracked on
its own.  Its value in cue *n* is the value of the last cue up to *n* that set
it, or its home value when none did.  A ``block`` look makes every value the
cue holds a hard value (re-asserted when the cue plays, tracked or not); an
``all_fade`` look sends the intensity of everything the cue does not set to
zero, raw channels included (Eos manual, "AllFade": "sends the intensity for all
channels not included in the cue to zero"); colour, position and beam keep
tracking.  Played out of sequence (GO TO, a clock locate), a cue asserts its
whole tracked state, as Eos does for an out-of-sequence cue.

:func:`track` walks a cue list and returns, for every cue, each known
parameter's value and how it got there (:class:`Tracked`): ``move`` (this cue
changes it), ``block`` (this cue sets it to the value it already had, or is a
block cue), ``track`` (from an earlier cue).  It is pure: the cue list in, the
table out (``cues list --tracking`` shows it).  :class:`Tracker` gives the player
the same values cue by cue, computed forward as the show plays.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..show.cues import Cue, CueList, LookAction

CHANNELS = "channels"  # the pseudo-fixture of a look's raw channels: key (CHANNELS, "17")
# home values, as a console's: intensity 0, colour white (every emitter full), pan/tilt centred, zoom/focus half
HOME: dict[str, float | str] = {"intensity": 0.0, "colour": "#ffffff", "pan": 0.0, "tilt": 0.0, "zoom": 0.5, "focus": 0.5}

Key = tuple[str, str]  # (fixture name, parameter) or (CHANNELS, channel number as text)
Value = float | str | int


@dataclass(frozen=True)
class Tracked:
    """A parameter's value in one cue and how: ``move``, ``block`` or ``track`` (see the module docstring)."""

    value: Value
    how: str
    source: str  # the number of the cue the value comes from (for ``track``, the cue that last set it)


def home(key: Key) -> Value:
    """The home value of a parameter (a raw channel's is 0)."""
    return 0 if key[0] == CHANNELS else HOME[key[1]]


def look_sets(look: LookAction) -> dict[Key, Value]:
    """What one look sets, by key: its fixtures' given parameters, then its raw channels."""
    out: dict[Key, Value] = {}
    for name, level in look.fixtures.items():
        for p, v in level.values().items():
            out[(name, p)] = v
    for ch, v in look.channels.items():
        out[(CHANNELS, str(ch))] = v
    return out


def cue_sets(cue: Cue, known: set[Key] | None = None) -> dict[Key, Value]:
    """What a cue sets, all its looks in order (a later look wins), plus, for an all-fade cue, every other
    ``known`` intensity and raw channel at zero."""
    out: dict[Key, Value] = {}
    looks = [a for a in cue.actions if isinstance(a, LookAction)]
    for look in looks:
        out.update(look_sets(look))
    if any(a.all_fade for a in looks):
        for k in sorted(known or ()):
            if k[0] == CHANNELS or k[1] == "intensity":
                out.setdefault(k, home(k))
    return out


def patch_keys(patch: dict | None) -> set[Key]:
    """Every (fixture, parameter) a patch (name -> :class:`~rehearse.cues.looks.Fixture`) has."""
    if not patch:
        return set()
    return {(name, p) for name, fx in patch.items() for p in fx.parameters}


def track(cues: CueList | list[Cue], patch: dict | None = None) -> list[dict[Key, Tracked]]:
    """Per cue (in list order): every parameter set so far, with its tracked value and how (see :class:`Tracked`).

    ``patch`` (fixture name -> fixture) adds the patch's fixtures to those an all-fade cue takes to zero.
    """
    out: list[dict[Key, Tracked]] = []
    state: dict[Key, Tracked] = {}
    everything = patch_keys(patch)
    for cue in cues:
        looks = [a for a in cue.actions if isinstance(a, LookAction)]
        sets = cue_sets(cue, everything | set(state))
        block = any(a.block for a in looks)
        new: dict[Key, Tracked] = {}
        for k, t in state.items():  # a block cue holds every value as its own hard value: later cues track from it
            new[k] = Tracked(t.value, "block", cue.number) if block else Tracked(t.value, "track", t.source)
        for k, v in sets.items():
            before = state[k].value if k in state else home(k)
            new[k] = Tracked(v, "move" if v != before else "block", cue.number)
        state = new
        out.append(dict(state))
    return out


class Tracker:
    """The tracked values of cue ``i`` for playback: :func:`track`'s values, computed forward from the last
    cue asked for (GO by GO costs only each cue's own values; a jump back starts again from the top)."""

    def __init__(self, cues: CueList | list[Cue], patch: dict | None = None) -> None:
        self.cues = cues
        self._patch_keys = patch_keys(patch)
        self._i = -1
        self._state: dict[Key, Value] = {}
        self._sets: dict[int, dict[Key, Value]] = {}

    def state_at(self, i: int) -> dict[Key, Value]:
        """Every key's value in cue ``i`` (only keys some cue up to ``i`` set); the caller must not change it."""
        if i < self._i:
            self._i, self._state = -1, {}
        while self._i < i:
            self._i += 1
            cue = self.cues[self._i]
            all_fade = any(isinstance(a, LookAction) and a.all_fade for a in cue.actions)
            sets = cue_sets(cue, self._patch_keys | set(self._state) if all_fade else None)
            self._sets[self._i] = sets
            self._state.update(sets)
        return self._state

    def sets_of(self, i: int) -> dict[Key, Value]:
        """What cue ``i`` sets (its looks, and an all-fade's zeros), as its tracked state was computed."""
        if i not in self._sets:
            self.state_at(i)
        return self._sets[i]


def tracking_table(cues: CueList | list[Cue], patch: dict | None = None) -> list[dict]:
    """:func:`track` as JSON-ready rows: ``{"number", "fixtures": {name: {parameter: {"value", "how", "from"}}}}``
    (raw channels under ``"channels"``), for ``cues list``."""
    rows = []
    for cue, state in zip(cues, track(cues, patch)):
        fixtures: dict[str, dict] = {}
        for (name, p), t in sorted(state.items(), key=lambda kv: (kv[0][0], _order(kv[0]))):
            fixtures.setdefault(name, {})[p] = {"value": t.value, "how": t.how, "from": t.source}
        rows.append({"number": cue.number, "fixtures": fixtures})
    return rows


def _order(key: Key) -> tuple[int, int]:
    if key[0] == CHANNELS:
        return (0, int(key[1]))
    return (list(HOME).index(key[1]), 0)


def describe(fixtures: dict[str, dict]) -> list[str]:
    """One :func:`tracking_table` row's fixtures as text lines for the cue table, one per fixture:
    ``wash1  intensity 0.3 move · colour #ff0000 track (1)``; raw channels as ``channels  17=255 move``."""
    lines = []
    for name, params in fixtures.items():
        parts = []
        for p, t in params.items():
            v = t["value"]
            text = f"{v:g}" if isinstance(v, float) else str(v)
            how = t["how"] + (f" ({t['from']})" if t["how"] == "track" else "")
            parts.append(f"{p}={text} {how}" if name == CHANNELS else f"{p} {text} {how}")
        lines.append(f"{name}  " + " · ".join(parts))
    return lines
