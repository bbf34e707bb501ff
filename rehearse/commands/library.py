"""The step library: whole-measure BVH clips with a catalogue of their steps and variations.

  rehearse library init DIR [--fps N] [--scale S]
  rehearse library import DIR TAKE.bvh (--song SONG.mid --offset S | --bpm N --meter A/B --offset S |
                                        --detect-beat [--bpm N] [--meter A/B] [--offset S])
                                       [--annotate "1-2=step:pas de bourree,foot:L,start:plie,end:sous-sus; 3-4=..."]
  rehearse library list DIR [--step NAME] [--json]
  rehearse library show DIR CLIP [--json]
  rehearse library annotate DIR CLIP --step NAME [--style S] [--foot L|R] [--start-pose P] [--end-pose P]
  rehearse library remove DIR CLIP
  rehearse library rebuild DIR          recompute the derived locomotion cache from the clip files
  rehearse library repair DIR [--json]  rebuild a damaged catalogue from the clip files (and their sidecars)

--offset S is where the take's first frame lies on the song's clock, in seconds
(with --bpm the clock's first downbeat is at 0 s, so a take whose first downbeat
comes 0.8 s in is --offset -0.8).  --detect-beat estimates tempo and phase from
the motion (printing its confidence); --bpm or --offset given with it fix that part.
--joint-map renames a take's joints to the library's (same rig, other names).
Annotated spans use the song's measure numbers, from 1; without --annotate every
whole measure becomes a one-measure clip.  One library holds one skeleton: a take
with another is refused, naming the joints that differ.  On import, frames a body
cannot make (root or joint speeds beyond human limits) are trimmed at the take's
ends or interpolated when short, or the take is refused; Euler flips are unwrapped.
What was done is printed and kept with the take (`library show`).  TAKE.bvh may be - (a
BVH on stdin, with --name).  `list` and `show` only read: a take an interrupted recording
left behind is named, not imported (`rehearse record --recover --library FOLDER` does that).
One library, one length unit: a take in another (centimetres into a metre library, or the
reverse) is converted on import, and the import says so; its unit is guessed from its
standing height (a 1.0-2.2 m figure) or given with --scale S (metres per file unit); a
take whose height is no figure in any unit (nor a short one, 0.3-3 m, in the library's) is
refused until --scale says its unit.
Catalogue paths must be clips/<name>: an entry naming a file elsewhere is never read,
written or deleted.  Errors of the catalogue (read-only folder, full disk, locked or
damaged catalogue) are one line naming the folder; a damaged one: `library repair DIR`.

JSON contracts:
  list --json, import --json: [clip, ...]
  show --json: clip plus "source": {"file", "sha256", "start_s", "clock", "cleaning"}, "footage" (or null)
  repair --json: {"folder", "problem" (null: the catalogue was sound), "kept_as", "clips", "from_sidecars",
         "from_bvh_only", "skipped", "dropped", "unknown_files", "video_clips"}
  clip: {"id", "take", "first_measure", "last_measure", "measures", "frame_start", "frame_stop",
         "frame_time" (s), "fps", "frames", "file" (relative to DIR), "meter", "step", "style", "foot",
         "start_pose", "end_pose", "boundaries" (frame of each measure start), "locomotion": [{"measure",
         "forward_m", "left_m", "turn_deg"}]}  (annotation fields null when not set)
"""

from __future__ import annotations

import argparse
import json
import logging
import sqlite3
from pathlib import Path

from ..errors import RehearseError
from ..library import Clip, StepLibrary, parse_annotations
from ..library.folder import sqlite_message
from ..library.footage import VideoClip
from ..library.importing import ClickTiming, take_clock
from ..library.repair import repair_library
from ..motion.bvh import parse_bvh, read_bvh
from ..motion.skeleton import Motion
from ..music.song import load_song_map
from ..music.timeline import TempoMap, parse_meter
from ..progress import progress
from ..record.recovery import pending_logs, pending_video_takes, recover_pending
from .streams import STDIN_NAME, is_stdio, only_one_stdin, read_stdin, read_text_arg

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True,
                                metavar="init|import|list|show|annotate|remove|rebuild|repair")
    p = sub.add_parser("init", help="make a new, empty library folder")
    p.add_argument("dir", metavar="FOLDER", help="the step library (a folder)")
    p.add_argument("--fps", type=float, help="the library's frame rate (default: the first take's)")
    p.add_argument("--scale", type=float, metavar="S", help="metres per file unit (default: guessed from body height)")

    _add_import_arguments(sub.add_parser("import", help="cut a take into whole-measure clips and catalogue them"))

    p = sub.add_parser("list", help="the clips in a library")
    p.add_argument("dir", metavar="FOLDER", help="the step library (a folder)")
    p.add_argument("--step", help="only clips of this step")
    p.add_argument("--json", action="store_true", help="a JSON list of clips")

    p = sub.add_parser("show", help="one clip: annotation, source, locomotion per measure")
    p.add_argument("dir", metavar="FOLDER", help="the step library (a folder)")
    p.add_argument("clip", metavar="CLIP")
    p.add_argument("--json", action="store_true", help="the clip as JSON")

    p = sub.add_parser("annotate", help="set a clip's step and variations")
    p.add_argument("dir", metavar="FOLDER", help="the step library (a folder)")
    p.add_argument("clip", metavar="CLIP")
    p.add_argument("--step", required=True, help="the step's name")
    p.add_argument("--style", help="style variation")
    p.add_argument("--foot", help="lead foot, L or R")
    p.add_argument("--start-pose", help="pose the step starts from")
    p.add_argument("--end-pose", help="pose the step ends in")
    _add_maintenance_parsers(sub)


