"""Fixture profiles: what each DMX channel of a fixture does, read from the QLC+ fixture library.

A profile is one *mode* of one fixture model: its channels in order, each
with a role (``intensity``, ``red``/``green``/``blue``/``white``, ``pan``/``tilt``
and their ``_fine`` bytes, ``zoom``, ``focus``, or ``other``) and the value it
rests at (``home``: 0, or "shutter open" for a shutter channel, so a fixture
whose shutter closes at 0 still gives light), plus the pan and tilt ranges in
degrees.

Profiles come from QLC+ ``.qxf`` files (XML, namespace
``http://www.qlcplus.org/FixtureDefinition``): Debian's ``qlcplus-data`` installs
the whole library in ``/usr/share/qlcplus/fixtures``; a few are shipped in
``config/fixtures`` (``rehearse.config_files``) for machines without it.  A rig
names a profile as ``"Manufacturer/Model/Mode"`` or by a ``.qxf`` path (then
``mode``).  The built-in kinds ``dimmer``, ``rgb``, ``drgb``, ``rgbw`` stay for
hand-made rigs.

Reading is defensive: files over 4 MB, document type declarations with an
internal subset or an external identifier, and entity declarations are
refused (no entity expansion at all), and every problem is one
:class:`ProfileError` line naming the file, the element and what is wrong.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from xml.parsers import expat

from ..config import CONFIG_FILES
from . import CueError

NS = "{http://www.qlcplus.org/FixtureDefinition}"
MAX_PROFILE_BYTES = 4 * 1024 * 1024
SYSTEM_LIBRARY = Path("/usr/share/qlcplus/fixtures")  # Debian's qlcplus-data

ROLES = ("intensity", "intensity_fine", "red", "red_fine", "green", "green_fine", "blue", "blue_fine",
         "white", "white_fine", "pan", "pan_fine", "tilt", "tilt_fine", "zoom", "zoom_fine", "focus",
         "focus_fine", "other")  # fmt: skip

# QLC+ channel presets (qlcchannel.cpp) -> (role, inverted: DMX 0 is the parameter's top)
_PRESETS = {
    "IntensityDimmer": ("intensity", False), "IntensityMasterDimmer": ("intensity", False),
    "IntensityDimmerFine": ("intensity_fine", False), "IntensityMasterDimmerFine": ("intensity_fine", False),
    "IntensityRed": ("red", False), "IntensityRedFine": ("red_fine", False),
    "IntensityGreen": ("green", False), "IntensityGreenFine": ("green_fine", False),
    "IntensityBlue": ("blue", False), "IntensityBlueFine": ("blue_fine", False),
    "IntensityWhite": ("white", False), "IntensityWhiteFine": ("white_fine", False),
    "PositionPan": ("pan", False), "PositionPanFine": ("pan_fine", False),
    "PositionTilt": ("tilt", False), "PositionTiltFine": ("tilt_fine", False),
    "BeamZoomSmallBig": ("zoom", False), "BeamZoomBigSmall": ("zoom", True), "BeamZoomFine": ("zoom_fine", False),
    "BeamFocusNearFar": ("focus", False), "BeamFocusFarNear": ("focus", True), "BeamFocusFine": ("focus_fine", False),
}  # fmt: skip
_COLOURS = {"Red": "red", "Green": "green", "Blue": "blue", "White": "white"}


class ProfileError(CueError):
    """A fixture profile that cannot be read or used: one line naming the file and the element."""


@dataclass(frozen=True)
class ProfileChannel:
    """One DMX channel of a mode: its name in the profile, role (see :data:`ROLES`), home value (0–255),
    and whether the parameter runs backwards on it (DMX 0 = the top of a zoom or focus)."""

    name: str
    role: str
    home: int = 0
    inverted: bool = False


@dataclass(frozen=True)
class FixtureProfile:
    """One mode of a fixture model: channels in DMX order, pan/tilt ranges (degrees, 0 = no such axis)."""

    manufacturer: str
    model: str
    mode: str
    channels: tuple[ProfileChannel, ...]
    pan_range_deg: float = 0.0
    tilt_range_deg: float = 0.0
    source: str = ""

    @property
    def name(self) -> str:
        """``Manufacturer/Model/Mode``, the way a rig names it."""
        return f"{self.manufacturer}/{self.model}/{self.mode}"

    def offset(self, role: str) -> int | None:
        """The first channel (0-based offset from the address) with ``role``, or None."""
        return next((k for k, c in enumerate(self.channels) if c.role == role), None)


def builtin_profile(kind: str) -> FixtureProfile:
    """The hand-made kinds: ``dimmer`` (I), ``rgb`` (R G B), ``drgb`` (I R G B), ``rgbw`` (R G B W)."""
    roles = BUILTIN[kind]
    return FixtureProfile("rehearse", kind, kind, tuple(ProfileChannel(r, r) for r in roles), source="built-in")


BUILTIN = {"dimmer": ("intensity",), "rgb": ("red", "green", "blue"), "drgb": ("intensity", "red", "green", "blue"),
           "rgbw": ("red", "green", "blue", "white")}  # fmt: skip


# -- reading .qxf ------------------------------------------------------------------------


def _tree(data: bytes, name: str) -> ET.Element:
    """Parse XML with expat into an ElementTree, refusing DTD tricks; errors name the innermost element."""
    builder = ET.TreeBuilder()
    stack: list[str] = []
    parser = expat.ParserCreate(namespace_separator="}")
    parser.SetParamEntityParsing(expat.XML_PARAM_ENTITY_PARSING_NEVER)

    def refuse(what: str):
        def handler(*_a):
            raise ProfileError(f"{name}: line {parser.CurrentLineNumber}: {what} are not allowed in a fixture profile")

        return handler

    def doctype(_name, system_id, public_id, has_internal_subset):
        if has_internal_subset or system_id or public_id:
            refuse("document type declarations with an internal subset or external identifier")()

    def start(tag: str, attrs: dict) -> None:
        tag = "{" + tag if "}" in tag else tag
        stack.append(tag.rsplit("}", 1)[-1])
        builder.start(tag, {k.rsplit("}", 1)[-1]: v for k, v in attrs.items()})

    def end(tag: str) -> None:
        stack.pop()
        builder.end("{" + tag if "}" in tag else tag)

    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = refuse("entity declarations")
    parser.UnparsedEntityDeclHandler = refuse("entity declarations")
    parser.ExternalEntityRefHandler = refuse("external entities")
    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CharacterDataHandler = builder.data
    try:
        parser.Parse(data, True)
    except expat.ExpatError as exc:
        where = "/".join(stack) or "document"
        raise ProfileError(f"{name}: line {exc.lineno} column {exc.offset} (in <{where}>): "
                           f"not well-formed XML: {expat.ErrorString(exc.code)}") from None  # fmt: skip
    except RecursionError:
        raise ProfileError(f"{name}: elements nested too deeply") from None
    except LookupError as exc:  # the XML declaration names an encoding Python does not know
        raise ProfileError(f"{name}: line 1: {exc} (a fixture profile is UTF-8)") from None
    root = builder.close()
    if root.tag != NS + "FixtureDefinition":
        raise ProfileError(f"{name}: <{root.tag.rsplit('}', 1)[-1]}>: expected a QLC+ <FixtureDefinition> "
                           "(namespace http://www.qlcplus.org/FixtureDefinition)")  # fmt: skip
    return root


def _text(el: ET.Element, tag: str) -> str:
    child = el.find(NS + tag)
    return (child.text or "").strip() if child is not None else ""


def _channel(el: ET.Element, name: str) -> ProfileChannel:
    """A ``<Channel Name=...>`` definition: its role from the preset, or from its group and colour."""
    cname = el.get("Name", "")
    preset = el.get("Preset", "")
    if preset in _PRESETS:
        role, inv = _PRESETS[preset]
        return ProfileChannel(cname, role, 0, inv)
    group = el.find(NS + "Group")
    gname = (group.text or "").strip() if group is not None else ""
    fine = group is not None and group.get("Byte", "0") == "1"
    role = "other"
    if gname in ("Pan", "Tilt"):
        role = gname.lower()
    elif gname == "Intensity":
        colour = _text(el, "Colour")
        if colour in _COLOURS:
            role = _COLOURS[colour]
        elif not colour or colour == "Generic":
            # a plain intensity group is the dimmer only when named like one (a CTC or saturation channel is not)
            low = cname.lower()
            role = "intensity" if any(w in low for w in ("dimmer", "intensity", "master")) else "other"
    if fine and role != "other":
        role += "_fine"
    home = 0
    if role == "other" and (gname == "Shutter" or preset.startswith("Shutter")):
        caps = list(el.iter(NS + "Capability"))
        # rest at "shutter open": its preset first, else a capability named so (not "opening pulse")
        opened = [c for c in caps if c.get("Preset") == "ShutterOpen"] or [
            c for c in caps if (c.text or "").strip().lower() in ("open", "shutter open", "on", "light on")]
        if opened:
            home = _int(opened[0].get("Min", "0"), name, f"<Channel Name={cname!r}>/<Capability> Min", 0, 255)
    return ProfileChannel(cname, role, home)


def _int(text: str, name: str, where: str, lo: int, hi: int) -> int:
    try:
        v = int(text)
    except (TypeError, ValueError):
        raise ProfileError(f"{name}: {where}: expected an integer, got {text!r}") from None
    if not lo <= v <= hi:
        raise ProfileError(f"{name}: {where}: {v} is outside {lo}..{hi}")
    return v


def _degrees(physical: ET.Element | None, axis: str, name: str, where: str) -> float | None:
    if physical is None:
        return None
    focus = physical.find(NS + "Focus")
    if focus is None or focus.get(axis) is None:
        return None
    try:
        v = float(focus.get(axis, ""))
    except ValueError:
        raise ProfileError(f"{name}: {where}/<Focus> {axis}: expected degrees, got {focus.get(axis)!r}") from None
    if not 0 <= v <= 720:
        raise ProfileError(f"{name}: {where}/<Focus> {axis}: {v:g}° is outside 0..720")
    return v


def parse_profiles(data: bytes, name: str = "<profile>", strict: bool = True) -> list[FixtureProfile]:
    """Every mode of a ``.qxf`` document (bytes) as a :class:`FixtureProfile`; :class:`ProfileError` otherwise.

    With ``strict`` False a broken mode is left out (the library has a few files with one bad mode) as
    long as one mode is good; the document itself must still be sound.
    """
    modes, errors = _parse_modes(data, name)
    if errors and (strict or not modes):
        raise ProfileError(next(iter(errors.values())))
    return modes


def _parse_modes(data: bytes, name: str) -> tuple[list[FixtureProfile], dict[str, str]]:
    if len(data) > MAX_PROFILE_BYTES:
        raise ProfileError(f"{name}: {len(data)} bytes is more than a fixture profile's {MAX_PROFILE_BYTES}")
    root = _tree(data, name)
    manufacturer, model = _text(root, "Manufacturer"), _text(root, "Model")
    if not manufacturer or not model:
        raise ProfileError(f"{name}: <FixtureDefinition>: needs <Manufacturer> and <Model>")
    defs: dict[str, ProfileChannel] = {}
    for el in root.findall(NS + "Channel"):
        cname = el.get("Name")
        if not cname:
            raise ProfileError(f"{name}: <Channel>: has no Name")
        defs[cname] = _channel(el, name)
    top = root.find(NS + "Physical")
    out: list[FixtureProfile] = []
    errors: dict[str, str] = {}
    for k, mode in enumerate(root.findall(NS + "Mode")):
        try:
            out.append(_mode(mode, defs, top, manufacturer, model, name))
        except ProfileError as exc:
            errors[mode.get("Name") or f"#{k}"] = str(exc)
    if not out and not errors:
        raise ProfileError(f"{name}: <FixtureDefinition>: has no <Mode>")
    return out, errors


def _mode(mode: ET.Element, defs: dict[str, ProfileChannel], top: ET.Element | None, manufacturer: str,
          model: str, name: str) -> FixtureProfile:
    mname = mode.get("Name")
    where = f"<Mode Name={mname!r}>"
    if not mname:
        raise ProfileError(f"{name}: <Mode>: has no Name")
    slots: dict[int, ProfileChannel] = {}
    for ch in mode.findall(NS + "Channel"):
        n = _int(ch.get("Number", ""), name, f"{where}/<Channel> Number", 0, 511)
        ref = (ch.text or "").strip()
        if ref not in defs:
            raise ProfileError(f"{name}: {where}/<Channel Number=\"{n}\">: no channel named {ref!r} is defined")
        if n in slots:
            raise ProfileError(f"{name}: {where}/<Channel Number=\"{n}\">: number used twice")
        slots[n] = defs[ref]
    if not slots:
        raise ProfileError(f"{name}: {where}: has no channels")
    if sorted(slots) != list(range(len(slots))):
        raise ProfileError(f"{name}: {where}: channel numbers are not 0..{len(slots) - 1} without gaps")
    phys = mode.find(NS + "Physical")
    pan = _degrees(phys, "PanMax", name, where)
    tilt = _degrees(phys, "TiltMax", name, where)
    pan = _degrees(top, "PanMax", name, "<FixtureDefinition>/<Physical>") if pan is None else pan
    tilt = _degrees(top, "TiltMax", name, "<FixtureDefinition>/<Physical>") if tilt is None else tilt
    return FixtureProfile(manufacturer, model, mname, tuple(slots[k] for k in sorted(slots)), pan or 0.0, tilt or 0.0,
                          name)  # fmt: skip


def read_profiles(path: str | os.PathLike, strict: bool = True) -> list[FixtureProfile]:
    """Every mode of the ``.qxf`` file at ``path`` (see :func:`parse_profiles`); :class:`ProfileError` naming the
    file otherwise."""
    return parse_profiles(_read(path), str(path), strict)


def _read(path: str | os.PathLike) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(MAX_PROFILE_BYTES + 1)
    except OSError as exc:
        raise ProfileError(f"{path}: {exc.strerror or exc}") from None


def load_mode(path: str | os.PathLike, mode: str | None) -> FixtureProfile:
    """Mode ``mode`` of the ``.qxf`` at ``path`` (a broken mode elsewhere in the file does not matter)."""
    modes, errors = _parse_modes(_read(path), str(path))
    for m, err in errors.items():
        if mode is not None and m.lower() == mode.lower():
            raise ProfileError(err)
    if not modes:
        raise ProfileError(next(iter(errors.values())))
    return pick_mode(modes, mode, str(path))


def pick_mode(profiles: list[FixtureProfile], mode: str | None, name: str) -> FixtureProfile:
    """The mode named ``mode`` (case-insensitive) of one file's profiles; the only one when ``mode`` is None."""
    if mode is None:
        if len(profiles) == 1:
            return profiles[0]
        raise ProfileError(f"{name}: give a mode: {', '.join(repr(p.mode) for p in profiles)}")
    for p in profiles:
        if p.mode.lower() == mode.lower():
            return p
    raise ProfileError(f"{name}: no mode {mode!r} (modes: {', '.join(repr(p.mode) for p in profiles)})")


