"""Every Debian package the code and the tests need is in .ci/apt-packages.txt (or on a fresh machine already).

A wheel from PyPI does not say which system libraries it loads: sounddevice opens
PortAudio, Qt's xcb platform plugin needs a dozen libxcb-* libraries, rtmidi links
ALSA.  On a machine where someone installed them by hand the suite passes; on a
fresh one it fails.  So these tests import every third-party module the code
imports (found in the source, not listed by hand), make them load what they load
only when used (a Qt window with text, the xcb plugin, a video, a WAV), read the
files mapped into the process from /proc/self/maps, and ask dpkg which package
each system file belongs to.  Each must be on the fresh machine's image
(.ci/base-packages.txt) or in .ci/apt-packages.txt, which `make test` and
`make demo` install.  The programs the code and the tests run (ffmpeg, socat,
olad, xvfb-run, ...) are found the same way, from the source.
"""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import IN_CI, REPO, missing, require_program

APT_LIST = REPO / ".ci" / "apt-packages.txt"
BASE_LIST = REPO / ".ci" / "base-packages.txt"
SOURCE_DIRS = ("rehearse",)  # drivers are rehearse/drivers/
# files the system generates after installing (no package owns them), which a fresh machine makes the same way
GENERATED = (re.compile(r"^/usr/lib/locale/locale-archive$"), re.compile(r"^/usr/share/fonts/.*\.uuid$"))

pytestmark = pytest.mark.timeout(240)


def _names(path: Path) -> set[str]:
    """Package names of a list file: one a line, '#' starts a comment."""
    out = set()
    for line in path.read_text(encoding="utf-8").splitlines():
        out.update(line.split("#", 1)[0].split())
    return out


def listed_packages() -> set[str]:
    """What `make test` installs: .ci/apt-packages.txt."""
    return _names(APT_LIST)


def base_packages() -> set[str]:
    """What a fresh machine of this project's kind already has: .ci/base-packages.txt."""
    return _names(BASE_LIST)


def _sources(dirs) -> list[Path]:
    return [f for d in dirs for f in sorted((REPO / d).rglob("*.py"))]


def imported_modules() -> list[str]:
    """Every third-party module (dotted, as written) that rehearse/ (drivers included) imports, at any depth."""
    mods: set[str] = set()
    for f in _sources(SOURCE_DIRS):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                mods.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                mods.add(node.module)
    own = {"rehearse", "__future__", "tests"}
    return sorted(m for m in mods if m.split(".")[0] not in sys.stdlib_module_names and m.split(".")[0] not in own)


_PROGRAM_CALLS = (
    re.compile(r"""require_program\(\s*["']([\w.+-]+)["']"""),
    re.compile(r"""shutil\.which\(\s*["']([\w.+-]+)["']"""),
    re.compile(r"""(?:subprocess\.(?:run|Popen|check_output|check_call)|Popen)\(\s*\[\s*["']([\w.+-]+)["']"""),
)


def programs_run() -> list[str]:
    """Every program the code or the tests look up or start by name (``require_program``, ``shutil.which``,
    ``subprocess.run(["name", ...])``)."""
    found: set[str] = set()
    for f in _sources((*SOURCE_DIRS, "tests")):
        text = f.read_text(encoding="utf-8")
        for pattern in _PROGRAM_CALLS:
            found.update(pattern.findall(text))
    found.discard("name")  # require_program's own signature
    return sorted(found)


def _dependency_names(field: str) -> set[str]:
    """Package names in a Depends field ("a (>= 1), b:any | c"): every alternative, versions and arch dropped."""
    names = set()
    for alt in re.split(r"[,|]", field):
        name = alt.strip().split(" ", 1)[0].split(":", 1)[0]
        if name:
            names.add(name)
    return names


