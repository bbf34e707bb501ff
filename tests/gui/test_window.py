"""The choreographer's interface, driven as a user would: drag steps, draw on the stage, undo, save, reopen."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from PySide6.QtCore import QPoint, QPointF, Qt
from PySide6.QtWidgets import QApplication

from rehearse.show.document import load_show
from rehearse.show.model import StepEntry
from rehearse.show.plan import PlanError, StoredPlan

pytestmark = pytest.mark.timeout(120)


# -- user actions ---------------------------------------------------------------------------


def drag_and_drop(source_tree, item, target, pos: QPoint) -> bool:
    """Drag ``item`` of a tree onto ``target``'s viewport at ``pos`` (what QDrag delivers, event by event)."""
    from PySide6.QtGui import QDragEnterEvent, QDragMoveEvent, QDropEvent

    mime = source_tree.mimeData([item])
    vp = target.viewport()
    args = (Qt.DropAction.CopyAction, mime, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier)
    def event(cls):
        try:
            return cls(QPointF(pos), *args)  # newer Qt: the QPoint constructors are deprecated
        except TypeError:
            return cls(pos, *args)  # older Qt (PySide6 >= 6.6 is allowed): QPoint only

    enter = event(QDragEnterEvent)
    QApplication.sendEvent(vp, enter)
    assert enter.isAccepted(), "the timeline refused the drag"
    move = event(QDragMoveEvent)
    QApplication.sendEvent(vp, move)
    drop = QDropEvent(QPointF(pos), *args)
    QApplication.sendEvent(vp, drop)
    return drop.isAccepted()


def click_stage(qtbot, stage, points, finish=True) -> None:
    """Click stage points (metres) with the mouse; Enter finishes a shape or path."""
    for x, y in points:
        qtbot.mouseClick(stage.viewport(), Qt.MouseButton.LeftButton, pos=stage.pixel_of(x, y))
    if finish:
        qtbot.keyClick(stage, Qt.Key.Key_Return)


def drag_over_measures(qtbot, timeline, lane: int, first: int, last: int) -> None:
    """Shift+drag: select measures of a lane even where segments already are (a plain drag moves them)."""
    vp = timeline.viewport()
    shift = Qt.KeyboardModifier.ShiftModifier
    qtbot.mousePress(vp, Qt.MouseButton.LeftButton, shift, timeline.pixel_of(first + 0.5, lane))
    qtbot.mouseRelease(vp, Qt.MouseButton.LeftButton, shift, timeline.pixel_of(last + 0.5, lane))


def saved(path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


# -- tests ----------------------------------------------------------------------------------


def test_a_new_show_without_a_file(qtbot):
    from rehearse.gui.window import MainWindow

    w = MainWindow()
    w.warn = pytest.fail
    qtbot.addWidget(w)
    qtbot.waitUntil(lambda: w.editor.plan is not None, timeout=10_000)
    assert len(w.editor.show.dancers) == 8 and w.windowTitle().startswith("untitled")
    assert w.timeline.place_step("all", 2, {"step": "walk", "measures": 2})
    assert w.editor.dirty and w.editor.autosave() is None  # nowhere to autosave before the first save
    asked = []
    w.ask = lambda q: asked.append(q) or False
    w.close()
    assert asked == ["Save the changes to the show before closing it?"]


def test_window_opens_in_under_two_seconds(demo_files, tmp_path):
    """From importing the interface to the painted window with the demo show, its plan and the library: < 2 s.

    Asserted on the process's CPU time, which other sessions' load on a shared machine does not inflate
    (the wall time is printed beside it; bench/gui.py measures it on a quiet machine).
    """
    show, steps = demo_files
    script = (
        "import time\n"
        "from PySide6.QtWidgets import QApplication\n"
        "app = QApplication([])\n"
        "t, c = time.perf_counter(), time.process_time()\n"
        "from rehearse.gui.window import MainWindow\n"
        f"w = MainWindow({str(show)!r}, {str(steps)!r})\n"
        "w.show(); app.processEvents(); w.grab()\n"
        "assert w.editor.plan is not None and len(w.editor.show.dancers) == 8\n"
        "assert w.steps_panel.tree.topLevelItemCount() == 1\n"
        "print(time.perf_counter() - t, time.process_time() - c)\n"
        "w.editor.undo.setClean()\n"
    )
    # as installed: with bytecode caches (this machine's PYTHONDONTWRITEBYTECODE would make every run compile
    # the package's ~200 modules from source, 0.5 s CPU no user pays); the first run writes them
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(QT_QPA_PLATFORM="offscreen", PYTHONPYCACHEPREFIX=str(tmp_path / "pycache"))
    runs = [tuple(map(float, subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                                            check=True, env=env, timeout=60).stdout.split()[-2:]))
            for _ in range(4)][1:]
    wall, cpu = min(r[0] for r in runs), min(r[1] for r in runs)
    print(f"window open: {wall:.2f} s wall, {cpu:.2f} s CPU (load {os.getloadavg()[0]:.1f})")
    assert cpu < 2.0


