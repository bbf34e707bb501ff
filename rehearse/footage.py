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

:class:`CameraRecording` records a camera (:class:`rehearse.drivers.camera.Camera`) into a
footage folder with two threads, grab and encode, and a bounded queue between them: encoding
never blocks grabbing or the caller, and a frame the encoder cannot keep up with is dropped
and counted (``late``).
"""

from __future__ import annotations

import collections
import json
import math
import os
import queue
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from rehearse.drivers.camera import Camera, CameraError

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
    preroll: int = 0  # frames read before the clock was set (CameraRecording.set_clock), let go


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


class CameraRecording:
    """Records ``source`` (device index, file or stream URL) into footage in ``folder``, stamped by ``clock``.

    ``clock()`` returns seconds on the clock named ``clock_name`` (the take's or the show's).
    Each frame's time is the driver's own timestamp mapped onto the clock (by the smallest
    arrival delay seen, so network and decode jitter do not reach the stamps), minus
    ``latency_s`` (the camera's calibrated delay, s).  Two threads: grab and encode, with a
    bounded queue between; a frame the encoder cannot keep up with is dropped and counted as
    ``late``.  Segments close every ``segment_s`` (s).  A file source is played at its own
    rate, as a live camera would deliver it.  ``camera`` may be given instead of opening
    ``source`` (anything with ``frames()``, ``fps``, ``live``, ``dropped`` and ``release()``,
    as :class:`rehearse.drivers.camera.Camera`).
    """

    QUEUE_S = 1.0  # frames held for a slow encoder, in seconds of video
    # While frames come later than the least-delayed one (a backlog: a stream hands over its first frames as
    # fast as they decode, at 720p some 0.5 s to catch up), they wait, until the camera has sent this many
    # seconds more by its own clock, so the frames after them correct the driver clock's offset; a frame
    # about as early as any lets every waiting one go.  Held frames are memory: a second of 720p is 80 MB
    HOLD_S = 1.0
    # how fast the offset floor may rise (s per s of the camera's clock): a camera clock running slow
    # against ours (a cheap webcam's crystal, 100s of ppm) would else leave the stamps ever earlier;
    # the least-delayed frames, which come every few frames, hold it down
    DRIFT = 1e-3
    STOP_WAIT_S = 2.0  # how long stop() waits for a read in progress (a stream that went silent) to return

    def __init__(self, source: str | int, folder: Path, clock: Callable[[], float] | None, *, clock_name: str = "take",
                 latency_s: float = 0.0, fps: float | None = None, segment_s: float = 1.0,
                 camera: Any = None) -> None:
        self.source = source
        self.folder = Path(folder)
        self.clock = clock
        self.clock_name = clock_name
        self.latency_s = float(latency_s)
        self.fps = fps
        self.segment_s = float(segment_s)
        self.camera = camera
        self.stats = FootageStats()
        self._stop = threading.Event()
        self._abandoned = threading.Event()
        self._hold_lock = threading.Lock()  # the held frames: the grab thread's, or stop()'s once it gives up
        self._first = threading.Event()
        self._threads: list[threading.Thread] = []
        self._queue: queue.Queue[tuple[np.ndarray, float] | None] | None = None
        self._writer: FootageWriter | None = None
        self._offset: float | None = None
        self._prev: tuple[float, float] | None = None  # the last frame's (driver time, arrival), s
        self._held: collections.deque[tuple[float, float, np.ndarray]] = collections.deque()
        self._last_t = -math.inf
        self._started = False

    def start(self) -> None:
        """Open the camera (raising :class:`FootageError` naming it if it cannot) and start both threads."""
        if self.camera is None:
            try:
                self.camera = Camera(self.source, fps=self.fps)
            except CameraError as exc:
                raise FootageError(f"camera {exc}") from None
        rate = float(self.fps or self.camera.fps)
        self._rate = rate
        # room for the held frames too: released all at once when the stream settles, they must not crowd out
        # the encoder's own second of slack
        self._queue = queue.Queue(maxsize=max(2, int(rate * (self.QUEUE_S + self.HOLD_S))))
        self.folder.mkdir(parents=True, exist_ok=True)
        self._threads = [threading.Thread(target=self._grab, name="camera-grab", daemon=True),
                         threading.Thread(target=self._encode, name="camera-encode", daemon=True)]
        for t in self._threads:
            t.start()
        self._started = True

    def set_clock(self, clock: Callable[[], float]) -> None:
        """Start stamping on ``clock`` (s): for a recording started with ``clock=None``, which reads the camera
        from :meth:`start` on and lets its frames go until now, so a stream opened early builds no backlog."""
        self.clock = clock

    def wait_first_frame(self, timeout_s: float) -> bool:
        """Block until the first frame is stamped (or ``timeout_s`` passes); True when it was."""
        return self._first.wait(timeout_s)

    def wait_ended(self, timeout_s: float) -> bool:
        """Block until the source ends (a file played out, a stream gone) or ``timeout_s``; True when it did."""
        if not self._threads:
            return False
        self._threads[0].join(timeout_s)
        return not self._threads[0].is_alive()

    def _arrived(self, driver_s: float, image: np.ndarray, dropped: int) -> None:
        """A frame the driver stamped ``driver_s`` arrived now, ``dropped`` frames missing before it: held
        :data:`HOLD_S`, then stamped and queued."""
        clock = self.clock
        if clock is None:  # before the take's clock is set: read and let go, so no backlog builds up
            self.stats.preroll += 1
            return
        arrived = clock()
        if self._prev is not None:  # the first frame's gap is from before the take
            self.stats.dropped += dropped
        offset = arrived - driver_s
        # The least-delayed frame gives the driver clock's offset from ours, so network and decode
        # jitter stay out of the stamps.  A driver clock that went back, or on by over a second more
        # than ours (a stream that restarted its clock), starts the estimate again once the frames
        # held on the old one are out; a frame that is only late keeps its driver time.
        with self._hold_lock:
            if self._abandoned.is_set():
                return
            if self._prev is not None:
                on_driver, on_ours = driver_s - self._prev[0], arrived - self._prev[1]
                if on_driver < 0 or on_driver > on_ours + 1.0:
                    self._release_held(all_=True)
                    self._offset = None
                elif self._offset is not None:  # the two clocks drift apart: let the floor rise slowly
                    self._offset += self.DRIFT * on_driver
            self._prev = (driver_s, arrived)
            # settled: this frame did not lower the estimate by over a tenth of a frame (in a backlog each
            # frame comes earlier than the one before it, relative to its driver time)
            settled = self._offset is not None and self._offset - offset < 0.1 / self._rate
            if self._offset is None or offset < self._offset:
                self._offset = offset
            self._held.append((arrived, driver_s, image))
            if settled:
                self._release_held(all_=True)
            while self._held and driver_s - self._held[0][1] >= self.HOLD_S:
                self._release_held()

    def _release_held(self, all_: bool = False, block: bool = False) -> None:
        """Stamp and queue the oldest held frame (``all_``: every held frame; ``block``: waiting for room in the
        queue, as at the end, where nothing is grabbed any more); called with the hold lock."""
        assert self._queue is not None
        while self._held:
            _, driver_s, image = self._held.popleft()
            t = max(driver_s + (self._offset or 0.0) - self.latency_s, self._last_t)
            self._last_t = t
            try:
                self._queue.put((image, t), timeout=5.0) if block else self._queue.put_nowait((image, t))
            except queue.Full:
                self.stats.late += 1
            self._first.set()
            if not all_:
                return

    def _grab(self) -> None:
        cam = self.camera
        assert self._queue is not None
        try:
            paced = not getattr(cam, "live", True)
            t0 = time.monotonic()
            for frame in cam.frames():
                if self._stop.is_set():
                    break
                if paced:  # a file plays at its own rate, as a camera would deliver it
                    wait = t0 + frame.time_s - time.monotonic()
                    if wait > 0 and self._stop.wait(wait):
                        break
                self._arrived(frame.time_s, frame.image, int(getattr(frame, "dropped", 0)))
            else:
                if not self._stop.is_set() and getattr(cam, "live", True):
                    self.stats.error = f"camera {self.source}: the stream stopped"
        except Exception as exc:  # a camera that fails must not take the take down: reported at stop
            self.stats.error = f"camera {self.source}: {exc}"
        finally:
            with self._hold_lock:
                if not self._abandoned.is_set():  # else stop() gave up waiting and ended the encoder itself
                    self._release_held(all_=True, block=True)
                    self._queue.put(None)  # blocks only until the encoder takes one item; it always drains
            # released here, by the thread that reads it: OpenCV crashes when a capture is released mid-read
            cam.release()

    def _encode(self) -> None:
        assert self._queue is not None
        writer: FootageWriter | None = None
        failed = False
        while True:
            item = self._queue.get()
            if item is None:
                break
            if failed:
                continue
            image, t = item
            try:
                if writer is None:
                    writer = FootageWriter(self.folder, self._rate, (image.shape[1], image.shape[0]),
                                           clock=self.clock_name, latency_s=self.latency_s,
                                           segment_s=self.segment_s)
                    self._writer = writer
                writer.write(image, t)
            except (FootageError, OSError, ValueError) as exc:
                self.stats.error = f"camera {self.source}: cannot write footage: {exc}"
                failed = True
                if writer is not None:
                    writer.abandon()

    def stop(self) -> FootageStats:
        """Stop grabbing, finish encoding what is queued, close the footage; returns the figures."""
        if not self._started:
            return self.stats
        self._started = False
        self._stop.set()
        grab, encode = self._threads
        assert self._queue is not None  # made by start()
        grab.join(timeout=self.STOP_WAIT_S)
        if grab.is_alive():  # a read blocked on a silent stream: it releases the camera when it returns
            with self._hold_lock:
                if grab.is_alive():
                    self._abandoned.set()
                    self.stats.error = self.stats.error or (
                        f"camera {self.source}: no frame for {self.STOP_WAIT_S:g} s at the end; the camera is let "
                        "go when its read returns")
                    self._release_held(all_=True, block=True)
                    self._queue.put(None)  # the encoder takes it after what is queued
        encode.join()
        writer = self._writer
        if writer is None:  # not one frame: still leave readable (empty) footage
            writer = FootageWriter(self.folder, self._rate, (0, 0), clock=self.clock_name,
                                   latency_s=self.latency_s, segment_s=self.segment_s)
        if not writer._tsv.closed:  # closed already when the encoder failed and abandoned it
            try:
                writer.close()
            except FootageError as exc:
                self.stats.error = str(exc)
                writer.abandon()
        self.stats.frames, self.stats.segments = writer.stats.frames, writer.stats.segments
        try:
            writer._write_meta(self.stats)
        except OSError as exc:
            self.stats.error = self.stats.error or f"{self.folder}: cannot write footage.json: {exc}"
        return self.stats

    def __enter__(self) -> CameraRecording:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
