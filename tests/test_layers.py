"""The layer contracts of ../shared/DESIGN.md, read from the source's import statements.

rehearse/drivers/ imports nothing else of rehearse and names
itself only relatively; the core (music, motion, library, show, stage, synth) imports
neither the applications nor the drivers, and runs no program and opens no device (no subprocess,
sounddevice, socket, serial, threading or cv2); the applications (record, cues, track) do not
import the commands or the interface; and no code names the checkout's top-level
``drivers`` (moved into rehearse/) or ``config`` folders (the wheel installs config/
inside ``rehearse``), so such an import passes the tests and breaks every install.
Lazy imports inside functions and ``TYPE_CHECKING`` blocks count like any other.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

CORE = ("music", "motion", "library", "show", "stage", "synth")
APPLICATIONS = ("record", "cues", "track")
NOT_FOR_CORE = ("drivers", "commands", "gui", "cues", "record", "track", "render", "cli")
# what a device or another program is reached with: the drivers' business, never the core's (it decodes files
# with soundfile and PyAV, and synth's worker processes compute; neither talks to the outside world)
DEVICE_AND_PROCESS = ("subprocess", "sounddevice", "socket", "serial", "rtmidi", "threading", "cv2")
NOT_FOR_APPLICATIONS = ("commands", "gui", "cli")

# Imports that break a contract today, each named exactly; the test fails when one of them
# goes away, so the list only shrinks.
KNOWN_BREACHES: set[tuple[str, str]] = set()


def module_name(path: Path) -> tuple[str, bool]:
    """The installed dotted name of a source file under rehearse/, and whether it is a package."""
    rel = path.relative_to(REPO).with_suffix("")
    parts = list(rel.parts)
    is_package = parts[-1] == "__init__"
    return ".".join(parts[:-1] if is_package else parts), is_package


def imported_names(source: str, name: str, is_package: bool) -> Iterator[tuple[int, str, bool]]:
    """(line, absolute module or ``module.member`` name, written relatively) for every import in ``source``.

    ``from a import b`` yields ``a.b``: ``b`` may be a module, and a member of ``a`` still
    depends on ``a``. Names given to :func:`importlib.import_module` as literals count too.
    """
    package = name if is_package else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(source, name)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name, False
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            for alias in node.names:
                yield node.lineno, f"{module}.{alias.name}", bool(node.level)
        elif (isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)
              and getattr(node.func, "attr", getattr(node.func, "id", "")) in ("import_module", "__import__")):
            yield node.lineno, node.args[0].value, node.args[0].value.startswith(".")


def sources(*folders: str) -> list[Path]:
    """Every Python file under the checkout's ``folders``."""
    return sorted(p for f in folders for p in (REPO / f).rglob("*.py") if "__pycache__" not in p.parts)


def layer(dotted: str) -> str:
    """``rehearse.music.timeline`` -> ``music``; ``rehearse.cli`` -> ``cli``; ``rehearse`` -> ``''``."""
    parts = dotted.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "rehearse" else ""


def breaches(path: Path, source: str | None = None) -> list[tuple[str, str, str]]:
    """(module, imported name, the contract it breaks) for one source file of rehearse/."""
    name, is_package = module_name(path)
    own = layer(name)
    found = []
    for line, imported, relative in imported_names(source if source is not None else path.read_text(), name,
                                                   is_package):
        where = f"{path.relative_to(REPO)}:{line}"
        target = layer(imported)
        if imported.split(".")[0] in ("drivers", "config"):
            found.append((name, imported, f"{where}: the checkout's top-level {imported.split('.')[0]}/ is "
                                          "not installed under that name"))
        elif own == "drivers" and imported.split(".")[0] == "rehearse":
            if target != "drivers":
                found.append((name, imported, f"{where}: drivers import nothing else of rehearse"))
            elif not relative:
                found.append((name, imported, f"{where}: drivers name their siblings relatively"))
        elif own in CORE and target in NOT_FOR_CORE:
            found.append((name, imported, f"{where}: the core ({own}) does not use {target}"))
        elif own in CORE and imported.split(".")[0] in DEVICE_AND_PROCESS:
            found.append((name, imported, f"{where}: the core ({own}) runs no program and opens no device "
                                          f"({imported.split('.')[0]}: drivers/ does)"))
        elif own in APPLICATIONS and target in NOT_FOR_APPLICATIONS:
            found.append((name, imported, f"{where}: an application ({own}) does not use {target}"))
    return found


