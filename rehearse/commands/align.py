"""Align a recording with its MIDI file: the MIDI's measures and markers land on the recording.

  rehearse align SONG.wav SONG.mid            write SONG.tempo.toml beside the recording
  rehearse align SONG.wav SONG.mid --json     also print the aligned timeline (the timeline JSON contract)
  rehearse align SONG.wav SONG.mid -o OUT.toml --dry-run

Dynamic time warping on chroma (harmony) features; every command then reads the
recording's measures from the tempo file. A drum-only MIDI has no harmony to align on.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..errors import RehearseError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("song", metavar="SONG.wav", help="the recording (WAV, FLAC, OGG, MP3, ...)")
    parser.add_argument("midi", metavar="SONG.mid", help="the MIDI file of the same piece")
    parser.add_argument("-o", "--output", metavar="OUT.toml", help="where the tempo file goes (default: beside the song)")
    parser.add_argument("--json", action="store_true", help="print the aligned timeline as JSON")
    parser.add_argument("--dry-run", action="store_true", help="align and report, write nothing")


def run(args: argparse.Namespace) -> int:
    from ..files import write_atomic
    from ..music.alignment import align, aligned_tempo_file
    from ..music.audio import is_audio_path
    from ..music.song import MIDI_SUFFIXES, tempo_file_for

    if not is_audio_path(args.song):
        raise RehearseError(f"{args.song}: the first argument is the recording (WAV, FLAC, OGG, MP3, ...)")
    if Path(args.midi).suffix.lower() not in MIDI_SUFFIXES:
        raise RehearseError(f"{args.midi}: the second argument is the MIDI file (.mid)")
    result = align(args.song, args.midi)
    tm = result.tempo_map
    print(f"aligned {tm.measure_count} measures of {Path(args.midi).name} onto {Path(args.song).name} "
          f"(mean chroma distance {result.cost:.3f}; 0 is identical harmony)", file=sys.stderr)
    if result.cost > 0.5:
        print("warning: the harmony hardly matches; is this the same piece?", file=sys.stderr)
    if not args.dry_run:
        out = Path(args.output) if args.output else tempo_file_for(args.song)
        write_atomic(out, aligned_tempo_file(result, args.song, args.midi).encode("utf-8"))
        print(f"wrote {out}", file=sys.stderr)
    if args.json:
        json.dump(tm.to_json(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    return 0
