"""Footage: camera video whose every frame carries its capture time on a named clock.

A footage folder holds

- ``footage.json``: ``{"clock", "fps", "size": [w, h], "latency_s", "segment_s"}`` (and, once
  closed, ``"stats"``);
- ``segments/000000.avi`` ...: MJPEG in AVI, each a complete playable file closed every
  ``segment_s`` seconds of frames (default 1 s: the flush interval);
- ``frames.tsv``: ``index	time_s	segment	frame``, one line per frame written, in seconds on the
  clock (capture time, the camera's latency already subtracted).

Crash safety: a frame's line is handed to the operating system as the frame is written and
``fsync``-ed with its segment when that segment closes, every ``segment_s``.  After a crash
(kill -9) :func:`read_footage` keeps every frame of every closed segment and the readable
frames of the torn last one; a power cut loses at most the open segment.  MJPEG is all key
frames, so a torn AVI still decodes up to where it was cut and any frame seeks exactly.

:class:`FootageWriter` writes it; :class:`rehearse.record.camera.CameraRecording` records a
camera into it.
"""

from __future__ import annotations

import collections
import json
import math
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import RehearseError

SEGMENT_EXT = "avi"
FRAMES_HEADER = "index\ttime_s\tsegment\tframe"


class FootageError(RehearseError):
    """A footage folder that cannot be read or written; the message names it and says why."""


@dataclass
class FootageStats:
    """What a recording kept: ``frames`` written, ``dropped`` by the source before reaching us,
    ``late`` (frames the encoder could not keep up with, dropped and counted), ``segments`` closed."""

    frames: int = 0
    dropped: int = 0
    late: int = 0
    segments: int = 0
    error: str | None = None  # why the recording ended early (camera lost, encoder failed), else None
    preroll: int = 0  # frames read before the clock was set (record.camera.CameraRecording.set_clock), let go


    def as_dict(self) -> dict[str, Any]:
        """The figures as plain JSON data."""
        return {"frames": self.frames, "dropped": self.dropped, "late": self.late, "segments": self.segments,
                "error": self.error, "preroll": self.preroll}


def _segment_name(n: int) -> str:
    return f"{n:06d}.{SEGMENT_EXT}"


