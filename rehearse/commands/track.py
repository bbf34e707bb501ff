"""Track dancers in stage video: where everyone was, frame by frame, in stage metres.

  rehearse track rehearsal.mp4 --calib calib.toml -o tracked.csv
  rehearse track rehearsal.mp4 --calib calib.toml --show show.json -o tracked.csv
  rehearse track 0 --calib calib.toml --show show.json -o tracked.csv     (camera 0, until it stops)

Each dancer wears an ArUco marker (DICT_4X4_50) whose id is their index in the
show's dancer list (--show gives the names: marker 0 is the first dancer);
without --show tracks are named m0, m1, ...  The floor calibration (calib.toml)
maps pixels to stage metres.  Output rows: time_s,id,x,y,confidence (seconds from
the source's clock, metres, 0..1: 1 when seen in that frame, lower while coasting
through an occlusion).  Progress goes to stderr.

With --markerless, dancers are silhouettes found by background subtraction
(MOG2; --background gives an empty-stage image, --foot uses the bottom of each
silhouette for an elevated camera) and are named by the plan stored in --show:
a new track takes the nearest planned dancer no other track holds (t0, t1, ...
without --show).
"""

from __future__ import annotations

import argparse
import sys

from ..errors import RehearseError


class TrackError(RehearseError):
    """A video or show that cannot be tracked."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("video", metavar="VIDEO|CAMERA", help="a video file, a device index (0) or a stream URL")
    parser.add_argument("--calib", required=True, metavar="calib.toml", help="floor calibration (image -> stage)")
    parser.add_argument("--show", metavar="SHOW.json", help="name tracks by the show's dancers (marker i = dancer i)")
    parser.add_argument("-o", "--out", required=True, metavar="tracked.csv", help="where to write the rows")
    parser.add_argument("--markerless", action="store_true",
                        help="no markers: silhouettes by background subtraction, named by the plan of --show")
    parser.add_argument("--background", metavar="IMAGE", help="an empty-stage image for --markerless")
    parser.add_argument("--foot", action="store_true", help="--markerless with an elevated camera: use foot points")
    parser.add_argument("--fps", type=float, help="frame rate, when the source reports none")
    parser.add_argument("--quiet", action="store_true", help="no progress on stderr")


def dancer_names(show_path: str) -> list[str]:
    """The dancer ids of a show, in order (marker id i belongs to the i-th)."""
    from ..show.document import load_show

    return [d.id for d in load_show(show_path).dancers]


def track_video(video: str, calib: str, names: list[str] | None, progress=None, fps: float | None = None,
                markerless: bool = False, background: str | None = None, foot: bool = False,
                plan_at=None) -> list:
    """Track every frame of ``video`` (a file, device index or stream URL); returns the rows as
    :class:`~rehearse.track.tracking.TrackPoint`.  ``progress(frames, total, dropped)`` is called now and then."""
    from drivers.camera import Camera, CameraError

    from ..track.calibration import FloorCalibration
    from ..track.detection import MarkerDetector
    from ..track.tracking import Tracker

    cal = FloorCalibration.load(calib)
    try:
        cam = Camera(video, fps=fps)
    except CameraError as exc:
        raise TrackError(str(exc)) from None
    if markerless:
        from ..track.detection import BlobDetector

        bg = None
        if background:
            import cv2

            bg = cv2.imread(background)
            if bg is None:
                raise TrackError(f"{background}: cannot read as an image")
        detector = BlobDetector(cal, background=bg, point="foot" if foot else "centroid")
    else:
        detector = MarkerDetector(cal, max_id=None if names is None else len(names) - 1)
    tracker = Tracker(names=names, plan_at=plan_at)
    rows: list = []
    k = 0
    with cam:
        for frame in cam.frames():
            if k == 0 and (frame.image.shape[1], frame.image.shape[0]) != tuple(cal.image_size):
                raise TrackError(f"{video}: frames are {frame.image.shape[1]}×{frame.image.shape[0]} but {calib} "
                                 f"is for {cal.image_size[0]}×{cal.image_size[1]}")
            rows.extend(tracker.step(frame.time_s, detector.detect(frame.image)))
            k += 1
            if progress and k % 30 == 0:
                progress(k, cam.frame_count, cam.dropped)
    if k == 0:
        raise TrackError(f"{video}: no frames could be read")
    if progress:
        progress(k, cam.frame_count, cam.dropped)
    return rows


def write_csv(rows: list, path: str) -> None:
    """``time_s,id,x,y,confidence`` rows, written atomically."""
    from ..files import write_atomic

    lines = ["time_s,id,x,y,confidence"]
    lines += [f"{r.time:.4f},{r.id},{r.x:.4f},{r.y:.4f},{r.confidence:.3f}" for r in rows]
    write_atomic(path, ("\n".join(lines) + "\n").encode("utf-8"))


def plan_sampler(show_path: str):
    """``t -> positions (n, 2) m`` of the show's stored plan (names markerless tracks)."""
    import numpy as np

    from ..show.document import load_show
    from ..stage.plan import plan_from_json
    from ..track.synthetic import sample_plan

    _, times, pos, fac = plan_from_json(load_show(show_path).plan)
    return lambda t: sample_plan(np.array([t]), times, pos, fac)[0][0]


def run(args: argparse.Namespace) -> int:
    names = dancer_names(args.show) if args.show else None
    plan_at = plan_sampler(args.show) if args.show and args.markerless else None

    def progress(k: int, total: int, dropped: int) -> None:
        of = f"/{total}" if total > 0 else ""
        lost = f", {dropped} dropped" if dropped else ""
        print(f"\rtrack: frame {k}{of}{lost}", end="", file=sys.stderr, flush=True)

    rows = track_video(args.video, args.calib, names, None if args.quiet else progress, args.fps,
                       args.markerless, args.background, args.foot, plan_at)
    if not args.quiet:
        print(file=sys.stderr)
    write_csv(rows, args.out)
    ids = sorted({r.id for r in rows})
    print(f"{args.out}: {len(rows)} rows, {len(ids)} tracks ({', '.join(ids[:12])}{' ...' if len(ids) > 12 else ''})")
    return 0
