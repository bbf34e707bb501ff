"""`rehearse show retime` and `rehearse show refit`: move a show onto a new song version or another venue.

Added to `rehearse show` by :func:`add_parsers`; :func:`run` runs them.  The work is done by
:mod:`rehearse.stage.retime` and :mod:`rehearse.stage.refit`; here are the arguments, the files and
the report.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path

from ..errors import RehearseError
from ..music.edits import EditMap, apply_edits_mapped
from ..music.song import load_song_map
from ..music.timeline import TempoMap
from ..progress import progress
from ..show.document import Show, dumps_show, save_show, validate
from ..show.versions import MeasureMap, diff_shows
from ..stage.refit import refit
from ..stage.retime import retime, retime_to_song
from ..stage.venue import load_venue, venue_from_size, venue_from_text
from .plan import limits_from_config
from .streams import is_stdio, load_show_arg, only_one_stdin, read_text_arg, write_bytes, writes

log = logging.getLogger(__name__)

ACTIONS = ("retime", "refit")

RETIME_HELP = """\
Move a show onto another version of its song.  Steps, motion segments (and so the formations they
reach), cues (an "at" trigger's measure and beat, a floor action's measure) and the song's markers
follow an edit map from the old measures to the new:

  --song NEW.mid              the map is found by aligning the two songs' measures (meter, tempo and
                              markers of each; added or cut measures go at the end of their section)
  --edit TEXT / --edits FILE  the map comes from the edits themselves, exactly (the forms of
                              `rehearse timeline --help`); with --song too, the new song must be what
                              the edits make of the show's song

The output says which way the map was made.  What cannot simply move is reported, never silently
changed: a step or segment that loses measures to a cut is shortened and named with the measures it
lost (dropped and named when all are cut), one with measures added inside it is stretched and named,
a cue on a cut measure fires on the downbeat of the next measure kept.  The plan is re-derived and
the feasibility warnings it did not have before are listed, then what changed per dancer (`show diff`).

examples:
  rehearse show retime show.json --song song-v2.mid -o show-v2.json
  rehearse show retime show.json --edit "add 2 measures to section 'chorus'" -o show-v2.json
  rehearse show retime show.json --edits changes.txt -o show-v2.json --json > report.json
  rehearse timeline edit song.mid --edit "remove 2 measures from section 'intro'" -o song-v2.mid \\
      --show show.json --show-out show-v2.json          (the song and the show in one go)

JSON contract (--json: one object on stdout, so not with -o -, which puts the show there):
  {"how": "edits" | "aligned", "map": {"how", "old_measures", "new_measures", "measures": [new measure
   or null per old measure], "scale": [...], "cut": [...], "inserted": [...]}, "notes": [str],
   "changes": [{"kind": "step"|"segment"|"cue"|"marker", "name", "old": [a, b], "new": [a, b] | null,
   "status": "moved"|"shortened"|"stretched"|"dropped"|"moved off a cut"|"differs", "detail"}],
   "new_warnings": [warning], "planned": bool, "output": str}
"""

REFIT_HELP = """\
Re-fit a show to another venue: a stage of another size, other wings, obstacles (a pit edge, a set
piece).  Formations keep their shape: each is scaled by one factor, the tighter of the two stage
ratios, but never so far that two marks come closer than the show's own minimum separation at a
measure end (spacing first, proportions second), and placed where the stage map puts it, moved the
least it takes to stay on the stage and clear of every obstacle.  Every dancer keeps their mark in
each formation; a named entrance becomes the nearest wing of the new venue; sketched paths,
attraction points and pins follow the stage map; then the plan is re-derived.

The report lists what could not be kept: a formation that no longer fits at the spacing, a measure
end under the show's minimum separation, each speed (or other) warning the original did not have, a
path through an obstacle; and per dancer, against the original: top speed, distance travelled, how far
their marks are from the original's scaled onto the new stage, warnings, wings.  The exit status is 0
when everything was kept, 1 when something was not (the show is written either way), 2 on an error.