def installed_closure(roots: set[str]) -> set[str]:
    """``roots`` and every installed package they depend on, at any depth (apt installs those with them).

    Read from this machine's dpkg database: a virtual name (libjack-0.125) stands for the installed packages
    that provide it; an alternative (a | b) counts whichever is installed here.
    """
    run = subprocess.run(["dpkg-query", "-W", "-f", "${Package}\t${Provides}\t${Depends}, ${Pre-Depends}\n"],
                         capture_output=True, text=True, timeout=60)
    deps: dict[str, set[str]] = {}
    provided: dict[str, set[str]] = {}
    for line in run.stdout.splitlines():
        name, provides, depends = (line.split("\t") + ["", ""])[:3]
        deps[name] = _dependency_names(depends)
        for v in _dependency_names(provides):
            provided.setdefault(v, set()).add(name)
    seen: set[str] = set()
    todo = list(roots)
    while todo:
        p = todo.pop()
        for real in ({p} if p in deps else provided.get(p, set())):
            if real not in seen:
                seen.add(real)
                todo.extend(deps[real])
    return seen | roots


def allowed_packages() -> set[str]:
    """What a fresh machine has after `make test`: its image, the list, and what the list depends on."""
    return base_packages() | installed_closure(listed_packages())


def owners(paths: list[str]) -> dict[str, set[str]]:
    """The Debian packages (architecture dropped) that own each path; a path no package owns is absent.

    Debian 12 merged /lib into /usr/lib but dpkg still records many libraries under /lib: a mapped
    /usr/lib/... path is also asked for as /lib/...
    """
    if not paths:
        return {}
    def ask(batch: list[str]) -> dict[str, set[str]]:
        run = subprocess.run(["dpkg", "-S", *batch], capture_output=True, text=True, timeout=120)
        got: dict[str, set[str]] = {}
        for line in run.stdout.splitlines():
            if line.startswith("diversion ") or ": " not in line:
                continue
            pkgs, path = line.split(": ", 1)
            got.setdefault(path, set()).update(p.strip().split(":")[0] for p in pkgs.split(","))
        return got

    got = ask(sorted(set(paths)))
    alias = {}
    for p in paths:
        if p not in got:
            for a, b in (("/usr/lib/", "/lib/"), ("/usr/lib64/", "/lib64/"), ("/usr/bin/", "/bin/"),
                         ("/usr/sbin/", "/sbin/"), ("/bin/", "/usr/bin/"), ("/sbin/", "/usr/sbin/")):
                if p.startswith(a):
                    alias[b + p[len(a):]] = p
    for other, pkgs in ask(sorted(alias)).items() if alias else ():
        got.setdefault(alias[other], set()).update(pkgs)
    return {p: got[p] for p in paths if p in got}


def require_dpkg() -> None:
    if shutil.which("dpkg") is None:
        missing("dpkg is not here: the packages are Debian's, and only dpkg says which files are theirs")


def unaccounted(paths: list[str]) -> list[str]:
    """The system files among ``paths`` whose package is neither listed nor on a fresh machine, or that no
    package owns (copied in by hand): one line each, with the package, for the assertion's message."""
    allowed = allowed_packages()
    owned = owners(paths)
    bad = []
    for p in sorted(paths):
        if p not in owned:
            if not any(g.match(p) for g in GENERATED):
                bad.append(f"{p}: no Debian package owns it (installed by hand?)")
        elif not owned[p] & allowed:
            bad.append(f"{p}: from {', '.join(sorted(owned[p]))}, which is neither in .ci/apt-packages.txt nor a dependency of one there")
    return bad


# -- the probe: a fresh interpreter that loads what the code loads ----------------------------------------