def known(module: str, imported: str) -> bool:
    return any(module == m and (imported == i or imported.startswith(i + ".")) for m, i in KNOWN_BREACHES)


def test_the_package_keeps_its_layers() -> None:
    """Every import in rehearse/ keeps the layer contracts (except the breaches named above)."""
    found = [b for p in sources("rehearse") for b in breaches(p)]
    assert [why for module, imported, why in found if not known(module, imported)] == []
    still = {(m, i) for m, i in KNOWN_BREACHES if any(m == f[0] and (f[1] == i or f[1].startswith(i + "."))
                                                      for f in found)}
    assert still == KNOWN_BREACHES, f"no longer breached, drop from KNOWN_BREACHES: {KNOWN_BREACHES - still}"


def test_tests_benches_and_scripts_import_only_installed_names() -> None:
    """tests/, bench/ and scripts/ reach drivers as rehearse.drivers, as an installed rehearse has them."""
    bad = []
    for p in sources("tests", "bench", "scripts"):
        for line, imported, _ in imported_names(p.read_text(), *module_name(p)):
            if imported.split(".")[0] in ("drivers", "config"):
                bad.append(f"{p.relative_to(REPO)}:{line}: {imported}")
    assert bad == []


@pytest.mark.parametrize(("path", "source", "contract"), [
    ("rehearse/drivers/enttec.py", "from rehearse.music.timeline import TempoMap\n", "drivers import nothing else"),
    ("rehearse/drivers/osc/transport.py", "from ... import errors\n", "drivers import nothing else"),
    ("rehearse/drivers/enttec.py", "def f():\n    from ..music import timeline\n", "drivers import nothing else"),
    ("rehearse/drivers/sim.py", "from rehearse.drivers import enttec\n", "name their siblings relatively"),
    ("rehearse/stage/plan.py", "if True:\n    from ..cues.player import Player\n", "core (stage) does not use cues"),
    ("rehearse/synth/joins.py", "import rehearse.drivers.midi\n", "core (synth) does not use drivers"),
    ("rehearse/music/beats.py", "import importlib\nimportlib.import_module('rehearse.gui.window')\n",
     "core (music) does not use gui"),
    ("rehearse/cues/player.py", "from ..commands import cues\n", "application (cues) does not use commands"),
    ("rehearse/music/audio.py", "def f():\n    import subprocess\n", "core (music) runs no program"),
    ("rehearse/music/click.py", "import sounddevice as sd\n", "core (music) runs no program and opens no device"),
    ("rehearse/stage/plan.py", "from ..render.plan_video import write_video\n", "core (stage) does not use render"),
    ("rehearse/record/recorder.py", "from drivers.osc_mocap import Preset\n", "top-level drivers/"),
])
def test_a_breach_is_found_and_named(path: str, source: str, contract: str) -> None:
    """The reader above sees each kind of breach, lazy and relative ones included (or the contract test proves nothing)."""
    found = breaches(REPO / path, source)
    assert len(found) == 1 and contract in found[0][2] and found[0][2].startswith(f"{path}:")


def test_what_keeps_the_contracts_is_not_reported() -> None:
    assert breaches(REPO / "rehearse/drivers/sim.py", "from . import enttec\nfrom .midi import encode_msc\nimport numpy\n") == []
    assert breaches(REPO / "rehearse/synth/joins.py", "from ..motion.skeleton import Skeleton\n"
                                                      "from ..config import BUNDLED_DATA\n") == []
    assert breaches(REPO / "rehearse/track/live.py", "from ..drivers.camera import Frame\n") == []


def test_import_linter_forbids_the_drivers_every_other_part_of_rehearse() -> None:
    """.importlinter lists the modules the drivers may not import by hand (a forbidden contract takes no wildcard,
    and ``rehearse`` itself would include the drivers): a new part of rehearse must join the list."""
    import configparser

    cfg = configparser.ConfigParser()
    cfg.read(REPO / ".importlinter", encoding="utf-8")
    listed = set(cfg["importlinter:contract:drivers"]["forbidden_modules"].split())
    parts = {f"rehearse.{p.stem if p.is_file() else p.name}" for p in (REPO / "rehearse").iterdir()
             if (p.suffix == ".py" and p.stem not in ("__init__", "__main__", "_lazy")) or (p / "__init__.py").is_file()}
    assert listed == parts - {"rehearse.drivers"}
