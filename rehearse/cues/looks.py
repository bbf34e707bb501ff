"""Lighting looks: the fixture patch, tracked parameters to DMX, and fades per DMX channel.

A patched :class:`Fixture` has a profile (:mod:`rehearse.cues.fixtures`: a QLC+
``.qxf`` mode or a built-in kind) and turns its tracked parameters
(:data:`~rehearse.show.cues.PARAMETERS`) into channel values.  Only the
channels of the parameters a cue moves are faded, so a colour that a cue does
not set keeps its value (tracking; :mod:`rehearse.cues.tracking`).

Every output (universe) keeps, per channel, the value a fade starts from, its
target, when the fade starts (after its delay) and how long it lasts, and the
tracked parameter values its channels were computed from.  Rising channels use
the up time and delay, falling ones the down time and delay.  Times are in
seconds of wall clock, divided by the rate override.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rehearse.drivers.floor import FloorError, MovingHead

from ..show.cues import LookAction
from ..tomltext import parse_toml
from . import CueError
from .fixtures import BUILTIN, FixtureProfile, ProfileError, builtin_profile, resolve_profile
from .tracking import CHANNELS, HOME, Key, Value, look_sets

KINDS = BUILTIN  # the hand-made kinds, by name -> channel roles
_COLOUR_ROLES = ("red", "green", "blue", "white")


def _rgb(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[i : i + 2], 16) for i in (1, 3, 5))  # type: ignore[return-value]


@dataclass(frozen=True)
class Fixture:
    """A patched fixture: name, DMX start address (1-based), channel layout (a built-in ``kind`` or a
    ``profile``), output name ('' = every DMX output of the look)."""

    name: str
    address: int
    kind: str = "drgb"
    output: str = ""
    profile: FixtureProfile | None = None
    layout: FixtureProfile = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.profile is None and self.kind not in KINDS:
            raise CueError(f"fixture {self.name!r}: kind {self.kind!r} is not one of {', '.join(KINDS)}")
        layout = self.profile or builtin_profile(self.kind)
        object.__setattr__(self, "layout", layout)
        if not 1 <= self.address <= 513 - len(layout.channels):
            raise CueError(f"fixture {self.name!r}: address {self.address} does not fit its "
                           f"{len(layout.channels)} channels in a universe")  # fmt: skip

    @property
    def roles(self) -> tuple[str, ...]:
        """Each channel's role, in DMX order from the address (see :data:`rehearse.cues.fixtures.ROLES`)."""
        return tuple(c.role for c in self.layout.channels)

    @property
    def parameters(self) -> tuple[str, ...]:
        """The tracked parameters this fixture has (intensity also on colour-only fixtures: it scales them)."""
        r = set(self.roles)
        out = []
        if "intensity" in r or r & set(_COLOUR_ROLES):
            out.append("intensity")
        if r & {"red", "green", "blue"}:
            out.append("colour")
        for p in ("pan", "tilt", "zoom", "focus"):
            if p in r:
                out.append(p)
        return tuple(out)

    def check(self, parameter: str, value: Value) -> str | None:
        """Why this fixture cannot take ``parameter`` = ``value`` (None: it can)."""
        if parameter not in self.parameters:
            return f"fixture {self.name!r} ({self.layout.name}) has no {parameter}"
        rng = {"pan": self.layout.pan_range_deg, "tilt": self.layout.tilt_range_deg}.get(parameter)
        if rng and abs(float(value)) > rng / 2 + 1e-9:
            return f"fixture {self.name!r}: {parameter} {value:g}° is outside its ±{rng / 2:g}°"
        return None

    def channels_for(self, state: dict[str, Value], parameters: set[str] | None = None) -> dict[int, int]:
        """DMX values (channel -> 0–255) for a full parameter ``state`` (missing ones at home), limited to the
        channels ``parameters`` drive (None: every channel).  Intensity drives the dimmer, or the colour
        channels of a fixture without one; a fixture's other channels rest at their home (shutter open)."""
        st = {**HOME, **state}
        roles = set(self.roles)
        has_dimmer = "intensity" in roles
        r, g, b = _rgb(str(st["colour"]))
        scale = 1.0 if has_dimmer else float(st["intensity"])
        colour = {"red": r, "green": g, "blue": b, "white": min(r, g, b)}
        pan_rng, tilt_rng = self.layout.pan_range_deg or 1.0, self.layout.tilt_range_deg or 1.0
        frac = {
            "intensity": float(st["intensity"]),
            "pan": float(st["pan"]) / pan_rng + 0.5, "tilt": float(st["tilt"]) / tilt_rng + 0.5,
            "zoom": float(st["zoom"]), "focus": float(st["focus"]),
        }  # fmt: skip
        coarse_of = {c.role: c for c in self.layout.channels if not c.role.endswith("_fine")}
        fine_of = {c.role.removesuffix("_fine") for c in self.layout.channels if c.role.endswith("_fine")}
        out: dict[int, int] = {}
        for k, ch in enumerate(self.layout.channels):
            base = ch.role.removesuffix("_fine")
            driver = "colour" if base in _COLOUR_ROLES else base
            if base in _COLOUR_ROLES and (not has_dimmer or not roles & {"red", "green", "blue"}):
                driven = {"colour", "intensity"}  # no dimmer: they carry the intensity; white alone: it is the lamp
            else:
                driven = {driver}
            if parameters is not None and not (driven & parameters) and base != "other":
                continue
            if base == "other":
                if ch.home or parameters is None:
                    out[self.address + k] = ch.home
                continue
            if base in _COLOUR_ROLES:
                f = colour[base] * scale / 255
            else:
                f = frac[base]
                inverted = coarse_of[base].inverted if base in coarse_of else ch.inverted
                f = 1.0 - f if inverted else f
            f = max(0.0, min(1.0, f))
            if base in fine_of:  # a 16-bit pair: coarse and fine bytes of one 0–65535 value
                full = int(round(f * 65535))
                out[self.address + k] = full & 0xFF if ch.role.endswith("_fine") else full >> 8
            else:
                out[self.address + k] = int(round(f * 255))
        return out


