"""Create, check, compare and merge show documents.

  rehearse show new --song SONG.mid --dancers 8 -o show.json [--title "Spring piece"]
  rehearse show check show.json [--rig RIG.toml] [--out NAME=SPEC ...] [--json]
  rehearse show new --bpm 120 --measures 16 -o - | rehearse show check -      (- : stdout / stdin)
  rehearse show diff monday.json tuesday.json [--json] [--sheets sheets/]
  rehearse show merge base.json mine.json theirs.json -o merged.json [--prefer mine|theirs] [--json]

A show is one JSON file: the song and a snapshot of its tempo map (so the show
opens without the MIDI file), the stage, the dancers and their groups, the step
timeline, formations, motion segments, the cue list and the derived plan.
Saves are atomic and keep the previous file as show.json.bak.  `show check`
prints one line naming the file, the JSON path and what was expected, and
exits 2, when something is wrong: the document's shape first (stopping at the
first error), then every reference the segments make to a formation, group,
dancer or wing the show does not have (with near matches: "to": "circel" ->
did you mean 'circle'?), every NaN or infinity, and everything `cues check`
finds in the cue list (against --rig and --out, as `cues check` does).

JSON contract (show check --json), when the show is valid:
  {"file": str ("<stdin>" for -), "ok": true, "version": int, "title": str, "dancers": int,
   "groups": int, "measures": int, "steps": int, "formations": int, "segments": int,
   "cues": int, "plan": bool (a derived plan is stored)}
A show that cannot be read prints no JSON: one line on stderr and exit status 2, as without
--json.  A readable show with problems (references, NaN, cues) prints one line per problem on
stderr, exits 2 and prints {"file": str, "ok": false, "problems": [{"cue": str ("" for the
show), "field": str (JSON path), "problem": str, "fix": str}]}.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
from pathlib import Path

from ..errors import RehearseError
from ..render.changesheets import changes, render_change_sheets
from ..show.checks import check_references
from ..show.document import SHOW_VERSION, Show, Stage, dumps_show, new_show, save_show, validate
from ..show.versions import merge_shows
from ..stage.plan import evaluate, stored_plan
from . import show_edit
from .cues import add_check_arguments, check_problems, report_problems
from .songopts import add_tempo_arguments, tempo_map_from_args
from .streams import FOLDER, is_stdio, load_config_arg, load_show_arg, write_bytes, writes

log = logging.getLogger(__name__)

DIFF_HELP = """\
What changed from OLD to NEW, per dancer and per measure (rehearse.show.versions).  Measures are
matched first: when the song changed (measures added or removed, tempo, meter, markers) the two
songs' measures are aligned, so "two measures added to the chorus" is one song change and every later
measure is compared with the measure it was.  Per dancer: marks (the plan's place at each measure's
end; moved more than 5 cm), facing (over 10 degrees), paths (over 10 cm apart inside a measure),
steps (added, removed, changed: step, foot, style) and groups; cues by number (added, removed,
moved, changed); formations and segments.  Marks come from each show's stored plan, or from a plan
evaluated now when it has none; the first line says which.  Exit 0 when nothing changed, 1 when
something did.

examples:
  rehearse show diff monday.json tuesday.json
  rehearse show diff monday.json tuesday.json --sheets sheets/    # a page per dancer + the stage manager's
  rehearse show diff monday.json tuesday.json --json | jq '.dancers.d3.changes'