def test_help_does_not_import_qt():
    """`rehearse gui --help` (and so `rehearse --help`) stays fast: Qt (and numpy) are imported only when the
    window opens."""
    code = ("import sys, rehearse.cli as c; c.command_parser('gui'); "
            "print('PySide6' in sys.modules, 'pyqtgraph' in sys.modules, 'numpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False", "False"]


def test_build_a_show_by_dragging_and_drawing_then_save_and_reload(qtbot, window, show_copy, tmp_path):
    w = window
    tl, stage = w.timeline, w.stage
    # Steps mode: drag a variation of the step from the list onto measure 3 of the 'Everyone' lane.
    w.set_mode("steps")
    item = w.steps_panel.item_for("style lead, foot L")
    assert item is not None, "the library's variations are listed under the step"
    w.steps_panel.length.setValue(4)
    assert drag_and_drop(w.steps_panel.tree, item, tl, tl.pixel_of(3.4, tl.lane_index("all")))
    assert w.editor.show.steps == [StepEntry("all", "salsa basic", 3, 4, {"style": "lead", "foot": "L"})]
    assert any(b.kind == "step" and b.first == 3 and b.end == 7 for b in tl.blocks)
    # A second drop onto measure 5 replaces the part it covers.
    step_item = w.steps_panel.item_for("salsa basic")
    w.steps_panel.length.setValue(2)
    assert drag_and_drop(w.steps_panel.tree, step_item, tl, tl.pixel_of(5.2, 0))
    assert [(s.start_measure, s.measures) for s in w.editor.show.steps] == [(5, 2)]

    # Group mode: draw a polygon with the mouse, make it a grid, mirrored.
    w.set_mode("group")
    n_before = len(w.editor.show.formations)
    qtbot.mouseClick(w.formations.findChildren(type(w.formations.apply_btn))[1], Qt.MouseButton.LeftButton)
    assert stage.tool == "polygon"
    corners = [(-3.0, 1.0), (3.0, 1.0), (3.0, 5.0), (-3.0, 5.0)]
    click_stage(qtbot, stage, corners)
    assert len(w.editor.show.formations) == n_before + 1
    drawn = w.editor.show.formations[-1]
    assert drawn.shape.kind == "polygon"
    assert np.allclose(drawn.shape.points, corners, atol=0.05)  # a pixel is about 2 cm here
    w.formations.pattern.setCurrentText("grid")
    w.formations.mirror.setChecked(True)
    w.formations.spacing.setValue(1.5)
    qtbot.mouseClick(w.formations.apply_btn, Qt.MouseButton.LeftButton)
    drawn = w.editor.show.formations[-1]
    assert (drawn.pattern, drawn.spacing, drawn.mirror) == ("grid", 1.5, ((0.0, 0.0), (0.0, 8.0)))

    # A fixed segment in the drawn formation over measures 13-16 (drag over the lane, then Add).
    drag_over_measures(qtbot, tl, tl.lane_index("all"), 13, 16)
    assert w.segments.first.value() == 13 and w.segments.last.value() == 16
    w.segments.type.setCurrentText("fixed")
    w.segments.formation.setCurrentText(drawn.name)
    assert w.segments.add_from_fields()
    seg = next(s for s in w.editor.show.segments if s.measures == (13, 16))
    assert (seg.type, seg.formation) == ("fixed", drawn.name)

    # A sketched path over measures 17-18, drawn on the stage.
    drag_over_measures(qtbot, tl, tl.lane_index("all"), 17, 18)
    w.segments.type.setCurrentText("sketch")
    w.segments.add_from_fields()
    assert stage.tool == "path"
    click_stage(qtbot, stage, [(0.0, 3.0), (1.0, 3.6), (2.0, 3.2)])
    seg = next(s for s in w.editor.show.segments if s.measures == (17, 18))
    assert seg.type == "sketch" and np.allclose(seg.path, [(0.0, 3.0), (1.0, 3.6), (2.0, 3.2)], atol=0.05)

    # A procedural rule over measures 25-28 with its attractor placed by a click.
    drag_over_measures(qtbot, tl, tl.lane_index("all"), 25, 28)
    w.segments.type.setCurrentText("procedural")
    w.segments.add_from_fields()
    assert stage.tool == "attractor"
    click_stage(qtbot, stage, [(1.5, 6.0)], finish=False)
    seg = next(s for s in w.editor.show.segments if s.measures == (25, 28))
    assert seg.rules[0].kind == "attract" and np.allclose(seg.rules[0].point, (1.5, 6.0), atol=0.05)

    # The plan follows the edits through the stage API: at the end of measure 16 everyone stands on a grid mark.
    plan = w.editor.regenerate_plan()
    assert plan is not None, w.editor.plan_error
    pos, _ = plan.at_measure_end(16)
    from rehearse.stage.formations import layout

    marks = layout(drawn, 8).positions
    assert np.abs(pos[:, None, :] - marks[None]).sum(axis=2).min(axis=1).max() < 0.05

    # Save (atomic, through the show module), reload, same document.
    assert w.save()
    on_disk = saved(show_copy)
    assert on_disk == w.editor.document()
    assert load_show(show_copy).to_json() == on_disk
    assert (show_copy.with_name(show_copy.name + ".bak")).is_file()
    from rehearse.gui.window import MainWindow

    again = MainWindow()
    again.warn = pytest.fail
    qtbot.addWidget(again)
    assert again.open_show(show_copy)
    assert again.editor.document() == on_disk