PROBE = r'''
import ctypes, importlib, json, os, sys, tempfile
from pathlib import Path

modules = json.loads(sys.argv[1])
failed, absent = {}, []
for m in modules:
    try:
        importlib.import_module(m)
    except ModuleNotFoundError as exc:  # a Python package not installed (essentia, PyOpenGL): pip's business
        absent.append(f"{m} ({exc})")
    except Exception as exc:  # noqa: BLE001 -- OSError for a missing shared library, ImportError from a .so
        failed[m] = repr(exc)

def use(name, fn):
    if name.split(".")[0] in sys.modules:
        try:
            fn()
        except Exception as exc:  # noqa: BLE001
            failed[f"using {name}"] = repr(exc)

tmp = Path(tempfile.mkdtemp())

def sound():
    import numpy as np, soundfile as sf
    sf.write(tmp / "a.wav", np.zeros(800, dtype="float32"), 8000)
    sf.read(tmp / "a.wav")

def portaudio():
    import sounddevice as sd
    try:
        sd.query_devices(kind="output")
    except sd.PortAudioError:
        pass  # no output device here: PortAudio itself loaded, which is what this checks

def video():
    import cv2, numpy as np
    w = cv2.VideoWriter(str(tmp / "a.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 10, (64, 48))
    for _ in range(3):
        w.write(np.zeros((48, 64, 3), np.uint8))
    w.release()
    cv2.VideoCapture(str(tmp / "a.mp4")).read()
    cv2.imencode(".png", np.zeros((8, 8, 3), np.uint8))

def plot():
    import io, matplotlib
    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_pdf import PdfPages
    fig = Figure()
    fig.add_subplot().set_title("measure 1")
    fig.savefig(io.BytesIO(), format="png")
    with PdfPages(tmp / "a.pdf") as pdf:
        pdf.savefig(fig)

def midi():
    import rtmidi
    try:
        rtmidi.MidiOut().get_ports()
    except Exception:  # noqa: BLE001 -- no ALSA sequencer device here: the library loaded
        pass

def qt():
    from PySide6.QtWidgets import QApplication, QLabel
    import pyqtgraph as pg
    app = QApplication.instance() or QApplication(["probe"])
    label = QLabel("measure 1 beat 1")
    label.resize(240, 60)
    label.show()
    plot = pg.PlotWidget()
    plot.plot([0, 1, 2], [0, 1, 0])
    plot.show()
    for _ in range(10):
        app.processEvents()
    label.grab(), plot.grab()
    print("platform:", app.platformName(), file=sys.stderr)
    # the xcb platform and its GL integrations: loaded for what they link to, even without a display
    import PySide6
    plugins = Path(PySide6.__file__).parent / "Qt" / "plugins"
    for so in [plugins / "platforms" / "libqxcb.so", *sorted((plugins / "xcbglintegrations").glob("*.so"))]:
        if so.is_file():
            ctypes.CDLL(str(so))

use("soundfile", sound)
use("sounddevice", portaudio)
use("cv2", video)
use("matplotlib", plot)
use("rtmidi", midi)
use("PySide6.QtWidgets", qt)

mapped = set()
for line in open("/proc/self/maps"):
    parts = line.split(None, 5)
    if len(parts) == 6 and parts[5].startswith("/"):
        mapped.add(parts[5].strip())
print(json.dumps({"failed": failed, "absent": absent, "mapped": sorted(mapped)}))
'''


def probe(platform: str, under_xvfb: str | None = None) -> dict:
    """Run the probe in a fresh interpreter on the Qt ``platform``; its JSON (failed imports, mapped files)."""
    env = {**os.environ, "QT_QPA_PLATFORM": platform, "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-c", PROBE, json.dumps(imported_modules())]
    if under_xvfb:
        cmd = [under_xvfb, "-a", "-s", "-screen 0 800x600x24", *cmd]
    run = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=200, cwd=REPO)
    assert run.returncode == 0, f"the probe crashed (rc {run.returncode}): {run.stderr[-3000:]}"
    out = json.loads(run.stdout.strip().splitlines()[-1])
    out["stderr"] = run.stderr
    return out


def system_files(mapped: list[str]) -> list[str]:
    """The mapped files that a Debian package would provide: under /usr or /lib, not /usr/local, not the venv."""
    keep = []
    for p in mapped:
        p = p.removesuffix(" (deleted)")
        if p.startswith((sys.prefix, str(REPO), "/usr/local/")):
            continue
        if p.startswith(("/usr/", "/lib/", "/lib64/", "/lib32/")):
            keep.append(p)
    return keep


# -- the tests ---------------------------------------------------------------------------------------------


def test_the_source_scans_find_what_the_code_uses():
    """The module and program lists come from the source: they must hold the known cases, or the scan broke."""
    mods = imported_modules()
    for m in ("sounddevice", "soundfile", "cv2", "PySide6.QtWidgets", "rtmidi", "pyqtgraph"):
        assert m in mods, mods
    assert not any(m.split(".")[0] in ("rehearse", "drivers", "os", "json") for m in mods), mods
    progs = programs_run()
    for p in ("ffmpeg", "fluidsynth", "socat", "oscdump", "olad", "jackd", "xvfb-run"):
        assert p in progs, progs


