"""The main window: steps mode and group mode over one music timeline (paper figures 5 and 6).

Layout: the mode's view in the centre (the selected clip as a figure in steps mode,
the stage from above in group mode), the panels on the right (steps, formations,
segments, groups, synthesis), the timeline along the bottom.  Every edit is an
undo step; the menus show the keyboard shortcuts.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import shiboken6
from PySide6.QtCore import QCoreApplication, QDeadlineTimer, QElapsedTimer, QEventLoop, Qt, QTimer
from PySide6.QtGui import QAction, QColor, QGuiApplication, QKeySequence
from PySide6.QtWidgets import (
    QApplication,
    QFileDialog,
    QInputDialog,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QMainWindow,
    QMessageBox,
    QSplitter,
    QStackedWidget,
    QTabWidget,
)

from ..errors import RehearseError
from ..footage import Footage
from ..library import StepLibrary
from ..record.recovery import recover_pending
from .editing import ShowEditor
from .figure import figure_of, make_clip_view
from .footage_view import ClipFootagePane
from .panels import FormationPanel, GroupPanel, SegmentPanel, StepPanel
from .stage_view import StageView
from .synthesis import SynthPanel
from .timeline import TimelineView, song_analysis
from .versions import ChangesDialog, ReportDialog, compare_shows, refit_show, venue_for

PLAY_FPS = 30


class _NobodyToAsk(Exception):
    """A question for the user where no one can see a message box (the offscreen platform)."""


def _someone_can_answer() -> bool:
    return QGuiApplication.platformName() != "offscreen"


class MainWindow(QMainWindow):
    """The choreographer's window.  ``ask`` answers yes/no questions (tests replace it)."""

    def __init__(self, show_path: str | Path | None = None, library: str | Path | None = None) -> None:
        super().__init__()
        self.editor = ShowEditor(parent=self)
        self.library: StepLibrary | None = None
        self.ask = self._ask  # yes/no questions and warnings go through these two (tests replace them)
        self.warn = self._warn
        self.mode = "steps"
        self.song_warned = False  # the analysis of the show's recording warned (the warnings tab shows in every mode)
        self.seconds = 0.0
        self.resize(1500, 920)

        self.timeline = TimelineView(self.editor)
        self.stage = StageView(self.editor)
        clip_widget, self.clip_view = make_clip_view()
        self.clip_footage = ClipFootagePane(clip_widget, self.clip_view)  # the clip's video beside it, a slider
        self.centre = QStackedWidget()
        self.centre.addWidget(self.clip_footage)
        self.centre.addWidget(self.stage)

        self.tabs = self._panels()
        self.setCentralWidget(self._splitters())

        self.where = QLabel()
        self.statusBar().addPermanentWidget(self.where)
        self._menus()
        self._wire()
        self.set_mode("steps")
        if library:
            self.open_library(library)
        if show_path:
            self.open_show(show_path)
        else:
            self.editor.schedule_plan()
        self._title()
        self.set_position(self.timeline.measure_to_seconds(1.0))

    def _panels(self) -> QTabWidget:
        """The tabs on the right: steps, formations, segments, warnings, groups, synthesis."""
        self.steps_panel = StepPanel(self.editor)
        self.formations = FormationPanel(self.editor)
        self.segments = SegmentPanel(self.editor)
        self.groups = GroupPanel(self.editor, self.positions_by_dancer)
        self.formations.positions = lambda: self.stage.positions()[:2]
        self.synth = SynthPanel(self.editor)
        self.warnings = QListWidget()
        self.warnings.setToolTip("what the song's analysis warned, and the plan's feasibility warnings; double-click one "
                                 "to go to its measure")
        self.warnings.itemDoubleClicked.connect(self._go_to_warning)
        tabs = QTabWidget()
        for w, name in ((self.steps_panel, "Steps"), (self.formations, "Formations"), (self.segments, "Segments"),
                        (self.warnings, "Warnings"), (self.groups, "Groups"), (self.synth, "Synthesis")):
            tabs.addTab(w, name)
        tabs.setMinimumWidth(440)
        return tabs

    def _splitters(self) -> QSplitter:
        """The mode's view beside the tabs, over the timeline."""
        top = QSplitter(Qt.Orientation.Horizontal)
        top.addWidget(self.centre)
        top.addWidget(self.tabs)
        top.setStretchFactor(0, 3)
        top.setStretchFactor(1, 1)
        top.setSizes([1020, 480])
        main = QSplitter(Qt.Orientation.Vertical)
        main.addWidget(top)
        main.addWidget(self.timeline)
        main.setStretchFactor(0, 3)
        main.setStretchFactor(1, 1)
        main.setSizes([620, 300])
        return main

    # -- menus and shortcuts ------------------------------------------------------------------

    def _action(self, menu, text: str, slot, shortcut=None, tip: str = "") -> QAction:
        a = QAction(text, self)
        if shortcut is not None:
            a.setShortcut(QKeySequence(shortcut))
        a.setStatusTip(tip)
        a.triggered.connect(slot)
        menu.addAction(a)
        return a

    def _menus(self) -> None:
        mb = self.menuBar()
        f = mb.addMenu("&File")
        self._action(f, "&Open Show…", self._open_dialog, QKeySequence.StandardKey.Open)
        self._action(f, "Open Step &Library…", self._library_dialog, "Ctrl+L")
        self._action(f, "&Save", lambda: self.save(), QKeySequence.StandardKey.Save)
        self._action(f, "Save &As…", self._save_as_dialog, "Ctrl+Shift+S")
        f.addSeparator()
        self._action(f, "&Compare with Earlier Version…", self._compare_dialog,
                     tip="what changed for each dancer since another version of this show, and their sheets")
        self._action(f, "&Refit to Another Stage…", self._refit_dialog,
                     tip="this show on a stage of another size or a venue file, saved as a new show")
        f.addSeparator()
        self._action(f, "&Quit", self.close, QKeySequence.StandardKey.Quit)
        e = mb.addMenu("&Edit")
        self.undo_action = self.editor.undo.createUndoAction(self, "&Undo")
        self.undo_action.setShortcut(QKeySequence.StandardKey.Undo)
        self.redo_action = self.editor.undo.createRedoAction(self, "&Redo")
        self.redo_action.setShortcuts([QKeySequence("Ctrl+Shift+Z"), QKeySequence("Ctrl+Y")])
        e.addAction(self.undo_action)
        e.addAction(self.redo_action)
        e.addSeparator()
        self._action(e, "&Delete Selected", self.delete_selected, QKeySequence.StandardKey.Delete)
        self._action(e, "&Lengthen Step by a Measure", lambda: self.resize_step(+1), "Ctrl+]")
        self._action(e, "&Shorten Step by a Measure", lambda: self.resize_step(-1), "Ctrl+[")
        v = mb.addMenu("&View")
        self._action(v, "&Steps Mode", lambda: self.set_mode("steps"), "Ctrl+1")
        self._action(v, "&Group Mode", lambda: self.set_mode("group"), "Ctrl+2")
        p = mb.addMenu("&Play")
        self.play_action = self._action(p, "&Play / Pause", self.toggle_play, "Space")
        self._action(p, "Back to the &Start", lambda: self.set_position(self.timeline.measure_to_seconds(1.0)),
                     "Home")
        self._action(p, "&Next Measure", lambda: self.jump(+1), "Ctrl+Right")
        self._action(p, "P&revious Measure", lambda: self.jump(-1), "Ctrl+Left")
        self._action(p, "Regenerate the P&lan", self.editor.regenerate_plan, "Ctrl+P")
        s = mb.addMenu("&Synthesis")
        self._action(s, "&Synthesize Dancers", self.synth.run, "Ctrl+R")

    def _wire(self) -> None:
        ed = self.editor
        ed.message.connect(lambda m: self.statusBar().showMessage(m, 8000))
        ed.undo.cleanChanged.connect(lambda clean: self._title())
        ed.path_changed.connect(self._title)
        ed.plan_changed.connect(self._plan_status)
        self.timeline.position_changed.connect(self.set_position)
        self.timeline.block_selected.connect(self._block_selected)
        self.timeline.span_selected.connect(self.segments.set_span)
        self.steps_panel.clip_selected.connect(self.show_clip)
        self.formations.formation_selected.connect(self.stage.show_formation)
        self.formations.draw_requested.connect(self.stage.start_tool)
        self.segments.tool_requested.connect(self.stage.start_tool)
        self.segments.segment_shown.connect(self.stage.show_segment)
        self.stage.drawn.connect(self._drawn)
        self.play_timer = QTimer(self)
        self.play_timer.setInterval(int(1000 / PLAY_FPS))
        self.play_timer.timeout.connect(self._play_tick)
        self.play_clock = QElapsedTimer()

    # -- modes --------------------------------------------------------------------------------

    def set_mode(self, mode: str) -> None:
        """'steps' (figure 5) or 'group' (figure 6)."""
        self.mode = mode
        steps = mode == "steps"
        self.centre.setCurrentIndex(0 if steps else 1)
        self.tabs.setTabVisible(0, steps)
        self.tabs.setTabVisible(1, not steps)
        self.tabs.setTabVisible(2, not steps)
        self._show_warnings_tab()
        self.tabs.setCurrentIndex(0 if steps else 1)
        self.timeline.set_mode(mode)
        self._title()

    def _title(self) -> None:
        ed = self.editor
        if not (shiboken6.isValid(self) and shiboken6.isValid(ed.undo)):
            return  # the undo stack says "clean" once more while the window is being destroyed
        name = ed.path.name if ed.path else "untitled"
        mark = " •" if ed.dirty else ""
        mode = "Steps mode" if self.mode == "steps" else "Group mode"
        self.setWindowTitle(f"{name}{mark} — {ed.show.title} — {mode} — rehearse")

    # -- files ----------------------------------------------------------------------------------

    def _ask(self, question: str) -> bool:
        if not _someone_can_answer():
            raise _NobodyToAsk(question)
        return QMessageBox.question(self, "rehearse", question) == QMessageBox.StandardButton.Yes

    def _warn(self, text: str) -> None:
        self.statusBar().showMessage(text, 15000)
        if self.isVisible() and _someone_can_answer():
            QMessageBox.warning(self, "rehearse", text)

    def _offer_autosave(self, auto: Path) -> bool:
        try:
            return self.ask(f"{auto.name} has changes newer than the show. Recover them?")
        except _NobodyToAsk:
            return False  # the autosave stays on disk for the next open where someone can answer

    def open_show(self, path) -> bool:
        """Open a show file (offering a newer autosave).  False with the reason shown when it is invalid."""
        try:
            self.editor.open(path, self._offer_autosave)
        except RehearseError as exc:
            self.warn(str(exc))
            return False
        self.stage.build_stage()
        self.set_position(self.timeline.measure_to_seconds(1.0))
        return True

    def open_library(self, path) -> bool:
        try:
            lib = StepLibrary.open(path, recover=recover_pending)
        except RehearseError as exc:
            self.statusBar().showMessage(str(exc), 15000)
            return False
        if self.library is not None:
            self.library.close()
        self.library = lib
        self.steps_panel.set_library(lib)
        self.synth.set_library(path)
        return True

    def save(self, path: str | Path | None = None) -> bool:
        """Save to ``path`` (default: the show's file; none yet: ask for one).  False with the reason shown."""
        if path is None and self.editor.path is None:
            return self._save_as_dialog()
        try:
            self.editor.save(path)
        except (RehearseError, OSError) as exc:  # an invalid show, or a file that cannot be written
            self.warn(str(exc))
            return False
        self.statusBar().showMessage(f"saved {self.editor.path}", 5000)
        return True

    def _open_dialog(self) -> None:
        if not self._may_discard():
            return
        path, _ = QFileDialog.getOpenFileName(self, "Open show", "", "Show documents (*.json)")
        if path:
            self.open_show(path)

    def _library_dialog(self) -> None:
        path = QFileDialog.getExistingDirectory(self, "Open step library")
        if path:
            self.open_library(path)

    def _save_as_dialog(self) -> bool:
        path, _ = QFileDialog.getSaveFileName(self, "Save show as", "", "Show documents (*.json)")
        return bool(path) and self.save(path)

    def compare_with(self, path: str | Path):
        """The changes from the show at ``path`` (an earlier version) to the one being edited, in a window
        (:class:`~rehearse.gui.versions.ChangesDialog`, shown, not modal); None with the reason shown."""
        try:
            diff, old = compare_shows(path, self.editor.show)
        except RehearseError as exc:
            self.warn(str(exc))
            return None
        name = self.editor.path.name if self.editor.path else "this version"
        dialog = ChangesDialog(self, diff, old, self.editor.show, (Path(path).name, name))
        dialog.show()
        return dialog

    def refit_to(self, stage: str, out: str | Path):
        """The show re-fitted to ``stage`` (``10x6`` metres, or a venue TOML file) and saved to ``out``, then
        opened; what could not be kept is shown in a window (returned), None with the reason shown."""
        if not self._may_discard():
            return None
        try:
            written, report = refit_show(self.editor.show, venue_for(stage), out)
        except RehearseError as exc:
            self.warn(str(exc))
            return None
        if not self.open_show(written):
            return None
        heading = (f"re-fitted to {stage} and saved as {written}: " +
                   ("everything kept" if report.kept else "not everything could be kept (below)"))
        dialog = ReportDialog(self, "Refit", heading, report.lines())
        dialog.show()
        return dialog

    def _compare_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Compare with an earlier version", "", "Show documents (*.json)")
        if path:
            self.compare_with(path)

    def _refit_dialog(self) -> None:
        stage, ok = QInputDialog.getText(self, "Refit to another stage",
                                         "Stage size in metres (width x depth, e.g. 10x6) or a venue .toml file:")
        if not ok or not stage.strip():
            return
        out, _ = QFileDialog.getSaveFileName(self, "Save the re-fitted show as", "", "Show documents (*.json)")
        if out:
            self.refit_to(stage, out)

    def _may_discard(self) -> bool:
        """Closing or opening another show: offer to save unsaved changes (the autosave stays until answered)."""
        if not self.editor.dirty:
            return True
        try:
            keep = self.ask("Save the changes to the show before closing it?")
        except _NobodyToAsk:
            # offscreen (a script, a test): nobody can answer a box, so keep the changes in the autosave,
            # which the next open offers back, rather than block for ever or lose them
            self.editor.autosave()
            return True
        if keep:
            return self.save()
        self.editor.discard_autosave()
        return True

    def closeEvent(self, ev) -> None:  # noqa: N802 (Qt's name)
        if self._may_discard():
            self.play(False)
            if self.library is not None:
                self.library.close()
            ev.accept()
        else:
            ev.ignore()

    # -- the music position ---------------------------------------------------------------------

    def set_position(self, seconds: float) -> None:
        """Move everything to ``seconds`` on the song's clock: cursor, stage, synthesized preview."""
        self.seconds = float(seconds)
        self.timeline.set_position(self.seconds)
        self.stage.set_time(self.seconds)
        self.synth.set_time(self.seconds)
        m, beat = self.editor.show.music.tempo_map.seconds_to_measure_beat(self.seconds)
        minutes, secs = divmod(max(self.seconds, 0.0), 60)
        self.where.setText(f"measure {int(m)}  beat {float(beat):.2f}   {int(minutes)}:{secs:05.2f}")

    def jump(self, measures: int) -> None:
        tm = self.editor.show.music.tempo_map
        m, _ = tm.seconds_to_measure_beat(self.seconds + 1e-6)
        target = min(max(int(m) + measures, 1), tm.measure_count + 1)
        self.set_position(float(tm.measure_start_s(target)))

    def play(self, on: bool = True) -> None:
        if on:
            self._play_from = self.seconds
            self.play_clock.start()
            self.play_timer.start()
        else:
            self.play_timer.stop()

    def toggle_play(self) -> None:
        self.play(not self.play_timer.isActive())

    def _play_tick(self) -> None:
        t = self._play_from + self.play_clock.elapsed() / 1000.0
        end = float(self.editor.show.music.tempo_map.measure_start_s(self.editor.show.music.tempo_map.measure_count
                                                                     + 1))
        if t >= end:
            t = end
            self.play(False)
        self.set_position(t)

    def positions_by_dancer(self) -> dict[str, tuple[float, float]]:
        pos, _, _ = self.stage.positions()
        return {d.id: (float(pos[i, 0]), float(pos[i, 1])) for i, d in enumerate(self.editor.show.dancers[:len(pos)])}

    # -- selection and edits ----------------------------------------------------------------------

    def show_clip(self, clip_id: str) -> None:
        """Preview a library clip as a figure (looping)."""
        if self.library is None:
            return
        if self.library.video_clip(clip_id) is not None:
            self._show_video_only(clip_id)
            return
        try:
            motion = self.library.motion(clip_id)
        except RehearseError as exc:
            self.statusBar().showMessage(str(exc), 8000)
            return
        self.clip_view.set_figures([figure_of(motion, name=clip_id, scale=self.library.metres_per_unit)])
        self.clip_footage.set_clip(self._clip_footage(clip_id), motion.frame_count, motion.frame_time)
        self.clip_view.play(True)
        self.statusBar().showMessage(f"clip {clip_id}: {motion.frame_count} frames at {motion.fps:.0f} fps", 5000)

    def _show_video_only(self, clip_id: str) -> None:
        """A video-only clip: its video, no figure; the slider scrubs it (nothing loops without a figure)."""
        self.clip_view.play(False)
        self.clip_view.set_figures([])
        footage = self._clip_footage(clip_id)
        frames = len(footage) if footage is not None else 0
        self.clip_footage.set_clip(footage, frames, 1.0 / footage.fps if footage is not None else 1.0)
        self.statusBar().showMessage(f"clip {clip_id}: video only, not synthesizable ({frames} frames): "
                                     "record it with the suit to dance it", 8000)

    def _clip_footage(self, clip_id: str) -> Footage | None:
        """The clip's reference video, None when it has none or it cannot be read."""
        if self.library is None:
            return None
        try:
            video = self.library.footage(clip_id)
            return None if video is None else video.read()
        except RehearseError as exc:
            self.statusBar().showMessage(f"clip {clip_id}: its video cannot be read: {exc}", 8000)
            return None

    def _block_selected(self, kind: str, index: int) -> None:
        if kind == "segment" or (kind == "" and self.mode == "group"):
            self.segments.select(index)
            if index >= 0:
                self.tabs.setCurrentWidget(self.segments)
        self.timeline.rebuild()

    def _drawn(self, tool: str, points: list) -> None:
        if tool in ("polyline", "polygon"):
            self.formations.add_drawn(tool, points)
        else:
            self.segments.stage_input(tool, points)

    def delete_selected(self) -> None:
        sel = self.timeline.selected
        if sel is None:
            return
        kind, i = sel
        if kind == "segment":
            self.segments.index = i
            self.segments.delete_selected()
        else:
            def change(show) -> None:
                del show.steps[i]
            self.editor.edit(f"Remove step '{self.editor.show.steps[i].step}'", change)
        self.timeline.selected = None
        self.timeline.rebuild()

    def resize_step(self, by: int) -> None:
        sel = self.timeline.selected
        if sel is None or sel[0] != "step":
            return
        i = sel[1]

        def change(show) -> None:
            s = show.steps[i]
            show.steps[i] = replace(s, measures=max(1, s.measures + by))

        self.editor.edit("Lengthen step" if by > 0 else "Shorten step", change)

    def _go_to_warning(self, item) -> None:
        m = item.data(Qt.ItemDataRole.UserRole)
        tm = self.editor.show.music.tempo_map
        self.set_position(float(tm.measure_beat_to_seconds(m, 1.5)))

    def _show_warnings_tab(self) -> None:
        """The warnings tab shows in the formation modes, and in the steps mode while the song warns (its
        warnings concern the steps too)."""
        self.tabs.setTabVisible(3, self.mode != "steps" or self.song_warned)

    def _plan_status(self) -> None:
        ed = self.editor
        self.warnings.clear()
        # what the analysis of the show's recording warned (an unsure meter, unsure measures) comes first: the
        # plan is counted in those measures
        song = song_analysis(ed)
        self.song_warned = bool(song is not None and song.warnings)
        self._show_warnings_tab()
        for text in (song.warnings if song is not None else []):
            it = QListWidgetItem(f"song  {text}")
            it.setToolTip(text)  # the line is longer than the list is wide: the fix command is at its end
            it.setData(Qt.ItemDataRole.UserRole, 1)
            it.setForeground(QColor("#7a4a00"))
            self.warnings.addItem(it)
        for w in (ed.plan.warnings if ed.plan is not None else []):
            it = QListWidgetItem(f"m{w.measure}  {w.kind}: {w.message}")
            it.setData(Qt.ItemDataRole.UserRole, int(w.measure))
            it.setForeground(QColor("#b01e1e") if w.kind == "collision" else QColor("#7a4a00"))
            self.warnings.addItem(it)
        self.tabs.setTabText(3, f"Warnings ({self.warnings.count()})")
        if ed.plan_error:
            self.statusBar().showMessage(f"plan: {ed.plan_error}", 15000)
        elif ed.plan is not None:
            said = f"; the song's analysis: {len(song.warnings)} warning(s)" if song is not None and song.warnings else ""
            self.statusBar().showMessage(f"plan: {len(ed.plan.warnings)} feasibility warnings{said}", 5000)


