"""A take's reference video: the camera recorded beside the mocap on the take's clock, cut with its clips.

While a take records, ``LIBRARY/recording/TAKE.footage/`` fills with footage
(:mod:`rehearse.footage`): every frame stamped in seconds on the song's clock (the
take's clock, the one its mocap frames are put on), the camera's latency taken off,
segments closed and fsynced every second.  When the take is in the library, each clip
gets the frames of its measures beside it (:func:`attach_take_footage`); a take a crash
cut off gets them when it is recovered, up to the last closed segment.

:class:`CameraRecording` records a camera (:class:`rehearse.drivers.camera.Camera`) into a
footage folder with two threads, grab and encode, and a bounded queue between them: encoding
never blocks grabbing or the caller, and a frame the encoder cannot keep up with is dropped
and counted (``late``).
"""

from __future__ import annotations

import collections
import math
import queue
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rehearse.drivers.camera import Camera, CameraError
from rehearse.drivers.sim_stream_camera import StreamedCamera, read_number

from ..footage import FootageError, FootageStats, FootageWriter, read_footage
from ..library.annotations import parse_annotations

FOOTAGE_SUFFIX = ".footage"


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


def take_footage_folder(log_path: Path) -> Path:
    """Where a take's footage is recorded: ``TAKE.footage`` beside its log ``TAKE.take``."""
    return Path(log_path).with_suffix(FOOTAGE_SUFFIX)


def open_camera(source: str, fps: float | None = None):
    """The camera at ``source`` (device index, file or stream URL), opened now (a stream waits for its first
    data); :class:`FootageError` naming it when it cannot be opened."""
    try:
        return Camera(source, fps=fps)
    except CameraError as exc:
        raise FootageError(f"--camera {exc}") from None


def take_camera(source: str, log_path: Path, t_zero: float | None, *, latency_s: float = 0.0,
                fps: float | None = None, segment_s: float = 1.0, camera=None) -> CameraRecording:
    """A camera recording for the take logged at ``log_path`` whose song second 0 is Unix time ``t_zero``.

    Frames are stamped on the song's clock (``time.time() - t_zero``, the clock the recorder
    puts mocap frames on) minus ``latency_s``.  ``t_zero`` None: not known yet (the count-in
    waits for a drum machine): the camera is read and its frames let go until
    :func:`start_take_clock`.  Not started: call ``start()``.
    """
    rec = CameraRecording(source, take_footage_folder(log_path), None, clock_name="take", latency_s=latency_s,
                          fps=fps, segment_s=segment_s, camera=camera)
    if t_zero is not None:
        start_take_clock(rec, t_zero)
    return rec


def start_take_clock(rec: CameraRecording, t_zero: float) -> None:
    """Stamp ``rec``'s frames from now on, in seconds on the song's clock whose 0 is Unix time ``t_zero``."""
    rec.set_clock(lambda: time.time() - t_zero)


def camera_summary(source: str, stats: FootageStats) -> str:
    """One line on what the camera recorded."""
    line = (f"camera {source}: {stats.frames} frames in {stats.segments} segment(s), {stats.dropped} dropped by the "
            f"source, {stats.late} too late for the encoder")
    return line + (f"; {stats.error}" if stats.error else "")


def attach_take_footage(lib, take_name: str, folder: Path, clock_shift_s: float = 0.0) -> list:
    """Cut the take's footage in ``folder`` to each of its clips in the open library ``lib`` (those without
    footage yet, so running it again after a crash finishes the job); the :class:`ClipFootage` made.

    ``clock_shift_s``: how far the take moved on the song's clock after recording (re-anchored on a drum
    machine's clicks): a frame at footage time ``t`` is at ``t - clock_shift_s`` on the take's final clock.
    """
    footage = read_footage(folder)
    take = lib.take(take_name)
    made = []
    try:
        for clip in lib.clips():
            if clip.take != take["name"] or lib.footage(clip.id) is not None:
                continue
            start = float(take["start_s"]) + clip.frame_start * clip.frame_time  # the clip's first frame, song s
            made.append(lib.add_footage(clip.id, footage, start + clock_shift_s))
    finally:
        footage.close()
    return made


