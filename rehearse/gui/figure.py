"""Stick figures of motions: a library clip (steps mode) or the synthesized dancers (synthesis preview).

Joint positions come from :func:`rehearse.motion.kinematics.forward_kinematics`
once for every frame (vectorised), in metres.  The figure is seen from the
audience: horizontal is the motion's first floor axis, vertical its up axis.  Where
pyqtgraph's OpenGL view works the clip can be shown in 3D (:func:`make_clip_view`
picks); offscreen and without OpenGL the projected 2D view is used.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QPoint, QPointF, QTimer

from ..motion.kinematics import forward_kinematics, metres_per_unit, skeleton_height, up_axis
from ..motion.skeleton import Motion
from ..render.preview import stage_points


@dataclass
class Figure:
    """A motion ready to draw: ``points`` (F, P, 3) metres (joints then End Sites), ``bones`` (B, 2) indices."""

    points: np.ndarray
    bones: np.ndarray
    frame_time: float
    up: int
    colour: str = "#2b6cb0"
    name: str = ""
    across: int | None = None  # the floor axis from the figure's right to its left (a front view)
    lift: float = 0.0  # drawn height += lift x depth: upstage dancers stand higher, as seen from the house

    @property
    def frames(self) -> int:
        return int(self.points.shape[0])

    def floor_axes(self) -> tuple[int, int]:
        """The two horizontal axes (across, depth) for the up axis."""
        rest = [a for a in range(3) if a != self.up]
        if self.across in rest and rest[0] != self.across:
            rest.reverse()
        return rest[0], rest[1]

    def projected(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """Bone end points of one frame seen from the front: x (2B,), height (2B,) metres."""
        p = self.points[min(max(frame, 0), self.frames - 1)]
        across, depth = self.floor_axes()
        seg = p[self.bones.reshape(-1)]
        return seg[:, across], seg[:, self.up] + self.lift * seg[:, depth]


def figure_of(motion: Motion, colour: str = "#2b6cb0", name: str = "", scale: float | None = None) -> Figure:
    """FK of every frame of ``motion`` in metres (``scale`` metres per file unit, guessed if None)."""
    up = up_axis(motion)
    if scale is None:
        scale = metres_per_unit(skeleton_height(motion, up))
    pose = forward_kinematics(motion, dtype=np.float32)
    pts = np.concatenate([pose.positions, pose.end_sites], axis=1) * np.float32(scale)
    if up[1] < 0:
        pts[..., up[0]] *= -1
    sk = motion.skeleton
    J = sk.joint_count
    return Figure(pts, np.asarray(sk.bones(), dtype=np.intp).reshape(-1, 2), motion.frame_time, up[0], colour, name,
                  _across_axis(sk.names, pts[:, :J], up[0]))


def stage_figure(motion: Motion, colour: str, name: str, scale: float | None = None, lift: float = 0.35) -> Figure:
    """A synthesized dancer on the stage (metres, x stage left, y upstage), by the synthesis's own mapping
    (:func:`rehearse.render.preview.stage_points`), seen from the house with upstage drawn ``lift`` higher."""
    up = up_axis(motion)
    if scale is None:
        scale = metres_per_unit(skeleton_height(motion, up))
    pts, bones, _ = stage_points(motion, up, scale)
    return Figure(pts.astype(np.float32), np.asarray(bones, dtype=np.intp).reshape(-1, 2), motion.frame_time, 2,
                  colour, name, across=0, lift=lift)


def _mirror_name(name: str) -> str | None:
    """The other side's joint name (lShldr <-> rShldr, LeftArm <-> RightArm), or None."""
    for a, b in (("Left", "Right"), ("left", "right"), ("L", "R"), ("l", "r")):
        for x, y in ((a, b), (b, a)):
            if name.startswith(x) and len(name) > len(x):
                return y + name[len(x):]
    return None


