"""Record a take to the click: mocap over OSC (or the simulated studio), on the song's measures, into the library.

  rehearse record --bpm 120 --meter 4/4 --measures 8 --source osc://0.0.0.0:9000 --skeleton rig.bvh \\
      --take waltz1 --library steps/
  rehearse record --bpm 96 --measures 4 --source "osc://0.0.0.0:12345?preset=kinectv2" --skeleton rig.bvh ...
  rehearse record --song song.mid --measures 4 --source sim://walk.bvh --sim-latency 0.03 --take t1 --library steps/
  rehearse record --bpm 120 --measures 8 --source bvh://192.168.1.20:7001 --skeleton neuron.bvh \\
      --click midi:jack/click --annotate "1-4=step:basic,foot:L; 5-8=step:turn" --take salsa1 --library steps/
  rehearse record calibrate --bpm 120 --measures 4 --source osc://0.0.0.0:9000 --skeleton rig.bvh --click audio

Sources: osc://HOST:PORT (UDP) or osc.tcp://HOST:PORT (OSC 1.1 SLIP framing, or
OSC 1.0 size prefixes as liblo sends) in the rehearse scheme (rehearse/drivers/osc_mocap.py:
one timetagged bundle per frame, /rehearse/frame i and /rehearse/j sfffffff per
joint), or ?preset=NAME for another sender: kinectv2 (KinectV2-OSC), osceleton,
natnet (NatNetThree2OSC), or a PATH.toml like those in config/mocap/.  Positions-
only senders (Kinect, OSCeleton) get rotations fitted on the rig, so every take
is a BVH; ?scale=N overrides the preset's units.  sim://CLIP.bvh[?preset=NAME]
streams a BVH clip from this process (the simulated studio; ?transport=tcp|bvh|bvh.udp).
bvh://HOST:PORT reads Axis Neuron's BVH data broadcast (text frames over TCP,
port 7001), bvh.udp://HOST:PORT its binary variant (UDP, port 7002), with the
channel layout of the reference BVH (--skeleton, ?reference=, or
config/mocap/bvh/axis_neuron.toml).  A TCP port is open to the network, so it is
bounded: --max-connections senders at once (more are refused, a line each second
on stderr) and --idle-timeout seconds of silence before a connection is closed.

The click: --click midi:PORT sends the click's notes and MIDI clock (FA at the
count-in, F8 24 per quarter, FC at the end) on a new MIDI output; audio plays it.
--clock midi:PORT / mtc:PORT instead follows a drum machine's MIDI clock or time
code, whose position 0 is the start of the count-in; --clock notes:PORT follows
a drum machine's click played as notes (any note on any channel, or
?note=N&channel=1-16, ?accent=N for the downbeat's note): its first click is the
count-in's first beat, the first click after the count-in is measure 1, and
the take is put on a least-squares line through its clicks (jitter averaged, a
missing click bridged); a drum machine at another tempo or meter than the song's
is warned about, not followed.  `rehearse record
calibrate` measures the delay from a movement to its frame (the dancer hops or
claps on each beat) and stores it in the record config (--config, default
$REHEARSE_RECORD_CONFIG or ~/.config/rehearse/record.toml); every take then takes
it off unless --latency says otherwise.

While recording it shows the count-in, the measure and beat, frames received
and dropped.  Frames go to LIBRARY/recording/TAKE.take as they come, written
every --flush-ms (default 50 ms, never more than 100 ms) and fsynced right after
by a thread of their own: a crash loses at most that much, a power cut also what
a busy disk had not synced yet.  An interrupted take is recovered when the library
next opens it, or at once with `rehearse record --recover --library FOLDER`.  At the
end the take is put on the song's clock (minus --latency, the calibrated delay
from movement to frame), cut into whole measures and imported into the library.

--camera SOURCE (a device index, a video file, udp://HOST:PORT ...) records reference
video beside the take, every frame stamped on the take's clock minus --camera-latency
(default: the one `rehearse track calibrate-latency` stored), into
LIBRARY/recording/TAKE.footage in segments closed and fsynced every second; each clip
gets its measures of video beside it.  --camera without --source is a video-only take:
catalogued and annotated like others, never synthesized.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import re
import shutil
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..errors import RehearseError
from ..library import StepLibrary
from ..library.annotations import Annotation, parse_annotations
from ..library.steps import CATALOGUE
from ..motion import Motion, Skeleton, read_bvh
from ..progress import on_terminal
from ..record.calibration import event_signal, load_latency, measure_offset, save_calibration
from ..record.camera import CameraRecording, camera_summary, open_camera, take_camera, take_footage_folder
from ..record.metronome import Click, beat_times, clock_source
from ..record.recorder import Progress, RecordedTake, Recorder, TakeLogWriteError
from ..record.recovery import RECORDING_DIR, pending_logs, pending_video_takes, recover_pending
from ..record.session import (
    TakeRun,
    TakeSetup,
    import_into_library,
    open_or_create_library,
    record_take,
    record_video_take,
)
from ..record.sources import MocapSource, open_receiver, parse_mocap_source, simulator
from ..track.latency import camera_latency_or
from . import Verb
from .songopts import add_tempo_arguments, tempo_map_from_args
from .streams import STDOUT_NAME, is_stdio, only_one_stdin, readable, writable, writes

log = logging.getLogger(__name__)
# the TCP receiver's bounds (rehearse/drivers/osc_mocap.py MocapReceiver): senders at once, and seconds a silent one keeps
# its place; and how far they may be set (a connection is a file descriptor; an hour of silence is no sender)
MAX_CONNECTIONS, MAX_CONNECTIONS_LIMIT = 16, 1024
IDLE_TIMEOUT_S, IDLE_TIMEOUT_RANGE_S = 10.0, (0.1, 3600.0)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """`rehearse record` (and `record take`): a take into the library."""
    _add_stream_arguments(parser, config_help="the record configuration holding the calibrated latency (default "
                          "$REHEARSE_RECORD_CONFIG, else ~/.config/rehearse/record.toml; - reads it from stdin)")
    parser.add_argument("--latency", type=float, default=None, metavar="S",
                        help="seconds from a movement to its frame arriving (default: the calibrated value in "
                             "--config, else 0)")
    parser.add_argument("--annotate", metavar="TEXT",
                        help="annotations of the take's measures, as `library import --annotate`: "
                             "\"1-2=step:pas de bourree,foot:L; 3-4=step:chasse\"")
    parser.add_argument("--take", metavar="NAME", help="the take's name in the library")
    parser.add_argument("--library", metavar="FOLDER", help="the step library (created if new)")
    parser.add_argument("--recover", action="store_true",
                        help="import every take left in LIBRARY/recording by an interrupted recording, then stop")
    parser.add_argument("--camera", metavar="SOURCE",
                        help="record reference video beside the take: a device index (0), a video file or a stream "
                             "URL (udp://127.0.0.1:PORT); every frame stamped on the take's clock, each clip gets "
                             "its measures of video in the library")
    parser.add_argument("--camera-latency", type=float, default=None, metavar="S",
                        help="seconds from a moment to the camera's frame of it arriving, taken off every frame "
                             "time (default: the one `rehearse track calibrate-latency` stored in "
                             "~/.config/rehearse/camera.toml, else 0)")
    parser.add_argument("--camera-fps", type=float, default=None, metavar="F",
                        help="the camera's frame rate when it reports none (default: the camera's own)")
    parser.set_defaults(action="take")


def add_calibrate_arguments(parser: argparse.ArgumentParser) -> None:
    """`rehearse record calibrate`: the dancer jumps (or claps) on every beat; the latency goes into --config."""
    _add_stream_arguments(parser, config_help="where the measured latency is stored (default "
                          "$REHEARSE_RECORD_CONFIG, else ~/.config/rehearse/record.toml; - writes the "
                          "configuration to stdout instead)", config_written=True)
    parser.add_argument("--method", choices=("jump", "clap"), default="jump",
                        help="what the dancer does on each beat (default jump)")
    parser.add_argument("--library", metavar="FOLDER", help="take the rig from this step library when there is no "
                        "--skeleton")
    parser.set_defaults(action="calibrate", latency=None, annotate=None, take=None, recover=False, camera=None)


def _add_stream_arguments(parser: argparse.ArgumentParser, config_help: str, config_written: bool = False) -> None:
    """The song, the stream, the click and the clock: what a take and a calibration both need (``config_help``:
    what --config is to this verb; ``config_written``: the verb writes it, so it is checked before any work)."""
    add_tempo_arguments(parser)
    parser.add_argument("--count-in", type=int, default=1, metavar="N", help="measures counted in before measure 1")
    parser.add_argument("--source", metavar="URL",
                        help="where the frames come from: osc://HOST:PORT[?preset=NAME] (UDP), osc.tcp://HOST:PORT, "
                             "bvh://HOST:7001 or bvh.udp://HOST:7002 (Axis Neuron BVH broadcast), "
                             "sim://CLIP.bvh[?preset=NAME|transport=tcp|bvh|bvh.udp]"
                             " (presets: kinectv2, osceleton, natnet, rehearse, PATH.toml)")
    parser.add_argument("--skeleton", metavar="RIG.bvh",
                        help="the rig's BVH (joint names and channels; its frame time unless --fps; for bvh:// the "
                             "reference header; - for stdin); default: the library's skeleton (for sim://, the "
                             "clip's)")
    parser.add_argument("--fps", type=float, help="the mocap frame rate (default: the skeleton BVH's or library's)")
    config = parser.add_argument("--config", metavar="FILE.toml", help=config_help)
    if config_written:
        writes(config)
    parser.add_argument("--clock", default="receive", metavar="receive|source|midi:PORT|mtc:PORT|notes:PORT",
                        help="time frames by arrival (default) or by the sender's timetags; midi:PORT / mtc:PORT "
                             "follow an external MIDI clock or time code whose position 0 is the count-in start "
                             "(PORT may be jack/NAME); notes:PORT[?note=N&channel=C&accent=N] follows a drum "
                             "machine's click played as notes, its first click the count-in's first beat")
    parser.add_argument("--click", default="none", metavar="midi:PORT|audio|sim|none",
                        help="the click while recording: MIDI notes and MIDI clock on a new output PORT (jack/NAME "
                             "for JACK), audio through the default sound device, sim (silent), none (default)")
    parser.add_argument("--ready", type=float, default=0.1, metavar="S",
                        help="seconds from starting to the first click of the count-in (time to connect the click "
                             "port or walk to the mark; default 0.1)")
    parser.add_argument("--sim-latency", type=float, default=0.0, metavar="S", help="sim:// network delay")
    parser.add_argument("--sim-jitter", type=float, default=0.0, metavar="S", help="sim:// extra random delay")
    parser.add_argument("--sim-drop", type=float, default=0.0, metavar="P", help="sim:// chance a frame is lost")
    parser.add_argument("--max-connections", type=int, default=MAX_CONNECTIONS, metavar="N",
                        help="osc.tcp:// sources: at most N senders connected at once (default "
                             f"{MAX_CONNECTIONS}); more are closed at once, with a line on stderr (one a second). "
                             "A TCP port is open to anyone on the network: without a limit a flood of connections "
                             "runs the recorder out of file descriptors mid-take")
    parser.add_argument("--idle-timeout", type=float, default=IDLE_TIMEOUT_S, metavar="S",
                        help="osc.tcp:// sources: a connection that sends nothing for S seconds is closed "
                             f"(default {IDLE_TIMEOUT_S:g}), so connections left open and idle (a crashed sender, "
                             "a port scan) cannot hold every place and keep the real sender out")
    parser.add_argument("--flush-ms", type=float, default=50.0, metavar="MS",
                        help="the take log is written at least every MS milliseconds (default 50, at most 100), "
                             "and fsynced as fast as the disk allows: a crash loses at most that much of the take")


def recover(library: str) -> int:
    """Import the takes whose logs a crash left behind (every complete frame of each)."""
    root = Path(library)
    if not (root / CATALOGUE).exists() and not pending_logs(root, set()) and not pending_video_takes(root, set()):
        print(f"nothing to recover in {root / RECORDING_DIR}")
        return 0
    failed: list[str] = []

    def fail(line: str) -> None:
        failed.append(line)
        print(line, file=sys.stderr)

    # no catalogue yet: the crash came before the first take made the library
    with open_or_create_library(root, recover=False) as lib:
        done = recover_pending(lib, print, fail)
    if not done and not failed:
        print(f"nothing to recover in {root / RECORDING_DIR}")
    return 1 if failed else 0


def _skeleton_and_frame_time(args: argparse.Namespace, skeleton: str | None,
                             clip: Motion | None) -> tuple[Skeleton, float | None]:
    """The rig the stream follows (a ``sim://`` clip's, the ``skeleton`` BVH's, else the library's) and its frame
    time in seconds (--fps first)."""
    frame_time = 1.0 / args.fps if args.fps else None
    if clip is not None:
        return clip.skeleton, frame_time or clip.frame_time
    if skeleton:
        with readable(skeleton, ".bvh") as path:  # `-`: the rig's BVH on stdin
            rig = read_bvh(path, lenient=True)
        return rig.skeleton, frame_time or rig.frame_time
    root = Path(args.library) if args.library else None
    if root is not None and (root / CATALOGUE).is_file():
        with StepLibrary.open(root, recover=recover_pending) as lib:
            if lib.skeleton is not None:
                return lib.skeleton, frame_time or (1.0 / lib.fps if lib.fps else None)
    raise RehearseError("no skeleton: give --skeleton RIG.bvh (the library has none yet)")


def run(args: argparse.Namespace) -> int:
    if args.recover:
        if not args.library:
            raise RehearseError("--recover needs --library FOLDER")
        return recover(args.library)
    calibrate = args.action == "calibrate"
    # stdin can be read once: one of the song, the rig and (for a take) the configuration
    only_one_stdin(**{"--song": args.song, "--skeleton": args.skeleton,
                      "--config": args.config if not calibrate else None})
    if getattr(args, "camera", None) and not args.source and not calibrate:
        return _record_video_only(args)
    take_name = _check_options(args, calibrate)
    annotations = parse_annotations(args.annotate) if args.annotate else None
    tempo_map = tempo_map_from_args(args)
    external_clock = _check_clock(args)
    # the arguments are checked before the clip is read and any port is opened
    source = parse_mocap_source(args.source)
    latency = _stream_latency(args, calibrate)
    rig = args.skeleton or source.reference or None  # a BVH broadcast's rig: its reference BVH
    skeleton, frame_time = _skeleton_and_frame_time(args, rig, source.clip)
    if not frame_time:
        raise RehearseError("no frame rate: give --fps")
    if source.kind == "bvh" and source.clip is None and not rig:
        raise RehearseError("bvh:// needs the avatar's reference BVH: --skeleton REF.bvh, ?reference=, or "
                            "config/mocap/bvh/axis_neuron.toml")
    log_path = _log_path(args, take_name, calibrate)
    setup = TakeSetup(log_path, take_name, tempo_map, args.count_in, args.measures, latency,
                      "source" if args.clock == "source" else "receive", source.stream, args.flush_ms / 1000,
                      args.annotate or "", args.ready)
    ended = _record(args, setup, source, skeleton, frame_time, external_clock)
    for w in ended.warnings:
        log.warning(w)
    if calibrate:
        ended.recorder.release()
        try:
            return _store_calibration(ended.take, args, ended.t0, ended.recorder)
        finally:
            shutil.rmtree(log_path.parent, ignore_errors=True)  # the take was only for measuring: no log left in /tmp
    return _file_take(args, ended, annotations)


def _check_options(args: argparse.Namespace, calibrate: bool) -> str:
    """The take's name, once every number and name the take needs is checked (one line for the first wrong)."""
    if not args.source or not (args.take or calibrate):
        raise RehearseError("give --source osc://HOST:PORT or sim://CLIP.bvh and --take NAME (or --recover)")
    if not calibrate and not args.library:
        raise RehearseError("give --library FOLDER: the step library the take goes into")
    if args.fps is not None and not args.fps > 0:
        raise RehearseError(f"--fps {args.fps}: expected a positive frame rate")
    if args.measures is not None and args.measures < 1:
        raise RehearseError(f"--measures {args.measures}: expected at least 1")
    if not 0.0 <= args.sim_drop < 1.0 or args.sim_latency < 0 or args.sim_jitter < 0:
        raise RehearseError("--sim-latency and --sim-jitter must be >= 0 and --sim-drop in [0, 1)")
    take_name = args.take or "calibration"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", take_name):  # it names a file in LIBRARY/recording
        raise RehearseError(f"--take {args.take!r}: use letters, digits, '.', '_' and '-' only")
    if not 1 <= args.max_connections <= MAX_CONNECTIONS_LIMIT:
        raise RehearseError(f"--max-connections {args.max_connections}: use 1 to {MAX_CONNECTIONS_LIMIT} (senders "
                            "connected at once; each holds a file descriptor)")
    low, high = IDLE_TIMEOUT_RANGE_S
    if not low <= args.idle_timeout <= high:  # NaN too
        raise RehearseError(f"--idle-timeout {args.idle_timeout:g}: use {low:g} to {high:g} seconds (a sender "
                            "silent that long loses its connection)")
    if not 1 <= args.flush_ms <= 100:
        raise RehearseError(f"--flush-ms {args.flush_ms:g}: use 1 to 100 (a crash may lose at most 100 ms)")
    return take_name


def _check_clock(args: argparse.Namespace) -> bool:
    """Whether ``--clock`` names an outside clock (MIDI clock, MTC, drum-machine notes), once it is checked."""
    clock = args.clock
    external = clock.split(":", 1)[0] in ("midi", "mtc", "notes")
    if clock not in ("receive", "source") and not external:
        raise RehearseError(f"--clock {clock!r}: expected receive, source, midi:PORT, mtc:PORT or notes:PORT")
    if external and args.count_in < 1:
        raise RehearseError(f"--clock {clock}: give --count-in 1 or more (the clock is trusted after its first two "
                            "beats, which the count-in covers)")
    if not external and not 0 <= args.ready <= 600:
        raise RehearseError(f"--ready {args.ready:g}: expected 0 to 600 seconds")
    return external


def _stream_latency(args: argparse.Namespace, calibrate: bool) -> float:
    """The stream's latency (s) taken off every frame: none while calibrating, else --latency or the config's."""
    if calibrate:
        return 0.0
    if args.latency is not None:
        return args.latency
    with readable(args.config, ".toml") if is_stdio(args.config) else _as_is(args.config) as config:
        return load_latency(config) or 0.0


def _log_path(args: argparse.Namespace, take_name: str, calibrate: bool) -> Path:
    """Where the take log goes: ``LIBRARY/recording/TAKE.take`` (a temporary folder while calibrating)."""
    if calibrate:
        log_dir = Path(tempfile.mkdtemp(prefix="rehearse-calibrate-"))
    else:
        log_dir = Path(args.library) / RECORDING_DIR
        log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{take_name}.take"
    if log_path.exists():
        raise RehearseError(f"{log_path} exists: a take named {take_name!r} was recorded already; pick another --take")
    return log_path


def _record(args: argparse.Namespace, setup: TakeSetup, source: MocapSource, skeleton: Skeleton, frame_time: float,
            external_clock: bool) -> TakeRun:
    """The take recorded (:func:`rehearse.record.session.record_take`), its count-in and beats shown as it goes."""
    measures = args.measures or setup.tempo_map.measure_count
    click = Click(args.click, setup.tempo_map, args.count_in, measures)
    # its port opens in wait_for_clock
    external = clock_source(args.clock, setup.tempo_map, args.count_in, measures) if external_clock else None
    rx = open_receiver(source, skeleton, frame_time, args.max_connections, args.idle_timeout)
    if external is not None:
        log.info(f"waiting for the clock on {args.clock} ...")
    tty = on_terminal()  # the live count-in line on a terminal (not with -q)
    try:
        return record_take(setup, rx, skeleton, frame_time, click, external=external, progress=_show_count(tty),
                           simulate=(lambda: simulator(source, rx, args.sim_latency, args.sim_jitter, args.sim_drop))
                           if source.clip is not None else None, camera=_take_camera(args, setup.log_path))
    except TakeLogWriteError as exc:  # a full disk mid-take: one line, saying how to get the take back
        if args.action == "calibrate" or not exc.kept:
            raise
        raise RehearseError(f"{exc}; free some space, then `rehearse record --recover --library "
                            f"{args.library}` imports its whole measures") from None
    finally:
        if tty:
            print(file=sys.stderr)


def _show_count(tty: bool) -> Callable[[Progress], None]:
    """The take's progress line: redrawn in place on a terminal, one line per beat in a log file."""
    last_shown = [""]

    def show(p: Progress) -> None:
        line = p.line()
        if tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        elif line.split("  ")[0] != last_shown[0]:  # in a log file: one line per beat, not per update
            log.info(line)
        last_shown[0] = line.split("  ")[0]

    return show


def _take_camera(args: argparse.Namespace, log_path: Path) -> Callable[[], CameraRecording] | None:
    """``--camera``: a function opening the take's camera recording (its latency logged), else None."""
    source = getattr(args, "camera", None)
    if not source:
        return None

    def film() -> CameraRecording:
        latency, latency_from = camera_latency_or(args.camera_latency)
        # before the count-in (a stream opens slowly), and read from now on so no backlog builds up
        camera = take_camera(source, log_path, None, latency_s=latency, fps=args.camera_fps,
                             camera=open_camera(source, args.camera_fps))
        log.info(f"camera {source}: latency {latency * 1000:.1f} ms ({latency_from})")
        return camera

    return film


def _file_take(args: argparse.Namespace, ended: TakeRun, annotations: list[Annotation] | None) -> int:
    """The take cut into the library with its video, and the lines that say what came in."""
    take, stats, camera_stats, log_path = ended.take, ended.stats, ended.camera_stats, ended.recorder.log_path
    footage = None
    if camera_stats is not None:
        (log.warning if camera_stats.error else log.info)(camera_summary(args.camera, camera_stats))
        footage = take_footage_folder(log_path)
    try:
        clips = import_into_library(take, args.library, annotations, footage)
    except RehearseError as exc:  # the frames are safe in the log: say where
        raise RehearseError(f"{exc}; the frames are kept in {log_path}") from None
    finally:
        ended.recorder.release()
    print(f"{take.name}: {take.received} frames received, {stats.dropped} dropped ({take.missing} filled in), "
          f"{stats.junk + stats.unknown_address + stats.bad_arguments} bad packets; first frame at "
          f"{take.take_start_s:.3f} s on the song's clock (latency {ended.recorder.latency_s * 1000:.1f} ms taken off)")
    print(f"{len(clips)} clip(s) into {args.library}: " + ", ".join(c.id for c in clips))
    if camera_stats is not None:
        print(f"camera: {camera_stats.frames} frames, {camera_stats.dropped} dropped by the camera, "
              f"{camera_stats.late} too late for the encoder; each clip's video is beside it (`library show`)")
    return 0


def _record_video_only(args: argparse.Namespace) -> int:
    """A take with a camera and no suit: video to the click, cut into measures, catalogued as video-only clips
    (annotated like others, never synthesized)."""
    if not args.take or not args.library:
        raise RehearseError("a video-only take (--camera without --source) needs --take NAME and --library FOLDER")
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", args.take):
        raise RehearseError(f"--take {args.take!r}: use letters, digits, '.', '_' and '-' only")
    if args.clock != "receive":
        raise RehearseError(f"--clock {args.clock}: a video-only take follows its own click (no --clock)")
    if args.measures is not None and args.measures < 1:
        raise RehearseError(f"--measures {args.measures}: expected at least 1")
    if args.annotate:
        parse_annotations(args.annotate)  # a bad annotation is refused before the camera opens
    tempo_map = tempo_map_from_args(args)
    measures = args.measures or tempo_map.measure_count
    latency, latency_from = camera_latency_or(args.camera_latency)
    log.info(f"camera {args.camera}: latency {latency * 1000:.1f} ms ({latency_from})")
    tty = on_terminal()

    def show(line: str) -> None:
        if tty:
            print("\r" + f"{line:<24}", end="", file=sys.stderr, flush=True)
        else:
            log.info(line)

    click = Click(args.click, tempo_map, args.count_in, measures)
    try:
        clips, stats = record_video_take(args.camera, Path(args.library), args.take, tempo_map,
                                         count_in=args.count_in, measures=measures, click=click, latency_s=latency,
                                         fps=args.camera_fps, annotate=args.annotate or "", ready_s=args.ready,
                                         show=show)
    finally:
        if tty:
            print(file=sys.stderr)
    (log.warning if stats.error else log.info)(camera_summary(args.camera, stats))
    print(f"{args.take}: video only, {stats.frames} frames ({stats.dropped} dropped by the camera, {stats.late} too "
          f"late for the encoder); not synthesizable")
    print(f"{len(clips)} video clip(s) into {args.library}: " + ", ".join(c.id for c in clips))
    return 0


def _as_is(path: str | None) -> contextlib.AbstractContextManager[str | None]:
    """A context that gives ``path`` back unchanged (the file, or None for the default configuration)."""
    return contextlib.nullcontext(path)


def _store_calibration(take: RecordedTake, args: argparse.Namespace, t0: float, rec: Recorder) -> int:
    """Measure the movement-vs-click offset of a calibration take and store it in the record configuration
    (``--config -``: the configuration goes to stdout and the report line to stderr)."""
    beats = beat_times(rec.tempo_map, rec.count_in, rec.measures, t0) - rec.t_zero
    beats = beats[beats >= rec.song_start_s]  # the beats of the measures, not the count-in (the dancer starts)
    sig = event_signal(take.motion, args.method)
    cal = measure_offset(sig, take.motion.frame_time, take.take_start_s, beats, args.method)
    to_stdout = is_stdio(args.config)
    with writable(args.config, ".toml") if to_stdout else _as_is(args.config) as target:
        saved = save_calibration(cal, target)  # `-`: into a temporary file that then goes to stdout
    path = STDOUT_NAME if to_stdout else saved
    print(f"latency {cal.latency_s * 1000:.1f} ms (median of {cal.beats} beats, spread {cal.spread_s * 1000:.1f} ms) "
          f"stored in {path}" + ("" if to_stdout else "; every take now takes it off"),
          file=sys.stderr if to_stdout else sys.stdout)
    return 0


VERBS = {
    "take": Verb("record a take to the click into the library (the default: `rehearse record ...`)", add_arguments, run),
    "calibrate": Verb("measure the mocap's latency while the dancer hops or claps on the beat; store it in --config",
                      add_calibrate_arguments, run),
}