examples:
  rehearse show refit show.json --stage 10x6 -o show-small.json
  rehearse show refit show.json --stage 9.6x6.4 --wings 2 --wing-width 1.2 -o show-small.json
  rehearse show refit show.json --venue townhall.toml -o show-townhall.json --json

Venue file (TOML, metres; origin centre stage on the front edge, x to stage left, y upstage):
  name = "Town hall"
  [stage]
  width = 10.0
  depth = 6.0
  wings_per_side = 2          # evenly spaced wings, when no [[wing]] is given
  wing_width = 1.2
  [[wing]]                    # or each entrance by its centre and size
  name = "SL1"
  x = 5.6
  y = 1.5
  width = 1.2
  depth = 1.0
  [[obstacle]]                # kind "rect" (x, y, width, depth) or "circle" (x, y, radius)
  name = "pit edge"
  x = 0.0
  y = 0.2
  width = 10.0
  depth = 0.4

JSON contract (--json: one object on stdout, so not with -o -):
  {"stage": {"width", "depth", "wings": [name], "obstacles": [name]}, "old_stage": [width, depth],
   "min_separation": metres, "kept": bool, "formations": [{"name", "scale", "moved", "spacing", "was",
   "fits", "note"}], "wings": [{"segment", "old", "new"}], "too_close": [{"measure", "dancers": [a, b],
   "distance"}], "new_warnings": [warning], "blocked": [str], "dancers": [{"dancer", "top_speed":
   [before, after], "travelled": [before, after], "off_map", "warnings": [before, after], "entrances":
   [[wing], [wing]]}], "unplanned": str | null (why the re-fitted show could not be planned), "output": str}
"""


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Add `retime` and `refit` to `rehearse show`'s sub-commands."""
    fmt = argparse.RawDescriptionHelpFormatter
    rt = sub.add_parser("retime", help="move a show onto a new version of its song (steps, segments, cues follow)",
                        description=_before_contract(RETIME_HELP), epilog=_contract(RETIME_HELP), formatter_class=fmt)
    rt.add_argument("show", metavar="SHOW.json", help="the show (- for stdin)")
    rt.add_argument("--song", metavar="NEW.mid", help="the new version of the song (MIDI or tempo file; not -: the "
                                                      "show names its song by path, to open it again)")
    rt.add_argument("--edit", action="append", default=[], metavar="TEXT",
                    help="one change to the show's song, in measures (repeatable)")
    rt.add_argument("--edits", metavar="FILE", help="a file of changes, one per line (# starts a comment; - for "
                                                    "stdin)")
    _output_arguments(rt)
    rf = sub.add_parser("refit", help="re-fit a show to another stage or venue (spacing first, then proportions)",
                        description=_before_contract(REFIT_HELP), epilog=_contract(REFIT_HELP), formatter_class=fmt)
    rf.add_argument("show", metavar="SHOW.json", help="the show (- for stdin)")
    where = rf.add_mutually_exclusive_group(required=True)
    where.add_argument("--stage", metavar="WxD", help="the new stage's width x depth in metres, e.g. 10x6")
    where.add_argument("--venue", metavar="VENUE.toml", help="a venue file: size, wings, obstacles (below; - for "
                                                             "stdin)")
    rf.add_argument("--wings", type=int, default=3, metavar="N",
                    help="with --stage: N evenly spaced wings off each side (default 3)")
    rf.add_argument("--wing-width", type=float, default=1.5, metavar="M",
                    help="with --stage: how far each wing reaches offstage, metres (default 1.5)")
    _output_arguments(rf)
    if isinstance(sub.metavar, str) and sub.metavar.endswith("}"):
        sub.metavar = sub.metavar[:-1] + "," + ",".join(ACTIONS) + "}"


def _contract(text: str) -> str:
    """The JSON contract at the end of a help text (shown after the options, as every command's is)."""
    return text[text.index("JSON contract"):]


def _before_contract(text: str) -> str:
    return text[:text.index("JSON contract")].rstrip() + "\n"