class FootageWriter:
    """Writes footage into ``folder``: ``fps`` nominal frames per second, ``size`` = (width, height) px.

    Frames are cut into segments of ``round(segment_s * fps)`` frames (``segment_s`` = 1 s by
    default); each segment is closed, checked (its frame count read back) and ``fsync``-ed
    with its ``frames.tsv`` lines before the next one opens, so ``segment_s`` is the flush interval.
    """

    def __init__(self, folder: Path, fps: float, size: tuple[int, int], *, clock: str = "take",
                 latency_s: float = 0.0, segment_s: float = 1.0) -> None:
        import cv2  # lazy: cv2 costs ~0.3-0.6 s at import (here, in frame() and in read_footage)

        if not (fps > 0 and math.isfinite(fps)):
            raise FootageError(f"{folder}: footage needs a frame rate above 0 (got {fps})")
        if not (segment_s > 0 and math.isfinite(segment_s)):
            raise FootageError(f"{folder}: the segment length must be above 0 s (got {segment_s})")
        self._cv2 = cv2
        self.folder = Path(folder)
        self.fps = float(fps)
        self.size = (int(size[0]), int(size[1]))
        self.clock = clock
        self.latency_s = float(latency_s)
        self.segment_s = float(segment_s)
        self.per_segment = max(1, int(round(self.segment_s * self.fps)))
        self.stats = FootageStats()
        self._segment: Any = None
        self._in_segment = 0
        self._last_t = -math.inf
        try:
            (self.folder / "segments").mkdir(parents=True, exist_ok=True)
            self._write_meta()
            self._tsv = open(self.folder / "frames.tsv", "w", encoding="utf-8")  # noqa: SIM115 (open for the take)
            self._tsv.write(FRAMES_HEADER + "\n")
            self._tsv.flush()
        except OSError as exc:
            raise FootageError(f"{self.folder}: cannot write footage here: {exc.strerror or exc}") from exc

    def _write_meta(self, stats: FootageStats | None = None) -> None:
        meta: dict[str, Any] = {"clock": self.clock, "fps": self.fps, "size": list(self.size),
                                "latency_s": self.latency_s, "segment_s": self.segment_s}
        if stats is not None:
            meta["stats"] = stats.as_dict()
        tmp = self.folder / "footage.json.tmp"
        with open(tmp, "w", encoding="utf-8") as f:
            json.dump(meta, f, indent=1)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.folder / "footage.json")

    def write(self, image: np.ndarray, time_s: float) -> None:
        """Append one BGR frame (uint8, height × width × 3) captured at ``time_s`` on the clock.

        ``time_s`` is the capture time with the camera's latency already subtracted; times
        must not decrease.  A frame of another size is scaled to the footage's size.
        """
        if not time_s >= self._last_t:
            raise ValueError(f"footage times must not decrease ({time_s} after {self._last_t})")
        if image.shape[1] != self.size[0] or image.shape[0] != self.size[1]:
            image = self._cv2.resize(image, self.size)
        if self._segment is None:
            self._open_segment()
        self._segment.write(np.ascontiguousarray(image, dtype=np.uint8))
        self._tsv.write(f"{self.stats.frames}\t{time_s:.6f}\t{self.stats.segments}\t{self._in_segment}\n")
        self._tsv.flush()  # to the OS now: a killed process keeps it; fsync comes with the segment
        self._last_t = float(time_s)
        self._in_segment += 1
        self.stats.frames += 1
        if self._in_segment >= self.per_segment:
            self._close_segment()

    def _open_segment(self) -> None:
        path = self.folder / "segments" / _segment_name(self.stats.segments)
        out = self._cv2.VideoWriter(str(path), self._cv2.VideoWriter.fourcc(*"MJPG"), self.fps, self.size)
        if not out.isOpened():
            raise FootageError(f"{path}: OpenCV cannot write MJPEG video here")
        self._segment = out
        self._in_segment = 0

    def _close_segment(self) -> None:
        path = self.folder / "segments" / _segment_name(self.stats.segments)
        self._segment.release()
        self._segment = None
        got = _frame_count(self._cv2, path)
        if got < self._in_segment:
            raise FootageError(f"{path}: the segment is incomplete ({got} of {self._in_segment} frames on disk; "
                               "disk full?)")
        try:
            with open(path, "rb") as f:
                os.fsync(f.fileno())
            self._tsv.flush()
            os.fsync(self._tsv.fileno())
        except OSError as exc:
            raise FootageError(f"{path}: cannot flush footage to disk: {exc.strerror or exc}") from exc
        self.stats.segments += 1
        self._in_segment = 0

    def close(self) -> FootageStats:
        """Close the open segment and the frame list; returns the figures (also kept in footage.json)."""
        if self._segment is not None:
            self._close_segment()
        if not self._tsv.closed:
            self._tsv.close()
            self._write_meta(self.stats)
        return self.stats

    def abandon(self) -> None:
        """Release the files without the checks (the caller is failing anyway)."""
        if self._segment is not None:
            self._segment.release()
            self._segment = None
        if not self._tsv.closed:
            self._tsv.close()


def _frame_count(cv2: Any, path: Path) -> int:
    cap = cv2.VideoCapture(str(path))
    try:
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    finally:
        cap.release()


def _decodable(cv2: Any, path: Path, limit: int) -> int:
    """How many leading frames of ``path`` (up to ``limit``) decode: a torn segment's readable part."""
    cap = cv2.VideoCapture(str(path))
    n = 0
    try:
        while cap.isOpened() and n < limit:
            ok, _ = cap.read()
            if not ok:
                break
            n += 1
    finally:
        cap.release()
    return n


