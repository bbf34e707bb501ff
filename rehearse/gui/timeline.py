"""The authoring timeline along the bottom: the song's measures and markers, one lane per group.

x is musical time in measures (measure ``m`` spans ``[m, m + 1)``); the music
cursor sits at a fractional measure and is converted to seconds through the
show's :class:`~rehearse.music.timeline.TempoMap`.  In steps mode the lanes hold
the step timeline (a step list item dragged onto a lane lands on the measure under
the pointer); in group mode they hold the motion segments and the feasibility
warnings of the plan.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPoint, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QPen
from PySide6.QtWidgets import QGraphicsRectItem

from ..errors import RehearseError
from ..music.beats import MEASURE_LOW_CONFIDENCE, BeatAnalysis, analyse_file
from ..music.formats import is_audio_path
from ..music.song import tempo_file_for
from ..music.timeline import TempoMap
from ..show.model import Segment, StepEntry
from .editing import ShowEditor
from .figure import view_pixel, view_point

STEP_MIME = "application/x-rehearse-step"
HEADER = 0.6  # the top row (measure numbers, meters, markers), in lane heights above lane 0
SEGMENT_COLOURS = {"fixed": "#7f93b8", "boundary": "#e8a33d", "sketch": "#5fae6b", "procedural": "#a873c9"}
STEP_COLOUR = "#4aa3a8"
WARNING_COLOUR = "#d62728"
UNSURE_COLOUR = "#5c4718"  # measures the recording's analysis is unsure of (header band: dark amber, markers stay legible)
LABEL_CHARS, LABEL_WIDTH = 22, 160  # lane names longer than this are elided (the axis hides what does not fit)


def _elide(text: str, n: int) -> str:
    return text if len(text) <= n else text[: n - 1] + "…"


@dataclass
class Lane:
    """One row: a group (or a dancer addressed directly) at ``depth`` in the hierarchy."""

    id: str
    label: str
    depth: int


@dataclass
class Block:
    """A box on a lane: ``kind`` 'step' or 'segment', ``index`` into show.steps / show.segments."""

    kind: str
    index: int
    lane: int
    first: float
    end: float  # exclusive, in measures
    label: str


def step_payload(step: str, measures: int, constraints: dict | None = None) -> bytes:
    """The drag-and-drop payload of a step list item."""
    return json.dumps({"step": step, "measures": int(measures), "constraints": constraints or {}}).encode()


def segment_label(seg: Segment) -> str:
    """A segment's text on the timeline: its id and what it does."""
    typ = seg.type
    whole = len(seg.to) == 1 and seg.to[0][0] is None
    what = {"fixed": seg.formation, "boundary": f"-> {seg.to[0][1]} ({seg.matching})" if whole else "-> sub-formations",
            "sketch": f"path of {len(seg.path)} points",
            "procedural": ", ".join(r.kind for r in seg.rules)}.get(typ, "")
    return f"{seg.id}: {typ} {what}" if seg.id else f"{typ} {what}"


def step_label(step: StepEntry) -> str:
    """A step's text on the timeline: its name and constraints."""
    extra = ", ".join(f"{k} {v}" for k, v in step.constraints.items() if isinstance(v, str | int | float))
    return step.step + (f" [{extra}]" if extra else "")