# -- the library -------------------------------------------------------------------------


def library_dirs() -> list[Path]:
    """Where profiles are looked up by name: ``$REHEARSE_FIXTURES`` (``:``-separated), the system's QLC+
    library, then the profiles shipped with rehearse."""
    dirs = [Path(p) for p in os.environ.get("REHEARSE_FIXTURES", "").split(os.pathsep) if p]
    return [*dirs, SYSTEM_LIBRARY, CONFIG_FILES / "fixtures"]


def _norm(s: str) -> str:
    return "".join(ch for ch in s.lower() if ch.isalnum())


@lru_cache(maxsize=64)
def _find_file(manufacturer: str, model: str, dirs: tuple[Path, ...]) -> Path | None:
    """The ``.qxf`` for a model: QLC+ names files ``Manufacturer-Model.qxf`` in a folder per manufacturer,
    so try that first, then read the headers of that manufacturer's files."""
    want_m, want = _norm(manufacturer), _norm(model)
    for d in dirs:
        if not d.is_dir():
            continue
        candidates = sorted(d.glob("*.qxf")) + sorted(d.glob("*/*.qxf"))
        by_name = [p for p in candidates if _norm(p.stem) == want_m + want]
        rest = [p for p in candidates if p not in by_name and want_m in _norm(p.parent.name + p.stem)]
        for p in by_name + rest:
            try:
                profiles = read_profiles(p, strict=False)
            except ProfileError:
                continue  # one broken file in a library does not hide the others
            if _norm(profiles[0].manufacturer) == want_m and _norm(profiles[0].model) == want:
                return p
    return None


