"""The choreographer's interface: steps mode, group mode, the music timeline, previews.

  rehearse gui                                   an empty 8-dancer show
  rehearse gui show.json --library steps/        the show and its step library
  rehearse show new --bpm 120 -o - | rehearse gui -     a show from stdin, opened untitled

Steps mode (Ctrl+1): the library's steps (names, variations, clip counts) on the
right, the selected clip as a figure in the centre; drag a step onto a group's
lane on the timeline, at the measure where it starts.  Group mode (Ctrl+2): the
stage from above with the dancers as circles and facing triangles; draw
formations with the mouse (polyline or polygon; density, pattern, symmetry), add
motion segments by dragging over measures of a lane (fixed, boundary with its
matching mode, a sketched path, a procedural attractor placed by click); Space
plays the plan, the red cursor scrubs it, feasibility warnings are marked on the
timeline and the stage.  The Synthesis tab runs `rehearse synth` and previews the
synthesized dancers in step with the music position.

Every edit can be undone (Ctrl+Z) and redone (Ctrl+Shift+Z); the show is saved
atomically (Ctrl+S, the old file kept as .bak) and autosaved to SHOW.json.autosave,
which is offered back when the show is opened after a crash.  A show read from
stdin (``-``) has no file to save back to: it opens untitled and unsaved, so
Ctrl+S asks where to save it, closing asks before dropping it, and nothing is
autosaved until it has a file.

  rehearse gui show.json --library steps/ --screenshot shots/

opens the window, switches through both modes, writes a picture of each as the
display shows it (shots/gui-steps.png, shots/gui-group.png) and quits: a check
that the interface starts on this machine's display (under Xvfb in the tests).
Before Qt starts, the system libraries its platform plugin needs are checked:
a missing one is named with its Debian package instead of Qt's abort.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, cast

from ..errors import RehearseError
from ..gui.qt_platform import platform_problem
from .streams import FOLDER, STDIN_NAME, is_stdio, readable

if TYPE_CHECKING:
    from PySide6.QtWidgets import QApplication

    from ..gui.window import MainWindow


class GuiError(RehearseError):
    """The interface cannot start: a missing show or library, or Qt not installed."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", nargs="?", metavar="SHOW.json",
                        help="the show to open (default: a new one); - reads it from stdin and opens it untitled: "
                             "Ctrl+S then asks where to save it")
    parser.add_argument("--library", metavar=FOLDER, help="the step library (a folder made by `rehearse library init`)")
    parser.add_argument("--mode", choices=("steps", "group"), default="steps", help="the mode to start in")
    parser.add_argument("--screenshot", metavar=FOLDER,
                        help="write a picture of each mode as the display shows it into FOLDER, then quit")


def run(args: argparse.Namespace) -> int:
    if is_stdio(args.show):  # read before Qt starts; the copy lives as long as the window
        with readable(args.show, ".json") as copy:
            return _run(args, copy)
    return _run(args, args.show)


def _run(args: argparse.Namespace, show_path: str | None) -> int:
    """The interface on the show at ``show_path`` (for ``-``, the temporary copy of stdin)."""
    if args.show and (show_path is None or not Path(show_path).is_file()):
        raise GuiError(f"{args.show}: no such show file (make one with `rehearse show new`)")
    if args.library and not Path(args.library).is_dir():
        raise GuiError(f"{args.library}: no such step library folder")
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
                                                 or os.environ.get("QT_QPA_PLATFORM")):
        raise GuiError("no display to open the window on (DISPLAY is not set); on a machine without one, "
                       "QT_QPA_PLATFORM=offscreen runs it invisibly")
    problem = platform_problem()  # Qt would abort the process (status 134) without saying what is missing
    if problem:
        raise GuiError(problem)
    try:
        from PySide6.QtWidgets import QApplication  # lazy: Qt loads only once the display and its libraries are there
    except ImportError as exc:  # a broken Qt install: say what is missing, in one line
        raise GuiError(f"the interface needs PySide6 and pyqtgraph ({exc})") from None
    from ..gui.window import MainWindow  # lazy: it imports Qt

    # a running instance is the widgets' QApplication (instance() is typed as its QCoreApplication base)
    app = cast("QApplication", QApplication.instance() or QApplication(["rehearse"]))
    app.setApplicationName("rehearse")
    win = MainWindow()
    if args.screenshot:  # nobody is there to answer: keep an autosave for later, warnings go to stderr
        win.ask = lambda question: False
        win.warn = lambda text: print(f"rehearse gui: {text}", file=sys.stderr)
    if args.library and not win.open_library(args.library):
        raise GuiError(win.statusBar().currentMessage())  # the library's own message names the folder
    if args.show and not win.open_show(show_path):
        raise GuiError(win.statusBar().currentMessage().replace(str(show_path), str(args.show)
                                                               if not is_stdio(args.show) else STDIN_NAME))
    if is_stdio(args.show):
        # no file behind it: untitled (Ctrl+S asks where), and unsaved (closing asks before dropping it)
        win.editor.path = None
        win.editor.undo.resetClean()
        win.editor.path_changed.emit()
    win.set_mode(args.mode)
    win.show()
    if args.screenshot:
        return _screenshots(app, win, Path(args.screenshot))
    return int(app.exec())


def _screenshots(app: QApplication, win: MainWindow, out: Path) -> int:
    """Both modes' pictures from the display, one line each (path, size in pixels, platform); then quit."""
    from ..gui.window import mode_pictures  # lazy: it imports Qt

    try:
        shots = mode_pictures(win, out, from_screen=True)
    except RehearseError as exc:
        raise GuiError(str(exc)) from None
    finally:
        win.editor.undo.setClean()  # nothing was edited: close without the save question
        win.close()
    from PySide6.QtGui import QImage  # lazy: Qt, as above

    for path in shots:
        img = QImage(str(path))
        print(f"{path}: {img.width()}x{img.height()} px on {app.platformName()}")
    return 0

