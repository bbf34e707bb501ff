"""Run a show's cue list: the stage manager's screen, or headless for scripted runs.

  rehearse cues run SHOW.json --clock internal --out dmx=enttec:/dev/ttyUSB0 \\
      --out artnet=127.0.0.1:0 --out qlab=osc://127.0.0.1:53000 [--headless --log FILE]
  rehearse cues list SHOW.json [--json]  the cue list as a table
  rehearse cues check SHOW.json [--rig RIG.toml] [--out NAME=SPEC ...] [--json]
                                         everything a run would drop or misplace, one line per problem (exit 2)
  rehearse cues demo SHOW.json -o OUT/   the show's cues (or the demo list) headless on simulated devices

SHOW.json may be - (the show on stdin; `cues run` then needs --headless, the screen reads the terminal).

Clocks: internal (the song's tempo map on this computer's clock; the first GO
starts it unless --start now), midi:PORT (chase a MIDI clock; PORT jack/NAME or
alsa/NAME opens a virtual port), mtc:PORT (chase MIDI time code, --mtc-offset),
audio[:SONG.wav] (play the recording, default the show's song, and follow its playback
position), audio-silent[:SONG.wav] (the same clock on a null device, without sound).
Outputs (--out NAME=SPEC, repeatable): enttec:/dev/ttyUSB0, artnet:HOST[:UNIVERSE],
sacn:HOST[:UNIVERSE], osc://HOST:PORT (NAME qlab or eos), msc:[jack/]PORT,
spikes:/dev/ttyACM0, or sim.  Without --out everything is simulated.
sACN options after the universe: ?priority=0..200&name=SOURCE&iface=ADDR&discovery=on|off&port=N
(sacn:multicast:1?priority=150&name=Main); Art-Net: ?iface=ADDR, and artnet:subscribers:U?poll=BCAST
sends only to the nodes whose ArtPollReply asks for universe U.
osc://HOST:PORT?reply (or ?workspace=ID&passcode-file=F, ?reply-port=N, &timeout=S) makes a qlab
or eos output two-way: every GO confirmed with its round trip in the log, a silent peer DOWN.
`cues check` (and `show check`) read the cue list against what a run would have: the patch
(--rig, as for run), the outputs (--out, as for run; without --out the simulated set run uses),
the song's measures and meters, the show's groups, dancers and plan.  Each problem is one line
naming the cue, the JSON path of the field and the fix: fixtures or parameters not in the
patch, an action whose output is not configured (MSC with no MSC output, QLab OSC with no QLab
output), an at-trigger past its measure's beats ("measure 6 beat 8" in a 7/8 measure) or past
the song, floor marks for a group that does not exist (with near matches) or with no plan,
NaN and out-of-range numbers.  A list that passes loses nothing when it runs; a run prints
every action it drops on stderr as it happens (and `cues run` warns of the check's problems
when it starts).

Follow spots (--follow HEAD=DANCER, repeatable, with --track SOURCE): a moving head of the rig aims at
where the tracked dancer is.  SOURCE psn://[GROUP][:PORT][?interface=ADDR] listens for PosiStageNet
(default 236.10.10.10:56565; a tracker named as a dancer is that dancer, else tracker i is dancer i, as
`rehearse track --psn` sends them); camera:SOURCE (a device index, video or stream URL, with --calib)
tracks ArUco-marked dancers as `rehearse track` does.  Each position is smoothed (alpha-beta, a
constant-velocity model) and predicted over the tracker's latency (--track-latency, default 100 ms);
pan and tilt move at most 180 and 120 deg/s (QLC+ profiles carry no speeds); a dancer with no update
for --track-lost (default 500 ms) is lost and the head goes to their planned position at the song
time (the show's plan), until tracking finds them again.  Only pan and tilt are driven: intensity and
colour stay with the looks.  A cue hands a head to another dancer with
{"type": "follow", "head": "mh1", "dancer": "d5"} ("" lets the head go back to the looks).

Screen keys: space GO, b back, Esc blackout, s stop, g go to, +/- rate, q q quit.
Back (b, or /rehearse/back) moves the playhead to the previous cue without sending anything:
the cue that last fired goes back on standby, its look is taken back on the lights, QLab, Eos,
MSC and floor outputs receive nothing, and the clock does not fire it again; GO fires it.  The
log records it as a manual action ({"event": "back", "manual": true, ...}).
OSC control in (--control HOST:PORT): /rehearse/go, /stop, /back, /goto <cue>,
/blackout, from --allow hosts only, with the passcode (last argument) if one is set.  Every
message from an allowed host is answered with /rehearse/reply [command, "ok"|"error", detail];
an unknown cue, bad arguments or a failing command is answered and logged and the listener
keeps running.  Packets from other hosts get no answer and at most one log line per host per
second, with a count.

JSON contracts:
  list --json:  [{"number": str, "label": str, "trigger": {"type": "go"|"at"|"follow"|"hang", "measure": int,
                  "beat": float, "wait_s": float}, "describe": "GO"|"at 9.1"|"follow 2 s", "duration_s": float,
                  "actions": [{"type": "look"|"msc"|"osc"|"floor"|..., fields of the action}], "notes": str}]
                (in firing order; with --tracking each also has "tracking": {fixture: {parameter: {"value",
                "how": "move"|"block"|"track", "from": cue number}}}, raw channels under "channels")
  check --json: {"file": str, "ok": bool, "cues": int, "problems": [{"cue": str, "field": str (JSON path),
                 "problem": str, "fix": str}]}   (problems: also one line each on stderr, and exit 2;
                 a show that cannot be read at all: one line on stderr, no JSON, exit 2)
  demo --json:  {"fired": [cue numbers], "late_ms_max": float, "problems": [str], "devices": [str],
                 "files": {name: path}, "completed": bool}
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
from collections.abc import Iterator
from dataclasses import asdict, fields, is_dataclass
from pathlib import Path
from typing import Any

from ..cues import CueError
from ..cues.checks import Problem, check_show_cues
from ..cues.headless import DEMO_OUTPUTS, check_cues, run_demo_cues
from ..cues.looks import load_rig
from ..cues.outputs import parse_outputs
from ..cues.session import RunSettings, run_cue_list
from ..cues.tracking import describe, tracking_table
from ..show.document import CueListError, Show
from .streams import is_stdio, load_show_arg, only_one_stdin, only_one_stdout, read_text_arg, readable, writes

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="{run,list,check,demo}")
    run = sub.add_parser("run", help="play the cue list (screen, or --headless)", description="Play a show's cue list.")
    _add_run_arguments(run)
    _add_tracking_arguments(run)
    run.epilog = (f"The control passcode comes from --passcode, else --passcode-file, else the environment "
                  f"variable {PASSCODE_ENV}.\n\n" + __doc__[__doc__.index("Follow spots ("):__doc__.index("Screen keys")])
    contracts = __doc__[__doc__.index("JSON contracts"):]
    for name, help_ in (("list", "the cue list as a table"), ("check", "check the cue list against what a run would have")):
        p = sub.add_parser(name, help=help_, description=help_[0].upper() + help_[1:] + ".", epilog=contracts)
        p.add_argument("show", metavar="SHOW.json", help="the show (- for stdin)")
        p.add_argument("--json", action="store_true", help="print it as JSON (contracts below)")
        if name == "check":
            add_check_arguments(p)
        if name == "list":
            p.add_argument("--tracking", action="store_true",
                           help="also each cue's tracked values per fixture: move, block, or track (from cue N)")
    demo = sub.add_parser("demo", help="run the show's cues (or the demo list) headless on simulated devices",
                          epilog=contracts)
    demo.add_argument("show", metavar="SHOW.json", help="the show (- for stdin)")
    demo.add_argument("-o", "--out", required=True, metavar="FOLDER")
    demo.add_argument("--rate", type=float, default=4.0, help="speed (default 4× so the demo is short)")
    demo.add_argument("--json", action="store_true", help="print the result as JSON (contracts below)")


def _add_run_arguments(run: argparse.ArgumentParser) -> None:
    """`cues run`: the show, its clock, outputs, log and control."""
    run.add_argument("show", metavar="SHOW.json", help="the show (- for stdin, with --headless)")
    run.add_argument("--clock", default="internal", help="internal | midi:PORT | mtc:PORT | audio[:SONG] | audio-silent[:SONG] (default internal)")
    run.add_argument("--out", action="append", default=[], metavar="NAME=SPEC", help="an output device (repeatable)")
    run.add_argument("--headless", action="store_true", help="no screen: run to the end of the list, logging")
    writes(run.add_argument("--log", metavar="FILE", help="append every event and fired cue as JSON lines (- for stdout, "
                                                  "with --headless; the console lines then go to stderr)"))
    run.add_argument("--go-after", type=float, default=None, metavar="S",
                     help="headless: GO each GO cue S seconds after it comes on standby "
                          "(default: wait for --control; 1 s when there is no --control)")  # fmt: skip
    run.add_argument("--control", metavar="HOST:PORT", help="listen for OSC control (/rehearse/go ...)")
    run.add_argument("--allow", action="append", default=[], metavar="HOST", help="control allow-list (default 127.0.0.1)")
    run.add_argument("--passcode", default=None,
                     help="control passcode (last argument of every message); other users can read a command "
                          f"line, so prefer --passcode-file or ${PASSCODE_ENV}")
    run.add_argument("--passcode-file", metavar="FILE",
                     help="read the control passcode from the first line of FILE (- for stdin)")
    run.add_argument("--min-go-interval", type=float, default=0.3, metavar="S", help="refuse GOs closer than this")
    run.add_argument("--rate", type=float, default=1.0, help="rate override, 1.0 = 100 %%")
    run.add_argument("--from-measure", type=int, default=1, metavar="M", help="start the internal clock at measure M")
    run.add_argument("--start", choices=("go", "now"), default="go", help="internal clock starts on the first GO or now")
    run.add_argument("--mtc-offset", type=float, default=0.0, metavar="S", help="time code of the song's start (s)")
    run.add_argument("--rig", metavar="RIG.toml", help="fixtures and moving heads (see config/devices/demo-rig.toml; "
                                                       "- for stdin, its .qxf paths then relative to here)")
    run.add_argument("--dmx-rate", type=float, default=40.0, metavar="HZ", help="DMX refresh (≤ 44 Hz)")
    run.add_argument("--timeout", type=float, default=3600.0, metavar="S", help="headless: give up after S seconds")
    writes(run.add_argument("--trace", metavar="FILE", help="headless: write simulated DMX changes as JSON lines (- for stdout)"))


def _add_tracking_arguments(run: argparse.ArgumentParser) -> None:
    """`cues run`: follow spots on tracked dancers, and a camera filming the run."""
    run.add_argument("--follow", action="append", default=[], metavar="HEAD=DANCER",
                     help="a follow spot: the rig's moving head HEAD aims at tracked DANCER (repeatable; needs --rig)")
    run.add_argument("--track", metavar="SOURCE", help="where dancers are tracked: psn://[GROUP][:PORT] or camera:SOURCE")
    run.add_argument("--track-latency", type=float, default=100.0, metavar="MS",
                     help="the tracker's latency, predicted over (default 100 ms)")
    run.add_argument("--track-lost", type=float, default=500.0, metavar="MS",
                     help="a dancer with no update for MS is lost: the head goes to the plan (default 500 ms)")
    run.add_argument("--calib", metavar="calib.toml", help="--track camera:...: the floor calibration (- for stdin)")
    run.add_argument("--camera", metavar="SOURCE",
                     help="record this camera during the run (a device index, video file or stream URL; with --video)")
    run.add_argument("--video", metavar="FOLDER", help="--camera: the footage folder, every frame stamped with the "
                                                       "show's time from the clock that fires the cues")
    run.add_argument("--camera-latency", type=float, default=None, metavar="S",
                     help="--camera: seconds from the scene to its frame arriving, taken off every stamp "
                          "(default: the latency `rehearse track calibrate-latency` stored, else 0)")


PASSCODE_ENV = "REHEARSE_PASSCODE"


def add_check_arguments(parser: argparse.ArgumentParser) -> None:
    """--rig and --out for a check (`cues check`, `show check`): what the run would have."""
    parser.add_argument("--rig", metavar="RIG.toml", help="the fixture patch and moving heads the run uses "
                                                          "(default: the demo patch, as `cues run` without --rig; "
                                                          "- for stdin)")
    parser.add_argument("--out", action="append", default=[], metavar="NAME=SPEC",
                        help="an output the run has (repeatable, as for `cues run`; default: its simulated set)")


def check_problems(show: Show, args: argparse.Namespace, cue_json: object = None) -> list[Problem]:
    """The :class:`~rehearse.cues.checks.Problem` list of a show's cues with the check's --rig and --out
    (``cue_json``: the cue list as written, when the show could not read it)."""
    patch, heads = load_rig_arg(args.rig, show=getattr(args, "show", None))
    outputs = parse_outputs(args.out or list(DEMO_OUTPUTS))  # devices are made, never opened
    return check_show_cues(show, patch=patch, outputs=outputs, heads=heads, cue_json=cue_json)


def load_rig_arg(path: str | None, **other_inputs: object) -> tuple[dict | None, list | None]:
    """(patch, heads) of the --rig file, or of a rig on stdin for ``-`` (its .qxf paths relative to the current
    folder); (None, None) without one.  ``other_inputs`` name the command's other arguments that may read stdin."""
    if not path:
        return None, None
    only_one_stdin(rig=path, **other_inputs)
    if not is_stdio(path):
        return load_rig(path)
    with readable(path, suffix=".toml") as copy:
        return load_rig(copy, base=Path.cwd())