def test_undo_and_redo_every_edit(qtbot, window):
    w = window
    ed = w.editor

    def authored() -> dict:  # the derived plan is not part of undo; compare the authored parts
        d = ed.document()
        d.pop("plan")
        return d

    states = [authored()]
    w.timeline.set_mode("steps")
    w.timeline.place_step("all", 1, {"step": "salsa basic", "measures": 2})
    states.append(authored())
    assert w.groups.split("all", "halves")
    states.append(authored())
    sub = ed.show.groups[0].subgroups[0].id
    assert w.groups.rename(sub, "the front line")
    states.append(authored())
    w.formations.add_drawn("polyline", [[-2, 2], [0, 3], [2, 2]])
    states.append(authored())
    w.segments.set_span("all", 1, 2)
    w.segments.type.setCurrentText("boundary")
    w.segments.formation.setCurrentText("ring")
    w.segments.matching.setCurrentText("bottleneck")
    assert w.segments.add_from_fields()
    states.append(authored())
    assert ed.undo.count() == 5
    for i in range(5, 0, -1):
        w.undo_action.trigger()
        assert authored() == states[i - 1], f"undo to state {i - 1}"
    assert not ed.dirty
    for i in range(1, 6):
        w.redo_action.trigger()
        assert authored() == states[i], f"redo to state {i}"
    assert ed.undo.undoText().startswith("Add boundary segment")
    # the menus show the shortcuts
    assert w.undo_action.shortcut().toString() == "Ctrl+Z"
    texts = {a.text().replace("&", ""): a.shortcut().toString() for m in w.menuBar().findChildren(type(
        w.menuBar().actions()[0].menu())) for a in m.actions()}
    assert texts["Group Mode"] == "Ctrl+2" and texts["Save"] == "Ctrl+S" and texts["Play / Pause"] == "Space"


def test_an_invalid_edit_is_refused_and_changes_nothing(window):
    ed = window.editor
    before = ed.document()
    messages = []
    ed.message.connect(messages.append)
    assert not ed.edit("step for nobody", lambda show: show.steps.append(
        StepEntry("nobody", "x", 1, 1)))
    assert ed.document() == before and ed.undo.count() == 0
    assert "unknown group or dancer" in messages[-1]


def test_autosave_is_offered_back_on_open(qtbot, window, show_copy):
    w = window
    w.groups.split("all", "alternate")
    edited = w.editor.document()
    auto = w.editor.autosave()
    assert auto is not None and auto.name == "show.json.autosave"
    assert saved(show_copy)["groups"][0]["subgroups"] == []  # the show itself is untouched
    from rehearse.gui.window import MainWindow

    other = MainWindow()
    other.warn = pytest.fail
    qtbot.addWidget(other)
    asked = []
    other.ask = lambda q: asked.append(q) or True
    assert other.open_show(show_copy)
    assert asked and "autosave" in asked[0]
    assert other.editor.document()["groups"] == edited["groups"]
    assert other.editor.dirty
    other.editor.undo.undo()  # back to the file on disk
    assert other.editor.document()["groups"] == saved(show_copy)["groups"]
    other.editor.undo.setClean()
    # declining keeps the file as it is
    third = MainWindow()
    third.warn = pytest.fail
    qtbot.addWidget(third)
    third.ask = lambda q: False
    third.open_show(show_copy)
    assert third.editor.document()["groups"] == saved(show_copy)["groups"]


