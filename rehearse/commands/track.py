"""Track dancers in stage video: where everyone was, frame by frame, in stage metres.

  rehearse track rehearsal.mp4 --calib calib.toml -o tracked.csv
  rehearse track rehearsal.mp4 --calib calib.toml --show show.json -o tracked.csv
  rehearse track 0 --calib calib.toml --show show.json -o tracked.csv     (camera 0, until it stops)

Each dancer wears an ArUco marker (DICT_4X4_50) whose id is their index in the
show's dancer list (--show gives the names: marker 0 is the first dancer);
without --show tracks are named m0, m1, ...  The floor calibration (calib.toml)
maps pixels to stage metres.  Output rows: time_s,id,x,y,confidence (seconds from
the source's clock, metres, 0..1: 1 when seen in that frame, lower while coasting
through an occlusion).  VIDEO may be footage (a folder, as `rehearse cues run --camera SOURCE --video FOLDER`
records): its frames are tracked at their stamps, and footage on the show clock writes show_s (seconds of
show time) in place of time_s, which `rehearse compare` lays over the plan as it is, with no --offset.
Progress goes to stderr: a bar on a terminal, a plain line every
10 s in a log file, none with -q.  - reads the video, --calib or --show from stdin and
writes -o (the CSV) or --annotate to stdout.

With --markerless, dancers are silhouettes found by background subtraction
(MOG2; --background gives an empty-stage image, --foot uses the bottom of each
silhouette for an elevated camera) and are named by the plan stored in --show:
a new track takes the nearest planned dancer no other track holds (t0, t1, ...
without --show).

Live, from a camera (or a video file played as one), against the plan:

  rehearse track 0 --calib calib.toml --show show.json --live --offset 0
  rehearse track 0 --calib calib.toml --show show.json --psn -o tracked.csv

--live prints, as each measure of the show ends (show time = video time +
--offset), every dancer's distance from their mark, flags those off by more
than --tolerance, and reports when they reach the mark late; with --marks
(a serial port, or sim) the LED spike-mark floor lights a late dancer's mark
in their colour until they reach it.  --psn sends the
tracked positions (PosiStageNet tracker i = dancer i) and the planned ones
(tracker 500 + i, "d1 (plan)") to 236.10.10.10:56565 for lighting and media
servers: x, y in stage metres (x to stage left, y upstage), z = 0.

Calibrate first, from the camera's view of the stage (an image, or a video whose
first --frames frames are used):

  rehearse track calibrate view.png --markers floor.toml -o calib.toml
  rehearse track calibrate view.png --points 102,655,-6,0 --points 1180,650,6,0 \
      --points 1010,90,6,8 --points 270,95,-6,8 -o calib.toml
  rehearse track calibrate view.mp4 --markers floor.toml --lens board.mp4 -o calib.toml
  rehearse track calibrate pets.mp4 --tsai View_001_calibration_tsai.xml -o calib.toml

floor.toml maps ArUco ids (use ids no dancer wears) to stage metres, e.g.
  dictionary = "DICT_4X4_50"
  [markers]
  40 = [-5.0, 1.0]
  41 = [5.0, 1.0]
and may describe a ChArUco [board] (squares = [7, 5], square_m, marker_m,
dictionary, and origin = [x, y] / rotation_deg when it lies on the floor).
--lens fits lens distortion from a video of that board held at many angles.
The reprojection error (cm on the stage, px in the image) is printed and kept
in calib.toml (-o - prints calib.toml on stdout; the view and --markers may be -).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys

from ..track.pipeline import SHOW_TIME_COLUMN, TrackError, csv_text, footage_clock, track_video
from . import Verb
from .streams import is_stdio, only_one_stdin, only_one_stdout, readable, writable, writes

log = logging.getLogger(__name__)

PSN_GROUP, PSN_PORT = "236.10.10.10", 56565
PLANNED_ID = 500  # PSN tracker id of dancer i's planned position: 500 + i (tracked: i)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("video", metavar="VIDEO|CAMERA",
                        help="a video file (- for stdin), a device index (0), a stream URL, or footage (a folder: "
                             "`cues run --video FOLDER`, tracked at its frames' stamps)")
    parser.add_argument("--calib", metavar="calib.toml",
                        help="floor calibration (image -> stage), from `rehearse track calibrate` (- for stdin)")
    parser.add_argument("--show", metavar="SHOW.json",
                        help="name tracks by the show's dancers (marker i = dancer i; - for stdin)")
    writes(parser.add_argument("-o", "--out", metavar="tracked.csv", help="where to write the rows (- for stdout)"))
    parser.add_argument("--markerless", action="store_true",
                        help="no markers: silhouettes by background subtraction, named by the plan of --show")
    parser.add_argument("--background", metavar="IMAGE", help="an empty-stage image for --markerless (- for stdin)")
    parser.add_argument("--foot", action="store_true", help="--markerless with an elevated camera: use foot points")
    parser.add_argument("--shadows", action="store_true",
                        help="--markerless: leave cast shadows out of the silhouettes (slower; for soft floor shadows)")
    parser.add_argument("--fps", type=float, help="frame rate, when the source reports none")
    writes(parser.add_argument("--annotate", metavar="out.mp4",
                        help="also write the video with tracks, ids and stage grid (- for stdout)"))
    parser.add_argument("--psn", nargs="?", const=f"{PSN_GROUP}:{PSN_PORT}", metavar="GROUP:PORT",
                        help=f"send tracked (and, with --show, planned) positions as PosiStageNet "
                             f"(default {PSN_GROUP}:{PSN_PORT})")
    parser.add_argument("--psn-interface", metavar="ADDRESS", help="the network interface (its address) for --psn")
    parser.add_argument("--live", action="store_true",
                        help="with --show: print every dancer's distance from their mark as each measure ends")
    parser.add_argument("--marks", metavar="PORT|sim",
                        help="--live: light a late dancer's mark on the LED spike-mark floor (serial port, or sim)")
    parser.add_argument("--offset", type=float, default=0.0, metavar="S",
                        help="show time (s) at the video's time 0, for --live and the planned positions of --psn")
    parser.add_argument("--tolerance", type=float, default=0.3, metavar="M", help="--live: on the mark within M metres")


def add_calibrate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", nargs="?", metavar="IMAGE|VIDEO",
                        help="the camera's view of the stage with the floor markers in it (- for stdin)")
    writes(parser.add_argument("-o", "--out", metavar="calib.toml", help="where the calibration goes (- for stdout)"))
    parser.add_argument("--markers", metavar="FILE",
                        help="markers file: ArUco id = [x, y] stage metres, optional [board] (- for stdin)")
    parser.add_argument("--points", action="append", default=[], metavar="U,V,X,Y",
                        help="an image point (px) and its stage position (m); give four or more")
    parser.add_argument("--lens", metavar="VIDEO|IMAGE",
                        help="views of the [board] ChArUco board: fit lens distortion (- for stdin)")
    parser.add_argument("--tsai", metavar="FILE.xml",
                        help="import a Tsai calibration (PETS 2009 XML) instead (- for stdin)")
    parser.add_argument("--frames", type=int, default=30, metavar="N",
                        help="calibrate from a video: use its first N frames (median marker positions)")


def write_csv(rows: list, path: str, time_column: str = "time_s") -> None:
    """``time_s,id,x,y,confidence`` rows, written atomically (``-``: to stdout); ``time_column`` ``show_s`` for
    rows on the show clock."""
    from .streams import write_bytes

    write_bytes(path, csv_text(rows, time_column).encode("utf-8"))


class AnnotateSink:
    """``--annotate``: the frames with tracks, ids and the grid of a ``width`` × ``depth`` m stage to MP4."""

    def __init__(self, path: str, width: float, depth: float) -> None:
        self.path, self.size, self.annotator = path, (width, depth), None

    def open(self, calibration, fps: float) -> None:
        from ..track.annotate import Annotator

        try:
            self.annotator = Annotator(self.path, calibration, fps, *self.size)
        except OSError as exc:
            raise TrackError(str(exc)) from None

    def __call__(self, frame, points: list) -> None:
        self.annotator.write(frame.image, points)

    def close(self) -> None:
        if self.annotator is not None:
            self.annotator.close()


class PsnSink:
    """``--psn``: each frame's tracked positions (tracker i = dancer i, else 1000 + order of appearance) and,
    with a plan, the planned ones (tracker 500 + i) as PosiStageNet; x, y = stage metres, z = 0; status =
    the track's confidence."""

    def __init__(self, target: str, interface: str | None, names: list[str] | None, plan_at, offset_s: float) -> None:
        """``plan_at``: :func:`plan_sampler` of the show's plan, or None (no planned trackers)."""
        from rehearse.drivers.psn import PsnSender

        group, _, port = target.rpartition(":")
        try:
            self.sender = PsnSender("rehearse track", group or PSN_GROUP, int(port), interface)
        except (ValueError, OSError) as exc:
            raise TrackError(f"--psn {target}: expected GROUP:PORT that can be sent to ({exc})") from None
        self.ids = {n: i for i, n in enumerate(names or [])}
        self.names = {i: n for n, i in self.ids.items()}
        self.plan_at = plan_at
        if self.plan_at is not None:
            self.names |= {PLANNED_ID + i: f"{n} (plan)" for n, i in self.ids.items()}
        self.offset_s = offset_s

    def _id(self, name: str) -> int:
        if name not in self.ids:
            self.ids[name] = 1000 + sum(1 for v in self.ids.values() if v >= 1000)
            self.names[self.ids[name]] = name
        return self.ids[name]

    def __call__(self, frame, points: list) -> None:
        from rehearse.drivers.psn import Tracker

        out = [Tracker(self._id(p.id), pos=(p.x, p.y, 0.0), status=p.confidence) for p in points]
        if self.plan_at is not None:
            planned = self.plan_at(frame.time_s + self.offset_s)
            out += [Tracker(PLANNED_ID + i, pos=(float(x), float(y), 0.0), status=1.0)
                    for i, (x, y) in enumerate(planned)]
        try:
            self.sender.send(out, int(round(frame.time_s * 1e6)), self.names)
        except OSError as exc:
            raise TrackError(f"--psn: cannot send: {exc}") from None

    def close(self) -> None:
        self.sender.close()


