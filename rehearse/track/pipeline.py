"""The tracking pipeline: a video (a file, a camera, a stream) frame by frame through detection and tracking,
to rows of stage positions.

What `rehearse track` runs, and what the cue player's follow spots (``--track camera:``) and the demo's
tracked rehearsal run without the command line.  Positions in stage metres, times in seconds of the
source's clock: for footage (:mod:`rehearse.footage`, e.g. what `rehearse cues run --camera --video` records)
the clock its frames are stamped on, the show's for a cue run (:func:`footage_clock` says which).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from rehearse.drivers.camera import Camera, CameraError, Frame

from ..errors import RehearseError
from ..footage import FootageError, read_footage, read_meta
from .calibration import FloorCalibration
from .detection import BlobDetector, Detections, MarkerDetector
from .tracking import Tracker, TrackPoint


class TrackError(RehearseError):
    """A video or show that cannot be tracked."""


PlanAt = Callable[[float], np.ndarray]  # t s -> planned positions (n, 2) m of the named dancers
Progress = Callable[[int, int, int], None]  # (frames tracked, frames in the source or <= 0, frames dropped)


class FrameSink(Protocol):
    """What watches the frames as they are tracked: called with each frame and its points."""

    def __call__(self, frame: Frame, points: list[TrackPoint]) -> None: ...

    def close(self) -> None: ...


class Detector(Protocol):
    """A :class:`MarkerDetector` or a :class:`BlobDetector`: one frame's dancers on the floor."""

    def detect(self, frame: np.ndarray) -> Detections: ...


@dataclass(frozen=True)
class Detection:
    """How dancers are found: ArUco markers (the default), or silhouettes (``markerless``) against the
    ``background`` image (a path; None: learnt from the video), at the ``foot`` of each silhouette (an elevated
    camera) rather than its centroid, with cast ``shadows`` left out."""

    markerless: bool = False
    background: str | None = None
    foot: bool = False
    shadows: bool = False


def footage_clock(video: str) -> str | None:
    """The clock a footage folder's frames are stamped on (``"show"`` for a cue run's video), None when
    ``video`` is not a footage folder (a file, a device or a stream: its own clock)."""
    if not Path(video).is_dir():
        return None
    try:
        return str(read_meta(Path(video))["clock"])
    except FootageError as exc:
        raise TrackError(str(exc)) from None


class FootageFrames:
    """A footage folder read as a camera (:class:`drivers.camera.Camera`'s surface): frames in order, each at
    its stamp on the footage's clock."""

    live = False

    def __init__(self, folder: str) -> None:
        try:
            self.footage = read_footage(folder)
        except FootageError as exc:
            raise TrackError(str(exc)) from None
        self.fps, self.frame_count, self.dropped = self.footage.fps, len(self.footage), 0

    def frames(self) -> Iterator[Frame]:
        for k, (t, image) in enumerate(self.footage.frames()):
            yield Frame(k, t, image)

    def __enter__(self) -> FootageFrames:
        return self

    def __exit__(self, *exc: object) -> None:
        self.footage.close()


def open_source(video: str, fps: float | None = None) -> Camera | FootageFrames:
    """The frames of ``video``: a footage folder at its stamps, else a file, device or stream (``fps`` when it
    reports none)."""
    try:
        return FootageFrames(video) if footage_clock(video) is not None else Camera(video, fps=fps)
    except CameraError as exc:
        raise TrackError(str(exc)) from None


def make_detector(cal: FloorCalibration, detection: Detection, names: Sequence[str] | None) -> Detector:
    """The detector ``detection`` asks for; marker ids past the ``names`` (the show's dancers) are ignored."""
    if not detection.markerless:
        return MarkerDetector(cal, max_id=None if names is None else len(names) - 1)
    bg = None
    if detection.background:
        import cv2  # lazy: cv2 costs 0.3 s at import; only a --background image needs it here

        bg = cv2.imread(detection.background)
        if bg is None:
            raise TrackError(f"{detection.background}: cannot read as an image")
    return BlobDetector(cal, background=bg, point="foot" if detection.foot else "centroid", shadows=detection.shadows)


def track_video(video: str, calib: str, names: list[str] | None, progress: Progress | None = None,
                fps: float | None = None, detection: Detection = Detection(), plan_at: PlanAt | None = None,
                sinks: Sequence[FrameSink] = (), rows: list[TrackPoint] | None = None) -> list[TrackPoint]:
    """Track every frame of ``video`` (a file, device index, stream URL or footage folder) with the floor
    calibration ``calib`` (a path); returns the rows as :class:`~rehearse.track.tracking.TrackPoint`.
    ``progress(frames, total, dropped)`` is called now and then; each of ``sinks`` is called with
    ``(frame, points)`` (a :class:`drivers.camera.Frame` and that frame's points) as it is tracked, and gets
    ``sink.open(calibration, fps)`` before the first frame if it has one.  ``plan_at`` names markerless tracks.
    Rows are appended to ``rows`` when given, so a caller keeps what was tracked if the run is interrupted."""
    cal = FloorCalibration.load(calib)
    cam = open_source(video, fps)
    detector = make_detector(cal, detection, names)
    tracker = Tracker(names=names, plan_at=plan_at)
    rows = [] if rows is None else rows
    for sink in sinks:
        if hasattr(sink, "open"):
            sink.open(cal, cam.fps)
    k = 0
    with cam:
        for frame in cam.frames():
            if k == 0:
                _check_size(frame, cal, video, calib)
            points = tracker.step(frame.time_s, detector.detect(frame.image))
            rows.extend(points)
            for sink in sinks:
                sink(frame, points)
            k += 1
            if progress and k % 30 == 0:
                progress(k, cam.frame_count, cam.dropped)
    if k == 0:
        raise TrackError(f"{video}: no frames could be read")
    if progress:
        progress(k, cam.frame_count, cam.dropped)
    return rows


def _check_size(frame: Frame, cal: FloorCalibration, video: str, calib: str) -> None:
    """A calibration is for one image size: frames of another cannot be mapped to the stage."""
    if (frame.image.shape[1], frame.image.shape[0]) != tuple(cal.image_size):
        raise TrackError(f"{video}: frames are {frame.image.shape[1]}×{frame.image.shape[0]} but {calib} "
                         f"is for {cal.image_size[0]}×{cal.image_size[1]}")


def track_until_stopped(video: str, calib: str, names: list[str] | None, sinks: Sequence[FrameSink],
                        rows: list[TrackPoint], progress: Progress | None = None, fps: float | None = None,
                        detection: Detection = Detection(), plan_at: PlanAt | None = None) -> bool:
    """:func:`track_video` into ``rows`` until the source ends or Ctrl-C (a live camera run ends so: what was
    tracked is kept); every sink is closed either way.  Returns whether it was interrupted."""
    try:
        track_video(video, calib, names, progress, fps, detection, plan_at, sinks, rows)
    except KeyboardInterrupt:
        return True
    finally:
        for sink in sinks:
            sink.close()
    return False
