"""Configuration from TOML: ``config/default.toml`` overlaid with a user's file; where shipped files are.

The default file documents every key (units and the stage convention).  A
user's file may set any of them; an unknown key or a value of the wrong type is
an error naming the file, the line and the key, so a typo never silently falls
back to a default.

The checkout's ``config/`` folder installs as the package ``rehearse.config_files``
and ``rehearse/data`` as package data, so every shipped file is found here with
:mod:`importlib.resources` (:func:`bundled_path`), the same from a wheel as from the
checkout, and never by walking up from ``__file__``.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

from .errors import RehearseError
from .files import read_text
from .tomltext import parse_toml


def bundled_path(package: str, *parts: str) -> Path:
    """The file or folder ``parts`` shipped inside the installed ``package`` (e.g. ``rehearse.config_files``).

    A real path on disk: callers open, glob and hand these to other programs, which a
    wheel installed by pip (always unpacked) allows; a zipped install is refused by name.
    """
    root = resources.files(package)
    if not isinstance(root, Path):
        raise RehearseError(f"{package} is not installed as files on disk ({root!r}); install rehearse with pip")
    return root.joinpath(*parts)


CONFIG_FILES = bundled_path("rehearse.config_files")  # the checkout's config/
DEFAULT_PATH = CONFIG_FILES / "default.toml"
MOCAP_PRESETS = CONFIG_FILES / "mocap"  # the folder rehearse.drivers.osc_mocap.load_preset looks names up in
DEVICE_RIGS = CONFIG_FILES / "devices"
BUNDLED_DATA = bundled_path("rehearse", "data")  # the bundled songs (midi/) and takes (bvh/)
MAX_CONFIG_BYTES = 1024 * 1024


class ConfigError(RehearseError, ValueError):
    """A configuration file that cannot be used; names file, line and key."""


def _line_of(text: str, table: list[str], key: str) -> int | None:
    """The line on which ``key`` is set inside ``[table]`` (best effort, for messages)."""
    current: list[str] = []
    for i, raw in enumerate(text.splitlines()):
        line = raw.strip()
        if line.startswith("[") and not line.startswith("[["):
            current = [p.strip().strip('"') for p in line.strip("[]").split(".")]
        elif line.split("=")[0].strip().strip('"') == key and current == table:
            return i + 1
    return None


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return "true/false"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "text"
    if isinstance(v, list):
        return "a list"
    if isinstance(v, dict):
        return "a table"
    return type(v).__name__


def _merge(base: dict, over: dict, text: str, name: str, path: list[str]) -> None:
    for key, value in over.items():
        where = ".".join(path + [key])
        line = _line_of(text, path, key)
        at = f"{name}:{line}" if line else name
        if key not in base:
            known = ", ".join(sorted(base)) or "none"
            raise ConfigError(f"{at}: unknown key {where!r} (known here: {known})")
        old = base[key]
        if isinstance(old, dict):
            if not isinstance(value, dict):
                raise ConfigError(f"{at}: {where}: expected a table, got {_kind(value)}")
            _merge(old, value, text, name, path + [key])
            continue
        if _kind(old) != _kind(value):
            raise ConfigError(f"{at}: {where}: expected {_kind(old)}, got {_kind(value)} ({value!r})")
        base[key] = value


def _parse(text: str, name: str) -> dict:
    return parse_toml(text, name, ConfigError)  # syntax, nesting, 64-bit integers, nan/inf: NAME:LINE:COLUMN


class StageSize(NamedTuple):
    """A stage as the configuration gives it: width and depth (m), wings per side, a wing's width (m).

    Plain numbers, so reading the configuration never loads the show model (and numpy with it)."""

    width: float
    depth: float
    wings_per_side: int
    wing_width: float


@dataclass(frozen=True)
class Config:
    """The merged settings; ``data`` holds the nested tables as read."""

    data: dict
    sources: tuple[str, ...]

    def get(self, dotted: str) -> Any:
        node: Any = self.data
        for part in dotted.split("."):
            node = node[part]
        return node

    def stage(self) -> StageSize:
        """The configured stage's size in metres and its wings (``Stage.default(*cfg.stage())`` builds it)."""
        s = self.data["stage"]
        if s["width"] <= 0 or s["depth"] <= 0:
            raise ConfigError(f"{self.sources[-1]}: stage width and depth must be positive metres")
        return StageSize(float(s["width"]), float(s["depth"]), int(s["wings_per_side"]), float(s["wing_width"]))


def config_from_text(text: str, name: str = "<config>", defaults: dict | None = None) -> Config:
    """Overlay config text on the defaults; raises :class:`ConfigError` naming the line."""
    base = copy.deepcopy(defaults if defaults is not None else _defaults())
    _merge(base, _parse(text, name), text, name, [])
    return Config(base, (str(DEFAULT_PATH), name))


def _defaults() -> dict:
    return _parse(DEFAULT_PATH.read_text(encoding="utf-8"), str(DEFAULT_PATH))


def load_config(path: str | os.PathLike | None = None) -> Config:
    """The default configuration, overlaid with ``path`` when given."""
    if path is None:
        return Config(_defaults(), (str(DEFAULT_PATH),))
    return config_from_text(read_text(path, MAX_CONFIG_BYTES, ConfigError, "a configuration file"), str(path))