def _across_axis(names: tuple[str, ...], joints: np.ndarray, up: int) -> int:
    """The floor axis along which left and right joints differ most (so the front view is seen square on)."""
    index = {n: i for i, n in enumerate(names)}
    pairs = [(i, index[m]) for n, i in index.items() if (m := _mirror_name(n)) in index and index[m] > i]
    floor = [a for a in range(3) if a != up]
    if not pairs:
        return floor[0]
    a, b = np.array(pairs).T
    spread = np.abs(joints[:, a][..., floor] - joints[:, b][..., floor]).mean(axis=(0, 1))
    return floor[int(np.argmax(spread))]


def bare_plot(widget: pg.PlotWidget, grid: float = 0.2, aspect: bool = True):
    """A plot without pyqtgraph's context menu and auto-range button, with a light grid; returns its PlotItem."""
    pi = widget.getPlotItem()
    pi.setMenuEnabled(False)
    pi.hideButtons()
    pi.setAspectLocked(aspect)
    pi.showGrid(x=True, y=True, alpha=grid)
    return pi


def view_point(widget: pg.PlotWidget, pos) -> QPointF:
    """A viewport pixel position (QPoint or QPointF) in the plot's view coordinates."""
    return widget.getPlotItem().vb.mapSceneToView(widget.mapToScene(pos.toPoint() if hasattr(pos, "toPoint")
                                                                    else pos))


def view_pixel(widget: pg.PlotWidget, x: float, y: float) -> QPoint:
    """The viewport pixel of view point (x, y): the inverse of :func:`view_point` (tests click with it)."""
    return widget.mapFromScene(widget.getPlotItem().vb.mapViewToScene(QPointF(x, y)))


class Looping:
    """Loops ``figures[0]`` at its own frame rate from a timer (about 30 redraws a second)."""

    figures: list[Figure]
    frame: int
    timer: QTimer
    on_frame = None  # called with the frame after each one drawn (the steps mode's video follows it)

    def play(self, on: bool = True) -> None:
        if on and self.figures:
            self.timer.start(33)
        else:
            self.timer.stop()

    def _tick(self) -> None:
        f = self.figures[0]
        self.set_frame((self.frame + max(1, int(round(0.033 / f.frame_time)))) % f.frames)  # type: ignore[attr-defined]


class FigureView(Looping, pg.PlotWidget):
    """Projected 2D stick figures; plays on a timer or follows :meth:`set_time`."""

    def __init__(self, parent=None, title: str = "") -> None:
        super().__init__(parent, background="#fbfaf7")
        pi = bare_plot(self)
        pi.getAxis("left").setLabel("height (m)")
        if title:
            pi.setTitle(title, color="#333333")
        self.figures: list[Figure] = []
        self.curves: list[pg.PlotDataItem] = []
        self.floor = pg.PlotDataItem(pen=pg.mkPen("#8a7a5c", width=2))
        pi.addItem(self.floor)
        self.frame = 0
        self.centre = True  # keep a single clip centred (it may travel out of view)
        self.floor_fixed = False  # set_stage drew a stage floor: the view no longer fits the figures
        self.timer = QTimer(self)
        self.timer.timeout.connect(self._tick)

    def set_figures(self, figures: list[Figure], centre: bool = True) -> None:
        """Replace what is drawn; ``centre`` keeps the figures' mean root in the middle."""
        pi = self.getPlotItem()
        for c in self.curves:
            pi.removeItem(c)
        self.figures, self.centre = figures, centre
        self.curves = [pg.PlotDataItem(connect="pairs", pen=pg.mkPen(f.colour, width=3)) for f in figures]
        for c in self.curves:
            pi.addItem(c)
        self.frame = 0
        self._fit()
        self.set_frame(0)

    def _fit(self) -> None:
        if not self.figures or self.floor_fixed:
            return
        across, depth = self.figures[0].floor_axes()
        hs = np.concatenate([(g.points[..., g.up] + g.lift * g.points[..., depth]).ravel() for g in self.figures])
        lo_h, hi_h = float(np.min(hs)), float(np.max(hs))
        if self.centre:
            half = max(1.0, (hi_h - lo_h) * 0.6)
            self._extent = (-half, half)
        else:
            xs = np.concatenate([g.points[..., across].ravel() for g in self.figures])
            self._extent = (float(np.min(xs)) - 0.5, float(np.max(xs)) + 0.5)
        self.getPlotItem().setXRange(*self._extent, padding=0.05 if self.centre else 0.02)
        self.getPlotItem().setYRange(lo_h - 0.1, hi_h + 0.1, padding=0.05)
        self.ground = lo_h

    def set_stage(self, width: float, depth: float, lift: float) -> None:
        """Draw the stage floor as the house sees it: the front edge at height 0, upstage ``lift`` x depth higher."""
        w, top = width / 2, lift * depth
        self.floor.setData([-w, w, w, -w, -w], [0, 0, top, top, 0])
        self.floor_fixed = True
        self.getPlotItem().setXRange(-w - 0.5, w + 0.5, padding=0.0)
        self.getPlotItem().setYRange(-0.2, top + 2.2, padding=0.0)

    def set_frame(self, frame: int) -> None:
        """Draw every figure at ``frame`` (clamped to each figure's length)."""
        self.frame = frame
        for f, c in zip(self.figures, self.curves):
            x, h = f.projected(frame)
            if self.centre:
                across, _ = f.floor_axes()
                x = x - float(f.points[min(max(frame, 0), f.frames - 1), 0, across])
            c.setData(x, h)
        if self.figures and not self.floor_fixed:
            lo, hi = self._extent
            self.floor.setData([lo, hi], [self.ground, self.ground])
        if self.on_frame is not None:
            self.on_frame(self.frame)

    def set_time(self, seconds: float) -> None:
        """Show the frame at ``seconds`` from the motions' first frame."""
        if self.figures:
            self.set_frame(int(round(seconds / self.figures[0].frame_time)))


