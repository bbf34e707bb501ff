"""Lighting looks: the fixture patch, and fades per DMX channel with separate up/down times and delays.

Every output (universe) keeps, per channel, the value a fade starts from, its
target, when the fade starts (after its delay) and how long it lasts.  A look
touches only the channels it names (the others track, as on a console).
Rising channels use the up time and delay, falling ones the down time and
delay.  Times are in seconds of wall clock, divided by the rate override.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from . import CueError
from .cuelist import FixtureLevel, LookAction

KINDS = {"dimmer": ("i",), "rgb": ("r", "g", "b"), "drgb": ("i", "r", "g", "b"), "rgbw": ("r", "g", "b", "w")}


@dataclass(frozen=True)
class Fixture:
    """A patched fixture: name, DMX start address (1-based), channel layout kind, output name."""

    name: str
    address: int
    kind: str = "drgb"
    output: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise CueError(f"fixture {self.name!r}: kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if not 1 <= self.address <= 513 - len(KINDS[self.kind]):
            raise CueError(f"fixture {self.name!r}: address {self.address} does not fit in a universe")

    def channels_for(self, level: FixtureLevel) -> dict[int, int]:
        """DMX values for an intensity (0–1) and colour; colourless fixtures scale white."""
        r, g, b = (255, 255, 255)
        if level.colour:
            r, g, b = (int(level.colour[i : i + 2], 16) for i in (1, 3, 5))
        out: dict[int, int] = {}
        for k, role in enumerate(KINDS[self.kind]):
            if role == "i":
                v = level.intensity * 255
            elif self.kind == "drgb":  # a separate dimmer carries the intensity; colour stays full
                v = {"r": r, "g": g, "b": b}[role]
            elif role == "w":
                v = level.intensity * min(r, g, b)
            else:
                v = level.intensity * {"r": r, "g": g, "b": b}[role]
            out[self.address + k] = int(round(max(0.0, min(255.0, v))))
        return out


def default_patch() -> dict[str, Fixture]:
    """Four dimmer+RGB washes at 1, 5, 9, 13 and a dimmer 'specials' at 17 (the demo rig)."""
    fx = [Fixture(f"wash{i + 1}", 1 + 4 * i, "drgb") for i in range(4)] + [Fixture("special", 17, "dimmer")]
    return {f.name: f for f in fx}


def patch_from_config(table: dict) -> dict[str, Fixture]:
    """A patch from a ``[fixtures.NAME]`` TOML table: ``address``, ``kind``, ``output``."""
    out = {}
    for name, spec in table.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("address"), int):
            raise CueError(f"fixtures.{name}: needs an integer address")
        out[name] = Fixture(name, spec["address"], str(spec.get("kind", "drgb")), str(spec.get("output", "")))
    return out


def load_rig(path) -> tuple[dict[str, Fixture], list]:
    """A rig file (TOML, see ``config/devices/demo-rig.toml``): the fixture patch and the moving heads."""
    import tomllib

    from rehearse.drivers.floor import FloorError, MovingHead

    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise CueError(f"rig {path}: {exc}") from None
    patch = patch_from_config(data.get("fixtures", {})) if "fixtures" in data else default_patch()
    heads = []
    for i, h in enumerate(data.get("heads", [])):
        try:
            pos = tuple(float(v) for v in h.get("position", (0.0, 4.0, 6.0)))
            keys = ("yaw_deg", "hanging", "pan_range_deg", "tilt_range_deg", "bits")
            heads.append(MovingHead(str(h.get("name", f"head{i + 1}")), int(h["address"]), pos,  # type: ignore[arg-type]
                                    **{k: h[k] for k in keys if k in h}))  # fmt: skip
        except (KeyError, TypeError, ValueError, FloorError) as exc:
            raise CueError(f"rig {path}: heads[{i}]: {exc}") from None
    return patch, heads


def look_channels(look: LookAction, patch: dict[str, Fixture]) -> dict[int, int]:
    """Channel -> value of a look: its fixture levels through the patch, then its raw channels on top."""
    out: dict[int, int] = {}
    for name, level in look.fixtures.items():
        fx = patch.get(name)
        if fx is None:
            raise CueError(f"look uses fixture {name!r}, which is not in the patch ({', '.join(patch) or 'empty'})")
        out.update(fx.channels_for(level))
    out.update(look.channels)
    return out


class Universe:
    """Fade state of one output's 512 channels (numpy, so a render is a few vector operations)."""

    def __init__(self, channels: int = 512) -> None:
        self.n = channels
        self.start = np.zeros(channels)
        self.target = np.zeros(channels)
        self.t0 = np.zeros(channels)
        self.dur = np.zeros(channels)
        self.lock = threading.Lock()

    def values_at(self, t: float) -> np.ndarray:
        with self.lock:
            return self._values_at(t)

    def _values_at(self, t: float) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(self.dur > 0, (t - self.t0) / self.dur, np.where(t >= self.t0, 1.0, 0.0))
        frac = np.clip(frac, 0.0, 1.0)
        return self.start + (self.target - self.start) * frac

    def apply(self, values: dict[int, int], t: float, look: LookAction, rate: float = 1.0) -> None:
        """Start fades to ``values`` at wall time ``t`` (s); ``rate`` > 1 plays faster."""
        if not values:
            return
        idx = np.fromiter((c - 1 for c in values), dtype=np.int64)
        tgt = np.fromiter(values.values(), dtype=np.float64)
        with self.lock:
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

    def snapshot(self) -> tuple[np.ndarray, ...]:
        with self.lock:
            return (self.start.copy(), self.target.copy(), self.t0.copy(), self.dur.copy())

    def restore(self, snap: tuple[np.ndarray, ...], t: float, fade_s: float = 0.0) -> None:
        """Go back to a snapshot's targets, fading from wherever the channels are now."""
        with self.lock:
            now = self._values_at(t)
            self.start[:] = now
            self.target[:] = snap[1]
            self.t0[:] = t
            self.dur[:] = fade_s

    def frame(self, t: float) -> bytes:
        return np.clip(np.rint(self.values_at(t)), 0, 255).astype(np.uint8).tobytes()