def settle(win: MainWindow, timeout_s: float = 10.0) -> None:
    """Process events until the window is exposed on its screen, the plan is evaluated and the paint is done."""
    deadline = QDeadlineTimer(int(timeout_s * 1000))
    handle = win.windowHandle()
    while not deadline.hasExpired() and (handle is None or not handle.isExposed() or win.editor.plan_pending()):
        QCoreApplication.processEvents(QEventLoop.ProcessEventsFlag.AllEvents, 50)
        handle = handle or win.windowHandle()
    for _ in range(3):  # the layout settles, then the repaint it asks for reaches the backing store
        QCoreApplication.processEvents()


def mode_pictures(win: MainWindow, out_dir: str | Path, from_screen: bool = False) -> list[Path]:
    """Switch the shown window through both modes and write a picture of each into ``out_dir``:
    ``gui-steps.png`` (the library's first clip, the step timeline) and ``gui-group.png`` (the stage at
    measure 9 with the plan, formations and segments).

    ``from_screen`` takes the pixels back from the display (the window as the X server or compositor
    holds it, through the platform plugin); otherwise the widgets render themselves into the picture.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def picture(name: str) -> Path:
        settle(win)
        path = out / name
        if from_screen:
            handle = win.windowHandle()
            shot = handle.screen().grabWindow(win.winId()) if handle is not None else None
            if shot is None or shot.isNull():
                raise RehearseError(f"{path}: the display gave back no picture of the window")
        else:
            shot = win.grab()
        if not shot.save(str(path)):
            raise RehearseError(f"{path}: the picture could not be written")
        return path

    first = win.steps_panel.tree.topLevelItem(0)
    if first is not None:
        win.steps_panel.tree.setCurrentItem(first)
        win.clip_view.play(False)
    win.set_mode("steps")
    shots = [picture("gui-steps.png")]
    win.set_mode("group")
    tm = win.editor.show.music.tempo_map
    win.set_position(float(tm.measure_start_s(min(9, tm.measure_count))))
    shots.append(picture("gui-group.png"))
    return shots


def demo_screenshots(show_path: str | Path, library_dir: str | Path | None, out_dir: str | Path) -> str:
    """Open the interface on a show (offscreen when there is no display) and write a picture of each mode
    into ``out_dir`` (see :func:`mode_pictures`).  Returns a one-line summary."""
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")  # read when the application is made, below
    app = QApplication.instance() or QApplication(["rehearse"])
    out = Path(out_dir)
    win = MainWindow(show_path, library_dir)
    win.warn = lambda text: None
    win.resize(1500, 920)
    win.show()
    app.processEvents()
    win.editor.regenerate_plan()
    mode_pictures(win, out)
    show = win.editor.show
    warnings = len(win.editor.plan.warnings) if win.editor.plan else 0
    win.editor.undo.setClean()
    win.close()
    return (f"gui: {len(show.dancers)} dancers, {len(show.steps)} steps, {len(show.formations)} formations, "
            f"{len(show.segments)} segments, {warnings} warnings -> {out.name}/gui-steps.png, gui-group.png")
