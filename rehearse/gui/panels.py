"""The side panels: step list (from the library), groups, formations, motion segments.

Each panel edits the show only through :meth:`ShowEditor.edit`, so every change
is one undo step and the document is validated by the show module.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from PySide6.QtCore import QMimeData, Qt, Signal
from PySide6.QtWidgets import (
    QAbstractItemView,
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFormLayout,
    QHBoxLayout,
    QInputDialog,
    QLabel,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QSpinBox,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

from ..show.document import Group
from ..show.model import MATCHING as MODES
from ..show.model import PATTERNS, Formation, Rule, Segment, Shape
from ..stage.document import formation_from_positions
from .editing import ShowEditor
from .timeline import STEP_MIME, step_payload

ROLE = Qt.ItemDataRole.UserRole


def _row(*widgets: QWidget) -> QWidget:
    w = QWidget()
    lay = QHBoxLayout(w)
    lay.setContentsMargins(0, 0, 0, 0)
    for x in widgets:
        lay.addWidget(x)
    return w


def _fresh(base: str, used, start: int = 1) -> str:
    """``base`` followed by the first number from ``start`` that makes a name not in ``used``."""
    k = start
    while f"{base}{k}" in used:
        k += 1
    return f"{base}{k}"


# -- steps ------------------------------------------------------------------------------------


def _typical_length(clips: list) -> int:
    """The most common clip length in measures: what a step or variation shows and fills when dropped."""
    return Counter(c.measure_count for c in clips).most_common(1)[0][0]


class StepTree(QTreeWidget):
    """Steps -> variations -> clips.  Dragging an item carries the step (and its variation) to the timeline."""

    def __init__(self, panel: StepPanel) -> None:
        super().__init__()
        self.panel = panel
        self.setHeaderLabels(["step / variation / clip", "clips", "measures"])
        self.setColumnWidth(0, 300)
        self.setDragEnabled(True)
        self.setDragDropMode(QAbstractItemView.DragDropMode.DragOnly)

    def mimeTypes(self) -> list[str]:  # noqa: N802 (Qt's name)
        return [STEP_MIME]

    def mimeData(self, items) -> QMimeData:  # noqa: N802
        md = QMimeData()
        if items:
            info = items[0].data(0, ROLE) or {}
            n = self.panel.length.value() or info.get("measures", 1)
            md.setData(STEP_MIME, step_payload(info["step"], n, info.get("constraints")))
            md.setText(info["step"])
        return md


class StepPanel(QWidget):
    """The step list of the library: names, variations (style, lead foot, poses) and clip counts."""

    clip_selected = Signal(str)

    def __init__(self, editor: ShowEditor) -> None:
        super().__init__()
        self.editor = editor
        self.library = None
        self.source = QLabel("no step library: File > Open Step Library…")
        self.source.setWordWrap(True)
        self.tree = StepTree(self)
        self.tree.itemSelectionChanged.connect(self._selected)
        self.length = QSpinBox()
        self.length.setRange(0, 64)
        self.length.setSpecialValueText("clip length")
        self.length.setSuffix(" measures")
        self.length.setToolTip("how many measures a dropped step fills (clip length: the clip's own)")
        lay = QVBoxLayout(self)
        lay.addWidget(self.source)
        lay.addWidget(self.tree, 1)
        lay.addWidget(_row(QLabel("drop fills"), self.length))
        hint = QLabel("Drag a step onto a group's lane in the timeline, at the measure where it starts.")
        hint.setWordWrap(True)
        hint.setStyleSheet("color: #666")
        lay.addWidget(hint)

    def set_library(self, library) -> None:
        """Fill the list from a :class:`~rehearse.library.StepLibrary` (None: empty)."""
        self.library = library
        self.tree.clear()
        if library is None:
            self.source.setText("no step library: File > Open Step Library…")
            return
        clips = library.clips()
        videos = library.video_clips()  # filmed without the suit: listed to watch, never synthesized
        self.source.setText(f"library {library.root}: {len(clips)} clips"
                            + (f", {len(videos)} video only (not synthesizable)" if videos else ""))
        by_step: dict[str, list] = defaultdict(list)
        by_video: dict[str, list] = defaultdict(list)
        for c in clips:
            by_step[c.step or "(not annotated)"].append(c)
        for v in videos:
            by_video[v.step or "(not annotated)"].append(v)
        for step in sorted(set(by_step) | set(by_video)):
            cs = by_step[step]
            typical = _typical_length(cs or by_video[step])
            top = QTreeWidgetItem([step, str(len(cs)), str(typical)])
            top.setData(0, ROLE, {"step": step, "measures": typical})
            self.tree.addTopLevelItem(top)
            _add_variations(top, step, cs)
            if by_video[step]:
                _add_video_only(top, step, by_video[step])
            top.setExpanded(True)
        self.tree.resizeColumnToContents(1)

    def item_for(self, text: str) -> QTreeWidgetItem | None:
        """The first item whose first column reads ``text`` (steps, variations or clip ids)."""
        found = self.tree.findItems(text, Qt.MatchFlag.MatchExactly | Qt.MatchFlag.MatchRecursive, 0)
        return found[0] if found else None

    def _selected(self) -> None:
        items = self.tree.selectedItems()
        if not items or self.library is None:
            return
        it = items[0]
        while it.childCount() and not (it.data(0, ROLE) or {}).get("clip"):
            it = it.child(0)  # a step or variation previews its first clip
        clip = (it.data(0, ROLE) or {}).get("clip")
        if clip:
            self.clip_selected.emit(clip)


def _add_variations(top: QTreeWidgetItem, step: str, clips: list) -> None:
    """Under step ``top``: one item per variation (style, foot, start and end pose) of ``clips``, each clip
    under its variation; a dropped variation carries its constraints, a dropped clip its id."""
    variations: dict[tuple, list] = defaultdict(list)
    for c in clips:
        variations[(c.style, c.foot, c.start_pose, c.end_pose)].append(c)
    for (style, foot, start, end), vcs in sorted(variations.items(), key=lambda kv: str(kv[0])):
        cons = {k: v for k, v in (("style", style), ("foot", foot), ("start_pose", start),
                                  ("end_pose", end)) if v}
        label = ", ".join(f"{k.replace('_pose', '')} {v}" for k, v in cons.items()) or "any variation"
        typical = _typical_length(vcs)
        vi = QTreeWidgetItem([label, str(len(vcs)), str(typical)])
        vi.setData(0, ROLE, {"step": step, "measures": typical, "constraints": cons})
        top.addChild(vi)
        for c in vcs:
            ci = QTreeWidgetItem([c.id, "", str(c.measure_count)])
            ci.setData(0, ROLE, {"step": step, "measures": c.measure_count, "constraints": cons, "clip": c.id})
            vi.addChild(ci)


def _add_video_only(top: QTreeWidgetItem, step: str, videos: list) -> None:
    """Under step ``top``: the takes filmed without the suit (to watch, never synthesized), with their own
    typical length."""
    typical = _typical_length(videos)
    vi = QTreeWidgetItem(["video only (not synthesizable)", str(len(videos)), str(typical)])
    vi.setToolTip(0, "takes filmed without the suit: learn the step from them, then record it")
    vi.setData(0, ROLE, {"step": step, "measures": typical})
    top.addChild(vi)
    for v in videos:
        ci = QTreeWidgetItem([v.id, "", str(v.measure_count)])
        ci.setData(0, ROLE, {"step": step, "measures": v.measure_count, "clip": v.id})
        vi.addChild(ci)


# -- groups -----------------------------------------------------------------------------------


class GroupPanel(QWidget):
    """The hierarchy of groups: create a subgroup, split a group in two, rename, delete."""

    def __init__(self, editor: ShowEditor, stage_positions=None) -> None:
        super().__init__()
        self.editor = editor
        self.stage_positions = stage_positions  # () -> {dancer id: (x, y)} at the music position
        self.tree = QTreeWidget()
        self.tree.setHeaderLabels(["group", "members"])
        self.tree.setColumnWidth(0, 150)
        self.tree.itemChanged.connect(self._renamed)
        new = QPushButton("New subgroup…")
        new.clicked.connect(self._new_dialog)
        self.split_by = QComboBox()
        self.split_by.addItems(["halves", "stage sides", "alternate"])
        self.split_by.setToolTip("halves: first and second half of the members; stage sides: left and right of "
                                 "the centre line at the music position; alternate: every other dancer")
        split = QPushButton("Split")
        split.clicked.connect(lambda: self.split(self.current(), self.split_by.currentText()))
        delete = QPushButton("Delete")
        delete.clicked.connect(lambda: self.delete(self.current()))
        lay = QVBoxLayout(self)
        lay.addWidget(self.tree, 1)
        lay.addWidget(_row(new, delete))
        lay.addWidget(_row(QLabel("split by"), self.split_by, split))
        tip = QLabel("Double-click a group's name to rename it.")
        tip.setStyleSheet("color: #666")
        lay.addWidget(tip)
        editor.changed.connect(lambda parts: self.rebuild() if "groups" in parts or "dancers" in parts else None)
        self.rebuild()

    def rebuild(self) -> None:
        self.tree.blockSignals(True)
        self.tree.clear()

        def add(g, parent) -> None:
            it = QTreeWidgetItem([g.name or g.id, ", ".join(g.members)])
            it.setData(0, ROLE, g.id)
            it.setFlags(it.flags() | Qt.ItemFlag.ItemIsEditable)
            it.setToolTip(0, f"id {g.id}")
            (parent.addChild(it) if parent is not None else self.tree.addTopLevelItem(it))
            for s in g.subgroups:
                add(s, it)
            it.setExpanded(True)

        for g in self.editor.show.groups:
            add(g, None)
        self.tree.blockSignals(False)

    def current(self) -> str | None:
        items = self.tree.selectedItems()
        return items[0].data(0, ROLE) if items else (self.editor.show.groups[0].id if self.editor.show.groups
                                                     else None)

    def _fresh_id(self, show, base: str) -> str:
        return _fresh(base, {g.id for g in show.all_groups()} | set(show.dancer_ids))

    def new_group(self, parent_id: str | None, name: str, members: list[str]) -> bool:
        """A new subgroup of ``parent_id`` (top level when None) holding ``members``."""
        def change(show) -> None:
            gid = self._fresh_id(show, "g")
            g = Group(gid, list(members), name)
            if parent_id is None:
                show.groups.append(g)
            else:
                show.group(parent_id).subgroups.append(g)

        return self.editor.edit(f"New group '{name}'", change)

    def split(self, group_id: str | None, how: str = "halves") -> bool:
        """Split ``group_id`` into two subgroups: ``halves``, ``stage sides`` or ``alternate``."""
        if group_id is None:
            return False
        members = list(self.editor.show.group(group_id).members)
        if len(members) < 2:
            self.editor.message.emit(f"split: group {group_id!r} has fewer than two dancers")
            return False
        if how == "stage sides" and self.stage_positions is not None:
            pos = self.stage_positions()
            left = [m for m in members if pos.get(m, (0.0, 0.0))[0] > 0]  # x > 0 is stage left
            parts = [("stage left", left), ("stage right", [m for m in members if m not in left])]
        elif how == "alternate":
            parts = [("odd", members[0::2]), ("even", members[1::2])]
        else:
            half = (len(members) + 1) // 2
            parts = [("first half", members[:half]), ("second half", members[half:])]
        if any(not p for _, p in parts):
            self.editor.message.emit(f"split by {how}: one side would be empty")
            return False

        def change(show) -> None:
            g = show.group(group_id)
            for label, ms in parts:
                gid = self._fresh_id(show, f"{group_id}-")
                g.subgroups.append(Group(gid, ms, label))

        return self.editor.edit(f"Split '{group_id}' by {how}", change)

    def rename(self, group_id: str, name: str) -> bool:
        def change(show) -> None:
            show.group(group_id).name = name

        return self.editor.edit(f"Rename group '{group_id}'", change)

    def delete(self, group_id: str | None) -> bool:
        """Remove a group with its subgroups, and the steps and segments addressed to them."""
        if group_id is None:
            return False

        def change(show) -> None:
            gone = {g.id for g in show.group(group_id).walk()}

            def prune(groups):
                return [g for g in groups if g.id != group_id]

            show.groups = prune(show.groups)
            for g in show.all_groups():
                g.subgroups = prune(g.subgroups)
            show.steps = [s for s in show.steps if s.group not in gone]
            show.segments = [s for s in show.segments if s.group not in gone]

        return self.editor.edit(f"Delete group '{group_id}'", change)

    def _renamed(self, item: QTreeWidgetItem, column: int) -> None:
        if column == 0:
            self.rename(item.data(0, ROLE), item.text(0))

    def _new_dialog(self) -> None:
        parent = self.current()
        pool = self.editor.show.group(parent).members if parent else self.editor.show.dancer_ids
        name, ok = QInputDialog.getText(self, "New subgroup", f"Name (members chosen from {parent or 'everyone'}):")
        if not ok or not name:
            return
        text, ok = QInputDialog.getText(self, "New subgroup", "Members (ids, comma separated):",
                                        text=", ".join(pool[: max(1, len(pool) // 2)]))
        if ok:
            self.new_group(parent, name, [m.strip() for m in text.split(",") if m.strip()])


# -- formations -------------------------------------------------------------------------------


def _formation_at(show, name: str) -> int:
    """The index of the formation called ``name`` (StopIteration, which the editor reports, when there is none)."""
    return next(i for i, f in enumerate(show.formations) if f.name == name)


def _uses(seg: Segment, name: str) -> bool:
    """Whether a segment names formation ``name``: a fixed segment's ``formation`` or a boundary segment's
    ``to`` (the whole group's, or one {group, formation} part's)."""
    return seg.formation == name or any(f == name for _, f in seg.to)


def _renamed(seg: Segment, old: str, new: str) -> Segment:
    """``seg`` with every reference to formation ``old`` naming ``new``."""
    if not _uses(seg, old):
        return seg
    return replace(seg, formation=new if seg.formation == old else seg.formation,
                   to=tuple((g, new if f == old else f) for g, f in seg.to))


class FormationPanel(QWidget):
    """The formation list; draw a new shape on the stage; density, pattern, symmetry and facing."""

    formation_selected = Signal(object)  # the selected Formation or None
    draw_requested = Signal(str)  # 'polyline' or 'polygon'
    replace_next = False  # the next drawn shape replaces the selected formation's instead of adding one

    def __init__(self, editor: ShowEditor) -> None:
        super().__init__()
        self.editor = editor
        #: () -> (positions (n, 2) m, facing (n,) deg) at the music position; the window sets it
        self.positions: Callable[[], tuple[np.ndarray, np.ndarray]] | None = None
        self.list = QListWidget()
        self.list.currentRowChanged.connect(self._selected)
        form = self._fields_form()
        self.rename_btn = QPushButton("Rename…")
        self.rename_btn.clicked.connect(self._rename_dialog)
        self.delete_btn = QPushButton("Delete")
        self.delete_btn.clicked.connect(self.delete_current)
        self.apply_btn = QPushButton("Apply")
        self.apply_btn.clicked.connect(self.apply_fields)
        poly, gon, redraw, here = self._drawing_buttons()
        lay = QVBoxLayout(self)
        lay.addWidget(self.list, 1)
        lay.addWidget(_row(poly, gon))
        lay.addWidget(_row(redraw, here))
        lay.addLayout(form)
        lay.addWidget(_row(self.apply_btn, self.rename_btn, self.delete_btn))
        editor.changed.connect(lambda parts: self.rebuild() if "formations" in parts else None)
        self.rebuild()

    def _drawing_buttons(self) -> tuple[QPushButton, QPushButton, QPushButton, QPushButton]:
        """Draw a polyline, draw a polygon, redraw the selected shape, save where the dancers stand."""
        poly = QPushButton("Draw polyline")
        poly.setToolTip("click points on the stage; double-click or Enter to finish, Esc to cancel")
        poly.clicked.connect(lambda: self.draw_requested.emit("polyline"))
        gon = QPushButton("Draw polygon")
        gon.setToolTip(poly.toolTip())
        gon.clicked.connect(lambda: self.draw_requested.emit("polygon"))
        redraw = QPushButton("Redraw selected")
        redraw.setToolTip("draw the selected formation's shape again (polygon if it was one, else polyline)")
        redraw.clicked.connect(self.redraw_current)
        here = QPushButton("Save positions as formation")
        here.setToolTip("where the dancers stand at the music position, as a new formation of explicit marks")
        here.clicked.connect(lambda: self.add_from_positions(*self.positions()) if self.positions else None)
        return poly, gon, redraw, here

    def _fields_form(self) -> QFormLayout:
        """The selected formation's pattern, spacing (m), density (/m²), symmetry and facing."""
        self.pattern = QComboBox()
        self.pattern.addItems(list(PATTERNS))
        self.spacing = QDoubleSpinBox()
        self.spacing.setRange(0.0, 5.0)
        self.spacing.setSingleStep(0.1)
        self.spacing.setSpecialValueText("auto")
        self.spacing.setSuffix(" m")
        self.density = QDoubleSpinBox()
        self.density.setRange(0.0, 4.0)
        self.density.setSingleStep(0.05)
        self.density.setSpecialValueText("—")
        self.density.setSuffix(" /m²")
        self.mirror = QCheckBox("mirror on the centre line")
        self.facing = QComboBox()
        self.facing.addItems(["audience", "centre", "along"])
        form = QFormLayout()
        form.addRow("pattern", self.pattern)
        form.addRow("spacing", self.spacing)
        form.addRow("density", self.density)
        form.addRow("symmetry", self.mirror)
        form.addRow("facing", self.facing)
        return form

    def rebuild(self) -> None:
        row = self.list.currentRow()
        self.list.blockSignals(True)
        self.list.clear()
        for f in self.editor.show.formations:
            it = QListWidgetItem(f"{f.name}  ·  {f.shape.kind}, {f.pattern}")
            it.setData(ROLE, f.name)
            self.list.addItem(it)
        self.list.blockSignals(False)
        if self.list.count():
            self.list.setCurrentRow(min(max(row, 0), self.list.count() - 1))
            self._selected(self.list.currentRow())

    def current(self) -> Formation | None:
        r = self.list.currentRow()
        fs = self.editor.show.formations
        return fs[r] if 0 <= r < len(fs) else None

    def select(self, name: str) -> None:
        for i, f in enumerate(self.editor.show.formations):
            if f.name == name:
                self.list.setCurrentRow(i)

    def _selected(self, row: int) -> None:
        f = self.current()
        if f is not None:
            for w in (self.pattern, self.spacing, self.density, self.mirror, self.facing):
                w.blockSignals(True)
            self.pattern.setCurrentText(f.pattern)
            self.spacing.setValue(float(f.spacing or 0.0))
            self.density.setValue(float(f.density or 0.0))
            self.mirror.setChecked(f.mirror is not None)
            self.facing.setCurrentText(f.facing if isinstance(f.facing, str) else "audience")
            for w in (self.pattern, self.spacing, self.density, self.mirror, self.facing):
                w.blockSignals(False)
        self.formation_selected.emit(f)

    def _fields(self) -> dict[str, Any]:
        """The panel's pattern, spacing (m), density (/m²), mirror line and facing, as Formation fields."""
        depth = self.editor.show.stage.depth
        return {"pattern": self.pattern.currentText(),
                "spacing": self.spacing.value() or None,
                "density": self.density.value() or None,
                "mirror": ((0.0, 0.0), (0.0, depth)) if self.mirror.isChecked() else None,
                "facing": self.facing.currentText()}

    def redraw_current(self) -> None:
        cur = self.current()
        if cur is not None:
            self.replace_next = True
            self.draw_requested.emit("polygon" if cur.shape.closed else "polyline")

    def add_from_positions(self, positions, facing) -> bool:
        """A new formation of explicit marks where the dancers stand now (the stage API's formation_from_positions)."""
        if len(positions) == 0:
            return False
        name = self._fresh_name()
        f = formation_from_positions(name, positions, facing)
        return self._edit_and_select(f"Save positions as '{name}'", lambda show: show.formations.append(f), name)

    def _fresh_name(self) -> str:
        return _fresh("formation ", {f.name for f in self.editor.show.formations})

    def _edit_and_select(self, text: str, change, name: str) -> bool:
        """One undoable edit; afterwards formation ``name`` is the selected one."""
        ok = self.editor.edit(text, change)
        if ok:
            self.select(name)
        return ok

    def add_drawn(self, kind: str, points: list) -> bool:
        """A new formation from a shape drawn on the stage (with the panel's pattern, density, symmetry);
        after "Redraw selected", the selected formation's shape is replaced instead."""
        need = {"polyline": 2, "polygon": 3}[kind]
        again, self.replace_next = self.replace_next, False
        if len(points) < need:
            self.editor.message.emit(f"a {kind} needs at least {need} points; got {len(points)}")
            return False
        cur = self.current()
        shape = Shape(kind, points=tuple((float(x), float(y)) for x, y in points))
        if again and cur is not None:
            name = cur.name

            def change(show) -> None:
                i = _formation_at(show, name)
                f = show.formations[i]
                show.formations[i] = replace(f, shape=shape, pattern=f.pattern if kind == "polygon" else "even",
                                             facings=())

            return self._edit_and_select(f"Redraw formation '{name}'", change, name)
        name = self._fresh_name()
        fields = self._fields()
        if kind != "polygon":
            fields["pattern"] = "even"  # area patterns need an enclosed shape
        f = Formation(name, shape, **fields)
        return self._edit_and_select(f"Draw {kind} '{name}'", lambda show: show.formations.append(f), name)

    def apply_fields(self) -> bool:
        """Set the selected formation's pattern, density, symmetry and facing from the panel."""
        cur = self.current()
        if cur is None:
            return False
        name = cur.name

        def change(show) -> None:
            i = _formation_at(show, name)
            show.formations[i] = replace(show.formations[i], **self._fields())

        return self.editor.edit(f"Formation '{name}': pattern, density, symmetry", change)

    def rename(self, old: str, new: str) -> bool:
        """Rename a formation and every segment that uses it."""
        def change(show) -> None:
            show.formations = [replace(f, name=new) if f.name == old else f for f in show.formations]
            show.segments = [_renamed(s, old, new) for s in show.segments]

        return self.editor.edit(f"Rename formation '{old}' to '{new}'", change)

    def _rename_dialog(self) -> None:
        cur = self.current()
        if cur is not None:
            new, ok = QInputDialog.getText(self, "Rename formation", "Name:", text=cur.name)
            if ok and new and new != cur.name:
                self.rename(cur.name, new)

    def delete_current(self) -> bool:
        cur = self.current()
        if cur is None:
            return False
        used = [s.id for s in self.editor.show.segments if _uses(s, cur.name)]
        if used:
            self.editor.message.emit(f"formation {cur.name!r} is used by segments {', '.join(used)}")
            return False
        return self.editor.edit(f"Delete formation '{cur.name}'",
                                lambda show: show.formations.pop(_formation_at(show, cur.name)))


