"""The stage from above (paper figure 6): outline, wings, centre line, dancers as circles with facing triangles.

Stage coordinates are the package's: metres, origin centre stage on the front
edge, x to stage left, y upstage; the audience is at the bottom of the view.
Facing is a bearing (0 = the audience), drawn as a triangle pointing out of the
dancer's circle.  The view also draws the tools' overlays: the selected
formation's shape and marks, a shape, path or attractor being placed with the
mouse, the selected segment's sketched path and attractors, and the plan's
feasibility warnings.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPoint, QPointF, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QPainterPath
from PySide6.QtWidgets import QGraphicsPathItem, QGraphicsRectItem

from ..errors import RehearseError
from ..show.model import Formation, Segment
from ..stage.formations import bearing_to_vector, layout
from .editing import ShowEditor
from .figure import bare_plot, view_pixel, view_point
from .timeline import WARNING_COLOUR

TOOLS = ("polyline", "polygon", "path", "attractor")
WING_COLOUR = "#8c8c8c"


def triangles_path(pos: np.ndarray, facing: np.ndarray, radius: np.ndarray) -> QPainterPath:
    """One path of facing triangles: tip 1.6 radii out along the bearing, base across the circle."""
    path = QPainterPath()
    if len(pos) == 0:
        return path
    fwd = bearing_to_vector(facing)  # (n, 2)
    side = np.stack([-fwd[:, 1], fwd[:, 0]], axis=1)
    r = radius[:, None]
    tip = pos + fwd * r * 1.65
    a = pos + side * r * 0.55 + fwd * r * 0.35
    b = pos - side * r * 0.55 + fwd * r * 0.35
    for t, p, q in zip(tip, a, b):
        path.moveTo(QPointF(*t))
        path.lineTo(QPointF(*p))
        path.lineTo(QPointF(*q))
        path.closeSubpath()
    return path


class StageView(pg.PlotWidget):
    """The 2D stage.  ``drawn(tool, points)`` fires when a shape, path or attractor is finished."""

    drawn = Signal(str, list)

    def __init__(self, editor: ShowEditor, parent=None) -> None:
        super().__init__(parent, background="#f4f1ea")
        self.editor = editor
        self.tool: str | None = None
        self.points: list[tuple[float, float]] = []
        self.seconds = 0.0
        self._static: list = []
        self._overlay: list = []
        pi = bare_plot(self, grid=0.15)
        pi.getAxis("bottom").setLabel("x (m, stage left →)")
        pi.getAxis("left").setLabel("y (m, upstage ↑)")
        self.circles = pg.ScatterPlotItem(pxMode=False)
        self.circles.setZValue(30)
        pi.addItem(self.circles)
        self.triangles = QGraphicsPathItem()
        self.triangles.setBrush(QBrush(QColor("#fdfdfd")))
        self.triangles.setPen(pg.mkPen("#202020", width=1.2, cosmetic=True))
        self.triangles.setZValue(31)
        pi.addItem(self.triangles)
        self.labels: list[pg.TextItem] = []
        self.warn_marks = pg.ScatterPlotItem(pxMode=False, symbol="o", brush=pg.mkBrush(0, 0, 0, 0),
                                             pen=pg.mkPen(WARNING_COLOUR, width=3, cosmetic=True))
        self.warn_marks.setZValue(29)
        pi.addItem(self.warn_marks)
        self.drawing = pg.PlotDataItem(pen=pg.mkPen("#1f77b4", width=2.5, style=Qt.PenStyle.DashLine),
                                       symbol="o", symbolSize=8, symbolBrush="#1f77b4")
        self.drawing.setZValue(40)
        pi.addItem(self.drawing)
        self.overlay_formation: Formation | None = None
        self.overlay_segment: Segment | None = None
        editor.changed.connect(self._changed)
        editor.plan_changed.connect(self.refresh)
        self.build_stage()
        self.refresh()

    def _drop(self, items: list) -> list:
        """Take ``items`` off the plot; returns the empty list to keep."""
        for it in items:
            self.getPlotItem().removeItem(it)
        return []

    # -- the stage itself -------------------------------------------------------------------

    def build_stage(self) -> None:
        """Outline, wings (grey rectangles), centre line, the audience side."""
        pi = self.getPlotItem()
        self._static = self._drop(self._static)
        st = self.editor.show.stage
        w, d = st.width, st.depth
        floor = QGraphicsRectItem(-w / 2, 0, w, d)
        floor.setBrush(QBrush(QColor("#d9c7a7")))
        floor.setPen(pg.mkPen("#3b3326", width=2.5, cosmetic=True))
        floor.setZValue(-20)
        self._static.append(floor)
        for wing in st.wings:
            r = QGraphicsRectItem(wing.x - wing.width / 2, wing.y - wing.depth / 2, wing.width, wing.depth)
            r.setBrush(QBrush(QColor(WING_COLOUR)))
            r.setPen(pg.mkPen("#5e5e5e", width=1, cosmetic=True))
            r.setZValue(-19)
            r.setToolTip(f"wing {wing.name}")
            self._static.append(r)
            t = pg.TextItem(wing.name, color="#f0f0f0", anchor=(0.5, 0.5))
            t.setPos(wing.x, wing.y)
            self._static.append(t)
        centre = pg.PlotDataItem([0, 0], [0, d], pen=pg.mkPen("#3b3326", width=1.2, style=Qt.PenStyle.DashLine))
        self._static.append(centre)
        quarter = pg.PlotDataItem([-w / 4, -w / 4, np.nan, w / 4, w / 4], [0, d, np.nan, 0, d], connect="finite",
                                  pen=pg.mkPen("#a08f70", width=0.8, style=Qt.PenStyle.DotLine))
        self._static.append(quarter)
        aud = pg.TextItem("AUDIENCE", color="#6b5f4b", anchor=(0.5, 0))
        aud.setPos(0, -0.25)
        self._static.append(aud)
        for side, x in (("SR", -w / 2), ("SL", w / 2)):
            t = pg.TextItem(side, color="#6b5f4b", anchor=(0.5, 1))
            t.setPos(x, d + 0.05)
            self._static.append(t)
        for it in self._static:
            pi.addItem(it)
        margin = max((abs(wg.x) + wg.width / 2 for wg in st.wings), default=w / 2) + 0.4
        pi.setXRange(-margin, margin, padding=0.0)
        pi.setYRange(-0.8, d + 0.5, padding=0.0)

    def _changed(self, parts: list) -> None:
        if "stage" in parts:
            self.build_stage()
        self.refresh()

    # -- dancers at the music position ----------------------------------------------------------

    def set_time(self, seconds: float) -> None:
        """Show the plan at ``seconds`` on the song's clock (the overlays do not depend on it)."""
        self.seconds = float(seconds)
        self._draw_dancers()

    def positions(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions (n, 2) m, facing (n,) deg and radius (n,) m of the dancers at the current time."""
        plan = self.editor.plan
        n = len(self.editor.show.dancers)
        if plan is None or len(plan.dancers) != n:
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
        pos, fac = plan.at(self.seconds)
        return pos[0], fac[0], plan.radius

    def refresh(self) -> None:
        """Redraw dancers and overlays for the current time and selection."""
        self._draw_dancers()
        self._draw_overlays()

    def _draw_dancers(self) -> None:
        """Circles, facing triangles, names and warning rings at the current time (30 times a second in play)."""
        show = self.editor.show
        pos, fac, rad = self.positions()
        ids = [d.id for d in show.dancers][: len(pos)]
        colours = [d.colour for d in show.dancers][: len(pos)]
        self.circles.setData(pos[:, 0] if len(pos) else [], pos[:, 1] if len(pos) else [],
                             size=2 * rad if len(pos) else 1, brush=[pg.mkBrush(c) for c in colours],
                             pen=pg.mkPen("#202020", width=1.5, cosmetic=True) if len(pos) else None,
                             data=ids)
        self.triangles.setPath(triangles_path(pos, fac, rad))
        if [t.toPlainText() for t in self.labels] != ids:  # new names only when the dancers change
            self.labels = self._drop(self.labels)
            for d in ids:
                t = pg.TextItem(d, color="#202020", anchor=(0.5, -0.15))
                t.setZValue(32)
                self.getPlotItem().addItem(t)
                self.labels.append(t)
        for t, p, r in zip(self.labels, pos, rad):
            t.setPos(p[0], p[1] - r)
        self._mark_warnings(pos, rad)

    def current_measure(self) -> int:
        m, _ = self.editor.show.music.tempo_map.seconds_to_measure_beat(self.seconds)
        return int(m)

    def _mark_warnings(self, pos: np.ndarray, rad: np.ndarray) -> None:
        plan = self.editor.plan
        if plan is None or not len(pos):
            self.warn_marks.setData([], [])
            return
        m = self.current_measure()
        idx = {d: i for i, d in enumerate(plan.dancers)}
        hit = sorted({idx[w.dancer] for w in plan.warnings if w.measure == m and w.dancer in idx})
        self.warn_marks.setData(pos[hit, 0], pos[hit, 1], size=2 * rad[hit] + 0.35)
        self.warn_marks.setToolTip("\n".join(w.message for w in plan.warnings if w.measure == m) or None)

    # -- overlays: formation shapes, paths, attractors ---------------------------------------

    def show_formation(self, formation: Formation | None) -> None:
        self.overlay_formation = formation
        self._draw_overlays()

    def show_segment(self, segment: Segment | None) -> None:
        self.overlay_segment = segment
        self._draw_overlays()

    def _draw_overlays(self) -> None:
        pi = self.getPlotItem()
        self._overlay = self._drop(self._overlay)
        f = self.overlay_formation
        if f is not None:
            self._formation_overlay(f)
        s = self.overlay_segment
        if s is not None and s.type == "sketch" and s.path:
            p = np.asarray(s.path, dtype=float)
            self._overlay.append(pg.PlotDataItem(p[:, 0], p[:, 1], pen=pg.mkPen("#2a9d3a", width=3),
                                                 symbol="s", symbolSize=7, symbolBrush="#2a9d3a"))
        if s is not None and s.type == "procedural":
            pts = [r.point for r in s.rules if r.kind in ("attract", "repel", "seek", "flee")]
            if pts:
                p = np.asarray(pts, dtype=float)
                self._overlay.append(pg.ScatterPlotItem(p[:, 0], p[:, 1], symbol="star", size=22,
                                                        brush=pg.mkBrush("#a873c9"), pen=pg.mkPen("#3d1f52")))
        for it in self._overlay:
            it.setZValue(25)
            pi.addItem(it)

    def _formation_overlay(self, form: Formation) -> None:
        v = form.shape.vertices() if form.shape.kind != "points" else np.asarray(form.shape.points, dtype=float)
        if form.shape.closed and len(v):
            v = np.vstack([v, v[:1]])
        if len(v):
            self._overlay.append(pg.PlotDataItem(v[:, 0], v[:, 1], pen=pg.mkPen("#1f77b4", width=2)))
        if form.mirror is not None:
            (ax, ay), (bx, by) = form.mirror
            self._overlay.append(pg.PlotDataItem([ax, bx], [ay, by],
                                                 pen=pg.mkPen("#1f77b4", width=1, style=Qt.PenStyle.DashDotLine)))
        try:
            marks = layout(form, len(self.editor.show.dancers))
        except RehearseError:
            return
        p = marks.positions
        self._overlay.append(pg.ScatterPlotItem(p[:, 0], p[:, 1], pxMode=False, size=0.5, symbol="o",
                                                brush=pg.mkBrush(31, 119, 180, 60), pen=pg.mkPen("#1f77b4")))

    # -- mouse tools ---------------------------------------------------------------------------

    def start_tool(self, tool: str | None) -> None:
        """Begin placing a ``polyline``/``polygon`` shape, a sketched ``path`` or an ``attractor`` (None: stop)."""
        if tool is not None and tool not in TOOLS:
            raise ValueError(f"unknown tool {tool!r}")
        self.tool = tool
        self.points = []
        self.drawing.setData([], [])
        self.setCursor(Qt.CursorShape.CrossCursor if tool else Qt.CursorShape.ArrowCursor)
        if tool:
            self.setFocus()

    def stage_point(self, pos) -> tuple[float, float]:
        """The stage point (x, y) metres, to the centimetre, under a viewport pixel position."""
        p = view_point(self, pos)
        return round(float(p.x()), 2), round(float(p.y()), 2)

    def pixel_of(self, x: float, y: float) -> QPoint:
        """Viewport pixel of stage point (x, y) metres -- for tests."""
        return view_pixel(self, x, y)

    def mousePressEvent(self, ev) -> None:  # noqa: N802 (Qt's name)
        if self.tool is None or ev.button() != Qt.MouseButton.LeftButton:
            return super().mousePressEvent(ev)
        pt = self.stage_point(ev.position())
        if self.tool == "attractor":  # one click places it
            self.start_tool(None)
            self.drawn.emit("attractor", [list(pt)])
        else:
            self.points.append(pt)
            p = np.asarray(self.points)
            closed = np.vstack([p, p[:1]]) if self.tool == "polygon" and len(p) > 2 else p
            self.drawing.setData(closed[:, 0], closed[:, 1])
        ev.accept()
        return None

    def mouseDoubleClickEvent(self, ev) -> None:  # noqa: N802
        if self.tool in ("polyline", "polygon", "path"):
            self.finish_tool()
            ev.accept()
            return None
        return super().mouseDoubleClickEvent(ev)

    def keyPressEvent(self, ev) -> None:  # noqa: N802
        if self.tool and ev.key() in (Qt.Key.Key_Return, Qt.Key.Key_Enter):
            self.finish_tool()
            return None
        if self.tool and ev.key() == Qt.Key.Key_Escape:
            self.start_tool(None)
            return None
        return super().keyPressEvent(ev)

    def finish_tool(self) -> None:
        """End the shape or path being drawn and report it (a double click's second press adds no point)."""
        tool, pts = self.tool, list(dict.fromkeys(self.points))
        self.start_tool(None)
        if tool:
            self.drawn.emit(tool, [list(p) for p in pts])