class LiveSink:
    """``--live``: prints each measure's deltas (and late arrivals) on stdout as the video plays."""

    def __init__(self, show, show_path: str, offset_s: float, tolerance_m: float, marks: str | None = None) -> None:
        """``show``: the loaded :class:`~rehearse.show.document.Show` read from ``show_path``."""
        from ..track.live import LiveComparer

        if show.plan is None or not show.plan.measures:
            raise TrackError(f"{show_path}: no plan stored; run `rehearse plan {show_path} --write` first")
        self.live = LiveComparer(show.plan, offset_s, tolerance_m)
        self.colours = {d.id: d.colour for d in show.dancers}
        self.marks = None
        if marks:
            from rehearse.drivers.floor import SpikeMarks
            from rehearse.drivers.sim import SimSpikeMarks

            self.marks = SimSpikeMarks() if marks == "sim" else SpikeMarks(marks)
            self.marks.start()

    def __call__(self, frame, points: list) -> None:
        for line in self.live.update(frame.time_s, points):
            print(line, flush=True)
        if self.marks is not None and self.live.corrections:
            from rehearse.drivers.floor import encode_clear, encode_target

            lines = [encode_target(d, *xy, self.colours.get(d, "#ffffff")) if op == "show" else encode_clear(d)
                     for op, d, xy in self.live.corrections]
            if not self.marks.send_lines(lines):  # a lost device is retried with the next correction
                log.warning(f"spike marks: {self.marks.health.state}: {self.marks.health.detail}")
        self.live.corrections.clear()  # sent, or nowhere to send them

    def close(self) -> None:
        if self.marks is not None:
            self.marks.close()