def report_problems(problems: list[Problem]) -> None:
    """One error line per problem on stderr."""
    for p in problems:
        log.error(p.line())


def resolve_passcode(args: argparse.Namespace) -> str:
    """The control passcode: --passcode, else the first line of --passcode-file, else $REHEARSE_PASSCODE."""
    if args.passcode is not None:
        return str(args.passcode)
    if args.passcode_file:
        only_one_stdin(show=args.show, passcode_file=args.passcode_file, rig=args.rig)
        text, _ = read_text_arg(args.passcode_file, "passcode")  # a file, or stdin for `-`; one line if unreadable
        code = text.splitlines()[0].strip() if text.strip() else ""
        if not code:
            raise CueError(f"--passcode-file {args.passcode_file}: the first line is empty")
        return code
    return os.environ.get(PASSCODE_ENV, "")


def run(args: argparse.Namespace) -> int:
    if args.action == "check":
        return _check(args)
    if args.action == "run":
        _refuse_run_options(args)
    show = load_show_arg(args.show)
    return ACTIONS[args.action](args, show)


def _refuse_run_options(args: argparse.Namespace) -> None:
    """`cues run` options that do not go together (CueError), before the show is read."""
    if is_stdio(args.show) and not args.headless:
        raise CueError("the stage manager's screen reads its keys from the terminal: a show on stdin (-) "
                       "runs with --headless")
    only_one_stdout(**{"--log": is_stdio(args.log), "--trace": is_stdio(args.trace)})
    if bool(args.camera) != bool(args.video):
        raise CueError("--camera SOURCE and --video FOLDER go together: the camera, and the folder for its footage")
    if not args.headless and (is_stdio(args.log) or is_stdio(args.trace)):
        raise CueError("--log - and --trace - write stdout, which the screen draws on: use them with --headless")