def _add_import_arguments(p: argparse.ArgumentParser) -> None:
    """`library import`: the take, its timing, annotations and units."""
    p.add_argument("dir", metavar="FOLDER", help="the step library (a folder)")
    p.add_argument("take", metavar="TAKE.bvh", help="the take (- for a BVH on stdin, with --name)")
    p.add_argument("--song", metavar="SONG", help="the song the take was danced to (MIDI or tempo file; not -: every "
                   "clip keeps the song's path)")
    p.add_argument("--bpm", type=float, help="tempo in quarter notes per minute (no song file)")
    p.add_argument("--meter", metavar="A/B", help="meter, e.g. 4/4 (with --bpm or --detect-beat; default 4/4)")
    p.add_argument("--offset", type=float, metavar="S", help="the take's first frame on the song's clock, seconds")
    p.add_argument("--detect-beat", action="store_true", help="estimate tempo and phase from the motion")
    p.add_argument("--annotate", metavar="SPANS", help='e.g. "1-2=step:pas de bourree,foot:L; 3-4=step:..."')
    p.add_argument("--name", help="the take's name in the library (default: the file name)")
    p.add_argument("--joint-map", metavar="MAP",
                   help="rename the take's joints to the library's: 'take=lib,take2=lib2' or a JSON file {take: lib} "
                        "(- for the JSON on stdin)")
    p.add_argument("--lenient", action="store_true", help="keep complete frames when Frames: disagrees")
    p.add_argument("--scale", type=float, metavar="S",
                   help="the take's metres per file unit (default: guessed from its standing height); a take in "
                        "another unit than the library's is converted (e.g. 0.01: a take in centimetres)")
    p.add_argument("--json", action="store_true", help="print the new clips as JSON")


def _add_maintenance_parsers(sub: argparse._SubParsersAction) -> None:
    """`library remove`, `rebuild` and `repair`."""
    p = sub.add_parser("remove", help="remove a clip (its file too)")
    p.add_argument("dir", metavar="FOLDER", help="the step library (a folder)")
    p.add_argument("clip", metavar="CLIP")

    p = sub.add_parser("rebuild", help="recompute derived caches (locomotion) from the clip files")
    p.add_argument("dir", metavar="FOLDER", help="the step library (a folder)")

    p = sub.add_parser("repair", help="rebuild a damaged catalogue from the clip files",
                       description=REPAIR_HELP,
                       epilog='JSON contract (--json): {"folder", "problem" (null: the catalogue was sound),\n'
                              '  "kept_as", "clips", "from_sidecars", "from_bvh_only", "skipped", "dropped", '
                              '"unknown_files"}')
    p.add_argument("dir", metavar="FOLDER", help="the step library (a folder)")
    p.add_argument("--json", action="store_true", help="the repair report as JSON")


REPAIR_HELP = """Rebuild a damaged catalogue from the clip files.

When: every library command says the catalogue "is empty (0 bytes)", "is not an
SQLite database" or "has none of the library's tables" (a full disk during a
write, a copy cut short).  The clips are safe: each clips/<clip>.bvh has a
clips/<clip>.json beside it with its annotation, its take's provenance and the
library's units, and repair makes a new catalogue of them all.  The damaged file
is kept as catalogue.sqlite.damaged-<UTC time>.  A clip without a .json (a library
made before they existed) comes back from its BVH and its name: its annotation
is lost and its measures are spread evenly; the report counts those.

On a sound catalogue, repair only drops entries whose clip file is gone or lies
outside clips/ (such a file is never touched) and names clip files the catalogue
does not list (an import killed before it finished leaves them).

  rehearse library repair steps/            then: rehearse library list steps/"""


class LibraryCommandError(RehearseError, ValueError):
    """Options of `rehearse library` that do not fit together."""



