"""rehearse.gui.qt_platform: the platform plugin Qt will use and the system libraries it lacks, named with
their Debian packages before Qt would abort the process."""

from __future__ import annotations

import subprocess

import pytest

from rehearse.gui import qt_platform
from tests.conftest import require_program


@pytest.mark.parametrize(("soname", "package"), [
    ("libxcb-icccm.so.4", "libxcb-icccm4"),
    ("libxcb-keysyms.so.1", "libxcb-keysyms1"),
    ("libxcb-cursor.so.0", "libxcb-cursor0"),
    ("libxcb-render-util.so.0", "libxcb-render-util0"),
    ("libxkbcommon-x11.so.0", "libxkbcommon-x11-0"),
    ("libX11-xcb.so.1", "libx11-xcb1"),
    ("libdbus-1.so.3", "libdbus-1-3"),
    ("libGL.so.1", "libgl1"),
    ("libglib-2.0.so.0", "libglib2.0-0"),
])  # fmt: skip
def test_debian_package_of_a_library(soname, package):
    assert qt_platform.debian_package(soname) == package


def test_the_platform_qt_tries_first():
    assert qt_platform.platform_to_use({"QT_QPA_PLATFORM": "offscreen"}) == "offscreen"
    assert qt_platform.platform_to_use({"QT_QPA_PLATFORM": "wayland;xcb"}) == "wayland"
    assert qt_platform.platform_to_use({"QT_QPA_PLATFORM": "vnc:size=800x600"}) == "vnc"
    assert qt_platform.platform_to_use({"DISPLAY": ":0"}) == "xcb"
    assert qt_platform.platform_to_use({"WAYLAND_DISPLAY": "wayland-0", "XDG_SESSION_TYPE": "wayland"}) == "wayland"


def test_the_wheels_plugins_are_found():
    for name in ("xcb", "offscreen"):
        so = qt_platform.plugin_path(name)
        assert so is not None and so.name == f"libq{name}.so" and so.is_file()
    assert qt_platform.plugin_path("no-such-platform") is None


@pytest.fixture
def plugin_missing_a_library(tmp_path):
    """A plugin-like shared library that links ``libxcb-nothere.so.4``, which is then taken away."""
    gcc = require_program("gcc")
    (tmp_path / "dep.c").write_text("int nothere(void) { return 1; }\n")
    (tmp_path / "plugin.c").write_text("extern int nothere(void);\nint plugin(void) { return nothere(); }\n")
    dep = tmp_path / "libxcb-nothere.so.4"
    subprocess.run([gcc, "-shared", "-fPIC", "-Wl,-soname,libxcb-nothere.so.4", "-o", str(dep), str(tmp_path / "dep.c")],
                   check=True, timeout=60)
    plugin = tmp_path / "libqfake.so"
    subprocess.run([gcc, "-shared", "-fPIC", "-o", str(plugin), str(tmp_path / "plugin.c"), f"-L{tmp_path}",
                    "-l:libxcb-nothere.so.4"], check=True, timeout=60)
    dep.unlink()
    return plugin


def test_missing_libraries_are_named(plugin_missing_a_library):
    assert qt_platform.missing_libraries(plugin_missing_a_library) == ["libxcb-nothere.so.4"]
    assert qt_platform.missing_libraries(qt_platform.plugin_path("offscreen")) == []


def test_the_gui_command_names_what_is_missing_instead_of_aborting(plugin_missing_a_library, demo_files, monkeypatch,
                                                                   capsys):
    """Qt itself would print "could not load the Qt platform plugin" and abort (status 134); the command stops
    first with one line that names the library and the package to install."""
    from rehearse.cli import main

    monkeypatch.setattr(qt_platform, "plugin_path", lambda platform: plugin_missing_a_library)
    monkeypatch.setenv("QT_QPA_PLATFORM", "xcb")
    monkeypatch.setenv("DISPLAY", ":99")
    assert main(["gui", str(demo_files[0])]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "xcb platform cannot load: libxcb-nothere.so.4 is missing" in err
    assert "apt-get install libxcb-nothere4" in err and "QT_QPA_PLATFORM=offscreen" in err


def test_nothing_is_reported_when_the_plugin_loads():
    assert qt_platform.platform_problem({"QT_QPA_PLATFORM": "offscreen"}) is None
    assert qt_platform.platform_problem({"QT_QPA_PLATFORM": "xcb", "QT_PLUGIN_PATH": "/elsewhere"}) is None
