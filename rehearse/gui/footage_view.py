"""Steps mode: a clip's reference video beside its figure, in sync, with a slider that scrubs both.

The clip's footage (``clips/<clip>.footage``, times on the clip's clock) is shown at the
figure's frame: frame ``k`` of the clip is the video frame shown at ``k * frame_time``
seconds (the last one captured by then).  The figure view calls back on every frame it draws,
so looping and scrubbing keep the two together; dragging the slider stops the loop.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import Qt
from PySide6.QtGui import QImage, QPixmap
from PySide6.QtWidgets import QLabel, QSizePolicy, QSlider, QSplitter, QVBoxLayout, QWidget


class ClipFootagePane(QWidget):
    """The steps mode's centre: ``clip_widget`` (showing ``clip_view``), the clip's video beside it, a slider."""

    def __init__(self, clip_widget: QWidget, clip_view, parent=None) -> None:
        super().__init__(parent)
        self.clip_view = clip_view
        self.footage = None  # rehearse.footage.Footage of the clip shown, or None
        self.frame_time = 0.0
        self.image: np.ndarray | None = None  # the video frame shown (BGR), for tests and screenshots
        self.shown_index = -1
        self.video = QLabel("no video for this clip")
        self.video.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.video.setMinimumSize(160, 120)
        self.video.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Ignored)
        self.video.setStyleSheet("background: #202020; color: #bbbbbb")
        self.video.setToolTip("the take's reference video, cut to this clip, at the figure's frame")
        self.video.hide()
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(clip_widget)
        split.addWidget(self.video)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 2)
        split.setSizes([600, 400])
        self.slider = QSlider(Qt.Orientation.Horizontal)
        self.slider.setToolTip("scrub the clip: the figure and its video follow")
        self.slider.setEnabled(False)
        self.slider.valueChanged.connect(self._scrubbed)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(split, 1)
        lay.addWidget(self.slider)
        clip_view.on_frame = self._frame_drawn

    def set_clip(self, footage, frames: int, frame_time: float) -> None:
        """Show ``footage`` (a :class:`rehearse.footage.Footage` on the clip's clock, or None) beside a clip of
        ``frames`` frames of ``frame_time`` s; the slider spans the clip."""
        if self.footage is not None:
            self.footage.close()
        self.footage = footage if footage is not None and len(footage) else None
        self.frame_time = frame_time
        self.shown_index = -1
        self.image = None
        self.slider.blockSignals(True)
        self.slider.setRange(0, max(0, frames - 1))
        self.slider.setValue(0)
        self.slider.blockSignals(False)
        self.slider.setEnabled(frames > 0)
        self.video.setVisible(self.footage is not None)
        self._frame_drawn(getattr(self.clip_view, "frame", 0))

    def _scrubbed(self, frame: int) -> None:
        self.clip_view.play(False)
        self.clip_view.set_frame(frame)

    def _frame_drawn(self, frame: int) -> None:
        """The figure shows ``frame``: the slider and the video follow."""
        if self.slider.value() != frame:
            self.slider.blockSignals(True)
            self.slider.setValue(frame)
            self.slider.blockSignals(False)
        if self.footage is None:
            return
        i = max(0, self.footage.index_at(frame * self.frame_time))
        if i == self.shown_index:
            return
        try:
            image = self.footage.frame(i)
        except Exception as exc:  # noqa: BLE001 -- a damaged file: say so in the pane, keep the figure going
            self.video.setText(f"video frame {i} cannot be read: {exc}")
            self.shown_index = i
            return
        self.shown_index, self.image = i, image
        self._paint()

    def _paint(self) -> None:
        if self.image is None:
            return
        h, w = self.image.shape[:2]
        img = QImage(np.ascontiguousarray(self.image).data, w, h, 3 * w, QImage.Format.Format_BGR888).copy()
        pix = QPixmap.fromImage(img).scaled(self.video.size(), Qt.AspectRatioMode.KeepAspectRatio,
                                            Qt.TransformationMode.SmoothTransformation)
        self.video.setPixmap(pix)

    def resizeEvent(self, event) -> None:  # noqa: N802 (Qt's name)
        super().resizeEvent(event)
        self._paint()