def _output_arguments(p: argparse.ArgumentParser) -> None:
    writes(p.add_argument("-o", "--output", required=True, metavar="OUT.json",
                          help="where the new show goes (- for stdout)"))
    p.add_argument("--force", action="store_true", help="replace an existing file (it is kept as .bak)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object (contract below)")
    p.add_argument("--fps", type=float, default=30.0, help="plan samples per second (default 30)")
    p.add_argument("--config", metavar="FILE.toml", help="feasibility limits from [dancers] (default config; - "
                                                         "for stdin)")
    p.add_argument("--no-diff", action="store_true", help="do not print what changed per dancer")


def run(args: argparse.Namespace) -> int:
    """Run `show retime` or `show refit`."""
    # stdin can be read once: one of the show, the edits or venue, and the configuration
    only_one_stdin(**{"SHOW.json": args.show, "--config": args.config, "--edits": getattr(args, "edits", None),
                      "--venue": getattr(args, "venue", None)})
    if args.action == "retime":
        return _retime(args)
    return _refit(args)


def _check_output(args: argparse.Namespace) -> None:
    """Refuse to replace a file without --force, and -o - with --json (both want stdout)."""
    if not is_stdio(args.output) and Path(args.output).exists() and not args.force:
        out = Path(args.output)
        raise RehearseError(f"{out} exists; pass --force to replace it (the old file is kept as {out.name}.bak)")
    if is_stdio(args.output) and args.json:
        raise RehearseError("-o - and --json both want stdout: write the show to a file, or leave out --json")


def write_show(show: Show, output: str) -> None:
    """Write ``show`` to ``output`` (a file, atomically with a .bak, or ``-`` for stdout), validated first."""
    if is_stdio(output):
        text = dumps_show(show)
        validate(json.loads(text), "<stdout>")
        write_bytes(output, text.encode("utf-8"))
    else:
        save_show(show, output)