def test_closing_with_unsaved_changes_where_nobody_can_answer_keeps_them(qtbot, show_copy, demo_files):
    """Offscreen (a script, CI) no message box can be answered: closing neither blocks nor loses the edit;
    it stays in the autosave, which the next open offers back."""
    from rehearse.gui.window import MainWindow

    w = MainWindow(show_copy, demo_files[1])  # its own ask and warn, as a user's window has
    qtbot.addWidget(w)
    qtbot.waitUntil(lambda: not w.editor.plan_pending(), timeout=10_000)
    before = show_copy.read_bytes()
    w.groups.split("all", "alternate")
    assert w.editor.dirty
    w.close()  # the autouse fixture fails the test if a box opens
    assert show_copy.read_bytes() == before
    kept = json.loads((show_copy.parent / "show.json.autosave").read_text(encoding="utf-8"))
    assert kept["groups"][0]["subgroups"] != []


def test_group_hierarchy_create_split_rename(window):
    w = window
    assert w.groups.new_group("all", "soloists", ["d1", "d2"])
    assert w.groups.split("all", "stage sides")
    all_ = w.editor.show.groups[0]
    names = [g.name for g in all_.subgroups]
    assert names[0] == "soloists" and any("stage left" in n for n in names)
    left = next(g for g in all_.subgroups if "stage left" in g.name)
    pos = w.positions_by_dancer()
    assert left.members and all(pos[d][0] > 0 for d in left.members)
    assert w.groups.rename(left.id, "SL crew")
    assert w.editor.show.group(left.id).name == "SL crew"
    assert w.groups.tree.topLevelItem(0).childCount() == 3
    # a subgroup gets its own lane on the timeline, under its parent
    assert [ln.id for ln in w.timeline.lanes][:2] == ["all", all_.subgroups[0].id]


def test_feasibility_warnings_are_marked_on_timeline_and_stage(window):
    w = window
    w.set_mode("group")
    plan = w.editor.plan
    assert plan is not None and plan.warnings, "the demo's crossings give the plan some warnings"
    assert w.warnings.count() == len(plan.warnings)
    w.warnings.itemDoubleClicked.emit(w.warnings.item(0))
    assert w.stage.current_measure() == plan.warnings[0].measure
    marks = w.timeline.warning_marks.data
    # each warning on the warnings row and on the one lane, 'all', which every dancer is in; hover shows its message
    assert w.timeline.lanes[0].id == "all" and len(w.timeline.lanes) == 1
    assert sorted(marks["data"]) == sorted(x.message for x in plan.warnings for _ in range(2))
    assert sorted(set(marks["y"])) == [0.9, w.timeline.lane_y(1)]
    warn = plan.warnings[0]
    tm = w.editor.show.music.tempo_map
    w.set_position(float(tm.measure_beat_to_seconds(warn.measure, 2.0)))
    x, y = w.stage.warn_marks.getData()
    assert len(x) >= 1
    pos, _, _ = w.stage.positions()
    i = plan.dancers.index(warn.dancer)
    assert np.min(np.hypot(x - pos[i, 0], y - pos[i, 1])) < 1e-6


def test_scrubbing_moves_the_dancers_along_the_plan(qtbot, window):
    w = window
    w.set_mode("group")
    w.formations.select("ring")
    plan = w.editor.plan
    tm = w.editor.show.music.tempo_map
    for m in (4, 10, 20):
        w.timeline.cursor.setValue(m + 1.0)  # the downbeat after measure m = the end of measure m
        pos, _, _ = w.stage.positions()
        want, _ = plan.at_measure_end(m)
        assert np.allclose(pos, want, atol=1e-3), m
        assert abs(w.seconds - float(tm.measure_start_s(m + 1))) < 1e-6
        # each name rides under its dancer's circle; the selected formation's overlay stays drawn
        at = {t.toPlainText(): (t.pos().x(), t.pos().y()) for t in w.stage.labels}
        assert sorted(at) == sorted(plan.dancers)
        assert all(abs(at[d][0] - pos[i, 0]) < 1e-6 and abs(at[d][1] - (pos[i, 1] - plan.radius[i])) < 1e-6
                   for i, d in enumerate(plan.dancers)), m
        assert w.stage._overlay, "the formation overlay is drawn"
    w.set_position(0.0)
    w.play(True)
    qtbot.wait(300)
    w.play(False)
    assert 0.15 < w.seconds < 1.5


def test_clip_preview_is_a_standing_figure(window):
    w = window
    w.set_mode("steps")
    item = w.steps_panel.item_for("style follow, foot R").child(0)
    w.steps_panel.tree.setCurrentItem(item)
    view = w.clip_view
    view.play(False)
    assert view.figures and view.figures[0].name == item.text(0)
    x, h = view.curves[0].getData()
    height = float(h.max() - h.min())
    assert 1.0 < height < 2.2, height  # metres, through the library's scale
    assert float(x.max() - x.min()) > 0.3  # seen from the front: shoulders and arms spread across


