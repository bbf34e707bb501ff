"""The tracking pipeline: a video (a file, a camera, a stream) frame by frame through detection and tracking,
to rows of stage positions.

What `rehearse track` runs, and what the cue player's follow spots (``--track camera:``) and the demo's
tracked rehearsal run without the command line.  Positions in stage metres, times in seconds of the
source's clock: for footage (:mod:`rehearse.footage`, e.g. what `rehearse cues run --camera --video` records)
the clock its frames are stamped on, the show's for a cue run (:func:`footage_clock` says which).
"""

from __future__ import annotations

from ..errors import RehearseError


class TrackError(RehearseError):
    """A video or show that cannot be tracked."""


def footage_clock(video: str) -> str | None:
    """The clock a footage folder's frames are stamped on (``"show"`` for a cue run's video), None when
    ``video`` is not a footage folder (a file, a device or a stream: its own clock)."""
    from pathlib import Path

    from ..footage import FootageError, read_meta

    if not Path(video).is_dir():
        return None
    try:
        return read_meta(Path(video))["clock"]
    except FootageError as exc:
        raise TrackError(str(exc)) from None


class FootageFrames:
    """A footage folder read as a camera (:class:`drivers.camera.Camera`'s surface): frames in order, each at
    its stamp on the footage's clock."""

    live = False

    def __init__(self, folder: str) -> None:
        from ..footage import FootageError, read_footage

        try:
            self.footage = read_footage(folder)
        except FootageError as exc:
            raise TrackError(str(exc)) from None
        self.fps, self.frame_count, self.dropped = self.footage.fps, len(self.footage), 0

    def frames(self):
        from rehearse.drivers.camera import Frame

        for k, (t, image) in enumerate(self.footage.frames()):
            yield Frame(k, t, image)

    def __enter__(self) -> FootageFrames:
        return self

    def __exit__(self, *exc: object) -> None:
        self.footage.close()


def track_video(video: str, calib: str, names: list[str] | None, progress=None, fps: float | None = None,
                markerless: bool = False, background: str | None = None, foot: bool = False,
                plan_at=None, sinks: list | None = None, shadows: bool = False, rows: list | None = None) -> list:
    """Track every frame of ``video`` (a file, device index, stream URL or footage folder); returns the rows as
    :class:`~rehearse.track.tracking.TrackPoint`.  ``progress(frames, total, dropped)`` is called now and then;
    each of ``sinks`` is called with ``(frame, points)`` (a :class:`drivers.camera.Frame` and that frame's
    points) as it is tracked, and gets ``sink.open(calibration, fps)`` before the first frame if it has one.
    Rows are appended to ``rows`` when given, so a caller keeps what was tracked if the run is interrupted."""
    from rehearse.drivers.camera import Camera, CameraError

    from .calibration import FloorCalibration
    from .detection import MarkerDetector
    from .tracking import Tracker

    cal = FloorCalibration.load(calib)
    try:
        cam = FootageFrames(video) if footage_clock(video) is not None else Camera(video, fps=fps)
    except CameraError as exc:
        raise TrackError(str(exc)) from None
    if markerless:
        from .detection import BlobDetector

        bg = None
        if background:
            import cv2

            bg = cv2.imread(background)
            if bg is None:
                raise TrackError(f"{background}: cannot read as an image")
        detector = BlobDetector(cal, background=bg, point="foot" if foot else "centroid", shadows=shadows)
    else:
        detector = MarkerDetector(cal, max_id=None if names is None else len(names) - 1)
    tracker = Tracker(names=names, plan_at=plan_at)
    rows = [] if rows is None else rows
    k = 0
    sinks = sinks or []
    for sink in sinks:
        if hasattr(sink, "open"):
            sink.open(cal, cam.fps)
    with cam:
        for frame in cam.frames():
            if k == 0 and (frame.image.shape[1], frame.image.shape[0]) != tuple(cal.image_size):
                raise TrackError(f"{video}: frames are {frame.image.shape[1]}×{frame.image.shape[0]} but {calib} "
                                 f"is for {cal.image_size[0]}×{cal.image_size[1]}")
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


SHOW_TIME_COLUMN = "show_s"  # the time column of rows tracked from footage on the show clock


def csv_text(rows: list, time_column: str = "time_s") -> str:
    """``time_s,id,x,y,confidence`` lines of tracked rows (seconds, stage metres, 0..1), with the header;
    ``time_column`` :data:`SHOW_TIME_COLUMN` says the times are the show's (`rehearse compare` then needs no offset)."""
    lines = [f"{time_column},id,x,y,confidence"]
    lines += [f"{r.time:.4f},{r.id},{r.x:.4f},{r.y:.4f},{r.confidence:.3f}" for r in rows]
    return "\n".join(lines) + "\n"
