"""Align a recording with its MIDI file: the MIDI's measures and markers land on the recording.

  rehearse align SONG.wav SONG.mid            write SONG.tempo.toml beside the recording
  rehearse align SONG.wav SONG.mid --json     also print the aligned timeline (the timeline JSON contract)
  rehearse align SONG.wav SONG.mid -o OUT.toml --dry-run
  rehearse align - SONG.mid -o - < SONG.wav    the recording from stdin, the tempo file to stdout

Dynamic time warping on chroma (harmony) features; every command then reads the
recording's measures from the tempo file. A drum-only MIDI has no harmony to align on.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from ..errors import RehearseError
from ..music.alignment import align, aligned_tempo_file
from ..music.formats import MIDI_SUFFIXES, is_audio_path
from ..music.song import tempo_file_for
from .streams import is_stdio, only_one_stdin, only_one_stdout, readable, write_bytes, writes

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("song", metavar="SONG.wav", help="the recording (WAV, FLAC, OGG, MP3, ...; - for stdin)")
    parser.add_argument("midi", metavar="SONG.mid", help="the MIDI file of the same piece (- for stdin)")
    writes(parser.add_argument("-o", "--output", metavar="OUT.toml",
                        help="where the tempo file goes (default: beside the song; - for stdout)"))
    parser.add_argument("--json", action="store_true", help="print the aligned timeline as JSON (the timeline "
                        "contract, `rehearse timeline --help`)")
    parser.add_argument("--dry-run", action="store_true", help="align and report, write nothing")


def run(args: argparse.Namespace) -> int:
    only_one_stdin(**{"SONG.wav": args.song, "SONG.mid": args.midi})
    only_one_stdout(**{"-o -": is_stdio(args.output) and not args.dry_run, "--json": args.json})
    if is_stdio(args.song) and not args.output and not args.dry_run:
        raise RehearseError("the recording comes from stdin: give -o OUT.toml (or -o -) for its tempo file")
    if not is_stdio(args.song) and not is_audio_path(args.song):
        raise RehearseError(f"{args.song}: the first argument is the recording (WAV, FLAC, OGG, MP3, ...)")
    if not is_stdio(args.midi) and Path(args.midi).suffix.lower() not in MIDI_SUFFIXES:
        raise RehearseError(f"{args.midi}: the second argument is the MIDI file (.mid)")
    with readable(args.song) as song, readable(args.midi, ".mid") as midi:
        if not is_audio_path(song):
            raise RehearseError(f"{args.song}: the first argument is the recording (WAV, FLAC, OGG, MP3, ...)")
        result = align(song, midi)
        tm = result.tempo_map
        log.info(f"aligned {tm.measure_count} measures of {Path(args.midi).name} onto {Path(args.song).name} "
                 f"(mean chroma distance {result.cost:.3f}; 0 is identical harmony)")
        if result.cost > 0.5:
            log.warning("the harmony hardly matches; is this the same piece?")
        text = aligned_tempo_file(result, args.song, args.midi)
    if not args.dry_run:
        out = args.output or str(tempo_file_for(args.song))
        write_bytes(out, text.encode("utf-8"))
        log.info(f"wrote {'stdout' if is_stdio(out) else out}")
    if args.json:
        json.dump(tm.to_json(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    return 0