def test_screenshots_of_both_modes(qtbot, window, out_dir):
    w = window
    w.set_mode("steps")
    w.timeline.place_step("all", 1, {"step": "salsa basic", "measures": 4, "constraints": {"style": "lead"}})
    w.timeline.place_step("all", 5, {"step": "salsa basic", "measures": 4, "constraints": {"style": "follow"}})
    w.steps_panel.tree.setCurrentItem(w.steps_panel.item_for("style lead, foot L").child(0))
    w.clip_view.play(False)
    w.clip_view.set_frame(40)
    qtbot.wait(50)
    steps = w.grab()
    steps.save(str(out_dir / "steps-mode.png"))
    w.set_mode("group")
    w.formations.select("ring")
    tm = w.editor.show.music.tempo_map
    travel = next(i for i, s in enumerate(w.editor.show.segments) if s.type == "sketch")
    w.timeline.selected = ("segment", travel)
    w.timeline.block_selected.emit("segment", travel)  # as a click on its block does: the path shows on stage
    w.set_position(float(tm.measure_beat_to_seconds(13, 1.0)))
    qtbot.wait(50)
    group = w.grab()
    group.save(str(out_dir / "group-mode.png"))
    for img in (steps, group):
        assert img.width() >= 1400 and img.height() >= 850
    # the stage's wings are grey rectangles; a wing pixel in the group-mode picture is grey
    px = w.stage.mapTo(w, w.stage.pixel_of(w.editor.show.stage.wings[0].x, w.editor.show.stage.wings[0].y))
    c = group.toImage().pixelColor(px.x(), px.y() + 12)
    assert abs(c.red() - c.green()) < 8 and abs(c.green() - c.blue()) < 8 and 100 < c.red() < 170


def test_feedback_and_progress_are_read_from_synthesis_output():
    from rehearse.gui.synthesis import feedback_lines, progress_of

    assert progress_of("[3/8] d3: 9217 frames") == pytest.approx(3 / 8)
    assert progress_of("rendering 40%") == pytest.approx(0.4)
    assert progress_of("library: 8 clips") is None
    # what `rehearse synth --feedback` writes: the report's feedback list and the Markdown made from the same objects
    from rehearse.synth.sequencing import Feedback
    from rehearse.synth.synthesis import DancerFeedback, Synthesis

    jazz = "record 'salsa basic' in style jazz"
    fbs = [DancerFeedback("d5", 1, 4, Feedback("no clip", ["p"], [jazz, "record a turn"])),
           DancerFeedback("d6", 1, 4, Feedback("no clip", ["p"], [jazz]))]
    report = {"dancers": {"d5": {"exact": False, "feedback": [fbs[0].to_json()]}},
              "feedback": [f.to_json() for f in fbs]}
    md = Synthesis({}, report, fbs).record_list()
    # each suggestion once, with its dancer (the Markdown repeats the report's suggestions)
    assert feedback_lines(report, md) == [f"d5: {jazz}", "d5: record a turn", f"d6: {jazz}"]
    assert feedback_lines({}, md) == [jazz, "record a turn"]  # no report: the Markdown's checklist
    assert feedback_lines({"feedback": []}, "# To record\n\nNothing: every dancer's steps can be danced exactly.\n") == []


def test_resynthesize_and_watch_from_the_window(qtbot, window, out_dir):
    """Change a step, resynthesize through `rehearse synth`, get the to-record list and watch the dancers."""
    w = window
    assert w.synth.run_btn.isEnabled(), w.synth.status.text()  # a library is open: synthesis can run
    assert w.groups.split("all", "halves")
    first, second = w.editor.show.groups[0].subgroups
    w.set_mode("steps")
    tl = w.timeline
    lead = w.steps_panel.item_for("style lead, foot L")
    w.steps_panel.length.setValue(4)
    assert drag_and_drop(w.steps_panel.tree, lead, tl, tl.pixel_of(1.5, tl.lane_index(first.id)))
    # the second half asks for a variation nobody recorded: synthesis answers with what to record
    w.timeline.place_step(second.id, 1, {"step": "salsa basic", "measures": 4, "constraints": {"style": "jazz"}})
    with qtbot.waitSignal(w.synth.finished, timeout=180_000):
        assert w.synth.run()
        assert not w.synth.run_btn.isEnabled()
    assert not w.editor.dirty, "the show was saved for synthesis to read"
    items = [w.synth.feedback.item(i).text() for i in range(w.synth.feedback.count())]
    assert items and any("jazz" in t for t in items), items
    assert w.synth.bar.value() > 0
    names = sorted(f.name for f in w.synth.preview.figures)
    assert names == sorted(first.members), names
    # the preview follows the music position, on the same stage positions as the plan
    tm = w.editor.show.music.tempo_map
    w.set_position(float(tm.measure_start_s(3)))
    pos, _, _ = w.stage.positions()
    fig = w.synth.preview.figures[0]
    i = w.editor.show.dancer_ids.index(fig.name)
    frame = w.synth.preview.frame
    assert frame == round((tm.measure_start_s(3) - tm.measure_start_s(1)) / fig.frame_time)
    root = fig.points[frame, 0]
    assert np.hypot(root[0] - pos[i, 0], root[1] - pos[i, 1]) < 0.5  # the pelvis over the planned mark
    w.tabs.setCurrentWidget(w.synth)
    w.set_mode("group")
    w.tabs.setCurrentWidget(w.synth)
    qtbot.wait(50)
    w.grab().save(str(out_dir / "synthesis.png"))


