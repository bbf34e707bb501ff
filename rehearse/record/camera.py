"""A take's reference video: the camera recorded beside the mocap on the take's clock, cut with its clips.

While a take records, ``LIBRARY/recording/TAKE.footage/`` fills with footage
(:mod:`rehearse.footage`): every frame stamped in seconds on the song's clock (the
take's clock, the one its mocap frames are put on), the camera's latency taken off,
segments closed and fsynced every second.  When the take is in the library, each clip
gets the frames of its measures beside it (:func:`attach_take_footage`); a take a crash
cut off gets them when it is recovered, up to the last closed segment.
"""

from __future__ import annotations

import socket
import time
from pathlib import Path

import numpy as np

from rehearse.drivers.camera import Camera, CameraError
from rehearse.drivers.sim_stream_camera import StreamedCamera, read_number

from ..footage import CameraRecording, FootageError, FootageStats, read_footage
from ..library.annotations import parse_annotations

FOOTAGE_SUFFIX = ".footage"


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