def plan_sampler(plan):
    """``t -> positions (n, 2) m`` of a show's stored ``plan`` (a :class:`~rehearse.show.plan.StoredPlan`;
    names markerless tracks, planned PSN trackers)."""
    from ..stage.plan import sample

    _, times, pos, fac = plan.samples()
    # stage.plan.sample works on the two samples around t (synthetic.sample_plan unwraps the whole facing
    # track on every call: ≈ 8 ms a frame for 20 dancers over 3 minutes, on the live --psn path)
    return lambda t: sample(times, pos, fac, t)[0][0]


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def read_views(source: str, max_frames: int, step: int = 1) -> list:
    """Images of ``source``: one image file, or up to ``max_frames`` frames (every ``step``-th) of a video."""
    from rehearse.drivers.camera import Camera, CameraError

    if source.lower().endswith(IMAGE_SUFFIXES):
        import cv2

        img = cv2.imread(source)
        if img is None:
            raise TrackError(f"{source}: cannot read as an image")
        return [img]
    try:
        cam = Camera(source)
    except CameraError as exc:
        raise TrackError(str(exc)) from None
    views = []
    with cam:
        for k, frame in enumerate(cam.frames()):
            if k % step == 0:
                views.append(frame.image)
            if len(views) >= max_frames:
                break
    if not views:
        raise TrackError(f"{source}: no frames could be read")
    return views