def _clock(args: argparse.Namespace, motion: Motion) -> tuple[TempoMap, float, dict]:
    """TempoMap, take start on its clock, and a record of how the timing was given."""
    given = [bool(args.song), args.bpm is not None and not args.detect_beat, args.detect_beat]
    if sum(given) != 1:
        raise LibraryCommandError("give exactly one of --song SONG --offset S, --bpm N --meter A/B --offset S, "
                                  "or --detect-beat")
    meter = parse_meter(args.meter) if args.meter else None
    if is_stdio(args.song):
        raise LibraryCommandError("--song -: every clip keeps the song's path in its provenance; give the song's file")
    if args.song:
        if args.offset is None:
            raise LibraryCommandError("--song needs --offset S: where the take starts on the song's clock")
        tm = load_song_map(args.song, meter, ())
        return tm, args.offset, {"song": args.song, "offset_s": args.offset}
    if not args.detect_beat and args.offset is None:
        raise LibraryCommandError("--bpm needs --offset S: where the take starts on the click's clock")
    return take_clock(motion, ClickTiming(meter=meter or (4, 4), bpm=args.bpm, offset_s=args.offset,
                                          detect_beat=args.detect_beat))


def _joint_map(text: str | None) -> dict[str, str] | None:
    """``--joint-map``: 'a=b,c=d' or the path of a JSON object."""
    if not text:
        return None
    if is_stdio(text) or Path(text).is_file():
        try:
            data = json.loads(read_text_arg(text, "JSON")[0])  # `-`: the JSON object on stdin
        except (OSError, ValueError) as exc:
            raise LibraryCommandError(f"--joint-map {text}: not a JSON object of names ({exc})") from None
        if not isinstance(data, dict) or not all(isinstance(v, str) for v in data.values()):
            raise LibraryCommandError(f"--joint-map {text}: expected a JSON object {{take joint: library joint}}")
        return data
    pairs = [p.split("=", 1) for p in text.split(",") if p.strip()]
    if not pairs or any(len(p) != 2 or not p[0].strip() or not p[1].strip() for p in pairs):
        raise LibraryCommandError(f"--joint-map takes 'take=library,...' or a JSON file, got {text!r}")
    return {a.strip(): b.strip() for a, b in pairs}


def _say_pending(lib: StepLibrary) -> None:
    """A warning naming the take logs an interrupted recording left in the library (not imported here)."""
    known = {r[0] for r in lib.conn.execute("SELECT name FROM takes")}
    left = pending_logs(lib.root, known) + pending_video_takes(lib.root, known)
    if left:
        names = ", ".join(p.name.removesuffix(".video.json").removesuffix(".take") for p in left)
        log.warning(f"{len(left)} interrupted take(s) waiting in {left[0].parent} ({names}); "
                    f"`rehearse record --recover --library {lib.root}` imports them")


def _clip_line(c: Clip | VideoClip) -> str:
    """One clip on a line: id, measures, frames, annotation, locomotion per measure."""
    loco = " ".join(f"{m.forward_m:+.2f}/{m.left_m:+.2f}m {m.turn_deg:+.0f}°" for m in c.locomotion)
    ann = ", ".join(f"{k}={v}" for k, v in (("step", c.step), ("style", c.style), ("foot", c.foot),
                                             ("start", c.start_pose), ("end", c.end_pose)) if v)
    span = f"{c.first_measure}" + (f"-{c.last_measure}" if c.last_measure != c.first_measure else "")
    return f"{c.id}  measures {span}  {c.frames} frames  {ann or '(not annotated)'}  [{loco}]"


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except sqlite3.Error as exc:  # the catalogue read outside the library's own guards (pending takes, recovery)
        raise LibraryCommandError(sqlite_message(Path(args.dir), exc)) from None


def _run(args: argparse.Namespace) -> int:
    """The action on the library: init and repair on the folder, the others on the opened catalogue."""
    if args.action == "init":
        StepLibrary.create(args.dir, fps=args.fps, scale=args.scale).close()
        print(f"made an empty step library in {args.dir}")
        return 0
    if args.action == "repair":
        report = repair_library(args.dir)
        print(json.dumps(report.to_json()) if args.json else "\n".join(report.lines()))
        return 0
    reading = args.action in ("list", "show")
    if args.action == "import":
        only_one_stdin(TAKE=args.take, **{"--joint-map": args.joint_map})
        if is_stdio(args.take) and not args.name:
            raise LibraryCommandError("a take read from stdin needs a name in the library: --name NAME")
    # a read command never writes: takes an interrupted recording left are named, not imported
    with StepLibrary.open(args.dir, recover=None if reading else recover_pending, read_only=reading) as lib:
        if reading:
            _say_pending(lib)
        return ACTIONS[args.action](args, lib)


