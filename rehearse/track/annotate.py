"""The tracked video: each frame with the stage grid, the stage outline and every track's id and trail drawn on it.

The grid (1 m) and the outline are stage lines mapped through the floor calibration
(lens included, so they bend as the floor does in the picture), drawn once into an
overlay that every frame is blended with.
"""

from __future__ import annotations

import colorsys
import zlib
from collections import deque
from pathlib import Path

import numpy as np

from ..video import Mp4Writer
from .calibration import FloorCalibration

TRAIL = 45  # frames of trail behind each track (1.5 s at 30 fps)


def _colour(name: str) -> tuple[int, int, int]:
    """A stable bright BGR colour for a track id."""
    h = (zlib.crc32(name.encode()) % 360) / 360.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.85, 1.0)
    return int(b * 255), int(g * 255), int(r * 255)


def stage_lines(width: float, depth: float, step: float = 1.0) -> tuple[list[np.ndarray], np.ndarray]:
    """Grid lines (each (K, 2) m, finely sampled) every ``step`` m over the stage, and its outline (5, 2) m."""
    s = np.linspace(0.0, 1.0, 50)[:, None]
    xs = np.arange(-np.floor(width / 2 / step), np.floor(width / 2 / step) + 1) * step
    ys = np.arange(0.0, np.floor(depth / step) + 1) * step
    lines = [np.c_[np.full(len(s), x), s[:, 0] * depth] for x in xs]
    lines += [np.c_[-width / 2 + s[:, 0] * width, np.full(len(s), y)] for y in ys]
    outline = np.array([[-width / 2, 0], [width / 2, 0], [width / 2, depth], [-width / 2, depth], [-width / 2, 0]])
    return lines, outline


class Annotator:
    """Writes ``path`` (MP4) at ``fps``: frames with the grid of a ``width`` × ``depth`` m stage and the tracks."""

    def __init__(self, path: str | Path, calibration: FloorCalibration, fps: float, width: float = 12.0,
                 depth: float = 8.0) -> None:
        import cv2  # lazy: cv2 costs 0.3 s at import; the tracking modules load with `rehearse track`'s parser

        self._cv2 = cv2
        self.cal = calibration
        w, h = (int(v) for v in calibration.image_size)
        self._out = Mp4Writer(path, fps, (w, h))
        self.path = str(path)
        self._overlay = np.zeros((h, w, 3), np.uint8)
        lines, outline = stage_lines(width, depth)

        def poly(m: np.ndarray) -> np.ndarray:
            return np.round(calibration.stage_to_image(m) * 16).astype(np.int32)  # 4 fractional bits

        cv2.polylines(self._overlay, [poly(m) for m in lines], False, (200, 200, 200), 1, cv2.LINE_AA, 4)
        cv2.polylines(self._overlay, [poly(outline)], False, (0, 230, 255), 2, cv2.LINE_AA, 4)
        for x in range(-int(width // 2), int(width // 2) + 1, 2):
            u, v = calibration.stage_to_image(np.array([x, -0.25]))
            if 0 <= u < w and 0 <= v < h:
                cv2.putText(self._overlay, f"{x}m", (int(u) - 10, int(v) + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                            (200, 200, 200), 1, cv2.LINE_AA)
        self._mask = self._overlay.any(axis=2)
        self._r = max(4, w // 100)  # disc radius (px): 12 at 1280 wide, still visible at 480
        self._font = max(0.35, 0.6 * w / 1280)
        self._trails: dict[str, deque] = {}

    def write(self, image: np.ndarray, points: list) -> None:
        """One frame with its :class:`~rehearse.track.tracking.TrackPoint` s drawn (coasting ones hollow)."""
        cv2 = self._cv2
        img = image.copy()
        img[self._mask] = (0.45 * img[self._mask] + 0.55 * self._overlay[self._mask]).astype(np.uint8)
        if points:
            px = self.cal.stage_to_image(np.array([[p.x, p.y] for p in points]))
            live = {p.id for p in points}
            for k in [k for k in self._trails if k not in live]:
                del self._trails[k]
            for p, (u, v) in zip(points, px, strict=True):
                trail = self._trails.setdefault(p.id, deque(maxlen=TRAIL))
                trail.append((u, v))
                c = _colour(p.id)
                if len(trail) > 1:
                    cv2.polylines(img, [np.round(np.array(trail) * 16).astype(np.int32)], False, c, 2, cv2.LINE_AA, 4)
                centre = (int(round(u * 16)), int(round(v * 16)))
                cv2.circle(img, centre, self._r * 16, c, -1 if p.confidence >= 0.99 else 2, cv2.LINE_AA, 4)
                at = (int(u) + self._r + 2, int(v) - self._r)
                cv2.putText(img, p.id, at, cv2.FONT_HERSHEY_SIMPLEX, self._font, (0, 0, 0), 3, cv2.LINE_AA)
                cv2.putText(img, p.id, at, cv2.FONT_HERSHEY_SIMPLEX, self._font, c, 1, cv2.LINE_AA)
        self._out.write(img)

    def close(self) -> None:
        """Finish the video; :class:`~rehearse.files.OutputError` if frames did not reach the disk."""
        self._out.close()