def _check(args: argparse.Namespace) -> int:
    """`cues check`: every problem a run would have, one line each (exit 2), or "N cues ok"."""
    name = "<stdin>" if is_stdio(args.show) else args.show
    try:
        show, as_written = load_show_arg(args.show), None
    except CueListError as exc:  # every problem of the cue list, not only the one the reader stopped at
        show, as_written = exc.show, exc.cue_json
    problems = check_problems(show, args, as_written)
    count = len(show.cues) if as_written is None else len(as_written) if isinstance(as_written, list) else 0
    if args.json:
        print(json.dumps({"file": name, "ok": not problems, "cues": count,
                          "problems": [p.to_json() for p in problems]}))
    report_problems(problems)
    if problems:
        return 2
    if not args.json:
        print(f"{name}: {count} cues ok")
    return 0


def _list(args: argparse.Namespace, show: Show) -> int:
    """`cues list`: the cue list in firing order, a table or JSON (with --tracking, what each cue tracks)."""
    cues = check_cues(show)
    table = tracking_table(cues) if args.tracking else None
    if args.json:
        rows = [cue_json(c) for c in cues]
        for row, t in zip(rows, table or []):
            row["tracking"] = t["fixtures"]
        print(json.dumps(rows))
        return 0
    for k, c in enumerate(cues):
        acts = ", ".join(_kind(a) for a in c.actions) or "-"
        print(f"{c.number:>8}  {c.label[:36]:<36}  {c.describe_trigger():<14} {acts}")
        for line in describe(table[k]["fixtures"]) if table else ():
            print(f"{'':>10}{line}")
    return 0