def _import(args: argparse.Namespace, lib: StepLibrary) -> int:
    """`library import`: read the take, place it on its clock, cut it into clips; the clips printed."""
    with progress("library import", total=3, unit="step") as bar:
        bar.update(0, note="reading the take")
        if is_stdio(args.take):
            motion = parse_bvh(read_stdin(), STDIN_NAME, lenient=args.lenient)
        else:
            motion = read_bvh(args.take, lenient=args.lenient)
        for w in motion.warnings:
            log.warning(w)
        bar.update(1, note="finding the beat" if args.detect_beat else "placing it on the clock")
        tm, start, clock = _clock(args, motion)
        annotations = parse_annotations(args.annotate) if args.annotate else None
        bar.update(2, note="cleaning, cutting into measures, writing clips")
        clips = lib.import_take(motion, tm, start, annotations, name=args.name or Path(args.take).stem,
                                clock=clock, joint_map=_joint_map(args.joint_map), scale=args.scale)
        bar.update(3)
    if clips:  # glitch repair on import (rehearse.motion.glitches): say what it did
        log.info(f"cleaning {args.take}: {lib.take(clips[0].take)['cleaning']}")
    if args.json:
        print(json.dumps([c.to_json() for c in clips]))
    else:
        print(f"imported {len(clips)} clip(s) from {args.take}:")
        for c in clips:
            print("  " + _clip_line(c))
    return 0


def _list(args: argparse.Namespace, lib: StepLibrary) -> int:
    """`library list`: the clips (of one step), then the clips of video-only takes."""
    clips = lib.clips(args.step)
    videos = lib.video_clips(args.step)  # of video-only takes: annotated, never synthesized
    if args.json:
        print(json.dumps([c.to_json() for c in clips] + [v.to_json() for v in videos]))
        return 0
    for c in clips:
        print(_clip_line(c))
    for v in videos:
        print(f"{_clip_line(v)}  video only, not synthesizable")
    if not clips and not videos:
        print("(no clips)")
    return 0


def _show(args: argparse.Namespace, lib: StepLibrary) -> int:
    """`library show`: one clip with its source take, footage and locomotion per measure."""
    v = lib.video_clip(args.clip)
    if v is not None:  # a clip of a video-only take
        return _show_video_clip(args, lib, v)
    c = lib.clip(args.clip)
    take = lib.take(c.take)
    d = c.to_json()
    d["source"] = {"file": take["source"], "sha256": take["sha256"], "start_s": take["start_s"],
                   "clock": take["clock"], "cleaning": take["cleaning"]}
    video = lib.footage(c.id)
    d["footage"] = None if video is None else video.to_json()
    if args.json:
        print(json.dumps(d))
        return 0
    print(_clip_line(c))
    print(f"  from {take['source']} frames {c.frame_start}-{c.frame_stop} at {1 / c.frame_time:.6g} fps")
    if take["cleaning"]:
        print(f"  cleaning on import: {take['cleaning']}")
    if video is not None:
        print(f"  video: {video.folder} ({video.frames} frames, {video.seconds:.2f} s, on the clip's clock)")
    for m in c.locomotion:
        print(f"  measure {c.first_measure + m.measure}: forward {m.forward_m:+.3f} m, "
              f"left {m.left_m:+.3f} m, turn {m.turn_deg:+.1f}°")
    return 0


def _show_video_clip(args: argparse.Namespace, lib: StepLibrary, v: VideoClip) -> int:
    """`library show` of a clip of a video-only take: its footage and source."""
    take = lib.take(v.take)
    d = v.to_json()
    d["source"] = {"file": take["source"], "start_s": take["start_s"], "clock": take["clock"]}
    if args.json:
        print(json.dumps(d))
        return 0
    print(f"{_clip_line(v)}  video only, not synthesizable")
    print(f"  video: {v.folder} ({v.frames} frames, {v.seconds:.2f} s, on the clip's clock), from {take['source']}")
    return 0


def _annotate(args: argparse.Namespace, lib: StepLibrary) -> int:
    c = lib.annotate(args.clip, step=args.step, style=args.style, foot=args.foot,
                     start_pose=args.start_pose, end_pose=args.end_pose)
    print(_clip_line(c))
    return 0


def _remove(args: argparse.Namespace, lib: StepLibrary) -> int:
    lib.remove(args.clip)
    print(f"removed {args.clip}")
    return 0


def _rebuild(args: argparse.Namespace, lib: StepLibrary) -> int:
    n = lib.rebuild()
    print(f"rebuilt locomotion for {n} clip(s)")
    return 0


ACTIONS = {"import": _import, "list": _list, "show": _show, "annotate": _annotate, "remove": _remove,
           "rebuild": _rebuild}
