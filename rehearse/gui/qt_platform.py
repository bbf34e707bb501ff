"""Which Qt platform plugin the interface will start on, and whether the system libraries it needs are there.

Qt aborts the whole process (SIGABRT, exit status 134) when its platform plugin cannot be
loaded, after a message that names neither the missing library nor its package:
"Could not load the Qt platform plugin "xcb" ... no Qt platform plugin could be
initialized".  The PySide6 wheel brings Qt itself but not the X11 libraries its xcb
plugin links (libxcb-icccm4, libxcb-keysyms1, libxcb-cursor0, ...), so on a machine
without them `rehearse gui` died that way.  :func:`platform_problem` asks the dynamic
linker (``ldd``) about the plugin first, before any QApplication exists, and says
which libraries are missing and which Debian packages hold them.

Nothing here imports Qt's modules: only the plugin file is looked at.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
import re
import shutil
import subprocess
from collections.abc import Mapping
from pathlib import Path

# Debian's package for a library, where Debian's naming rule (see debian_package) does not give it
DEBIAN_PACKAGES = {
    "libglib-2.0.so.0": "libglib2.0-0",
    "libgthread-2.0.so.0": "libglib2.0-0",
    "libgobject-2.0.so.0": "libglib2.0-0",
}


def debian_package(soname: str) -> str:
    """The Debian package that usually holds a library: ``libxcb-icccm.so.4`` -> ``libxcb-icccm4``
    (Debian's rule: the name, lower case, then the major version, with a '-' when the name ends in a digit)."""
    if soname in DEBIAN_PACKAGES:
        return DEBIAN_PACKAGES[soname]
    m = re.fullmatch(r"(.+?)\.so\.(\d+)(?:\.\d+)*", soname)
    if not m:
        return soname
    name, major = m.group(1).lower(), m.group(2)
    return f"{name}-{major}" if name[-1].isdigit() else f"{name}{major}"


def platform_to_use(environ: Mapping[str, str] | None = None) -> str:
    """The platform plugin Qt will try first: ``QT_QPA_PLATFORM``'s first entry, else (on Linux) wayland in a
    Wayland session, xcb otherwise."""
    env = os.environ if environ is None else environ
    asked = env.get("QT_QPA_PLATFORM", "").split(";")[0].split(":")[0].strip()
    if asked:
        return asked
    if env.get("WAYLAND_DISPLAY") and env.get("XDG_SESSION_TYPE") == "wayland":
        return "wayland"
    return "xcb"


def plugin_path(platform: str) -> Path | None:
    """The PySide6 wheel's plugin file for ``platform`` (None when PySide6 or the plugin is not there)."""
    spec = importlib.util.find_spec("PySide6")
    if spec is None or not spec.submodule_search_locations:
        return None
    for root in spec.submodule_search_locations:
        so = Path(root) / "Qt" / "plugins" / "platforms" / f"libq{platform}.so"
        if so.is_file():
            return so
    return None


def missing_libraries(library: str | os.PathLike) -> list[str]:
    """The shared libraries ``library`` needs (at any depth) that the dynamic linker cannot find, as sonames.

    ``ldd`` lists them all; where there is no ldd, loading the file names the first one missing.
    """
    ldd = shutil.which("ldd")
    if ldd:
        run = subprocess.run([ldd, str(library)], capture_output=True, text=True, timeout=30, check=False)
        found = re.findall(r"^\s*(\S+) => not found", run.stdout, re.M)
        return list(dict.fromkeys(found))
    try:
        ctypes.CDLL(str(library))
    except OSError as exc:
        m = re.search(r"(\S+\.so[.\d]*): cannot open shared object file", str(exc))
        return [m.group(1)] if m else [str(exc)]
    return []


def platform_problem(environ: Mapping[str, str] | None = None) -> str | None:
    """Why Qt could not start on the platform it will use here, in one line naming the missing libraries and
    their Debian packages; None when nothing is missing (or the plugin is not PySide6's own, unchecked)."""
    env = os.environ if environ is None else environ
    if env.get("QT_QPA_PLATFORM_PLUGIN_PATH") or env.get("QT_PLUGIN_PATH"):
        return None  # plugins from elsewhere: Qt's own message will have to do
    platform = platform_to_use(env)
    so = plugin_path(platform)
    if so is None:
        return None
    gone = missing_libraries(so)
    if not gone:
        return None
    packages = " ".join(dict.fromkeys(debian_package(s) for s in gone))
    return (f"Qt's {platform} platform cannot load: {', '.join(gone)} "
            f"{'is' if len(gone) == 1 else 'are'} missing (Debian: apt-get install {packages}); "
            "QT_QPA_PLATFORM=offscreen runs the interface without a display")