def default_patch() -> dict[str, Fixture]:
    """Four dimmer+RGB washes at 1, 5, 9, 13 and a dimmer 'special' at 17 (the patch without a rig)."""
    fx = [Fixture(f"wash{i + 1}", 1 + 4 * i, "drgb") for i in range(4)] + [Fixture("special", 17, "dimmer")]
    return {f.name: f for f in fx}


def patch_from_config(table: dict, base: Path | None = None) -> dict[str, Fixture]:
    """A patch from a ``[fixtures.NAME]`` TOML table: ``address``, then ``kind`` (built-in), ``profile``
    (``Manufacturer/Model/Mode`` or a ``.qxf`` path, relative to ``base``) with an optional ``mode``, and
    ``output``."""
    out = {}
    for name, spec in table.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("address"), int):
            raise CueError(f"fixtures.{name}: needs an integer address")
        unknown = set(spec) - {"address", "kind", "profile", "mode", "output"}
        if unknown:
            raise CueError(f"fixtures.{name}: unknown key {sorted(unknown)[0]!r} (address, kind, profile, mode, output)")
        profile = None
        if "profile" in spec:
            try:
                profile = resolve_profile(str(spec["profile"]), None if "mode" not in spec else str(spec["mode"]), base)
            except ProfileError as exc:
                raise CueError(f"fixtures.{name}: {exc}") from None
        kind = str(spec.get("kind", "qxf" if profile else "drgb"))
        out[name] = Fixture(name, spec["address"], kind, str(spec.get("output", "")), profile)
    return out


def head_from_fixture(fx: Fixture, spec: dict) -> ProfiledHead:
    """A moving head for floor cues from a patched fixture with pan and tilt: the profile gives the channels
    and the pan/tilt ranges, ``spec`` the rig's position, ``yaw_deg`` and ``hanging``."""
    lay = fx.layout
    pan, tilt = lay.offset("pan"), lay.offset("tilt")
    if pan is None or tilt is None or not lay.pan_range_deg or not lay.tilt_range_deg:
        raise CueError(f"fixture {fx.name!r} ({lay.name}) has no pan and tilt with ranges to aim")
    pf, tf = lay.offset("pan_fine"), lay.offset("tilt_fine")
    bits = 16 if pf == pan + 1 and tf == tilt + 1 else 8
    if bits == 8 and (pf is not None or tf is not None):
        raise CueError(f"fixture {fx.name!r} ({lay.name}): fine pan/tilt not right after the coarse channel")
    red = lay.offset("red")
    rgb = red if red is not None and lay.offset("green") == red + 1 and lay.offset("blue") == red + 2 else None
    keys = {k: spec[k] for k in ("yaw_deg", "hanging") if k in spec}
    return ProfiledHead(fx.name, fx.address, head_position(spec), pan_range_deg=lay.pan_range_deg,
                        tilt_range_deg=lay.tilt_range_deg, bits=bits, pan_offset=pan, tilt_offset=tilt,
                        dimmer_offset=lay.offset("intensity"), rgb_offset=rgb, fixture=fx, **keys)  # fmt: skip