def test_the_command_opens_the_window(demo_files):
    """`rehearse gui SHOW --library DIR --mode group` opens the window on them; a missing show is a one-line error.

    Run in its own process: the command runs Qt's event loop until the window closes."""
    show, steps = demo_files
    script = (
        "import sys\n"
        "from PySide6.QtCore import QTimer\n"
        "from PySide6.QtWidgets import QApplication\n"
        "from rehearse.cli import main\n"
        "app = QApplication([])\n"
        "def look():\n"
        "    w = [w for w in QApplication.topLevelWidgets() if type(w).__name__ == 'MainWindow'][0]\n"
        "    print(w.windowTitle()); print(','.join(ln.id for ln in w.timeline.lanes))\n"
        "    w.editor.undo.setClean(); w.close()\n"
        "QTimer.singleShot(500, look)\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
    run = subprocess.run([sys.executable, "-c", script, "gui", str(show), "--library", str(steps), "--mode", "group"],
                         capture_output=True, text=True, env=env, timeout=60)
    assert run.returncode == 0, run.stderr
    title, lanes = run.stdout.splitlines()[-2:]
    assert "show.json" in title and "Group mode" in title
    assert lanes == "all"
    bad = subprocess.run([sys.executable, "-m", "rehearse", "gui", str(show.with_name("nope.json"))],
                         capture_output=True, text=True, env=env, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "nope.json: no such show file" in bad.stderr
    # a folder that is not a step library: one line naming the folder once
    notlib = show.parent / "not-a-library"
    notlib.mkdir(exist_ok=True)
    bad = subprocess.run([sys.executable, "-m", "rehearse", "gui", "--library", str(notlib)],
                         capture_output=True, text=True, env=env, timeout=60)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
    assert bad.stderr.count(str(notlib)) == 1 and "not a step library" in bad.stderr, bad.stderr


def test_demo_screenshots(demo_files, out_dir):
    from rehearse.gui.window import demo_screenshots

    line = demo_screenshots(demo_files[0], demo_files[1], out_dir)
    assert line.startswith("gui: 8 dancers") and "9 segments" in line
    assert (out_dir / "gui-steps.png").stat().st_size > 20_000
    assert (out_dir / "gui-group.png").stat().st_size > 20_000


def test_change_an_existing_formation_by_redrawing_it(qtbot, window):
    """The demo's line, redrawn as a diagonal with the mouse: every segment using it follows."""
    w = window
    w.set_mode("group")
    w.formations.select("line")
    qtbot.mouseClick(next(b for b in w.formations.findChildren(type(w.formations.apply_btn))
                          if b.text() == "Redraw selected"), Qt.MouseButton.LeftButton)
    assert w.stage.tool == "polyline"
    click_stage(qtbot, w.stage, [(-4.0, 1.5), (4.0, 5.5)])
    line = next(f for f in w.editor.show.formations if f.name == "line")
    assert line.shape.kind == "polyline" and np.allclose(line.shape.points, [[-4, 1.5], [4, 5.5]], atol=0.05)
    hold = next(s for s in w.editor.show.segments if s.formation == "line")
    w.set_position(float(w.editor.show.music.tempo_map.measure_start_s(hold.last)))
    plan = w.editor.regenerate_plan()
    pos, _ = plan.at_measure_end(hold.last)
    # everyone stands on the drawn diagonal y = 3.5 + x / 2
    assert np.allclose(pos[:, 1], 3.5 + pos[:, 0] / 2, atol=0.05)
    # the stage shows the new plan at once, at the music position
    x, y = w.stage.circles.getData()
    now, _ = plan.at(w.seconds)
    assert np.allclose(x, now[0, :, 0]) and np.allclose(y, now[0, :, 1])
    w.undo_action.trigger()
    assert next(f for f in w.editor.show.formations if f.name == "line").shape.kind == "line"


def test_save_where_the_dancers_stand_as_a_formation(window):
    w = window
    w.set_mode("group")
    tm = w.editor.show.music.tempo_map
    w.set_position(float(tm.measure_start_s(12)))
    pos, fac, _ = w.stage.positions()
    assert w.formations.add_from_positions(pos, fac)
    f = w.editor.show.formations[-1]
    assert f.shape.kind == "points" and np.allclose(f.shape.points, pos, atol=1e-3)


@pytest.mark.parametrize("seed", range(3))
def test_malformed_show_files_give_one_line_errors(tmp_path, seed):
    """Whatever is in the file, opening it for editing raises the show module's one-line error or works."""
    from hypothesis import given, settings
    from hypothesis import seed as hypothesis_seed
    from hypothesis import strategies as st

    from rehearse.errors import RehearseError
    from rehearse.gui.editing import load_for_editing

    path = tmp_path / f"fuzz-{seed}.json"
    leaf = st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8)
    doc = st.recursive(leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c,
                                                                                    max_size=4), max_leaves=20)

    @hypothesis_seed(seed)  # three different, reproducible runs
    @settings(max_examples=60, deadline=None, database=None)
    @given(st.one_of(st.binary(max_size=200), doc.map(lambda d: json.dumps(d).encode()),
                     st.fixed_dictionaries({"version": st.just(1), "plan": doc}).map(lambda d: json.dumps(d).encode())))
    def check(data: bytes) -> None:
        path.write_bytes(data)
        try:
            load_for_editing(path)
        except RehearseError as exc:
            msg = str(exc)
            assert "\n" not in msg and str(path) in msg

    check()