# -- motion segments --------------------------------------------------------------------------


class SegmentPanel(QWidget):
    """Motion segments of the selected lane and span: fixed, boundary (matching), sketch (path), procedural."""

    tool_requested = Signal(str)  # 'path' or 'attractor': the stage should take a click
    segment_shown = Signal(object)  # the selected Segment (for the stage overlay) or None

    def __init__(self, editor: ShowEditor) -> None:
        super().__init__()
        self.editor = editor
        self.index: int | None = None  # the selected segment
        self.pending: dict | None = None  # a new sketch or procedural segment waiting for the stage click
        self.type = QComboBox()
        self.type.addItems(["fixed", "boundary", "sketch", "procedural"])
        self.type.currentTextChanged.connect(self._type_fields)
        self.group = QComboBox()
        self.first = QSpinBox()
        self.last = QSpinBox()
        for s in (self.first, self.last):
            s.setRange(1, 100_000)
        self.formation = QComboBox()
        self.matching = QComboBox()
        self.matching.addItems(list(MODES))
        self.strength = QDoubleSpinBox()
        self.strength.setRange(0.1, 10.0)
        self.strength.setValue(1.5)
        self.label = QLabel("Click a segment on the timeline to edit it, drag it to move it; to add one, drag over "
                            "measures of a lane (Shift+drag over existing segments) or type them here.")
        self.label.setWordWrap(True)
        add = QPushButton("Add segment")
        add.clicked.connect(self.add_from_fields)
        self.apply_btn = QPushButton("Apply")
        self.apply_btn.clicked.connect(self.apply_fields)
        self.path_btn = QPushButton("Draw path on stage")
        self.path_btn.clicked.connect(lambda: self.tool_requested.emit("path"))
        self.attr_btn = QPushButton("Place attractor")
        self.attr_btn.clicked.connect(lambda: self.tool_requested.emit("attractor"))
        delete = QPushButton("Delete")
        delete.clicked.connect(self.delete_selected)
        form = QFormLayout()
        form.addRow("type", self.type)
        form.addRow("group", self.group)
        form.addRow("measures", _row(self.first, QLabel("to"), self.last))
        form.addRow("formation", self.formation)
        form.addRow("matching", self.matching)
        form.addRow("attractor strength", self.strength)
        lay = QVBoxLayout(self)
        lay.addWidget(self.label)
        lay.addLayout(form)
        lay.addWidget(_row(add, self.apply_btn, delete))
        lay.addWidget(_row(self.path_btn, self.attr_btn))
        lay.addStretch(1)
        editor.changed.connect(lambda parts: self.refresh_choices())
        self.refresh_choices()
        self._type_fields(self.type.currentText())

    def refresh_choices(self) -> None:
        show = self.editor.show
        g, f = self.group.currentText(), self.formation.currentText()
        self.group.clear()
        self.group.addItems([x.id for x in show.all_groups()] + show.dancer_ids)
        self.group.setCurrentText(g)
        self.formation.clear()
        self.formation.addItems([x.name for x in show.formations])
        self.formation.setCurrentText(f)
        M = show.music.tempo_map.measure_count
        self.first.setMaximum(M)
        self.last.setMaximum(M)
        if self.index is not None and self.index >= len(show.segments):
            self.select(-1)

    def _type_fields(self, typ: str) -> None:
        self.formation.setEnabled(typ in ("fixed", "boundary"))
        self.matching.setEnabled(typ == "boundary")
        self.path_btn.setEnabled(typ == "sketch")
        self.attr_btn.setEnabled(typ == "procedural")
        self.strength.setEnabled(typ == "procedural")

    def set_span(self, lane: str, first: int, last: int) -> None:
        """The lane and measures the user dragged over on the timeline."""
        self.group.setCurrentText(lane)
        self.first.setValue(first)
        self.last.setValue(last)

    def select(self, index: int) -> None:
        """Show segment ``index`` (-1: none) in the fields."""
        segs = self.editor.show.segments
        self.index = index if 0 <= index < len(segs) else None
        if self.index is None:
            self.segment_shown.emit(None)
            return
        s = segs[self.index]
        self.type.setCurrentText(s.type)
        self.group.setCurrentText(s.group)
        self.first.setValue(s.first)
        self.last.setValue(s.last)
        if s.formation is not None:
            self.formation.setCurrentText(s.formation)
        if len(s.to) == 1 and s.to[0][0] is None:
            self.formation.setCurrentText(s.to[0][1])
        self.matching.setCurrentText(s.matching)
        self.label.setText(f"segment {s.id!r}: {s.type}, {s.group}, measures {s.first}-{s.last}")
        self.segment_shown.emit(s)

    def _body(self) -> dict:
        """The fields as a segment's JSON (type, group, measures and the type's own fields)."""
        typ = self.type.currentText()
        body: dict[str, Any] = {"type": typ, "group": self.group.currentText(),
                                "measures": [self.first.value(), max(self.first.value(), self.last.value())]}
        if typ == "fixed":
            body["formation"] = self.formation.currentText()
        elif typ == "boundary":
            body.update(to=self.formation.currentText(), matching=self.matching.currentText(), facing="path")
        return body

    def add_from_fields(self) -> bool:
        """Add a segment from the fields; a sketch or procedural one first takes its path or attractor."""
        body = self._body()
        if body["type"] in ("fixed", "boundary") and not body.get("formation", body.get("to")):
            self.editor.message.emit("draw or pick a formation first")
            return False
        if body["type"] in ("sketch", "procedural"):
            self.pending = body
            self.tool_requested.emit("path" if body["type"] == "sketch" else "attractor")
            return True
        return self._insert(body)

    def _insert(self, body: dict) -> bool:
        first, last = body["measures"]
        segs = self.editor.show.segments
        sid = _fresh(f"{body['type']} ", {s.id for s in segs}, len(segs) + 1)

        def change(show) -> None:
            seg = Segment.from_json({"id": sid, **body}, len(show.segments))
            # A new segment replaces the ones it overlaps on the same lane (one segment owns a dancer at a time).
            keep = [s for s in show.segments if s.group != body["group"] or s.last < first or s.first > last]
            show.segments = sorted(keep + [seg], key=lambda s: s.first)

        ok = self.editor.edit(f"Add {body['type']} segment, measures {first}-{last}", change)
        if ok:
            self.select(next(i for i, s in enumerate(self.editor.show.segments) if s.id == sid))
        return ok

    def stage_input(self, tool: str, points: list) -> bool:
        """A path drawn or an attractor placed on the stage: for the pending new segment, else the selected one."""
        if not points:
            return False
        if self.pending is not None:
            body, self.pending = self.pending, None
            if tool == "path" and body["type"] == "sketch":
                body.update(path=points, spline=len(points) > 2, orient="translate", facing="path")
                return self._insert(body)
            if tool == "attractor" and body["type"] == "procedural":
                body.update(seed=0, max_speed=1.2, rules=[self._attractor(points[0]),
                                                          {"kind": "separation", "radius": 1.4, "strength": 1.5}])
                return self._insert(body)
            return False
        if self.index is None:
            return False
        i = self.index
        seg = self.editor.show.segments[i]
        if tool == "path" and seg.type == "sketch":
            def change(show) -> None:
                show.segments[i] = replace(show.segments[i], path=tuple((x, y) for x, y in points))
            return self._edit_segment(i, "Redraw the path", change)
        if tool == "attractor" and seg.type == "procedural":
            def change(show) -> None:
                s = show.segments[i]
                show.segments[i] = replace(s, rules=s.rules + (Rule.from_json(self._attractor(points[0])),))
            return self._edit_segment(i, "Place an attractor", change)
        return False

    def _attractor(self, point: list) -> dict:
        """An attract rule toward ``point`` (metres) at the panel's strength."""
        return {"kind": "attract", "point": point, "strength": self.strength.value(), "falloff": 2.5}

    def _edit_segment(self, i: int, text: str, change) -> bool:
        """One undoable edit of segment ``i`` (the selected one), selected again afterwards."""
        ok = self.editor.edit(f"{text} of segment {i + 1}", change)
        if ok:
            self.select(i)
        return ok

    def apply_fields(self) -> bool:
        """Apply the fields (type-specific ones, group and measures) to the selected segment."""
        if self.index is None:
            return False
        i, body = self.index, self._body()

        def change(show) -> None:
            s = show.segments[i]
            if s.type != body["type"]:
                raise ValueError("to change a segment's type, delete it and add a new one")
            show.segments[i] = Segment.from_json({**s.to_json(), **body}, i)

        return self._edit_segment(i, "Edit", change)

    def delete_selected(self) -> bool:
        if self.index is None:
            return False
        i = self.index

        def change(show) -> None:
            del show.segments[i]

        ok = self.editor.edit(f"Delete segment {i + 1}", change)
        if ok:
            self.select(-1)
        return ok