JSON contract (show diff --json):
  {"same": bool, "marks": {"old": "stored"|"evaluated", "new": ...},
   "song": {"measures": {"old": int, "new": int}, "matched_by": "identity"|"aligned"|"edits",
            "measure_map": [new measure or null, per old measure],
            "changes": [{"kind": "measures_added"|"measures_removed"|"tempo"|"meter"|"marker",
                         "measures": [first, last] (new numbering) | null, "old_measures": [first, last] | null,
                         "old": ..., "new": ..., "text": str}]},
   "dancers": {"d1": {"name": str, "status": "same"|"added"|"removed",
                      "in_added_measures": [{"measure": int, "kind": "added_measures", "measures": [first, last],
                                             "steps": [str], "start"/"end": [x, y, facing] (with marks), "text"}],
                      "changes": [{"measure": int (new numbering; 0 = the place before measure 1) | null,
                                   "old_measure": int | null, "kind": "mark"|"facing"|"path"|"step"|"group"|"dancer",
                                   "text": str, ...}]}},
     mark/facing/path: "old": [x m, y m, facing deg], "new": [...], "moved_m" | "turned_deg" | "apart_m";
     step: "measures": [first, last], "change": "added"|"removed"|"changed", "old_step"/"new_step":
           {"step", "foot", "style", "constraints"} | null;  group: "joined": [ids], "left": [ids];
     dancer: "fields": ["name 'A' -> 'B'", "colour ...", "radius_m 0.3 -> 0.35"]
   "cues": [{"number": str, "kind": "added"|"removed"|"moved"|"changed", "label": str,
             "measure": int | null, "old": str | null, "new": str | null, "what": [str], "text": str}],
   "formations": [{"name", "kind", "measures", "text"}], "segments": [{"name", "kind", "measures", "text"}],
   "other": [str], "sheets": [file, ...] (with --sheets)}
"""

MERGE_HELP = """\
Three-way merge of two people's edits (MINE and THEIRS) of one show (BASE) into OUT
(rehearse.show.versions.merge_shows).  Whatever only one side changed is taken from it: the title,
the stage, the song, each dancer, group, formation, segment and cue, each step entry.  When both
changed one thing differently, or both changed steps or segments for one dancer in one measure, it
is a conflict: listed (per dancer, measure, cue) and never resolved silently -- OUT keeps the base's
version there and the exit status is 1, unless --prefer mine|theirs takes that side for every
conflict (still listed).  When one side moved the song's measures and the other edited steps,
segments or cues, nothing is merged: retime that side onto the new song first (show retime).  OUT
must read as a show and its segments' references must exist (any problem: exit 2, nothing written).
Its plan is kept when it is one side's, else evaluated again (--no-plan: left out).

examples:
  rehearse show merge base.json anna.json ben.json -o merged.json
  rehearse show merge base.json anna.json ben.json -o merged.json --prefer theirs
  rehearse show merge base.json anna.json ben.json -o merged.json --json | jq '.conflicts[].text'

JSON contract (show merge --json): {"output": str, "conflicts": [{"what": str, "name": str,
  "dancers": [str], "measures": [first, last] | null, "mine": str, "theirs": str,
  "resolved": "mine"|"theirs"|null, "text": str}], "unresolved": int, "taken": [str],
  "plan": "mine"|"theirs"|"base"|"evaluated"|"none", "problems": [str]}
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="{new,check}")
    new = sub.add_parser("new", help="a new show on a song", description="Create a new show document on a song.")
    add_tempo_arguments(new, song_stdin="a show names its song by path, to open it again")
    new.add_argument("--dancers", type=int, default=8, help="number of dancers (default 8), ids d1..dN")
    new.add_argument("--title", help="the show's title (default: the song's name)")
    new.add_argument("--config", metavar="FILE.toml", help="stage settings (default: config/default.toml; - for stdin)")
    writes(new.add_argument("-o", "--output", required=True, metavar="SHOW.json", help="where the show goes (- for stdout)"))
    new.add_argument("--force", action="store_true", help="replace an existing file (it is kept as .bak)")
    check = sub.add_parser("check", help="validate a show document", description="Validate a show document.",
                           epilog=__doc__[__doc__.index("JSON contract"):])
    check.add_argument("show", metavar="SHOW.json", help="the show (- for stdin)")
    check.add_argument("--json", action="store_true", help="print the summary as one JSON object (contract below)")
    add_check_arguments(check)
    for name, (helps, adder, _) in ACTIONS.items():
        adder(sub.add_parser(name, help=helps, description=globals()[f"{name.upper()}_HELP"],
                             formatter_class=argparse.RawDescriptionHelpFormatter))
    show_edit.add_parsers(sub)  # retime, refit (rehearse/commands/show_edit.py)
    sub.metavar = "{" + ",".join(sub.choices) + "}"  # every action, however many modules add them