def test_a_broken_stored_plan_is_ignored_and_rebuilt(demo_files):
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from rehearse.gui.editing import stored_plan

    show = load_show(demo_files[0])
    good = show.plan
    assert stored_plan(show) is not None
    nums = st.floats(allow_nan=True, allow_infinity=True) | st.integers() | st.text(max_size=3)

    @settings(max_examples=80, deadline=None, database=None)
    @given(st.fixed_dictionaries({"dancers": st.lists(st.sampled_from(show.dancer_ids), max_size=9) | nums,
                                  "fps": nums, "frames": st.dictionaries(st.sampled_from(show.dancer_ids),
                                                                         st.lists(st.lists(nums, max_size=4),
                                                                                  max_size=3), max_size=8) | nums,
                                  "warnings": st.lists(st.dictionaries(st.text(max_size=6), nums), max_size=2)}))
    def check(plan) -> None:
        try:
            show.plan = StoredPlan.from_json(plan)
        except PlanError:  # refused as it is read: load_for_editing leaves it out and the editor regenerates it
            return
        p = stored_plan(show)  # never raises: a plan it cannot use is None (and gets regenerated)
        assert p is None or (p.positions.shape[1] == len(show.dancers) and np.isfinite(p.positions).all())

    check()
    show.plan = good


def test_move_a_step_and_a_segment_by_dragging_their_blocks(qtbot, window):
    w = window
    tl = w.timeline
    w.set_mode("steps")
    assert tl.place_step("all", 3, {"step": "salsa basic", "measures": 2})
    vp = tl.viewport()
    qtbot.mousePress(vp, Qt.MouseButton.LeftButton, pos=tl.pixel_of(3.5, 0))
    qtbot.mouseRelease(vp, Qt.MouseButton.LeftButton, pos=tl.pixel_of(7.5, 0))
    assert [(s.start_measure, s.measures) for s in w.editor.show.steps] == [(7, 2)]
    w.set_mode("group")
    bow = len(w.editor.show.segments) - 1
    first, last = w.editor.show.segments[bow].measures
    qtbot.mousePress(vp, Qt.MouseButton.LeftButton, pos=tl.pixel_of(first + 0.5, 0))
    qtbot.mouseRelease(vp, Qt.MouseButton.LeftButton, pos=tl.pixel_of(first + 5.5, 0))
    assert w.editor.show.segments[bow].measures == (first, last)  # kept inside the song's last measure
    w.undo_action.trigger()
    assert w.editor.show.steps[0].start_measure == 3


def test_a_formation_named_by_a_part_of_a_boundary_is_kept_and_renamed_with_it(window):
    """A boundary into sub-formations names its formations inside ``to``: delete refuses, rename follows."""
    w = window
    ed = w.editor
    assert w.groups.split("all", "halves")
    front, back = (g.id for g in ed.show.groups[0].subgroups)
    i = next(k for k, s in enumerate(ed.show.segments) if s.to == ((None, "wedge"),))

    def split(show) -> None:
        show.segments[i] = replace(show.segments[i], to=((front, "wedge"), (back, "ring")))

    assert ed.edit("Split the wedge", split)
    messages: list[str] = []
    ed.message.connect(messages.append)
    w.formations.select("wedge")
    assert not w.formations.delete_current()
    assert "wedge" in [f.name for f in ed.show.formations]
    assert "into the wedge" in messages[-1]
    assert w.formations.rename("wedge", "arrow")
    assert [f for _, f in ed.show.segments[i].to] == ["arrow", "ring"]
    assert ed.document()["segments"][i]["to"] == [{"group": front, "formation": "arrow"},
                                                  {"group": back, "formation": "ring"}]
    assert ed.regenerate_plan() is not None and ed.plan_error is None, ed.plan_error