def _demo(args: argparse.Namespace, show: Show) -> int:
    """`cues demo`: the show's cues (or the demo list) headless on simulated devices; 1 when it did not finish."""
    r = run_demo_cues(show, args.out, rate=args.rate)
    if args.json:
        print(json.dumps(asdict(r)))
        return 0 if r.completed else 1
    print(f"fired {len(r.fired)} cues ({' '.join(r.fired)}), worst clock lateness {r.late_ms_max:.2f} ms")
    for p in r.problems:
        print(f"  problem: {p}")
    print("files: " + ", ".join(r.files.values()))
    return 0 if r.completed else 1


def _run(args: argparse.Namespace, show: Show) -> int:
    """`cues run`: the inputs read (rig, passcode, calibration; any may be stdin), then the run itself."""
    patch, heads = load_rig_arg(args.rig, show=args.show, passcode_file=args.passcode_file)
    passcode = resolve_passcode(args) if args.control else ""
    with _calibration(args) as calib:
        return run_cue_list(show, _run_settings(args, patch=patch, heads=heads, passcode=passcode, calib=calib))


ACTIONS = {"list": _list, "demo": _demo, "run": _run}


@contextlib.contextmanager
def _calibration(args: argparse.Namespace) -> Iterator[str | None]:
    """The --calib file of a camera-tracked run (for ``-``, a copy of stdin, kept while the camera tracks)."""
    if not (args.track and args.calib):
        yield None
        return
    only_one_stdin(show=args.show, rig=args.rig, passcode_file=args.passcode_file, calib=args.calib)
    with readable(args.calib, suffix=".toml") as copy:
        yield copy