def _add_diff(p: argparse.ArgumentParser) -> None:
    p.add_argument("old", metavar="OLD.json", help="the earlier version (- for stdin)")
    p.add_argument("new", metavar="NEW.json", help="the later version (- for stdin)")
    p.add_argument("--json", action="store_true", help="print the diff as one JSON object (contract below)")
    p.add_argument("--sheets", metavar=FOLDER,
                   help="write 'what changed for me' pages into FOLDER: <dancer>.pdf/.png each and stage-manager.pdf/.png")
    p.add_argument("--dancer", action="append", default=[], metavar="ID",
                   help="sheets for this dancer only (repeatable; the stage manager's page is always written)")
    p.add_argument("--dpi", type=int, default=110, help="resolution of the PNG sheets (default 110)")


def _add_merge(p: argparse.ArgumentParser) -> None:
    p.add_argument("base", metavar="BASE.json", help="the version both started from (- for stdin)")
    p.add_argument("mine", metavar="MINE.json", help="one person's edit (- for stdin)")
    p.add_argument("theirs", metavar="THEIRS.json", help="the other person's edit (- for stdin)")
    writes(p.add_argument("-o", "--output", required=True, metavar="OUT.json",
                          help="the merged show (- for stdout); the old file is kept as .bak"))
    p.add_argument("--prefer", choices=("mine", "theirs"), help="take this side's version of every conflict")
    p.add_argument("--no-plan", action="store_true", help="do not evaluate a plan the merge leaves out")
    p.add_argument("--json", action="store_true", help="print the merge report as one JSON object (contract below)")


def _run_diff(args: argparse.Namespace) -> int:
    """`show diff`: print the diff (or its JSON), write the sheets when asked; 0 when nothing changed, 1 when
    something did."""
    old, new = _two_shows(args.old, args.new)
    diff = changes(old, new)
    files: list[str] = []
    if args.sheets:
        titles = (_name(args.old), _name(args.new))
        files = [str(p) for p in render_change_sheets(diff, old, new, args.sheets, dpi=args.dpi, titles=titles,
                                                      dancers=args.dancer or None)]
    if args.json:
        print(json.dumps(diff.to_json() | ({"sheets": files} if args.sheets else {})))
    else:
        for line in diff.lines():
            print(line)
        if files:
            print(f"sheets: {len(files)} files in {args.sheets} (a PDF and a PNG for each dancer and the stage manager)")
    return 0 if diff.empty else 1


def _run_merge(args: argparse.Namespace) -> int:
    """`show merge`: write the merged show; 1 while conflicts remain unresolved, 2 when it does not check."""
    named = [a for a in (args.base, args.mine, args.theirs) if is_stdio(a)]
    if len(named) > 1:
        raise RehearseError("show merge: only one of BASE, MINE and THEIRS can be - (stdin)")
    base, mine, theirs = (load_show_arg(a) for a in (args.base, args.mine, args.theirs))
    result = merge_shows(base, mine, theirs, prefer=args.prefer or "")
    show, plan = result.show, result.plan
    if result.problems:
        for p in result.problems:
            log.error(f"merged show: {p}")
        if args.json:
            print(json.dumps({"output": None, **result.to_json()}))
        return 2
    if show.plan is None and not args.no_plan and show.segments:
        show.plan = stored_plan(evaluate(show))
        plan = "evaluated"
    if is_stdio(args.output):
        write_bytes(args.output, dumps_show(show).encode("utf-8"))
    else:
        save_show(show, args.output)
    for line in result.taken:
        log.info(f"merged: {line}")
    for c in result.conflicts:
        log.warning(f"conflict: {c.text}")
    if args.json:
        print(json.dumps({"output": args.output, **result.to_json(), "plan": plan}))
    elif not is_stdio(args.output):
        left = len(result.unresolved)
        print(f"{args.output}: {len(result.taken)} changes merged, {len(result.conflicts)} conflicts"
              + (f", {left} left at the base's version: decide them and edit {args.output}" if left else "")
              + f"; plan {plan}")
    return 1 if result.unresolved else 0