def test_a_dropped_variation_fills_the_length_its_row_shows(window):
    """With "drop fills: clip length", a step or variation fills its most common clip length, the number listed."""
    from types import SimpleNamespace

    def clip(cid: str, measures: int) -> SimpleNamespace:
        return SimpleNamespace(id=cid, step="turn", style="lead", foot="L", start_pose=None, end_pose=None,
                               measure_count=measures)

    lib = SimpleNamespace(root="mixed", clips=lambda: [clip("a", 2), clip("b", 4), clip("c", 4)], video_clips=lambda: [])
    panel = window.steps_panel
    panel.set_library(lib)
    panel.length.setValue(0)
    for text in ("turn", "style lead, foot L"):
        item = panel.item_for(text)
        assert item.text(2) == "4"
        payload = json.loads(bytes(panel.tree.mimeData([item]).data("application/x-rehearse-step")).decode())
        assert payload["measures"] == 4, text


def test_the_video_only_row_fills_the_length_of_its_own_takes(window):
    """A step's video-only row shows and fills its takes' common length, not that of the step's last variation."""
    from types import SimpleNamespace

    def clip(cid: str, measures: int, style: str | None = "lead") -> SimpleNamespace:
        return SimpleNamespace(id=cid, step="turn", style=style, foot=None, start_pose=None, end_pose=None,
                               measure_count=measures)

    lib = SimpleNamespace(root="mixed", clips=lambda: [clip("a", 2), clip("b", 4, "follow")],
                          video_clips=lambda: [clip("v1", 3, None), clip("v2", 3, None), clip("v3", 1, None)])
    panel = window.steps_panel
    panel.set_library(lib)
    panel.length.setValue(0)
    item = panel.item_for("video only (not synthesizable)")
    assert item.parent().text(0) == "turn" and item.text(1) == "3" and item.text(2) == "3"
    payload = json.loads(bytes(panel.tree.mimeData([item]).data("application/x-rehearse-step")).decode())
    assert payload == {"step": "turn", "measures": 3, "constraints": {}}


def test_saving_where_the_file_cannot_be_written_says_why_and_keeps_the_show(window, tmp_path):
    w = window
    where = w.editor.path
    warned: list[str] = []
    w.warn = warned.append
    (tmp_path / "a-file").write_text("not a folder")
    assert w.groups.split("all", "halves")
    assert not w.save(tmp_path / "a-file" / "show.json")  # Save As into a "folder" that is a file
    assert len(warned) == 1 and "a-file" in warned[0]
    assert w.editor.path == where and w.editor.dirty
    assert w.save() and not w.editor.dirty and saved(where)["groups"][0]["subgroups"]


def test_the_song_markers_stand_on_their_measures(window):
    """The demo song's markers, 'verse' on the downbeat of measure 1 and 'chorus' on measure 17."""
    import pyqtgraph as pg

    tl = window.timeline
    lines = sorted(float(it.value()) for it in tl._items if isinstance(it, pg.InfiniteLine))
    texts = {it.toPlainText(): float(it.pos().x()) for it in tl._items if isinstance(it, pg.TextItem)}
    assert lines == pytest.approx([1.0, 17.0])
    assert texts["verse"] == pytest.approx(1.05) and texts["chorus"] == pytest.approx(17.05)


def test_an_attractor_placed_for_a_selected_procedural_segment_is_added_to_its_rules(qtbot, window):
    w = window
    w.set_mode("group")
    i = next(k for k, s in enumerate(w.editor.show.segments) if s.type == "procedural")
    rules_before = len(w.editor.show.segments[i].rules)
    w.segments.select(i)
    w.segments.strength.setValue(2.5)
    qtbot.mouseClick(w.segments.attr_btn, Qt.MouseButton.LeftButton)
    assert w.stage.tool == "attractor"
    click_stage(qtbot, w.stage, [(-2.0, 4.0)], finish=False)
    assert w.stage.tool is None
    rules = w.editor.show.segments[i].rules
    assert len(rules) == rules_before + 1
    assert rules[-1].kind == "attract" and rules[-1].strength == 2.5
    assert np.allclose(rules[-1].point, (-2.0, 4.0), atol=0.05)
    assert w.editor.undo.undoText().startswith("Place an attractor")
