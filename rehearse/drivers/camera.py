"""Camera frames from a video file, a device index or a stream URL (RTSP/UDP/HTTP), through OpenCV.

Each :class:`Frame` carries its index, a timestamp in seconds and how many frames
were dropped just before it.  Timestamps come from the container or the driver
(``CAP_PROP_POS_MSEC``) when it gives increasing values, else from the monotonic
clock at grab time (live sources) or ``index / fps`` (files).  A frame is counted
as dropped when consecutive timestamps are more than 1.5 nominal intervals apart
(:func:`dropped_between`).  Plain data only: nothing here imports rehearse.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import DriverError


class CameraError(DriverError):
    """A source that cannot be opened or read; the message names it."""


@dataclass
class Frame:
    """One frame: ``index`` (0-based, counting dropped ones), ``time_s``, BGR ``image``, ``dropped`` before it."""

    index: int
    time_s: float
    image: np.ndarray
    dropped: int = 0


def dropped_between(previous_s: float, current_s: float, fps: float) -> int:
    """Frames missing between two timestamps (s) of a ``fps`` source: 0 unless the gap exceeds 1.5 intervals."""
    gap = (current_s - previous_s) * fps
    return max(0, int(round(gap)) - 1) if gap > 1.5 else 0


def parse_source(source: str | int) -> str | int:
    """A device index for ``"0"``, ``"1"``, ... (or an int), else the path or URL unchanged."""
    if isinstance(source, int):
        return source
    s = str(source)
    return int(s) if s.isdigit() else s


class Camera:
    """Frames from ``source``; ``fps`` overrides the source's nominal rate (needed when it reports none).

    ``capture`` may be given instead of opening one (any object with OpenCV's ``read``/``get``/``release``).
    """

    def __init__(self, source: str | int, fps: float | None = None, capture: Any = None) -> None:
        self.source = parse_source(source)
        self.live = not (isinstance(self.source, str) and "://" not in self.source)
        if capture is None:
            os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
            import cv2  # lazy: cv2 costs ~0.3-0.6 s at import, and a test hands in its own capture

            if isinstance(self.source, str) and "://" not in self.source and not os.path.isfile(self.source):
                raise CameraError(f"{self.source}: no such file")
            capture = cv2.VideoCapture(self.source)
            if not capture.isOpened():
                raise CameraError(f"{self.source}: cannot open as a video source")
        self._cap = capture
        nominal = float(capture.get(5) or 0.0)  # cv2.CAP_PROP_FPS
        self.fps = float(fps) if fps else nominal
        if not (0 < self.fps <= 1000):
            self.release()
            raise CameraError(f"{self.source}: no usable frame rate ({nominal}); give fps")
        self.frame_count = int(capture.get(7) or 0) if not self.live else 0  # cv2.CAP_PROP_FRAME_COUNT
        self.dropped = 0

    def frames(self) -> Iterator[Frame]:
        """Frames until the source ends; a frame that fails to read ends a file and is retried 3× live."""
        prev: float | None = None
        t0 = time.monotonic()
        index = -1
        failures = 0
        while True:
            ok, img = self._cap.read()
            grabbed = time.monotonic() - t0
            if not ok:
                failures += 1
                if not self.live or failures > 3:
                    return
                continue
            failures = 0
            ms = float(self._cap.get(0) or 0.0)  # cv2.CAP_PROP_POS_MSEC
            if ms > 0 or index < 0:
                t = ms / 1000.0
            else:
                t = grabbed if self.live else (index + 1) / self.fps
            if prev is not None and t <= prev:  # no usable stream clock
                t = grabbed if self.live else prev + 1.0 / self.fps
            lost = 0 if prev is None else dropped_between(prev, t, self.fps)
            index += 1 + lost
            self.dropped += lost
            prev = t
            yield Frame(index, t, img, lost)

    def release(self) -> None:
        """Close the source."""
        self._cap.release()

    def __enter__(self) -> Camera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