@dataclass
class Footage:
    """Readable footage: ``times_s`` (s on ``clock``, float64) holds one capture time per frame."""

    folder: Path
    clock: str
    fps: float
    size: tuple[int, int]
    latency_s: float
    times_s: np.ndarray
    segments: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))  # segment per frame
    positions: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, int))  # frame in segment
    lost: int = 0  # frames listed in frames.tsv that a crash left unreadable
    _cap: Any = field(default=None, init=False, repr=False, compare=False)
    _cap_segment: int = field(default=-1, init=False, repr=False, compare=False)
    _cap_next: int = field(default=-1, init=False, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.times_s)

    @property
    def duration_s(self) -> float:
        """Seconds from the first frame to the end of the last (0 when empty)."""
        return float(self.times_s[-1] - self.times_s[0] + 1.0 / self.fps) if len(self.times_s) else 0.0

    def index_at(self, t: float) -> int:
        """The index of the frame shown at clock time ``t`` (s): the last frame with time ≤ t; -1 before the first."""
        return int(np.searchsorted(self.times_s, t, side="right")) - 1

    def frame(self, i: int) -> np.ndarray:
        """Frame ``i`` (0-based) as a BGR uint8 image, height × width × 3."""
        import cv2

        if not 0 <= i < len(self.times_s):
            raise IndexError(f"{self.folder}: no frame {i} (the footage has {len(self.times_s)})")
        seg, pos = int(self.segments[i]), int(self.positions[i])
        if self._cap is None or self._cap_segment != seg or self._cap_next != pos:
            if self._cap is None or self._cap_segment != seg:
                self.close()
                self._cap = cv2.VideoCapture(str(self.folder / "segments" / _segment_name(seg)))
                self._cap_segment = seg
                self._cap_next = 0
            if self._cap_next != pos:  # MJPEG: every frame is a key frame, so seeking is exact
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, pos)
        ok, image = self._cap.read()
        if not ok:
            self.close()
            raise FootageError(f"{self.folder}: frame {i} (segment {seg}, frame {pos}) cannot be read")
        self._cap_next = pos + 1
        return image

    def frame_at(self, t: float) -> np.ndarray:
        """The frame shown at clock time ``t`` (s): the last frame with time ≤ t (the first before it starts)."""
        if not len(self.times_s):
            raise FootageError(f"{self.folder}: the footage has no frames")
        return self.frame(max(0, self.index_at(t)))

    def frames(self) -> Iterator[tuple[float, np.ndarray]]:
        """(time_s, image) for every frame, in order."""
        for i in range(len(self.times_s)):
            yield float(self.times_s[i]), self.frame(i)

    def close(self) -> None:
        """Release the open segment file (reopened on the next read)."""
        if self._cap is not None:
            self._cap.release()
        self._cap = None
        self._cap_segment = -1

    def __enter__(self) -> Footage:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_meta(folder: Path) -> dict[str, Any]:
    """footage.json of ``folder``, checked; :class:`FootageError` naming the folder when absent or bad."""
    path = Path(folder) / "footage.json"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FootageError(f"{folder}: not footage (no footage.json)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise FootageError(f"{path}: cannot read: {exc}") from None
    try:
        fps = float(meta["fps"])
        w, h = (int(v) for v in meta["size"])
        if not (fps > 0 and math.isfinite(fps)) or w < 0 or h < 0:
            raise ValueError("fps or size out of range")
        meta["fps"], meta["size"] = fps, (w, h)
        meta["clock"] = str(meta.get("clock", "take"))
        meta["latency_s"] = float(meta.get("latency_s", 0.0))
    except (KeyError, TypeError, ValueError) as exc:
        raise FootageError(f"{path}: not a footage description ({exc})") from None
    return meta


def read_footage(folder: Path | str) -> Footage:
    """The footage in ``folder``, also after a crash.

    Keeps every frame of every complete segment and the readable frames of a torn last
    segment (its unreadable tail is dropped and counted in ``lost``); a torn last line of
    frames.tsv is ignored.  :class:`FootageError` (one line naming the folder) when the
    folder is not footage.
    """
    import cv2

    folder = Path(folder)
    meta = read_meta(folder)
    try:
        lines = (folder / "frames.tsv").read_text(encoding="utf-8").split("\n")
    except FileNotFoundError:
        raise FootageError(f"{folder}: footage without frames.tsv") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FootageError(f"{folder / 'frames.tsv'}: cannot read: {exc}") from None
    if not lines or lines[0].strip() != FRAMES_HEADER:
        raise FootageError(f"{folder / 'frames.tsv'}: not a frame list (the first line must be "
                           f"{FRAMES_HEADER!r})")
    complete = lines[1:-1]  # the text after the last newline is a line the crash cut, or empty
    rows: list[tuple[float, int, int]] = []
    for n, line in enumerate(complete, start=2):
        parts = line.split("\t")
        try:
            rows.append((float(parts[1]), int(parts[2]), int(parts[3])))
        except (IndexError, ValueError):
            raise FootageError(f"{folder / 'frames.tsv'}:{n}: not 'index, time_s, segment, frame'") from None
    times = np.array([r[0] for r in rows], dtype=np.float64)
    segs = np.array([r[1] for r in rows], dtype=int)
    pos = np.array([r[2] for r in rows], dtype=int)
    if len(times) > 1 and np.any(np.diff(times) < 0):
        raise FootageError(f"{folder / 'frames.tsv'}: frame times go backwards")
    keep = np.ones(len(times), dtype=bool)
    for s in np.unique(segs):
        mine = segs == s
        path = folder / "segments" / _segment_name(int(s))
        listed = int(pos[mine].max()) + 1
        readable = _frame_count(cv2, path) if path.exists() else 0
        if readable < listed and path.exists():  # a torn segment: its header never got the count
            readable = _decodable(cv2, path, listed)
        keep &= ~mine | (pos < readable)
    footage = Footage(folder, meta["clock"], meta["fps"], meta["size"], meta["latency_s"], times[keep],
                      segs[keep], pos[keep], lost=int((~keep).sum()))
    return footage


def cut_footage(footage: Footage, start_s: float, end_s: float, folder: Path, *, shift_s: float = 0.0,
                clock: str | None = None) -> Footage:
    """The frames of ``footage`` with time in [start_s, end_s) written as new footage in ``folder``.

    Their times are shifted by ``-shift_s`` (e.g. the clip's start, for clip time), on the
    clock named ``clock`` (default: the source's).  Frames are re-encoded (MJPEG, one segment
    per ``segment_s`` of the source).
    """
    meta = read_meta(footage.folder)
    i0 = int(np.searchsorted(footage.times_s, start_s, side="left"))
    i1 = int(np.searchsorted(footage.times_s, end_s, side="left"))
    writer = FootageWriter(Path(folder), footage.fps, footage.size, clock=clock or footage.clock,
                           latency_s=footage.latency_s, segment_s=float(meta.get("segment_s", 1.0)))
    try:
        for i in range(i0, i1):
            writer.write(footage.frame(i), float(footage.times_s[i]) - shift_s)
        writer.close()
    except BaseException:
        writer.abandon()
        raise
    return read_footage(folder)


def link_footage(footage: Footage, start_s: float, end_s: float, folder: Path, *, shift_s: float = 0.0,
                 clock: str | None = None) -> Footage:
    """As :func:`cut_footage`, without decoding or encoding a frame: the frames in [start_s, end_s), times
    shifted by ``-shift_s``, as new footage in ``folder`` whose segments are the source's that hold them,
    hard-linked (copied where links cannot be made).  A segment may hold frames beyond the span: ``frames.tsv``
    names only the span's, so they are not the new footage's.  Instant, and lossless.
    """
    meta = read_meta(footage.folder)
    i0 = int(np.searchsorted(footage.times_s, start_s, side="left"))
    i1 = int(np.searchsorted(footage.times_s, end_s, side="left"))
    folder = Path(folder)
    try:
        (folder / "segments").mkdir(parents=True, exist_ok=True)
        for seg in np.unique(footage.segments[i0:i1]):
            src = footage.folder / "segments" / _segment_name(int(seg))
            dst = folder / "segments" / src.name
            dst.unlink(missing_ok=True)
            try:
                os.link(src, dst)
            except OSError:  # another file system, or one without hard links
                shutil.copyfile(src, dst)
        lines = [FRAMES_HEADER] + [f"{j}\t{footage.times_s[i] - shift_s:.6f}\t{footage.segments[i]}\t"
                                   f"{footage.positions[i]}" for j, i in enumerate(range(i0, i1))]
        with open(folder / "frames.tsv", "w", encoding="utf-8") as f:
            f.write("\n".join(lines) + "\n")
            f.flush()
            os.fsync(f.fileno())
        doc = {"clock": clock or footage.clock, "fps": footage.fps, "size": list(footage.size),
               "latency_s": footage.latency_s, "segment_s": float(meta.get("segment_s", 1.0)),
               "cut_from": {"start_s": start_s, "end_s": end_s, "shift_s": shift_s}}
        with open(folder / "footage.json", "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=1)
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise FootageError(f"{folder}: cannot write footage here: {exc.strerror or exc}") from exc
    return read_footage(folder)


class DriverClock:
    """Maps a driver's frame timestamps (s, any origin) onto the monotonic clock: the least arrival delay
    seen is the offset, so a frame that arrives late keeps its driver time.  A delay over a second longer
    than that, steady (within 0.25 s) over ``restart_frames`` frames in a row, is a stream that restarted its
    clock: the estimate starts again from those frames.  This process stalling (a busy machine) instead
    catches up on a burst of queued frames whose delays shrink frame by frame: they keep their driver times."""

    def __init__(self, restart_frames: int = 15) -> None:
        self._offset: float | None = None
        self._jumped: collections.deque[float] = collections.deque(maxlen=restart_frames)

    def capture(self, driver_s: float, arrived: float) -> float:
        """The monotonic instant (s) of a frame stamped ``driver_s`` by its driver, arriving at ``arrived``."""
        offset = arrived - driver_s
        if self._offset is None or offset < self._offset:
            self._offset = offset
            self._jumped.clear()
        elif offset - self._offset > 1.0:
            self._jumped.append(offset)
            if len(self._jumped) == self._jumped.maxlen and max(self._jumped) - min(self._jumped) <= 0.25:
                self._offset = min(self._jumped)
                self._jumped.clear()
        else:
            self._jumped.clear()
        return driver_s + self._offset