def parse_point(text: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """``"U,V,X,Y"`` → ((u, v) px, (x, y) m)."""
    import math

    from ..track.calibration import CalibrationError

    try:
        u, v, x, y = (float(t) for t in text.split(","))
    except ValueError:
        raise CalibrationError(f"--points {text!r}: expected U,V,X,Y (pixel column, row, stage x, y in m)") from None
    if not all(map(math.isfinite, (u, v, x, y))):
        raise CalibrationError(f"--points {text!r}: numbers must be finite")
    return (u, v), (x, y)


def run_calibrate(args: argparse.Namespace) -> int:
    """``rehearse track calibrate IMAGE|VIDEO --markers FILE | --points ... | --tsai FILE -o calib.toml``."""
    import numpy as np

    from ..track.calibration import CalibrationError, TsaiCamera, fit_homography
    from ..track.survey import calibrate_lens, load_markers, survey

    if not args.source:
        raise CalibrationError("give the camera's view: rehearse track calibrate IMAGE|VIDEO "
                               "--markers FILE -o calib.toml")
    if not args.out:
        raise CalibrationError("where should the calibration go? give -o calib.toml (or -o -)")
    if not (args.markers or args.points or args.tsai):
        raise CalibrationError("give --markers FILE, four or more --points U,V,X,Y, or --tsai FILE")
    if args.frames < 1:
        raise CalibrationError(f"--frames: expected 1 or more, got {args.frames}")
    only_one_stdin(**{"IMAGE|VIDEO": args.source, "--markers": args.markers, "--lens": args.lens,
                      "--tsai": args.tsai})
    with readable(args.source) as source:
        views = read_views(source, args.frames)
    size = (views[0].shape[1], views[0].shape[0])
    if args.tsai:
        with readable(args.tsai, ".xml") as xml:
            cal = TsaiCamera.from_xml(xml).floor_calibration(size)
        said = f"Tsai camera {args.tsai}"
    else:
        with readable(args.markers, ".toml") if args.markers else contextlib.nullcontext() as path:
            markers = load_markers(path) if path else None
        lens = None
        if args.lens:
            if markers is None or markers.board is None:
                raise CalibrationError("--lens: the --markers file needs a [board] (the ChArUco board filmed)")
            with readable(args.lens) as lens_views:
                lens, rms, used = calibrate_lens(read_views(lens_views, 300, step=5), markers.board)
            log.info(f"lens: {used} board views, reprojection RMS {rms:.2f} px, focal {lens.K[0, 0]:.0f} px, "
                     f"k1 {lens.dist[0]:+.3f}")
        img, stg, missing = survey(views, markers) if markers else (np.zeros((0, 2)), np.zeros((0, 2)), [])
        pairs = [parse_point(p) for p in args.points]
        if pairs:
            img = np.r_[img, np.array([p[0] for p in pairs])]
            stg = np.r_[stg, np.array([p[1] for p in pairs])]
        if len(img) < 4:
            lost = f"; not seen: {', '.join(missing[:8])}" if missing else ""
            raise CalibrationError(f"{len(img)} known points found, need at least 4{lost}")
        if missing:
            log.warning(f"not seen: {', '.join(missing)}")
        cal = fit_homography(img, stg, size, lens=lens)
        said = f"{len(img)} points"
    with writable(args.out, ".toml") as out:
        cal.save(out)
    rep = cal.report()
    es, _ = cal.reprojection_errors()
    worst = int(np.argmax(es)) if len(es) else -1
    far = "" if worst < 0 else (f"; worst at image ({cal.image_points[worst][0]:.0f}, {cal.image_points[worst][1]:.0f})"
                                f" px = stage ({cal.stage_points[worst][0]:.2f}, {cal.stage_points[worst][1]:.2f}) m")
    report = print if not is_stdio(args.out) else log.info
    report(f"{'<stdout>' if is_stdio(args.out) else args.out}: {said}, reprojection RMS {rep.get('rms_m', 0) * 100:.2f} cm "
          f"(max {rep.get('max_m', 0) * 100:.2f} cm) on the stage, {rep.get('rms_px', 0):.2f} px "
          f"(max {rep.get('max_px', 0):.2f} px) in the image{far}")
    return 0


def run(args: argparse.Namespace) -> int:
    if not args.calib:
        raise TrackError("track: --calib calib.toml is needed (make one with `rehearse track calibrate`)")
    if not args.out and not args.live:
        raise TrackError("track: give -o tracked.csv (or --live to print the per-measure deltas)")
    if args.live and not args.show:
        raise TrackError("track: --live compares with the plan: give --show SHOW.json")
    if args.marks and not args.live:  # checked before any sink opens a socket or a device
        raise TrackError("track: --marks lights late dancers' marks in --live mode; add --live")
    only_one_stdin(VIDEO=args.video, **{"--calib": args.calib, "--show": args.show, "--background": args.background})
    only_one_stdout(**{"-o -": is_stdio(args.out), "--annotate -": is_stdio(args.annotate), "--live": args.live})
    show = None
    if args.show:  # read once: names, plan, stage and colours all come from it
        from .streams import load_show_arg

        show = load_show_arg(args.show)
    names = [d.id for d in show.dancers] if show is not None else None  # marker id i is the i-th dancer
    # the plan names markerless tracks and gives --psn its planned trackers
    plan_at = plan_sampler(show.plan) if show is not None and (args.markerless or args.psn and show.plan) else None
    from ..progress import progress

    rows: list = []
    interrupted = False
    with contextlib.ExitStack() as stack:
        video = stack.enter_context(readable(args.video)) if is_stdio(args.video) else args.video
        calib = stack.enter_context(readable(args.calib, ".toml"))
        background = stack.enter_context(readable(args.background)) if args.background else None  # `-`: stdin
        annotate = stack.enter_context(writable(args.annotate, ".mp4")) if args.annotate else None
        sinks: list = []
        if annotate:
            stage = (show.stage.width, show.stage.depth) if show is not None else (12.0, 8.0)  # no show: a 12 × 8 m grid
            sinks.append(AnnotateSink(annotate, *stage))
        if args.psn:
            sinks.append(PsnSink(args.psn, args.psn_interface, names, plan_at, args.offset))
        if args.live:
            sinks.append(LiveSink(show, args.show, args.offset, args.tolerance, args.marks))
        frames_done = None
        if not args.live:  # --live prints its own lines as measures end
            # a bar on a terminal; in a log file a plain line every 10 s, never \r counters; none with -q
            bar = stack.enter_context(progress("track", unit="frame", plain_every_s=10.0))

            def frames_done(k: int, total: int, dropped: int) -> None:
                bar.update(k, total if total > 0 else None, note=f"{dropped} dropped" if dropped else None)

        try:
            track_video(video, calib, names, frames_done, args.fps,
                        args.markerless, background, args.foot, plan_at if args.markerless else None, sinks,
                        args.shadows, rows)
        except KeyboardInterrupt:  # Ctrl-C ends a live camera run: keep what was tracked
            interrupted = True
        finally:
            for sink in sinks:
                sink.close()
    if interrupted:
        log.warning(f"interrupted; keeping the {len(rows)} rows tracked so far")
    if not args.out:
        return 130 if interrupted else 0
    clock = footage_clock(video)
    write_csv(rows, args.out, SHOW_TIME_COLUMN if clock == "show" else "time_s")
    say = log.info if is_stdio(args.out) or is_stdio(args.annotate) else print
    log.info("timing: the video's show-clock stamps (show_s)" if clock == "show" else
             f"timing: the footage's {clock} clock" if clock else "timing: the video's own clock (time_s from its start)")
    if args.annotate:
        say(f"{'<stdout>' if is_stdio(args.annotate) else args.annotate}: the video with tracks, ids and the stage grid")
    ids = sorted({r.id for r in rows})
    say(f"{'<stdout>' if is_stdio(args.out) else args.out}: {len(rows)} rows, {len(ids)} tracks "
        f"({', '.join(ids[:12])}{' ...' if len(ids) > 12 else ''})")
    return 130 if interrupted else 0


def add_latency_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = ("Measure the camera's latency with the rig: the lights flash at known instants, the camera "
                          "finds each flash, and the median delay is stored in the camera configuration, taken off "
                          "every later camera recording (cues run --camera, record --camera) unless "
                          "--camera-latency gives another.")
    parser.add_argument("--camera", required=True, metavar="SOURCE",
                        help="the camera: a device index or a stream URL; sim:LATENCY_MS[:JITTER_MS] is a simulated "
                             "camera watching --out dmx=sim (to try the command)")
    parser.add_argument("--out", required=True, metavar="NAME=SPEC",
                        help="the DMX output that flashes, as for `cues run` (dmx=enttec:/dev/ttyUSB0, "
                             "dmx=artnet:HOST, dmx=sacn:HOST, dmx=sim)")
    parser.add_argument("--rig", metavar="RIG.toml",
                        help="the fixture patch (default: the demo patch, as `cues run`; - for stdin)")
    parser.add_argument("--fixture", action="append", default=[], metavar="NAME",
                        help="flash this fixture of the patch (repeatable; default every fixture)")
    parser.add_argument("--roi", metavar="X,Y,W,H", help="watch this region of the frame (px; default the whole frame)")
    parser.add_argument("--flashes", type=int, default=8, metavar="N", help="how many flashes (default 8)")
    parser.add_argument("--period", type=float, default=0.6, metavar="S",
                        help="seconds between flashes (default 0.6; longer than the camera's latency)")
    parser.add_argument("--on", type=float, default=0.25, metavar="S", help="seconds each flash is lit (default 0.25)")
    parser.add_argument("--fps", type=float, help="the camera's frame rate, when it reports none")
    writes(parser.add_argument("--config", metavar="FILE.toml",
                               help="where the latency is stored (default $REHEARSE_CAMERA_CONFIG, else "
                                    "~/.config/rehearse/camera.toml; - writes the configuration to stdout instead)"))
    parser.add_argument("--dmx-rate", type=float, default=40.0, metavar="HZ", help="DMX refresh (as for `cues run`)")


def _sim_camera(spec: str, out, flasher, fps: float | None):
    """``--camera sim:LATENCY_MS[:JITTER_MS]``: a simulated camera of that latency watching a simulated DMX output."""
    from rehearse.drivers.camera import Camera
    from rehearse.drivers.sim import SimDmxUniverse
    from rehearse.drivers.sim_camera import SimCamera, dmx_scene

    from ..track.latency import LatencyError

    try:
        ms = [float(v) for v in spec.split(":")[1:]]
    except ValueError:
        ms = []
    if not 1 <= len(ms) <= 2 or min(ms) < 0:
        raise LatencyError(f"--camera {spec!r}: expected sim:LATENCY_MS or sim:LATENCY_MS:JITTER_MS")
    if not isinstance(out.device, SimDmxUniverse):
        raise LatencyError(f"--camera {spec}: a simulated camera sees only simulated lights: give --out dmx=sim")
    scene = dmx_scene(out.device, flasher.changing())
    return Camera(spec, capture=SimCamera(scene, fps or 30.0, ms[0] / 1000, (ms[1] if len(ms) > 1 else 0.0) / 1000))


def run_latency(args: argparse.Namespace) -> int:
    """``rehearse track calibrate-latency --camera SOURCE --out dmx=...``: measure, store and say the latency."""
    from rehearse.drivers.camera import Camera, CameraError

    from ..cues.looks import default_patch
    from ..cues.outputs import parse_outputs
    from ..track.latency import (
        LatencyError,
        calibrate,
        camera_frames,
        fixture_flasher,
        latency_toml,
        save_camera_latency,
    )
    from .cues import load_rig_arg

    roi = None
    if args.roi:
        try:
            roi = tuple(int(v) for v in args.roi.split(","))
        except ValueError:
            roi = ()
        if len(roi) != 4 or roi[2] <= 0 or roi[3] <= 0:
            raise LatencyError(f"--roi {args.roi!r}: expected X,Y,W,H in pixels (width and height above 0)")
    outputs = parse_outputs([args.out], dmx_rate_hz=args.dmx_rate)
    out = next(iter(outputs.by_name.values()))
    if out.kind != "dmx":
        raise LatencyError(f"--out {args.out}: flashing needs a DMX output (dmx=enttec:..., artnet:, sacn:, sim)")
    patch = load_rig_arg(args.rig)[0] or default_patch()
    flasher = fixture_flasher(out.device, patch, args.fixture or None)
    try:
        cam = _sim_camera(args.camera, out, flasher, args.fps) if args.camera.startswith("sim") else \
            Camera(args.camera, fps=args.fps)
    except CameraError as exc:
        raise LatencyError(f"--camera {exc}") from None
    outputs.start()
    try:
        log.info(f"calibrate-latency: {args.flashes} flashes of {', '.join(args.fixture) or 'every fixture'} "
                 f"on {out.name}, watching {args.camera}")
        cal = calibrate(camera_frames(cam), flasher, cam.fps, flashes=args.flashes, period_s=args.period,
                        on_s=args.on, roi=roi, method=f"flash {out.name}")
    finally:
        cam.release()
        outputs.close()
    if is_stdio(args.config):
        sys.stdout.write(latency_toml(cal))
    path = "<stdout>" if is_stdio(args.config) else save_camera_latency(cal, args.config)
    (log.info if is_stdio(args.config) else print)(f"camera latency {cal.latency_s * 1000:.1f} ms (median of {cal.flashes} of {cal.commanded} flashes seen, "
          f"spread {cal.spread_s * 1000:.1f} ms, {cam.fps:g} fps) -> {path}")
    return 0


VERBS = {"calibrate": Verb("the floor calibration from the camera's view: image pixels to stage metres",
                           add_calibrate_arguments, run_calibrate),
         "calibrate-latency": Verb("the camera's latency, measured by flashing the rig's lights (stored for every "
                                   "later camera recording)", add_latency_arguments, run_latency)}