class TimelineView(pg.PlotWidget):
    """Measures, markers, lanes and blocks; emits what the user points at."""

    position_changed = Signal(float)  # seconds on the song's clock
    block_selected = Signal(str, int)  # kind, index (-1: none)
    span_selected = Signal(str, int, int)  # lane id, first, last measure (inclusive)

    def __init__(self, editor: ShowEditor, parent=None) -> None:
        super().__init__(parent, background="#1e2126")
        self.editor = editor
        self.mode = "steps"
        self.lanes: list[Lane] = []
        self.blocks: list[Block] = []
        self.selected: tuple[str, int] | None = None
        self.span: tuple[str, int, int] | None = None
        self._items: list = []
        self._press: tuple[int, int] | None = None
        self._grabbed: Block | None = None
        self._ranged = False  # the x range is set once; later rebuilds keep the user's zoom
        self.warning_marks: pg.ScatterPlotItem | None = None  # the warning marks drawn in group mode
        self.unsure_measures: list[tuple[int, float]] = []  # (measure, confidence) shown as unsure
        self.setAcceptDrops(True)
        self.viewport().setAcceptDrops(True)
        pi = self.getPlotItem()
        pi.setMenuEnabled(False)
        pi.hideButtons()
        pi.invertY(True)
        pi.setMouseEnabled(x=True, y=False)
        pi.showGrid(x=False, y=False)
        for ax in ("left", "bottom"):
            pi.getAxis(ax).setTextPen("#c8ccd2")
            pi.getAxis(ax).setPen("#5a6068")
        pi.getAxis("left").setWidth(LABEL_WIDTH)
        self.cursor = pg.InfiniteLine(pos=1.0, angle=90, movable=True, pen=pg.mkPen("#ff5050", width=2),
                                      hoverPen=pg.mkPen("#ff9090", width=3))
        self.cursor.setZValue(100)
        self.cursor.sigPositionChanged.connect(self._cursor_moved)
        pi.addItem(self.cursor, ignoreBounds=True)
        editor.changed.connect(lambda parts: self.rebuild())
        editor.plan_changed.connect(self.rebuild)
        self.rebuild()

    # -- coordinates ----------------------------------------------------------------------

    @property
    def tempo_map(self):
        return self.editor.show.music.tempo_map

    def measure_to_seconds(self, x: float) -> float:
        """Seconds at fractional measure ``x`` (measure m, beat 1 + fraction x numerator)."""
        m = int(math.floor(x))
        beats = self.tempo_map.meter_at_measure(max(m, 1)).numerator
        return float(self.tempo_map.measure_beat_to_seconds(m, 1.0 + (x - m) * beats))

    def seconds_to_measure(self, s: float) -> float:
        m, beat = self.tempo_map.seconds_to_measure_beat(s)
        beats = self.tempo_map.meter_at_measure(max(int(m), 1)).numerator
        return float(m) + (float(beat) - 1.0) / beats

    def lane_y(self, lane: int) -> float:
        return lane + 0.5

    def view_point(self, pos) -> QPointF:
        """Widget (viewport) pixel position to (measure, lane row) view coordinates."""
        return view_point(self, pos)

    def pixel_of(self, measure: float, lane: int) -> QPoint:
        """Viewport pixel position of (measure, middle of lane) -- for tests and tooltips."""
        return view_pixel(self, measure, self.lane_y(lane))

    def lane_at(self, y: float) -> int | None:
        i = int(math.floor(y))
        return i if 0 <= i < len(self.lanes) else None

    def lane_index(self, lane_id: str) -> int | None:
        return next((i for i, ln in enumerate(self.lanes) if ln.id == lane_id), None)

    # -- content -------------------------------------------------------------------------

    def set_mode(self, mode: str) -> None:
        """'steps' (the step timeline) or 'group' (motion segments and warnings)."""
        self.mode = mode
        self.selected = None
        self.rebuild()

    def _lanes(self) -> list[Lane]:
        show = self.editor.show
        lanes: list[Lane] = []

        def walk(g, depth: int) -> None:
            lanes.append(Lane(g.id, g.name or g.id, depth))
            for s in g.subgroups:
                walk(s, depth + 1)

        for g in show.groups:
            walk(g, 0)
        known = {ln.id for ln in lanes}
        items = show.steps if self.mode == "steps" else show.segments
        for d in show.dancers:  # a dancer gets a lane when something addresses them directly
            if d.id not in known and any(it.group == d.id for it in items):
                lanes.append(Lane(d.id, d.name, 1))
        return lanes

    def rebuild(self) -> None:
        """Redraw everything from the document (cheap: tens of items)."""
        pi = self.getPlotItem()
        for it in self._items:
            pi.removeItem(it)
        self._items = []
        self.warning_marks = None
        tm = self.editor.show.music.tempo_map
        self.lanes = self._lanes()
        n = len(self.lanes)
        bottom = n + (1 if self.mode == "group" else 0)
        self._draw_grid(tm.measure_count, bottom)
        self._draw_header(tm)
        self.blocks = self._blocks()
        self._draw_blocks()
        self._draw_span()
        if self.mode == "group":
            self._warnings(n)
        self._set_axes(tm.measure_count, bottom)

    def _band(self, rect: QRectF, colour: str | QColor, z: float) -> QGraphicsRectItem:
        """A filled rectangle without an outline at depth ``z``, added to the plot."""
        r = QGraphicsRectItem(rect)
        r.setBrush(QBrush(QColor(colour)))
        r.setPen(QPen(Qt.PenStyle.NoPen))
        r.setZValue(z)
        self._add(r)
        return r

    def _draw_grid(self, measures: int, bottom: int) -> None:
        """Lane backgrounds (alternating), the header row, a thin line at every measure, a stronger one at
        every 4th (phrases)."""
        for i in range(bottom):
            self._band(QRectF(1, i, measures, 1), "#262a30" if i % 2 == 0 else "#2c3037", -10)
        self._band(QRectF(1, -HEADER, measures, HEADER), "#33373e", -10)
        xs = np.arange(1, measures + 2, dtype=float)
        ys = np.tile([-HEADER, bottom], len(xs))
        self._add(pg.PlotDataItem(np.repeat(xs, 2), ys, connect="pairs", pen=pg.mkPen("#464b53", width=1)))
        strong = xs[(xs - 1) % 4 == 0]
        self._add(pg.PlotDataItem(np.repeat(strong, 2), np.tile([-HEADER, bottom], len(strong)), connect="pairs",
                                  pen=pg.mkPen("#6a717b", width=1.5)))

    def _draw_header(self, tm: TempoMap) -> None:
        """Measure numbers and meter changes in the header, the measures the analysis is unsure of, markers."""
        every = 1 if tm.measure_count <= 48 else 4
        for measure in tm.measures:
            if (measure.index - 1) % every == 0:
                t = pg.TextItem(str(measure.index), color="#c8ccd2", anchor=(0, 0))
                t.setPos(measure.index + 0.05, -HEADER)
                self._add(t)
        for meter in tm.meters:
            mi, _ = tm.ticks_to_measure_beat(meter.tick)
            t = pg.TextItem(meter.text, color="#8fd0ff", anchor=(1, 0))  # top right of its first measure
            t.setPos(int(mi) + 0.97, -HEADER)
            self._add(t)
        # measures the analysis of a recording is unsure of: an amber band in the header, with a tooltip
        self.unsure_measures = self._unsure_measures()
        for m, c in self.unsure_measures:
            band = self._band(QRectF(m, -HEADER, 1, HEADER), UNSURE_COLOUR, -9)
            band.setToolTip(f"measure {m}: the analysis is unsure of it ({c:.2f}); check it, or pin it with "
                            "`rehearse timeline fix SONG --downbeat S --meter A/B` (or --tap)")
        # markers: dashed lines with their text
        for mk in tm.markers:
            x = self.seconds_to_measure(float(tm.ticks_to_seconds(mk.tick)))
            self._add(pg.InfiniteLine(pos=x, angle=90, pen=pg.mkPen("#f0b030", width=1.5, style=Qt.PenStyle.DashLine)))
            t = pg.TextItem(mk.text, color="#f0b030", anchor=(0, 1))
            t.setPos(x + 0.05, -0.02)
            self._add(t)

    def _draw_blocks(self) -> None:
        """The steps or segments as boxes on their lanes, the selected one outlined, each with its label."""
        show = self.editor.show
        for b in self.blocks:
            colour = STEP_COLOUR if b.kind == "step" else SEGMENT_COLOURS.get(
                show.segments[b.index].type, "#888888")
            r = QGraphicsRectItem(QRectF(b.first + 0.04, b.lane + 0.12, b.end - b.first - 0.08, 0.76))
            brush = QColor(colour)
            r.setBrush(QBrush(brush))
            sel = self.selected == (b.kind, b.index)
            r.setPen(pg.mkPen("#ffffff", width=2.5) if sel else pg.mkPen(brush.darker(150), width=1))
            r.setZValue(5)
            r.setToolTip(b.label)
            # the label is a child of its box, clipped to it: long names never spill onto the next block
            r.setFlag(QGraphicsRectItem.GraphicsItemFlag.ItemClipsChildrenToShape, True)
            self._add(r)
            t = pg.TextItem(b.label, color="#101214", anchor=(0, 0.5))
            t.setParentItem(r)
            t.setPos(b.first + 0.1, b.lane + 0.5)

    def _draw_span(self) -> None:
        """The span being drawn (lane, first and last measure), as a dotted box."""
        li = None if self.span is None else self.lane_index(self.span[0])
        if self.span is None or li is None:
            return
        r = QGraphicsRectItem(QRectF(self.span[1], li + 0.05, self.span[2] - self.span[1] + 1, 0.9))
        r.setBrush(QBrush(QColor(255, 255, 255, 40)))
        r.setPen(pg.mkPen("#ffffff", width=1, style=Qt.PenStyle.DotLine))
        r.setZValue(4)
        self._add(r)

    def _set_axes(self, measures: int, bottom: int) -> None:
        """Lane names down the left, measure numbers along the bottom, the limits; the first time, the whole song."""
        pi = self.getPlotItem()
        n = len(self.lanes)
        ticks = [(self.lane_y(i), _elide(("  " * ln.depth) + ln.label, LABEL_CHARS)) for i, ln in enumerate(self.lanes)]
        if self.mode == "group":
            ticks.append((self.lane_y(n), "warnings"))
        pi.getAxis("left").setTicks([ticks, []])
        pi.getAxis("bottom").setTicks([[(float(m), str(m)) for m in range(1, measures + 2, 4)],
                                       [(float(m), "") for m in range(1, measures + 2)]])
        pi.setLimits(xMin=0.5, xMax=measures + 1.5, yMin=-HEADER - 0.1, yMax=bottom + 0.1)
        pi.setYRange(-HEADER, bottom, padding=0.02)
        if not self._ranged:
            pi.setXRange(1, measures + 1, padding=0.01)
            self._ranged = True

    def _unsure_measures(self) -> list[tuple[int, float]]:
        """(measure, confidence) of the measures below MEASURE_LOW_CONFIDENCE, when the show's song is a
        recording read by the analysis (no tempo file pins it); [] otherwise."""
        res = song_analysis(self.editor)
        if res is None:
            return []
        return [(i + 1, float(c)) for i, c in enumerate(res.measure_confidence) if c < MEASURE_LOW_CONFIDENCE]

    def _add(self, item) -> None:
        self.getPlotItem().addItem(item, ignoreBounds=True)
        self._items.append(item)

    def _blocks(self) -> list[Block]:
        show = self.editor.show
        out = []
        if self.mode == "steps":
            for i, s in enumerate(show.steps):
                li = self.lane_index(s.group)
                if li is not None:
                    out.append(Block("step", i, li, s.start_measure, s.start_measure + s.measures, step_label(s)))
        else:
            for i, g in enumerate(show.segments):
                li = self.lane_index(g.group)
                if li is not None:
                    out.append(Block("segment", i, li, g.first, g.last + 1, segment_label(g)))
        return out

    def _warnings(self, row: int) -> None:
        """A mark per warning on the warnings row and on every lane the dancer is in (hover: the message)."""
        plan = self.editor.plan
        if plan is None or not plan.warnings:
            return
        members = {g.id: set(g.members) for g in self.editor.show.all_groups()}
        xs, ys, tips = [], [], []
        for w in plan.warnings:
            rows = [self.lane_y(row)] + [i + 0.9 for i, ln in enumerate(self.lanes)
                                         if ln.id == w.dancer or w.dancer in members.get(ln.id, ())]
            xs += [w.measure + 0.5] * len(rows)
            ys += rows
            tips += [w.message] * len(rows)
        sc = pg.ScatterPlotItem(xs, ys, data=tips, symbol="t1", size=11, brush=pg.mkBrush(WARNING_COLOUR),
                                pen=pg.mkPen("#ffffff", width=0.8), tip=None, hoverable=True)
        sc.setToolTip(f"{len(plan.warnings)} feasibility warnings; hover a mark")
        sc.setZValue(20)
        self._add(sc)
        self.warning_marks = sc

    # -- the music cursor ------------------------------------------------------------------

    def set_position(self, seconds: float) -> None:
        """Move the cursor to ``seconds`` without echoing position_changed."""
        self.cursor.blockSignals(True)
        self.cursor.setValue(self.seconds_to_measure(seconds))
        self.cursor.blockSignals(False)

    def position(self) -> float:
        """The cursor's time in seconds."""
        return self.measure_to_seconds(float(self.cursor.value()))

    def _cursor_moved(self) -> None:
        M = self.tempo_map.measure_count
        x = min(max(float(self.cursor.value()), 1.0), M + 1.0)
        self.position_changed.emit(self.measure_to_seconds(x))

    # -- mouse -------------------------------------------------------------------------------

    def block_at(self, x: float, y: float) -> Block | None:
        return next((b for b in self.blocks if b.lane == int(math.floor(y)) and b.first <= x < b.end), None)

    def mousePressEvent(self, ev) -> None:  # noqa: N802 (Qt's name)
        if ev.button() != Qt.MouseButton.LeftButton:
            return super().mousePressEvent(ev)
        p = self.view_point(ev.position())
        near_cursor = abs(self.pixel_of(float(self.cursor.value()), 0).x() - ev.position().x()) < 6
        if near_cursor:
            return super().mousePressEvent(ev)
        if p.y() < 0:  # header: place the music cursor
            self.cursor.setValue(max(1.0, p.x()))
            ev.accept()
            return None
        b = self.block_at(p.x(), p.y())
        self.selected = (b.kind, b.index) if b else None
        self.block_selected.emit(b.kind if b else "", b.index if b else -1)
        li = self.lane_at(p.y())
        self._press = (li, int(math.floor(p.x()))) if li is not None else None
        # a press on a block and a release elsewhere moves the block; with Shift it selects a span over blocks
        self._grabbed = None if ev.modifiers() & Qt.KeyboardModifier.ShiftModifier else b
        ev.accept()
        return None

    def mouseReleaseEvent(self, ev) -> None:  # noqa: N802
        if self._press is None or ev.button() != Qt.MouseButton.LeftButton:
            return super().mouseReleaseEvent(ev)
        li, m0 = self._press
        self._press = None
        p = self.view_point(ev.position())
        m1 = int(math.floor(p.x()))
        M = self.tempo_map.measure_count
        grabbed, self._grabbed = self._grabbed, None
        to_lane = self.lane_at(p.y())
        if grabbed is not None and to_lane is not None and (m1 != m0 or to_lane != li):
            self.move_block(grabbed, m1 - m0, self.lanes[to_lane].id)
            ev.accept()
            return None
        a, b = sorted((min(max(m0, 1), M), min(max(m1, 1), M)))
        self.span = (self.lanes[li].id, a, b)
        self.span_selected.emit(*self.span)
        self.rebuild()
        ev.accept()
        return None

    def mouseMoveEvent(self, ev) -> None:  # noqa: N802
        if self._press is not None:
            ev.accept()
            return None
        return super().mouseMoveEvent(ev)

    def move_block(self, block: Block, by: int, lane: str) -> bool:
        """Move a step or segment ``by`` measures (and onto ``lane``), kept inside the song."""
        M = self.tempo_map.measure_count
        length = int(block.end - block.first)
        first = min(max(int(block.first) + by, 1), M - length + 1)
        i = block.index

        def change(show) -> None:
            if block.kind == "step":
                show.steps[i] = replace(show.steps[i], start_measure=first, group=lane)
            else:
                show.segments[i] = replace(show.segments[i], first=first, last=first + length - 1, group=lane)

        what = "step" if block.kind == "step" else "segment"
        ok = self.editor.edit(f"Move {what} to {lane}, measure {first}", change)
        if ok:
            self.selected = (block.kind, i)
            self.rebuild()
        return ok

    # -- drag and drop of steps --------------------------------------------------------------

    def dragEnterEvent(self, ev) -> None:  # noqa: N802
        if ev.mimeData().hasFormat(STEP_MIME) and self.mode == "steps":
            ev.acceptProposedAction()
        else:
            ev.ignore()

    def dragMoveEvent(self, ev) -> None:  # noqa: N802
        p = self.view_point(ev.position())
        if ev.mimeData().hasFormat(STEP_MIME) and self.lane_at(p.y()) is not None and p.x() >= 1:
            ev.acceptProposedAction()
        else:
            ev.ignore()

    def dropEvent(self, ev) -> None:  # noqa: N802
        if not ev.mimeData().hasFormat(STEP_MIME):
            ev.ignore()
            return
        payload = json.loads(bytes(ev.mimeData().data(STEP_MIME)).decode())
        p = self.view_point(ev.position())
        li = self.lane_at(p.y())
        if li is None or p.x() < 1:
            ev.ignore()
            return
        if self.place_step(self.lanes[li].id, int(math.floor(p.x())), payload):
            ev.acceptProposedAction()
        else:
            ev.ignore()

    def place_step(self, group: str, measure: int, payload: dict) -> bool:
        """Put a step on ``group``'s lane from ``measure``; steps of that lane it covers are replaced."""
        M = self.tempo_map.measure_count
        n = max(1, min(int(payload.get("measures", 1)), M - measure + 1))
        if measure > M:
            return False
        item = StepEntry(group, payload["step"], measure, n, dict(payload.get("constraints") or {}))

        def change(show) -> None:
            keep = [s for s in show.steps if s.group != group or s.start_measure + s.measures <= measure
                    or s.start_measure >= measure + n]
            show.steps = sorted(keep + [item], key=lambda s: (s.group, s.start_measure))

        return self.editor.edit(f"Place '{payload['step']}' on {group}, measure {measure}", change)


def song_analysis(editor: ShowEditor) -> BeatAnalysis | None:
    """The analysis the show's song was read by, when it is a recording that no tempo file pins (cached per
    file: the show's map came from it); None for a MIDI song, a pinned one, or one that cannot be read."""
    rel = editor.show.music.path
    if not rel:
        return None
    song = Path(rel)
    if not song.is_absolute() and editor.path is not None:
        song = editor.path.parent / song
    if not (is_audio_path(song) and song.is_file()) or tempo_file_for(song).exists():
        return None
    try:
        return analyse_file(song)
    except RehearseError:
        return None