def _two_shows(a: str, b: str) -> tuple[Show, Show]:
    """OLD and NEW of `show diff`, at most one of them from stdin."""
    if is_stdio(a) and is_stdio(b):
        raise RehearseError("show diff: only one of OLD and NEW can be - (stdin)")
    return load_show_arg(a), load_show_arg(b)


def _name(path: str) -> str:
    """The name a sheet's title gives a show file."""
    return "<stdin>" if is_stdio(path) else Path(path).name


# name -> (one line of help, add its arguments, run it).  A new `show` action is one entry here plus its
# NAME_HELP text (description, examples, JSON contract) above.
ACTIONS = {
    "diff": ("what changed between two versions, per dancer and measure; --sheets: a page per dancer",
             _add_diff, _run_diff),
    "merge": ("three-way merge of two people's edits of one show; conflicts listed, never silently resolved",
              _add_merge, _run_merge),
}


def run(args: argparse.Namespace) -> int:
    if args.action in show_edit.ACTIONS:
        return show_edit.run(args)
    if args.action in ACTIONS:
        return ACTIONS[args.action][2](args)
    return _run_check(args) if args.action == "check" else _run_new(args)


def _run_check(args: argparse.Namespace) -> int:
    """`show check`: 0 and a summary line (or JSON) for a valid show, 2 and the problems for one that is not."""
    show = load_show_arg(args.show)
    d = check_summary(show, "<stdin>" if is_stdio(args.show) else args.show)
    problems = check_references(show) + check_problems(show, args)
    if problems:
        if args.json:
            print(json.dumps({"file": d["file"], "ok": False, "problems": [p.to_json() for p in problems]}))
        report_problems(problems)
        return 2
    if args.json:
        print(json.dumps(d))
        return 0
    print(f"{d['file']}: ok: '{d['title']}', {d['dancers']} dancers, {d['groups']} groups, "
          f"{d['measures']} measures, {d['steps']} steps, {d['formations']} "
          f"formations, {d['segments']} segments, {d['cues']} cues")
    return 0


def _run_new(args: argparse.Namespace) -> int:
    """`show new`: a new show on the song (its path relative to the show's folder) with ``--dancers`` dancers."""
    to_stdout = is_stdio(args.output)
    out = Path(args.output)
    if not to_stdout and out.exists() and not args.force:
        raise RehearseError(f"{out} exists; pass --force to replace it (the old file is kept as {out.name}.bak)")
    if is_stdio(args.song):
        raise RehearseError("--song -: a show names its song by path, to open it again; give the song's file")
    cfg = load_config_arg(args.config)  # `-`: the TOML on stdin
    tm = tempo_map_from_args(args)
    for w in tm.warnings:
        log.warning(w)
    song_rel = None
    if args.song:
        base = Path.cwd() if to_stdout else out.resolve().parent
        song_rel = os.path.relpath(Path(args.song).resolve(), base)
    title = args.title or (Path(args.song).stem if args.song else "Untitled show")
    show = new_show(tm, args.dancers, title, song_rel, Stage.default(*cfg.stage()))
    if to_stdout:
        text = dumps_show(show)
        validate(json.loads(text), "<stdout>")
        write_bytes(args.output, text.encode("utf-8"))
    else:
        save_show(show, out)
    log.info(f"wrote {'stdout' if to_stdout else out}: {len(show.dancers)} dancers on a {show.stage.width:g} m x "
             f"{show.stage.depth:g} m stage, {tm.measure_count} measures")
    return 0


def check_summary(show: Show, name: str) -> dict:
    """The `show check --json` object of a valid ``show`` read from ``name``."""
    return {"file": name, "ok": True, "version": SHOW_VERSION, "title": show.title, "dancers": len(show.dancers),
            "groups": sum(1 for _ in show.all_groups()), "measures": show.music.tempo_map.measure_count,
            "steps": len(show.steps), "formations": len(show.formations), "segments": len(show.segments),
            "cues": len(show.cues), "plan": bool(show.plan)}
