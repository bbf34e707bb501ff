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

from rehearse.drivers.camera import Camera, CameraError
from rehearse.drivers.sim import SimDmxUniverse
from rehearse.drivers.sim_camera import SimCamera, dmx_scene

from ..cues.looks import default_patch
from ..cues.outputs import Output, parse_outputs
from ..progress import progress
from ..track.calibration import CalibrationError, Lens, TsaiCamera
from ..track.latency import (
    DmxFlasher,
    LatencyError,
    calibrate,
    camera_frames,
    fixture_flasher,
    latency_toml,
    save_camera_latency,
)
from ..track.pipeline import Detection, Progress, TrackError, footage_clock, track_until_stopped
from ..track.rows import SHOW_TIME_COLUMN, csv_text
from ..track.sinks import PSN_GROUP, PSN_PORT, Watchers, open_sinks, plan_sampler
from ..track.survey import FloorMarkers, calibrate_lens, fit_surveyed, load_markers, parse_point, read_views
from ..track.tracking import TrackPoint
from . import Verb
from .cues import load_rig_arg
from .streams import is_stdio, load_show_arg, only_one_stdin, only_one_stdout, readable, writable, write_bytes, writes

log = logging.getLogger(__name__)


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


def write_csv(rows: list[TrackPoint], path: str, time_column: str = "time_s") -> None:
    """``time_s,id,x,y,confidence`` rows, written atomically (``-``: to stdout); ``time_column`` ``show_s`` for
    rows on the show clock."""
    write_bytes(path, csv_text(rows, time_column).encode("utf-8"))


def run_calibrate(args: argparse.Namespace) -> int:
    """``rehearse track calibrate IMAGE|VIDEO --markers FILE | --points ... | --tsai FILE -o calib.toml``."""
    _check_calibrate_args(args)
    only_one_stdin(**{"IMAGE|VIDEO": args.source, "--markers": args.markers, "--lens": args.lens,
                      "--tsai": args.tsai})
    with readable(args.source) as source:
        views = read_views(source, args.frames)
    if args.tsai:
        with readable(args.tsai, ".xml") as xml:
            cal = TsaiCamera.from_xml(xml).floor_calibration((views[0].shape[1], views[0].shape[0]))
        said = f"Tsai camera {args.tsai}"
    else:
        with readable(args.markers, ".toml") if args.markers else contextlib.nullcontext() as path:
            markers = load_markers(path) if path else None
        lens = _lens(args.lens, markers) if args.lens else None
        pairs = [parse_point(p) for p in args.points]
        cal = fit_surveyed(views, markers, pairs, lens, warn=log.warning)
        said = f"{len(cal.image_points)} points"
    with writable(args.out, ".toml") as out:
        cal.save(out)
    report = print if not is_stdio(args.out) else log.info
    report(f"{'<stdout>' if is_stdio(args.out) else args.out}: {said}, {cal.accuracy_line()}")
    return 0


def _check_calibrate_args(args: argparse.Namespace) -> None:
    """Refuse a calibration that lacks a view, a destination or any known points (before anything is read)."""
    if not args.source:
        raise CalibrationError("give the camera's view: rehearse track calibrate IMAGE|VIDEO "
                               "--markers FILE -o calib.toml")
    if not args.out:
        raise CalibrationError("where should the calibration go? give -o calib.toml (or -o -)")
    if not (args.markers or args.points or args.tsai):
        raise CalibrationError("give --markers FILE, four or more --points U,V,X,Y, or --tsai FILE")
    if args.frames < 1:
        raise CalibrationError(f"--frames: expected 1 or more, got {args.frames}")


def _lens(source: str, markers: FloorMarkers | None) -> Lens:
    """``--lens``: the lens distortion fitted from views of the markers file's ChArUco board."""
    if markers is None or markers.board is None:
        raise CalibrationError("--lens: the --markers file needs a [board] (the ChArUco board filmed)")
    with readable(source) as lens_views:
        lens, rms, used = calibrate_lens(read_views(lens_views, 300, step=5), markers.board)
    log.info(f"lens: {used} board views, reprojection RMS {rms:.2f} px, focal {lens.K[0, 0]:.0f} px, "
             f"k1 {lens.dist[0]:+.3f}")
    return lens