def _edits(args: argparse.Namespace) -> list[str]:
    """The --edit texts and the lines of --edits FILE (blank lines and # comments left out)."""
    edits = list(args.edit)
    if args.edits:
        text, _ = read_text_arg(args.edits, "text")
        edits += [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    return edits


def _song_rel(song: str, output: str) -> str:
    """The song's path as the show at ``output`` names it: relative to the show's folder."""
    base = Path.cwd() if is_stdio(output) else Path(output).resolve().parent
    return os.path.relpath(Path(song).resolve(), base)


def _retime(args: argparse.Namespace) -> int:
    """`show retime`: the show moved onto --song or through --edit, written to -o, and what changed."""
    _check_output(args)
    edits = _edits(args)
    if not args.song and not edits:
        raise RehearseError("retime onto what? give --song NEW.mid (the new version of the song) or --edit \"...\"")
    if is_stdio(args.song or ""):
        raise RehearseError("--song -: a show names its song by path, to open it again; give the song's file")
    limits_from_config(args.config)  # a bad configuration is said before the work
    show = load_show_arg(args.show)
    song_path = _song_rel(args.song, args.output) if args.song else None
    with progress("retime: planning the old and the new show", total=2, unit="plan") as bar:
        if edits:
            new, notes, emap = apply_edits_mapped(show.music.tempo_map, edits)
            if args.song:
                given = load_song_map(args.song)
                if given.measure_count != new.measure_count:
                    raise RehearseError(f"--song {args.song} has {given.measure_count} measures; the edits make "
                                        f"{new.measure_count} of the show's song: is it the edited version?")
                new = given
            out, report = retime(show, new, emap, song_path, fps=args.fps, notes=notes, progress=bar.callback)
        else:
            out, report = retime_to_song(show, load_song_map(args.song), song_path, fps=args.fps,
                                         progress=bar.callback)
    write_show(out, args.output)
    wrote = "stdout" if is_stdio(args.output) else args.output
    if args.json:
        print(json.dumps({**report.to_json(), "output": wrote}))
        return 0
    lines = report.lines()
    if not args.no_diff:
        lines += _diff_lines(show, out, report.map)
    _say(lines, args.output)
    log.info(f"wrote {wrote}: {out.music.tempo_map.measure_count} measures, {len(out.steps)} steps, "
             f"{len(out.segments)} segments, {len(out.cues)} cues")
    return 0


def retime_show_file(show_path: str, output: str, new_map: TempoMap, emap: EditMap, notes: list[str],
                     song_output: str, fps: float = 30.0) -> None:
    """`timeline edit --show`: move the show at ``show_path`` onto the edited song ``new_map`` through ``emap``
    and write it to ``output`` (the report with the messages); the show then names ``song_output``."""
    show = load_show_arg(show_path)
    if show.music.tempo_map.measure_count != emap.old_count:
        raise RehearseError(f"--show {show_path}: its song has {show.music.tempo_map.measure_count} measures, the "
                            f"edited song had {emap.old_count}: is it the show of this song?")
    song = None if is_stdio(song_output) else _song_rel(song_output, output)
    if song is None:
        log.warning(f"{output}: the show still names its old song {show.music.path!r}: the edited track went to stdout")
    with progress("retime: planning the old and the new show", total=2, unit="plan") as bar:
        out, report = retime(show, new_map, emap, song, fps=fps, notes=notes, progress=bar.callback)
    write_show(out, output)
    for line in report.lines()[1 + len(notes):]:  # the map and the song's notes are the change list's
        log.info(line)
    log.info(f"wrote {'stdout' if is_stdio(output) else output}: the show on the edited song")


def _diff_lines(old: Show, new: Show, emap: EditMap | None = None) -> list[str]:
    """What changed per dancer, as `rehearse show diff` says it (measures matched through ``emap``)."""
    mm = MeasureMap.from_edit_map(emap) if emap is not None else None
    d = diff_shows(old, new, measure_map=mm)
    return ["", "what changed (rehearse show diff):"] + [f"  {x}" for x in d.lines()]


def _say(lines: list[str], output: str) -> None:
    """The report on stdout, or with the messages when stdout holds the show."""
    text = "\n".join(lines)
    if is_stdio(output):
        log.info(text)
    else:
        print(text)


def _refit(args: argparse.Namespace) -> int:
    """`show refit`: the show fitted to --venue or --stage, written to -o; 1 when some mark could not be kept."""
    _check_output(args)
    if args.venue and is_stdio(args.venue):
        text, name = read_text_arg(args.venue, "TOML")
        venue = venue_from_text(text, name)
    else:
        venue = load_venue(args.venue) if args.venue else venue_from_size(args.stage, args.wings, args.wing_width)
    limits = limits_from_config(args.config)
    show = load_show_arg(args.show)
    with progress("refit: planning the original and the re-fitted show", total=2, unit="plan") as bar:
        out, report = refit(show, venue, fps=args.fps, limits=limits, progress=bar.callback)
    write_show(out, args.output)
    wrote = "stdout" if is_stdio(args.output) else args.output
    if args.json:
        print(json.dumps({**report.to_json(), "output": wrote}))
    else:
        lines = report.lines()
        if not args.no_diff and not report.unplanned:
            lines += _diff_lines(show, out)[:2] + [f"  {x}" for x in _dancer_totals(show, out)]
        _say(lines, args.output)
        log.info(f"wrote {wrote}: the show on {venue.describe()}")
    return 0 if report.kept else 1


def _dancer_totals(old: Show, new: Show) -> list[str]:
    """Per dancer, how many measure-end marks `show diff` finds moved and the largest move (on a smaller stage
    every mark moves, so the count and the largest say more than the list `show diff` prints)."""
    d = diff_shows(old, new)
    out = []
    for k, dd in d.dancers.items():
        marks = [c for c in dd.changes if c.kind == "mark"]
        other = len(dd.changes) - len(marks)
        biggest = max((float(c.data.get("moved_m", 0.0)) for c in marks), default=None)
        out.append(f"{k}: {len(marks)} mark change(s)" + (f", largest {biggest:.2f} m" if biggest else "")
                   + (f", {other} other change(s)" if other else ""))
    return out
