"""Write a click track that follows the song's tempo map and meter changes.

  rehearse click --song SONG.mid --count-in 1 -o click.wav
  rehearse click --bpm 96 --meter 7/8 --grouping 2+2+3 --measures 8 --subdivide 2 -o click.mid
  rehearse click --song song.mid -o - --format wav | aplay     the click on stdout

MIDI: General MIDI drums on channel 10, hi wood block on downbeats, low wood
block on the other beats (louder at the start of each pulse), closed hi-hat on
subdivisions, with the song's tempo and meter in a conductor track.  WAV:
48 kHz mono, 16-bit; each click starts on the sample nearest its beat.  With a
count-in, the song's measure 1 starts after the count-in measures.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
from pathlib import Path

from ..errors import RehearseError
from ..music.click import click_audio, click_midi_bytes, click_track, wav_bytes
from .songopts import add_tempo_arguments, tempo_map_from_args
from .streams import is_stdio, readable, write_bytes, writes

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_tempo_arguments(parser)
    parser.add_argument("--count-in", type=int, default=0, metavar="N", help="measures of count-in before measure 1")
    parser.add_argument("--subdivide", type=int, default=1, metavar="N", help="clicks per beat (2 = eighths in 4/4)")
    parser.add_argument("--sample-rate", type=int, default=48_000, help="WAV sample rate (default 48000)")
    writes(parser.add_argument("-o", "--output", required=True, metavar="OUT.mid|OUT.wav",
                        help="where to write the click (- for stdout, with --format)"))
    parser.add_argument("--format", choices=("mid", "wav"), help="MIDI or WAV (default: from the output's suffix)")


def run(args: argparse.Namespace) -> int:
    out = Path(args.output)
    suffix = f".{args.format}" if args.format else out.suffix.lower()
    if suffix == ".midi":
        suffix = ".mid"
    if suffix not in (".mid", ".wav"):
        if is_stdio(args.output):
            raise RehearseError("-o -: say which format goes to stdout with --format mid or --format wav")
        raise RehearseError(f"{out}: expected an output ending in .mid or .wav")
    if not 8000 <= args.sample_rate <= 192_000:
        raise RehearseError(f"--sample-rate {args.sample_rate}: expected 8000..192000")
    with readable(args.song) if args.song else contextlib.nullcontext() as song:
        args.song = song
        tm = tempo_map_from_args(args)
    for w in tm.warnings:
        log.warning(w)
    track = click_track(tm, args.count_in, args.subdivide)
    if suffix == ".wav":
        data = wav_bytes(click_audio(track, args.sample_rate), args.sample_rate)
    else:
        data = click_midi_bytes(track)
    write_bytes(args.output, data)
    log.info(f"wrote {'stdout' if is_stdio(args.output) else out}: {len(track.grid.ticks)} clicks over "
             f"{track.tempo_map.measure_count} measures ({args.count_in} count-in), {track.tempo_map.duration_s:.2f} s")
    return 0