def _run_settings(args: argparse.Namespace, *, patch: dict | None, heads: list | None, passcode: str,
                  calib: str | None) -> RunSettings:
    """`cues run`'s options as :class:`RunSettings`, with the inputs already read (rig, passcode, calibration)."""
    return RunSettings(
        clock=args.clock, outputs=tuple(args.out), headless=args.headless, log=args.log, trace=args.trace,
        go_after_s=args.go_after, control=args.control, allow=tuple(args.allow or ["127.0.0.1"]),
        min_go_interval_s=args.min_go_interval, rate=args.rate, from_measure=args.from_measure,
        start_now=args.start == "now", mtc_offset_s=args.mtc_offset, dmx_rate_hz=args.dmx_rate,
        timeout_s=args.timeout,
        # the show's song path is relative to the show file (an absolute one stays as it is)
        song_folder=Path.cwd() if is_stdio(args.show) else Path(args.show).parent,
        follow=tuple(args.follow), track=args.track, track_latency_ms=args.track_latency,
        track_lost_ms=args.track_lost, camera=args.camera, video=args.video, camera_latency_s=args.camera_latency,
        patch=patch, heads=heads, passcode=passcode, calib=calib)


def _kind(action: object) -> str:
    """An action's kind as the cue list names it: LookAction -> "look"."""
    return type(action).__name__.replace("Action", "").lower()


def cue_json(cue: Any) -> dict:
    """One cue of `cues list --json` (the contract above)."""
    return {"number": cue.number, "label": cue.label, "trigger": _fields(cue.trigger),
            "describe": cue.describe_trigger(), "duration_s": cue.duration_s,
            "actions": [{"type": _kind(a), **_fields(a)} for a in cue.actions], "notes": cue.notes}


def _fields(obj: object) -> Any:
    """A cue part's fields as plain data, without the JSON it was read from (``source``)."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _fields(getattr(obj, f.name)) for f in fields(obj) if f.name != "source"}
    if isinstance(obj, dict):
        return {k: _fields(x) for k, x in obj.items()}
    return [_fields(x) for x in obj] if isinstance(obj, list | tuple) else obj