def find_profile(manufacturer: str, model: str, mode: str | None = None) -> FixtureProfile:
    """A mode of a model from the library (:func:`library_dirs`), names compared ignoring case and punctuation."""
    dirs = tuple(library_dirs())
    path = _find_file(manufacturer, model, dirs)
    if path is None:
        searched = [d for d in dirs if d.is_dir()]
        hint = "" if SYSTEM_LIBRARY in searched else " (install Debian's qlcplus-data for the whole QLC+ library)"
        raise ProfileError(f"fixture {manufacturer}/{model}: not in the fixture library "
                           f"({', '.join(map(str, searched))}){hint}")  # fmt: skip
    return load_mode(path, mode)


def resolve_profile(spec: str, mode: str | None = None, base: Path | None = None) -> FixtureProfile:
    """A rig's profile: a built-in kind, ``Manufacturer/Model/Mode`` (or ``Manufacturer/Model`` + ``mode``),
    or a ``.qxf`` path (relative to ``base``) + ``mode``."""
    if spec in BUILTIN:
        return builtin_profile(spec)
    if spec.lower().endswith(".qxf"):
        p = Path(spec)
        if not p.is_absolute() and base is not None:
            p = base / p
        return load_mode(p, mode)
    parts = spec.split("/")
    if len(parts) >= 3 and mode is None:  # a model's name may itself hold a "/" ("PAR 64 RGB/W")
        return find_profile(parts[0], "/".join(parts[1:-1]), parts[-1])
    if len(parts) >= 2:
        return find_profile(parts[0], "/".join(parts[1:]), mode)
    raise ProfileError(f"profile {spec!r}: expected one of {', '.join(BUILTIN)}, Manufacturer/Model/Mode or a .qxf path")