# -- the simulated studio's camera --------------------------------------------------------------

class SimulatedTakeCamera:
    """A network camera for the demo and tests: :mod:`rehearse.drivers.sim_stream_camera` (frames that show their
    number, handed to ffmpeg ``latency_s`` plus up to ``jitter_s`` after capture, streamed as MPEG-TS over UDP on
    loopback) recorded beside the take logged at ``log_path``.  Opens now (the stream's first frames are let go
    until :meth:`start_clock`); needs ffmpeg."""

    def __init__(self, log_path: Path, *, fps: float = 30.0, latency_s: float = 0.060, jitter_s: float = 0.020) -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # a free port on loopback
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        self.url = f"udp://127.0.0.1:{port}"
        self.sender = StreamedCamera(port, fps=fps, latency_s=latency_s, jitter_s=jitter_s)
        self.sender.start()  # the camera opens on its stream: frames sent before it listens are simply lost
        try:
            camera = open_camera(self.url + "?timeout=2000000", fps)
        except BaseException:
            self.sender.stop()
            raise
        self.folder = take_footage_folder(log_path)
        self.recording = take_camera(self.url, log_path, None, latency_s=latency_s, fps=fps, camera=camera)
        self.recording.start()
        self.t_zero = 0.0

    def start_clock(self, t_zero: float) -> None:
        """Stamp frames from now on, in seconds on the song's clock whose 0 is Unix time ``t_zero``."""
        self.t_zero = t_zero
        start_take_clock(self.recording, t_zero)

    def stop(self) -> FootageStats:
        """Stop the recording, then the stream; the recording's figures."""
        try:
            return self.recording.stop()
        finally:
            self.sender.stop()

    def stamp_errors(self):
        """Each recorded frame's stamp minus its true capture time on the song's clock (s, numpy array)."""
        captured = {n: c - self.t_zero for n, c, _ in self.sender.truth}
        with read_footage(self.folder) as footage:
            numbers = [read_number(img) for _, img in footage.frames()]
            return np.array([t - captured.get(n, np.nan) for t, n in zip(footage.times_s, numbers)])


# -- video-only takes ----------------------------------------------------------------------------

VIDEO_HEADER_SUFFIX = ".video.json"  # beside TAKE.footage: what a recovery needs to catalogue the take


def video_header_path(recording: Path, take: str) -> Path:
    """``recording/TAKE.video.json``: a video-only take's header, written when its count-in starts."""
    return Path(recording) / f"{take}{VIDEO_HEADER_SUFFIX}"


def video_spans(tempo_map, measures: int, annotate: str, last_frame_s: float | None = None) -> tuple[list, list]:
    """The (first, last) measure spans and annotation fields of a video-only take: the ``annotate`` text's spans,
    else one clip per measure; with ``last_frame_s`` (a take a crash cut off), only whole measures filmed."""
    if annotate:
        ann = parse_annotations(annotate)
        spans, fields = [(a.first, a.last) for a in ann], [dict(a.fields) for a in ann]
    else:
        spans, fields = [(m, m) for m in range(1, measures + 1)], [{} for _ in range(measures)]
    if last_frame_s is not None:
        keep = [i for i, (_, last) in enumerate(spans) if float(tempo_map.measure_start_s(last + 1)) <= last_frame_s]
        spans, fields = [spans[i] for i in keep], [fields[i] for i in keep]
    return spans, fields


__all__ = ["FootageError", "attach_take_footage", "camera_summary", "open_camera",
           "SimulatedTakeCamera", "start_take_clock", "take_camera", "take_footage_folder", "video_header_path", "video_spans"]
