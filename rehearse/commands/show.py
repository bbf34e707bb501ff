"""Create and check show documents.

  rehearse show new --song SONG.mid --dancers 8 -o show.json [--title "Spring piece"]
  rehearse show check show.json

A show is one JSON file: the song and a snapshot of its tempo map (so the show
opens without the MIDI file), the stage, the dancers and their groups, the step
timeline, formations, motion segments, the cue list and the derived plan.
Saves are atomic and keep the previous file as show.json.bak.  `show check`
prints one line naming the file, the JSON path and what was expected, and
exits 2, when something is wrong.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .songopts import add_tempo_arguments, tempo_map_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="{new,check}")
    new = sub.add_parser("new", help="a new show on a song", description="Create a new show document on a song.")
    add_tempo_arguments(new)
    new.add_argument("--dancers", type=int, default=8, help="number of dancers (default 8), ids d1..dN")
    new.add_argument("--title", help="the show's title (default: the song's name)")
    new.add_argument("--config", metavar="FILE.toml", help="stage settings (default: config/default.toml)")
    new.add_argument("-o", "--output", required=True, metavar="SHOW.json")
    new.add_argument("--force", action="store_true", help="replace an existing file (it is kept as .bak)")
    check = sub.add_parser("check", help="validate a show document", description="Validate a show document.")
    check.add_argument("show", metavar="SHOW.json")


def run(args: argparse.Namespace) -> int:
    from ..errors import RehearseError
    from ..show.document import load_show, new_show, save_show

    if args.action == "check":
        show = load_show(args.show)
        groups = sum(1 for _ in show.all_groups())
        print(f"{args.show}: ok: '{show.title}', {len(show.dancers)} dancers, {groups} groups, "
              f"{show.music.tempo_map.measure_count} measures, {len(show.steps)} steps, {len(show.formations)} "
              f"formations, {len(show.segments)} segments, {len(show.cues)} cues")
        return 0
    out = Path(args.output)
    if out.exists() and not args.force:
        raise RehearseError(f"{out} exists; pass --force to replace it (the old file is kept as {out.name}.bak)")
    from ..config import load_config

    cfg = load_config(args.config)
    tm = tempo_map_from_args(args)
    for w in tm.warnings:
        print(f"warning: {w}", file=sys.stderr)
    song_rel = None
    if args.song:
        song_rel = os.path.relpath(Path(args.song).resolve(), out.resolve().parent)
    title = args.title or (Path(args.song).stem if args.song else "Untitled show")
    show = new_show(tm, args.dancers, title, song_rel, cfg.stage())
    save_show(show, out)
    print(f"wrote {out}: {len(show.dancers)} dancers on a {show.stage.width:g} m x {show.stage.depth:g} m stage, "
          f"{tm.measure_count} measures", file=sys.stderr)
    return 0
