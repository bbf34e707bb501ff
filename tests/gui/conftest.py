"""Fixtures for the interface tests: offscreen Qt, the demo show (8 dancers, formations, segments) and a
step library from the bundled salsa takes."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # before pytest-qt makes the QApplication

import shutil
from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def no_modal_boxes(monkeypatch):
    """A message box would wait for a click for ever offscreen: fail the test instead."""
    from PySide6.QtWidgets import QMessageBox

    def refuse(*args, **kwargs):
        raise AssertionError(f"a modal message box was opened: {args[1:3]}")

    for name in ("question", "warning", "information", "critical"):
        monkeypatch.setattr(QMessageBox, name, refuse)


@pytest.fixture(scope="session")
def demo_files(tmp_path_factory) -> tuple[Path, Path]:
    """(show.json, steps/): the demo's group motion on a 32-measure song, and a library of annotated clips."""
    from rehearse.library import BUNDLED_DANCE_TAKES, StepLibrary
    from rehearse.music.timeline import Marker, TempoMap
    from rehearse.show.document import new_show, save_show
    from rehearse.stage.choreography import demo_group_motion
    from rehearse.stage.plan import evaluate, stored_plan

    root = tmp_path_factory.mktemp("gui-demo")
    base = TempoMap.constant(100, measures=32)
    tm = TempoMap(base.ticks_per_beat, base.tempos, base.meters,
                  (Marker("marker", "verse", 0), Marker("marker", "chorus", base.ticks_per_beat * 4 * 16)),
                  base.end_tick)
    with StepLibrary.from_takes(root / "steps", tm, [(p, 0.0) for p in BUNDLED_DANCE_TAKES]) as lib:
        for c in lib.clips():
            lead = "60_10" in c.id
            lib.annotate(c.id, step="salsa basic", style="lead" if lead else "follow", foot="L" if lead else "R")
    show = new_show(tm, 8, "Demo: salsa for eight")
    demo_group_motion(show)
    show.plan = stored_plan(evaluate(show))  # as `rehearse plan` and the demo leave it
    save_show(show, root / "show.json")
    return root / "show.json", root / "steps"


@pytest.fixture
def show_copy(demo_files, tmp_path) -> Path:
    """A fresh copy of the demo show for a test that edits and saves it."""
    dst = tmp_path / "show.json"
    shutil.copy(demo_files[0], dst)
    return dst


@pytest.fixture
def window(qtbot, show_copy, demo_files):
    """The main window on the demo show and library, shown (offscreen) at a fixed size."""
    from rehearse.gui.window import MainWindow

    w = MainWindow(show_copy, demo_files[1])
    w.ask = lambda question: True
    warned: list[str] = []
    w.warn = warned.append  # a modal box would block an offscreen test for ever
    w.resize(1500, 920)
    qtbot.addWidget(w)
    w.show()
    qtbot.waitExposed(w)
    qtbot.waitUntil(lambda: not w.editor.plan_pending(), timeout=10_000)  # the fresh plan after the stored one
    yield w
    w.editor.undo.setClean()  # close without the save question
    w.editor.discard_autosave()
    assert not warned, warned
