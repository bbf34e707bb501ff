"""pyproject.toml ships every package and every shipped file of the checkout, under ``rehearse`` only.

The package list is written by hand (config/ is mapped into ``rehearse``, which
``packages.find`` cannot do), so a new subpackage or a new kind of config file
would silently be left out of the wheel; these tests name it instead. The wheel itself
is built, installed and run by .ci/wheel-check.sh.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SETUPTOOLS = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
MAPPED = {"rehearse.config_files": "config"}


def _package_of(folder: Path) -> str:
    """The installed name of a checkout folder holding an ``__init__.py``."""
    parts = folder.relative_to(REPO).parts
    for name, where in MAPPED.items():
        if parts[0] == where:
            return ".".join([name, *parts[1:]])
    return ".".join(parts)


def _shipped(root: Path, patterns: list[str]) -> set[Path]:
    return {p for pattern in patterns for p in root.glob(pattern) if p.is_file()}


def test_every_package_is_listed_and_all_install_under_rehearse() -> None:
    folders = [p.parent for top in ("rehearse", "config") for p in (REPO / top).rglob("__init__.py")
               if "__pycache__" not in p.parts]
    assert sorted(SETUPTOOLS["packages"]) == sorted({_package_of(f) for f in folders})
    assert all(p == "rehearse" or p.startswith("rehearse.") for p in SETUPTOOLS["packages"])
    assert SETUPTOOLS["package-dir"] == MAPPED


def test_every_config_and_data_file_is_package_data() -> None:
    data = SETUPTOOLS["package-data"]
    config = REPO / "config"
    in_config = {p for p in config.rglob("*") if p.is_file() and p.suffix not in (".py", ".pyc")}
    assert in_config and in_config == _shipped(config, data["rehearse.config_files"])
    bundled = REPO / "rehearse" / "data"
    in_data = {p for p in bundled.rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    assert in_data and in_data <= _shipped(REPO / "rehearse", data["rehearse"])
    schemas = set((REPO / "rehearse").rglob("*.json")) - in_data
    assert schemas and schemas <= _shipped(REPO / "rehearse", data["rehearse"])  # show.schema.json