@dataclass(frozen=True)
class ProfiledHead(MovingHead):
    """A :class:`~rehearse.drivers.floor.MovingHead` from a fixture profile: its other channels (a shutter
    that closes at 0, a white emitter) rest at their home values when it is aimed."""

    fixture: Fixture | None = None

    def dmx(self, pan: float, tilt: float, intensity: float = 1.0, colour: str | None = None) -> dict[int, int]:
        """Channel -> value for an aim (degrees), an intensity (0–1) and a colour, with the profile's rest values."""
        out = super().dmx(pan, tilt, intensity, colour)
        if self.fixture is not None:
            st: dict[str, Value] = {"intensity": intensity, **({"colour": colour} if colour else {})}
            out = {**self.fixture.channels_for(st, {"colour"} if colour else set()), **out}
        return out


def head_position(spec: dict) -> tuple[float, float, float]:
    """A moving head's ``position`` in a rig entry: (x, y, z) in metres, default (0, 4, 6); three numbers or
    a ValueError, at load rather than when the head first aims."""
    x, y, z = (float(v) for v in spec.get("position", (0.0, 4.0, 6.0)))
    return x, y, z


def load_rig(path, base: Path | None = None) -> tuple[dict[str, Fixture], list]:
    """A rig file (TOML, see ``config/devices/demo-rig.toml``): the fixture patch and the moving heads.

    A ``[[heads]]`` entry names a patched ``fixture`` (its profile gives channels and pan/tilt ranges) or,
    the older way, gives ``address`` and the ranges by hand.  Profile (.qxf) paths are relative to ``base``,
    by default the rig's own folder."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CueError(f"rig {path}: {exc}") from None
    data = parse_toml(text, f"rig {path}", CueError)  # FILE:LINE:COLUMN, as every TOML rehearse reads
    try:
        folder = Path(path).parent if base is None else base
        patch = patch_from_config(data["fixtures"], folder) if "fixtures" in data else default_patch()
    except CueError as exc:
        raise CueError(f"rig {path}: {exc}") from None
    heads: list[MovingHead] = []
    for i, h in enumerate(data.get("heads", [])):
        try:
            if "fixture" in h:
                if h["fixture"] not in patch:
                    raise CueError(f"fixture {h['fixture']!r} is not in the rig's fixtures")
                heads.append(head_from_fixture(patch[h["fixture"]], h))
                continue
            keys = ("yaw_deg", "hanging", "pan_range_deg", "tilt_range_deg", "bits")
            heads.append(MovingHead(str(h.get("name", f"head{i + 1}")), int(h["address"]), head_position(h),
                                    **{k: h[k] for k in keys if k in h}))  # fmt: skip
        except (KeyError, TypeError, ValueError, FloorError, CueError) as exc:
            raise CueError(f"rig {path}: heads[{i}]: {exc}") from None
    return patch, heads


def look_channels(look: LookAction, patch: dict[str, Fixture]) -> dict[int, int]:
    """Channel -> value of a look on its own (untracked parameters at home): its fixture parameters through
    the patch, then its raw channels on top; a fixture not in the patch is a CueError."""
    state: dict[str, dict[str, Value]] = {}
    raw: dict[int, int] = {}
    for (name, p), v in look_sets(look).items():
        if name == CHANNELS:
            raw[int(p)] = int(v)
        elif name not in patch:
            raise CueError(f"look uses fixture {name!r}, which is not in the patch ({', '.join(patch) or 'empty'})")
        else:
            state.setdefault(name, {})[p] = v
    out: dict[int, int] = {}
    for name, st in state.items():
        out.update(patch[name].channels_for(st, set(st)))
    out.update(raw)
    return out


def tracked_channels(patch: dict[str, Fixture], before: dict[Key, Value], moves: dict[Key, Value]
                     ) -> tuple[dict[int, int], dict[Key, Value], list[str]]:  # fmt: skip
    """Channel -> value for ``moves`` on top of the tracked ``before`` values: only the channels the moved
    parameters drive, plus, for a fixture no cue has touched yet on this output, its other parameters at
    home (a console outputs home values from the start: colour white, pan/tilt centred).

    Returns the channels, the parameter values they carry (moves and homes), and one problem line per
    move dropped (a fixture not in the patch, a parameter the fixture lacks or out of its range); the valid
    moves of the look are never dropped with it."""
    problems: list[str] = []
    by_fixture: dict[str, dict[str, Value]] = {}
    raw: dict[int, int] = {}
    missing: list[str] = []
    for (name, p), v in moves.items():
        if name == CHANNELS:
            raw[int(p)] = int(v)
            continue
        fx = patch.get(name)
        if fx is None:
            if name not in missing:
                missing.append(name)
            continue
        why = fx.check(p, v)
        if why:
            problems.append(f"dropped {why}")
            continue
        by_fixture.setdefault(name, {})[p] = v
    for name in missing:
        problems.append(f"dropped fixture {name!r}: not in the patch ({', '.join(patch) or 'empty'})")
    out: dict[int, int] = {}
    carried: dict[Key, Value] = {(CHANNELS, str(c)): v for c, v in raw.items()}
    for name, moved in by_fixture.items():
        fx = patch[name]
        fresh = set() if any(k[0] == name for k in before) else set(fx.parameters) - set(moved)
        state = {p: before.get((name, p), HOME[p]) for p in fx.parameters} | moved
        out.update(fx.channels_for(state, set(moved) | fresh))
        carried.update({(name, p): state[p] for p in set(moved) | fresh})
    out.update(raw)
    return out, carried, problems


class Universe:
    """Fade state of one output's 512 channels (numpy, so a render is a few vector operations)."""

    def __init__(self, channels: int = 512) -> None:
        self.n = channels
        self.start = np.zeros(channels)
        self.target = np.zeros(channels)
        self.t0 = np.zeros(channels)
        self.dur = np.zeros(channels)
        self.params: dict[Key, Value] = {}  # tracked parameter values the targets were computed from
        self.foreign: set[int] = set()  # channels last set outside tracking (floor cues aiming heads)
        self.state_of: int | None = None  # the cue (index) whose tracked state ``params`` holds
        self.lock = threading.Lock()

    def values_at(self, t: float) -> np.ndarray:
        """Every channel's value (0–255, fractional mid-fade) at wall time ``t`` (s)."""
        with self.lock:
            return self._values_at(t)

    def _values_at(self, t: float) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(self.dur > 0, (t - self.t0) / self.dur, np.where(t >= self.t0, 1.0, 0.0))
        frac = np.clip(frac, 0.0, 1.0)
        return self.start + (self.target - self.start) * frac

    def apply(self, values: dict[int, int], t: float, look: LookAction, rate: float = 1.0, tracked: bool = False) -> None:
        """Start fades to ``values`` at wall time ``t`` (s); ``rate`` > 1 plays faster.  ``tracked``: the values
        come from tracked parameters (a look); other callers' channels are remembered as :attr:`foreign`."""
        if not values:
            return
        idx = np.fromiter((c - 1 for c in values), dtype=np.int64)
        tgt = np.fromiter(values.values(), dtype=np.float64)
        with self.lock:
            if tracked:
                self.foreign.difference_update(values)
            else:
                self.foreign.update(values)
            now = self._values_at(t)
            up = tgt >= now[idx]
            self.start[idx] = now[idx]
            self.target[idx] = tgt
            self.t0[idx] = t + np.where(up, look.up_delay_s, look.down_delay_s) / rate
            self.dur[idx] = np.where(up, look.up_s, look.down_s) / rate

    def freeze(self, t: float) -> None:
        """Stop every fade where it is now (the stop command)."""
        with self.lock:
            now = self._values_at(t)
            self.start[:] = now
            self.target[:] = now
            self.dur[:] = 0
            self.t0[:] = t

    def snapshot(self) -> tuple:
        """The fade state and the tracked parameters (for BACK)."""
        with self.lock:
            return (self.start.copy(), self.target.copy(), self.t0.copy(), self.dur.copy(), dict(self.params),
                    self.state_of)  # fmt: skip

    def restore(self, snap: tuple, t: float, fade_s: float = 0.0) -> None:
        """Go back to a snapshot's targets (and tracked parameters), fading from wherever the channels are now."""
        with self.lock:
            now = self._values_at(t)
            self.start[:] = now
            self.target[:] = snap[1]
            self.t0[:] = t
            self.dur[:] = fade_s
            if len(snap) > 5:
                self.params, self.state_of = dict(snap[4]), snap[5]

    def frame(self, t: float) -> bytes:
        """The 512-byte DMX frame at wall time ``t`` (s)."""
        return np.clip(np.rint(self.values_at(t)), 0, 255).astype(np.uint8).tobytes()
