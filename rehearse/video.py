"""MP4 files written frame by frame through OpenCV, and proof that every frame reached the disk.

OpenCV's writer only warns on stderr when a frame cannot be written (a full disk) and
leaves a truncated file; :class:`Mp4Writer` reads the finished file's frame count back
and raises :class:`rehearse.files.OutputError` when frames are missing, so a video we
cannot stand behind is never reported as written.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import numpy as np

from .files import OutputError


class Mp4Writer:
    """Writes ``path`` (MP4, mp4v) at ``fps`` frames per second, ``size`` = (width, height) pixels."""

    def __init__(self, path: str | os.PathLike, fps: float, size: tuple[int, int]) -> None:
        import cv2  # lazy: cv2 costs ~0.3-0.6 s at import

        self._cv2 = cv2
        self.path = Path(path)
        self.frames = 0
        self._out = cv2.VideoWriter(str(self.path), cv2.VideoWriter.fourcc(*"mp4v"), float(fps), tuple(size))
        if not self._out.isOpened():
            if _disk_full(self.path.parent):
                raise OutputError(f"{self.path}: cannot write: disk full; nothing was written", errno.ENOSPC)
            raise OutputError(f"{self.path}: OpenCV cannot write an MP4 here (no mp4v encoder?)")

    def write(self, image: np.ndarray) -> None:
        """Append one BGR frame (uint8, height × width × 3)."""
        self._out.write(image)
        self.frames += 1

    def close(self) -> int:
        """Finish the file and check it holds every frame written; returns the frame count."""
        self._out.release()
        cap = self._cv2.VideoCapture(str(self.path))
        try:
            got = int(cap.get(self._cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
        finally:
            cap.release()
        if got < self.frames:
            full = _disk_full(self.path.parent)
            why = "disk full" if full else "the file is incomplete"
            raise OutputError(f"{self.path}: cannot write: {why} ({got} of {self.frames} frames in the file)",
                              errno.ENOSPC if full else errno.EIO)
        return self.frames

    def abandon(self) -> None:
        """Release the file without the check (the caller is failing anyway)."""
        self._out.release()


def _disk_full(folder: Path) -> bool:
    try:
        st = os.statvfs(folder)
    except OSError:
        return False
    return st.f_bavail * st.f_frsize < (1 << 20)  # under a MiB left: the encoder's next write did not fit
