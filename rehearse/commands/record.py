"""Record a take to the click: mocap over OSC (or the simulated studio), on the song's measures, into the library.

  rehearse record --bpm 120 --meter 4/4 --measures 8 --source osc://0.0.0.0:9000 --skeleton rig.bvh \\
      --take waltz1 --library steps/
  rehearse record --bpm 96 --measures 4 --source "osc://0.0.0.0:12345?preset=kinectv2" --skeleton rig.bvh ...
  rehearse record --song song.mid --measures 4 --source sim://walk.bvh --sim-latency 0.03 --take t1 --library steps/

Sources: osc://HOST:PORT (UDP) or osc.tcp://HOST:PORT (OSC 1.1 SLIP framing, or
OSC 1.0 size prefixes as liblo sends) in the rehearse scheme (drivers/osc_mocap.py:
one timetagged bundle per frame, /rehearse/frame i and /rehearse/j sfffffff per
joint), or ?preset=NAME for another sender: kinectv2 (KinectV2-OSC), osceleton,
natnet (NatNetThree2OSC), or a PATH.toml like those in config/mocap/.  Positions-
only senders (Kinect, OSCeleton) get rotations fitted on the rig, so every take
is a BVH; ?scale=N overrides the preset's units.  sim://CLIP.bvh[?preset=NAME]
streams a BVH clip from this process (the simulated studio).

While recording it shows the count-in, the measure and beat, frames received
and dropped.  Frames go to LIBRARY/recording/TAKE.take as they come, written and
fsynced every --flush-ms (default 50 ms, never more than 100 ms): a crash or power
cut loses at most that much.  An interrupted take is recovered when the library
next opens it, or at once with `rehearse record --recover --library DIR`.  At the
end the take is put on the song's clock (minus --latency, the calibrated delay
from movement to frame), cut into whole measures and imported into the library.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import RehearseError
from .songopts import add_tempo_arguments, tempo_map_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_tempo_arguments(parser)
    parser.add_argument("--count-in", type=int, default=1, metavar="N", help="measures counted in before measure 1")
    parser.add_argument("--source", metavar="osc://HOST:PORT[?preset=NAME]|osc.tcp://HOST:PORT|sim://CLIP.bvh",
                        help="where the frames come from (presets: kinectv2, osceleton, natnet, rehearse, PATH.toml)")
    parser.add_argument("--skeleton", metavar="RIG.bvh",
                        help="the rig's BVH (joint names and channels; its frame time unless --fps); "
                             "default: the library's skeleton (for sim://, the clip's)")
    parser.add_argument("--fps", type=float, help="the mocap frame rate (default: the skeleton BVH's or library's)")
    parser.add_argument("--latency", type=float, default=0.0, metavar="S",
                        help="seconds from a movement to its frame arriving (calibrated; default 0)")
    parser.add_argument("--clock", choices=("receive", "source"), default="receive",
                        help="time frames by arrival (default) or by the sender's timetags")
    parser.add_argument("--sim-latency", type=float, default=0.0, metavar="S", help="sim:// network delay")
    parser.add_argument("--sim-jitter", type=float, default=0.0, metavar="S", help="sim:// extra random delay")
    parser.add_argument("--sim-drop", type=float, default=0.0, metavar="P", help="sim:// chance a frame is lost")
    parser.add_argument("--flush-ms", type=float, default=50.0, metavar="MS",
                        help="the take log is written and fsynced at least every MS milliseconds (default 50, at "
                             "most 100): a crash loses at most that much of the take")
    parser.add_argument("--take", metavar="NAME", help="the take's name in the library")
    parser.add_argument("--library", required=True, metavar="DIR", help="the step library (created if new)")
    parser.add_argument("--recover", action="store_true",
                        help="import every take left in LIBRARY/recording by an interrupted recording, then stop")


def recover(library: str) -> int:
    """Import the takes whose logs a crash left behind (every complete frame of each)."""
    from ..library import StepLibrary
    from ..library.steps import CATALOGUE
    from ..record.recorder import import_into_library, recover_take

    root = Path(library)
    logs = sorted((root / "recording").glob("*.take"))
    done: set[str] = set()
    if (root / CATALOGUE).is_file():
        with StepLibrary.open(root) as lib:
            done = {r[0] for r in lib.conn.execute("SELECT name FROM takes")}
    found = failed = 0
    for log in logs:
        try:
            take = recover_take(log)
        except RehearseError as exc:
            print(f"{log}: not recoverable: {exc}", file=sys.stderr)
            failed += 1
            continue
        if take.name in done:
            continue
        try:
            clips = import_into_library(take, root)
        except RehearseError as exc:  # one bad take must not keep the others out of the library
            print(f"{log}: not imported: {exc}", file=sys.stderr)
            failed += 1
            continue
        found += 1
        print(f"{take.name}: recovered {take.received} frames{' (cut off by a crash)' if take.recovered else ''}, "
              f"{len(clips)} clip(s): " + ", ".join(c.id for c in clips))
    if not found and not failed:
        print(f"nothing to recover in {root / 'recording'}")
    return 1 if failed else 0


def _skeleton_and_frame_time(args: argparse.Namespace, clip):
    """The rig the stream follows and its frame time in seconds."""
    from ..library import StepLibrary
    from ..library.steps import CATALOGUE
    from ..motion import read_bvh

    frame_time = 1.0 / args.fps if args.fps else None
    if clip is not None:
        return clip.skeleton, frame_time or clip.frame_time
    if args.skeleton:
        rig = read_bvh(args.skeleton, lenient=True)
        return rig.skeleton, frame_time or rig.frame_time
    root = Path(args.library)
    if (root / CATALOGUE).is_file():
        with StepLibrary.open(root) as lib:
            if lib.skeleton is not None:
                return lib.skeleton, frame_time or (1.0 / lib.fps if lib.fps else None)
    raise RehearseError("no skeleton: give --skeleton RIG.bvh (the library has none yet)")


def run(args: argparse.Namespace) -> int:
    if args.recover:
        return recover(args.library)
    if not args.source or not args.take:
        raise RehearseError("give --source osc://HOST:PORT or sim://CLIP.bvh and --take NAME (or --recover)")
    if args.fps is not None and not args.fps > 0:
        raise RehearseError(f"--fps {args.fps}: expected a positive frame rate")
    if args.measures is not None and args.measures < 1:
        raise RehearseError(f"--measures {args.measures}: expected at least 1")
    if not 0.0 <= args.sim_drop < 1.0 or args.sim_latency < 0 or args.sim_jitter < 0:
        raise RehearseError("--sim-latency and --sim-jitter must be >= 0 and --sim-drop in [0, 1)")
    import re

    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", args.take):  # it names a file in LIBRARY/recording
        raise RehearseError(f"--take {args.take!r}: use letters, digits, '.', '_' and '-' only")
    tempo_map = tempo_map_from_args(args)
    source = args.source
    clip = None
    from drivers.osc_mocap import PresetError, load_preset, parse_source_url

    transport, options = "udp", {}
    if source.startswith("sim://"):
        from ..motion import read_bvh

        path, _, query = source[len("sim://"):].partition("?")
        if not Path(path).is_file():
            raise RehearseError(f"--source {source}: no such BVH file {path}")
        clip = read_bvh(path)
        host, port = "127.0.0.1", 0
        try:
            transport, _h, _p, options = parse_source_url(f"osc://127.0.0.1:0?{query}")
        except ValueError as exc:
            raise RehearseError(str(exc)) from None
        transport = options.pop("transport", "udp")
        if transport not in ("udp", "tcp"):
            raise RehearseError(f"--source {source}: transport is udp or tcp")
    elif source.split("://", 1)[0] in ("osc", "osc.udp", "osc.tcp"):
        try:
            transport, host, port, options = parse_source_url(source)
        except ValueError as exc:
            raise RehearseError(str(exc)) from None
    else:
        raise RehearseError(f"--source {source}: expected osc://HOST:PORT or sim://CLIP.bvh")
    unknown = sorted(set(options) - {"preset", "scale"})
    if unknown:
        raise RehearseError(f"--source {source}: unknown option {unknown[0]!r} (known: preset, scale)")
    try:
        preset = load_preset(options.get("preset", "rehearse"))
    except PresetError as exc:
        raise RehearseError(f"--source {source}: {exc}") from None
    stream = preset.describe()
    if "scale" in options:
        try:
            stream["scale"] = float(options["scale"])
        except ValueError:
            raise RehearseError(f"--source {source}: scale={options['scale']}: expected a number") from None
    if not 1 <= args.flush_ms <= 100:
        raise RehearseError(f"--flush-ms {args.flush_ms:g}: use 1 to 100 (a crash may lose at most 100 ms)")
    skeleton, frame_time = _skeleton_and_frame_time(args, clip)
    if not frame_time:
        raise RehearseError("no frame rate: give --fps")

    from drivers.osc_mocap import MocapReceiver
    from drivers.sim_studio import SimSettings, SimStudio

    from ..record.recorder import Recorder, import_into_library

    log_dir = Path(args.library) / "recording"
    log_dir.mkdir(parents=True, exist_ok=True)
    log_path = log_dir / f"{args.take}.take"
    if log_path.exists():
        raise RehearseError(f"{log_path} exists: a take named {args.take!r} was recorded already; pick another --take")
    try:
        rx = MocapReceiver(skeleton.names, host, port, preset=preset, frame_time=frame_time, transport=transport)
    except OSError as exc:
        raise RehearseError(f"--source {source}: cannot listen on {host}:{port}: {exc.strerror}") from None
    tty = sys.stderr.isatty()
    last_shown = [""]

    def show(p) -> None:
        line = p.line()
        if tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
        elif line.split("  ")[0] != last_shown[0]:  # in a log file: one line per beat, not per update
            print(line, file=sys.stderr)
        last_shown[0] = line.split("  ")[0]

    sim = None
    with rx:
        rec = Recorder(rx, skeleton, frame_time, tempo_map, log_path=log_path, take=args.take,
                       count_in=args.count_in, measures=args.measures, latency_s=args.latency, clock=args.clock,
                       stream=stream, flush_interval=args.flush_ms / 1000)
        import time

        t0 = time.time() + 0.1
        if clip is not None:
            from ..record.studio import clip_stream

            names, pos, quats = clip_stream(clip, preset)
            if quats is None:
                import numpy as np

                quats = np.zeros(pos.shape[:2] + (4,))
            sim = SimStudio(names, pos, quats, clip.frame_time, "127.0.0.1", rx.port,
                            SimSettings(args.sim_latency, args.sim_jitter, args.sim_drop, preset=preset,
                                        transport=transport))
            sim.start(t0)
        try:
            take = rec.run(t0, progress=show)
        finally:
            if sim is not None:
                sim.stop()
            if tty:
                print(file=sys.stderr)
        stats = rx.stats
    for w in take.warnings:
        print(f"warning: {w}", file=sys.stderr)
    try:
        clips = import_into_library(take, args.library)
    except RehearseError as exc:  # the frames are safe in the log: say where
        raise RehearseError(f"{exc}; the frames are kept in {log_path}") from None
    print(f"{args.take}: {take.received} frames received, {stats.dropped} dropped ({take.missing} filled in), "
          f"{stats.junk + stats.unknown_address + stats.bad_arguments} bad packets; first frame at "
          f"{take.take_start_s:.3f} s on the song's clock")
    print(f"{len(clips)} clip(s) into {args.library}: " + ", ".join(c.id for c in clips))
    return 0