def test_native_libraries_the_modules_load_come_from_listed_packages():
    """Import every module the code imports, use the ones that load libraries late (PortAudio, the xcb
    plugin, a video, a WAV, a window with text offscreen): every system file mapped comes from a listed
    package or the fresh machine's image."""
    require_dpkg()
    out = probe("offscreen")
    assert not out["failed"], f"modules that do not load here (a missing system library?): {out['failed']}"
    files = system_files(out["mapped"])
    sonames = {Path(p).name.split(".so")[0] for p in files}
    # what the probe must have loaded, or it did not exercise them (and this test would pass for nothing)
    assert {"libportaudio", "libasound", "libxcb-icccm", "libxcb-cursor", "libxkbcommon-x11", "libfontconfig",
            "libEGL"} <= sonames, sorted(sonames)
    bad = unaccounted(files)
    assert not bad, "system files a fresh machine would not have:\n" + "\n".join(bad)


def test_the_x11_interface_loads_only_listed_packages():
    """The same under a real X server (xvfb-run) on Qt's xcb platform: keyboard maps, fonts, GLX."""
    require_dpkg()
    xvfb = require_program("xvfb-run")
    out = probe("xcb", under_xvfb=xvfb)
    assert "platform: xcb" in out["stderr"], out["stderr"][-2000:]
    assert not out["failed"], out["failed"]
    files = system_files(out["mapped"])
    assert any(Path(p).name.startswith("libxcb-keysyms") for p in files), files
    bad = unaccounted(files)
    assert not bad, "system files a fresh machine would not have:\n" + "\n".join(bad)


@pytest.mark.parametrize("program", programs_run())
def test_each_program_run_comes_from_a_listed_package(program):
    require_dpkg()
    path = require_program(program)
    candidates = [path, os.path.realpath(path)]
    owned = owners(candidates)
    pkgs = set().union(*owned.values()) if owned else set()
    assert pkgs, f"{program} ({path}): no Debian package owns it (installed by hand?)"
    assert pkgs & allowed_packages(), \
        f"{program} comes from {', '.join(sorted(pkgs))}: add it to .ci/apt-packages.txt"


def test_the_soundfont_comes_from_a_listed_package():
    """fluidsynth renders the song with the first General MIDI soundfont found: its package is listed."""
    require_dpkg()
    from rehearse.drivers.audio_tools import SOUNDFONTS

    found = [s for s in SOUNDFONTS if Path(s).is_file()]
    if not found:
        missing("no General MIDI soundfont (Debian: timgm6mb-soundfont)")
    bad = unaccounted([os.path.realpath(found[0])])
    assert not bad, bad


def test_listed_packages_are_installed_in_ci():
    """`make test` installs the list as root before the tests: in CI every listed package is installed
    (a misspelt or vanished name would otherwise only show as another test's skip)."""
    require_dpkg()
    if not IN_CI:
        pytest.skip("outside CI the list may be installed only in part (make test installs it when root)")
    names = sorted(listed_packages())
    run = subprocess.run(["dpkg-query", "-W", "-f", "${Package} ${db:Status-Status}\n", *names],
                         capture_output=True, text=True, timeout=60)
    status = dict(line.split(" ", 1) for line in run.stdout.splitlines() if " " in line)
    assert [n for n in names if status.get(n) != "installed"] == []


def test_the_readme_names_every_listed_package():
    """A user who is not root installs the packages by hand: the README's command names each of them."""
    text = (REPO / "README.md").read_text(encoding="utf-8")
    m = re.search(r"Not root\?.*?```sh\n(.*?)```", text, re.S)
    assert m and "apt-get install" in m.group(1), "the README's set-up has no apt-get command for non-root users"
    named = set(m.group(1).replace("\\", " ").split()) - {"sudo", "apt-get", "install", "--no-install-recommends"}
    assert named == listed_packages(), (sorted(listed_packages() - named), sorted(named - listed_packages()))