def opengl_available() -> bool:
    """Whether a 3D (OpenGL) clip view can be made here: not offscreen, and pyqtgraph.opengl imports."""
    if os.environ.get("QT_QPA_PLATFORM", "") in ("offscreen", "minimal") or os.environ.get("REHEARSE_GUI_NO_GL"):
        return False
    try:
        import pyqtgraph.opengl  # noqa: F401  # lazy: needs PyOpenGL, optional; without it the 2D view is used
    except Exception:  # noqa: BLE001 -- any failure means: use the 2D view
        return False
    return True


class GLFigureView(Looping):
    """The clip as a 3D figure in pyqtgraph's OpenGL view (same interface as :class:`FigureView`)."""

    def __init__(self, parent=None) -> None:
        import pyqtgraph.opengl as gl  # lazy: as in opengl_available (made only where that says it can be)

        self.widget = gl.GLViewWidget(parent)
        self.widget.setCameraPosition(distance=4.5, elevation=12, azimuth=-90)
        grid = gl.GLGridItem()
        grid.setSize(6, 6)
        self.widget.addItem(grid)
        self.lines = gl.GLLinePlotItem(mode="lines", width=3, color=(0.17, 0.42, 0.69, 1.0), antialias=True)
        self.widget.addItem(self.lines)
        self.figures: list[Figure] = []
        self.frame = 0
        self.timer = QTimer(self.widget)
        self.timer.timeout.connect(self._tick)

    def set_figures(self, figures: list[Figure], centre: bool = True) -> None:
        self.figures = figures
        self.set_frame(0)

    def set_frame(self, frame: int) -> None:
        if not self.figures:  # nothing to draw; a video-only clip's video still follows the frame
            self.frame = frame
            if self.on_frame is not None:
                self.on_frame(frame)
            return
        f = self.figures[0]
        self.frame = min(max(frame, 0), f.frames - 1)
        p = f.points[self.frame]
        across, depth = f.floor_axes()
        xyz = np.stack([p[:, across] - p[0, across], p[:, depth] - p[0, depth], p[:, f.up]], axis=1)
        self.lines.setData(pos=xyz[f.bones.reshape(-1)])
        if self.on_frame is not None:
            self.on_frame(self.frame)


def make_clip_view(parent=None):
    """(widget, view): the 3D view where OpenGL works, else the projected 2D view."""
    if opengl_available():
        try:
            v = GLFigureView(parent)
            return v.widget, v
        except Exception:  # noqa: BLE001 -- a broken GL driver falls back to 2D
            pass
    v2 = FigureView(parent, "clip preview (front view)")
    return v2, v2
