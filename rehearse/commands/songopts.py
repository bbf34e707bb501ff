"""The options every command uses to name its song or tempo, parsed the same way everywhere."""

from __future__ import annotations

import argparse

from ..music.song import load_song_map
from ..music.timeline import TempoMap, TimelineError, parse_grouping, parse_meter
from .streams import readable


def add_tempo_arguments(parser: argparse.ArgumentParser, song_flag: bool = True, song_stdin: str = "") -> None:
    """--song (unless the command takes the song positionally), --bpm, --meter, --measures, --offset, --grouping.

    ``song_stdin``: why this command's --song cannot be ``-`` (its help says so); empty: ``-`` reads stdin."""
    g = parser.add_argument_group("song or tempo")
    if song_flag:
        g.add_argument("--song", metavar="SONG", help="the song: MIDI (.mid), a tempo file (.toml), "
                       "or a recording with NAME.tempo.toml beside it; "
                       + (f"not -: {song_stdin}" if song_stdin else "- for stdin (MIDI, audio or a tempo file)"))
    g.add_argument("--bpm", type=float, help="tempo in quarter notes per minute, for a song without MIDI")
    g.add_argument("--meter", metavar="A/B", help="meter, e.g. 4/4 or 7/8 (with a MIDI song: overrides its time signatures)")
    g.add_argument("--measures", type=int, help="number of measures (with --bpm; default 16)")
    g.add_argument("--offset", type=float, default=0.0, metavar="S",
                   help="time of the first downbeat in seconds (with --bpm; default 0)")
    g.add_argument("--grouping", metavar="2+2+3", help="how the beats of the meter group into pulses")


def tempo_map_from_args(args: argparse.Namespace, song: str | None = None) -> TempoMap:
    """The TempoMap the options describe; a one-line TimelineError when they do not describe one."""
    song = song if song is not None else getattr(args, "song", None)
    meter = parse_meter(args.meter) if args.meter else None
    grouping = parse_grouping(args.grouping, meter[0] if meter else None) if args.grouping else ()
    if song and args.bpm is not None:
        raise TimelineError("give either a song or --bpm, not both")
    if song:
        # `-`: a copy of stdin named for what its bytes are (MThd: .mid, RIFF WAVE: .wav ...), text: a tempo file
        with readable(song, default=".toml") as path:
            return load_song_map(path, meter, grouping)
    if args.bpm is None:
        raise TimelineError("no song: give --song SONG.mid, or --bpm N [--meter A/B --measures N]")
    return TempoMap.constant(args.bpm, meter or (4, 4), args.measures or 16, args.offset, grouping,
                             source=f"--bpm {args.bpm:g}")