def run(args: argparse.Namespace) -> int:
    _check_track_args(args)
    show = load_show_arg(args.show) if args.show else None  # read once: names, plan, stage and colours
    names = [d.id for d in show.dancers] if show is not None else None  # marker id i is the i-th dancer
    # the plan names markerless tracks and gives --psn its planned trackers
    plan_at = plan_sampler(show.plan) if show is not None and show.plan is not None and (
        args.markerless or args.psn) else None
    rows: list[TrackPoint] = []
    with contextlib.ExitStack() as stack:
        video = stack.enter_context(readable(args.video)) if is_stdio(args.video) else args.video
        calib = stack.enter_context(readable(args.calib, ".toml"))
        background = stack.enter_context(readable(args.background)) if args.background else None  # `-`: stdin
        annotate = stack.enter_context(writable(args.annotate, ".mp4")) if args.annotate else None
        watch = Watchers(annotate, args.psn, args.psn_interface, args.live, args.show, args.marks, args.offset,
                         args.tolerance)
        sinks = open_sinks(watch, show, names, plan_at)
        frames_done = None if args.live else _progress_bar(stack)  # --live prints its own lines as measures end
        detection = Detection(args.markerless, background, args.foot, args.shadows)
        interrupted = track_until_stopped(video, calib, names, sinks, rows, frames_done, args.fps, detection,
                                          plan_at if args.markerless else None)
    if interrupted:
        log.warning(f"interrupted; keeping the {len(rows)} rows tracked so far")
    if args.out:
        _write_rows(args, video, rows)
    return 130 if interrupted else 0


def _check_track_args(args: argparse.Namespace) -> None:
    """Refuse a run that cannot give what was asked, before any file, socket or device opens."""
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


def _progress_bar(stack: contextlib.ExitStack) -> Progress:
    """The run's progress: a bar on a terminal; in a log file a plain line every 10 s, never \\r counters;
    none with -q."""
    bar = stack.enter_context(progress("track", unit="frame", plain_every_s=10.0))

    def frames_done(k: int, total: int, dropped: int) -> None:
        bar.update(k, total if total > 0 else None, note=f"{dropped} dropped" if dropped else None)

    return frames_done


def _write_rows(args: argparse.Namespace, video: str, rows: list[TrackPoint]) -> None:
    """-o: the rows (on the show clock when the footage is), and the lines that say what was written."""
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


def _sim_camera(spec: str, out: Output, flasher: DmxFlasher, fps: float | None) -> Camera:
    """``--camera sim:LATENCY_MS[:JITTER_MS]``: a simulated camera of that latency watching a simulated DMX output."""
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


def _roi(text: str | None) -> tuple[int, int, int, int] | None:
    """``--roi X,Y,W,H`` in pixels (None: the whole frame)."""
    if not text:
        return None
    try:
        roi = tuple(int(v) for v in text.split(","))
    except ValueError:
        roi = ()
    if len(roi) != 4 or roi[2] <= 0 or roi[3] <= 0:
        raise LatencyError(f"--roi {text!r}: expected X,Y,W,H in pixels (width and height above 0)")
    return roi[0], roi[1], roi[2], roi[3]


def run_latency(args: argparse.Namespace) -> int:
    """``rehearse track calibrate-latency --camera SOURCE --out dmx=...``: measure, store and say the latency."""
    roi = _roi(args.roi)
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
    (log.info if is_stdio(args.config) else print)(
        f"camera latency {cal.latency_s * 1000:.1f} ms (median of {cal.flashes} of {cal.commanded} flashes seen, "
        f"spread {cal.spread_s * 1000:.1f} ms, {cam.fps:g} fps) -> {path}")
    return 0


VERBS = {"calibrate": Verb("the floor calibration from the camera's view: image pixels to stage metres",
                           add_calibrate_arguments, run_calibrate),
         "calibrate-latency": Verb("the camera's latency, measured by flashing the rig's lights (stored for every "
                                   "later camera recording)", add_latency_arguments, run_latency)}
