"""Read a song's timeline: measures, tempo changes, meters and markers.

  rehearse timeline SONG.mid                 a readable table
  rehearse timeline SONG.mid --json          one JSON object (the stable contract below)
  rehearse timeline SONG.mid --plot out.png  a picture of measures, tempo and markers (--plot - : PNG to stdout)
  rehearse timeline --bpm 120 --meter 7/8 --grouping 2+2+3 --measures 32 --offset 0.5
  rehearse timeline song.tempo.toml          sections written by hand (see below)

The musician's loop: apply changes asked for in measures and get a new
conductor track plus a change list for the musician:

  rehearse timeline edit SONG.mid --edit "add 2 measures to section 'chorus'" \\
      --edit "make measures 17-20 3/4" --edit "move marker 'hit' to measure 33 beat 3" \\
      -o song-v2.mid --changes changes.md

With --show SHOW.json [--show-out OUT.json] the show moves onto the edited song too: its steps,
segments and cues follow the edits measure for measure (`rehearse show retime --help`).

A recording without a tempo file is analysed (beats, downbeats, meter, tempo curve; with
--json also a confidence per measure and suggested sections). The table starts with the
reading and how sure it is, beside the runner-up ("reading: 3/4 at 95 bpm, 0.96; next: 9/8 at
95 dotted quarters per minute, 0.03; grid 0.74"): the probability that the meter and tempo
level are right. Below 0.99 a warning names the `timeline fix` command that pins it. Each
measure's confidence is the probability that its downbeat is right, and the grid their mean: a stretch of two or more measures under 0.5 after
surer ones is named with the `timeline fix --from-measure M` that pins it (a bar of 3/4 in a
4/4 song puts every measure after it off), and a grid under 0.7 says the measures themselves
are unsure. Exit status 3 when the analysis warns (unsure reading or measures, weak
pulse, too short to tell the meter; the timeline is printed all the same), 2 for input it cannot
read, else 0. Correct it in seconds:

  rehearse timeline fix SONG.wav --downbeat 12.34 --meter 3/4 [--bpm 96] [--from-measure 33]
  rehearse timeline fix SONG.wav --meter 3/4            (the downbeat and the tempo re-fitted in 3/4)
  rehearse timeline fix SONG.wav --tap                  (tap the downbeats on the space bar)

pins a downbeat (and the meter, and the tempo), re-fits the rest and writes SONG.tempo.toml
beside the song, which every command then reads (-o FILE elsewhere, -o - to stdout).

SONG may be - (stdin: MIDI, a tempo file or a recording, told apart by their bytes);
-o - and --changes - write stdout.

Edits: add N measures to section 'NAME' | remove N measures from section 'NAME' |
make measures A-B M/N [grouping 2+2+3] | move marker 'NAME' to measure M [beat B] |
add marker 'NAME' at measure M [beat B] | set tempo BPM at measure M [beat B].

JSON contract (timeline --json, timeline fix --json): {"source", "ticks_per_beat", "duration_s", "tempos": [{"tick", "time_s",
"bpm"}], "meters": [{"tick", "time_s", "measure", "numerator", "denominator"}],
"markers": [{"kind", "text", "tick", "time_s", "measure", "beat"}], "measures":
[{"index", "start_s", "duration_s", "numerator", "denominator", "bpm"}]} (plus exact
fields: offset_s, end_tick, us_per_quarter, grouping). Measures run to the end of
the song's last event; beats count in the meter's unit (eighths in 6/8), from 1.
A recording without a tempo file adds "analysis" ({"meter", "suggested_sections": [...]})
and a "confidence" (0..1: the probability that the measure's downbeat is right) per measure.

Tempo file (TOML), for a song that exists only as a recording:
  offset_s = 0.48
  [[section]]
  name = "intro"
  bpm = 120
  meter = "4/4"
  measures = 4
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import sys
from pathlib import Path

from ..errors import RehearseError
from ..music.beats import analyse_file, fix_timeline
from ..music.edits import apply_edits_mapped, change_list
from ..music.formats import is_audio_path
from ..music.midifile import conductor_bytes, quantized_for_midi, song_from_bytes
from ..music.song import load_song_map, tempo_file_for
from ..music.taps import reading_from_taps
from ..music.timeline import TempoMap
from ..record.taps import taps_from_terminal
from ..render.timeline_plot import plot_timeline
from . import Verb
from .show_edit import retime_show_file
from .songopts import add_tempo_arguments, tempo_map_from_args
from .streams import (
    STDIN_NAME,
    is_stdio,
    only_one_stdin,
    only_one_stdout,
    read_text_arg,
    readable,
    writable,
    write_bytes,
    writes,
)

log = logging.getLogger(__name__)
WARNED = 3  # exit status: the analysis of a recording warned (as `rehearse synth` does for its warnings)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("song", nargs="?", metavar="SONG",
                        help="the song: MIDI, a tempo file, or a recording (analysed unless a tempo file is beside "
                             "it); - reads it from stdin")
    parser.add_argument("--json", action="store_true", help="print the timeline as one JSON object (contract above)")
    writes(parser.add_argument("--plot", metavar="OUT.png", help="draw measures, tempo and markers to a PNG (or PDF); - for "
                        "PNG on stdout"))
    parser.add_argument("--all", action="store_true", help="list every tempo change in the table (default: first 20)")
    add_tempo_arguments(parser, song_flag=False)


def add_edit_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("song", nargs="?", metavar="SONG", help="the song to change (MIDI or tempo file; - for stdin)")
    parser.add_argument("--edit", action="append", default=[], metavar="TEXT",
                        help="one change, in measures (repeatable; the forms are in `rehearse timeline --help`)")
    parser.add_argument("--edits", metavar="FILE", help="a file of changes, one per line (# starts a comment; - stdin)")
    writes(parser.add_argument("-o", "--output", metavar="OUT.mid", help="the new conductor track (MIDI; - for stdout)"))
    writes(parser.add_argument("--changes", metavar="OUT.md",
                        help="the change list for the musician (default: print it; - for stdout)"))
    parser.add_argument("--show", metavar="SHOW.json",
                        help="also move this show onto the edited song (see `rehearse show retime --help`; "
                             "- for stdin, with --show-out)")
    writes(parser.add_argument("--show-out", metavar="OUT.json",
                               help="where the retimed show goes (default: over SHOW.json, the old one kept as .bak; "
                                    "- for stdout)"))
    add_tempo_arguments(parser, song_flag=False)


def add_fix_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("song", metavar="SONG.wav", help="the recording (- for stdin, with -o)")
    parser.add_argument("--downbeat", type=float, metavar="S", help="a downbeat of the recording, in seconds")
    parser.add_argument("--meter", metavar="A/B", help="the meter from that downbeat, e.g. 3/4")
    parser.add_argument("--bpm", type=float, help="the tempo there, quarter notes per minute (default: re-fitted)")
    parser.add_argument("--from-measure", type=int, metavar="M",
                        help="the downbeat starts measure M; measures before it stay as they are")
    writes(parser.add_argument("-o", "--output", metavar="OUT.toml",
                        help="where the tempo file goes (default: SONG.tempo.toml beside the song; - for stdout)"))
    parser.add_argument("--json", action="store_true", help="also print the fixed timeline as JSON (contract above)")
    parser.add_argument("--tap", action="store_true",
                        help="tap the downbeats of a few measures on the space bar while the song plays (Enter or q "
                             "ends); sets the grid, the meter (unless --meter) and the tempo from the taps")
    parser.add_argument("--no-play", action="store_true",
                        help="with --tap: do not play the song (tap along to it playing elsewhere, from its start)")


def _print_warnings(tm: TempoMap) -> None:
    """The song's warnings (a meter guessed, a short measure ...) on stderr."""
    for w in tm.warnings:
        log.warning(w)


def run(args: argparse.Namespace) -> int:
    plot_stdout = is_stdio(args.plot)
    only_one_stdout(**{"--plot -": plot_stdout, "--json": args.json})
    status = 0
    with readable(args.song) if args.song else contextlib.nullcontext() as song:
        reading_line = None
        if song and args.bpm is None and _unanalysed_recording(song):
            res = analyse_file(song, meter=args.meter)
            for w in res.warnings:
                log.warning(w)
            if args.json:
                data = res.to_json()
                if is_stdio(args.song):
                    data["source"] = STDIN_NAME
                json.dump(data, sys.stdout, indent=1)
                sys.stdout.write("\n")
                return WARNED if res.warnings else 0
            # the analysis, said as a person acts on it: the reading, how sure, what came next; the warning
            # below the threshold names the `timeline fix` command that pins it
            if res.reading is not None:
                reading_line = f"reading: {res.reading.line()}"
            status = WARNED if res.warnings else 0
        tm = _named(tempo_map_from_args(args, song), args.song)
    _print_warnings(tm)
    if args.plot:
        with writable(args.plot, ".png") as out:
            plot_timeline(tm, out)
        if not plot_stdout:
            log.info(f"wrote {args.plot}")
    if args.json:
        json.dump(tm.to_json(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    elif not args.plot:
        if reading_line:
            print(reading_line)
        print(_table(tm, args.all))
    return status


def _named(tm: TempoMap, song: str | None) -> TempoMap:
    """``tm`` with its source called ``<stdin>`` when it was read from stdin (not the temporary copy's name)."""
    if not is_stdio(song):
        return tm
    return dataclasses.replace(tm, source=STDIN_NAME)


def _unanalysed_recording(song: str) -> bool:
    """Whether ``song`` is a recording with no tempo file beside it (so its timeline is the analysis)."""
    return is_audio_path(song) and Path(song).is_file() and not tempo_file_for(song).exists()


def run_fix(args: argparse.Namespace) -> int:
    """`timeline fix SONG --downbeat S --meter A/B [--bpm N] [--from-measure M]`: write SONG.tempo.toml."""
    _check_fix_args(args)
    with readable(args.song) as song:
        if not is_audio_path(song):
            raise RehearseError("`timeline fix` corrects a recording: rehearse timeline fix SONG.wav --downbeat S "
                                "--meter A/B")
        previous = load_song_map(song) if args.from_measure and args.from_measure > 1 else None
        downbeat, meter, bpm = _known_grid(args, song)
        fixed = fix_timeline(song, downbeat, meter, bpm, args.from_measure, previous)
    out = args.output or str(tempo_file_for(args.song))
    write_bytes(out, fixed.text.encode("utf-8"))
    for note in fixed.notes:
        log.info(f"note: {note}")
    log.info(f"wrote {'stdout' if is_stdio(out) else out}: {fixed.tempo_map.measure_count} measures")
    if args.json:
        json.dump(fixed.tempo_map.to_json(), sys.stdout, indent=1)
        sys.stdout.write("\n")
    return 0


def _check_fix_args(args: argparse.Namespace) -> None:
    """Refuse a `timeline fix` that has nothing to pin or nowhere to write, before the song is read."""
    if is_stdio(args.song) and not args.output:
        raise RehearseError("`timeline fix -` has no song file to write the tempo file beside: give -o OUT.toml "
                            "(or -o - for stdout)")
    only_one_stdout(**{"-o -": is_stdio(args.output), "--json": args.json})
    if args.downbeat is None and not args.meter and args.bpm is None and not getattr(args, "tap", False):
        if not is_stdio(args.song) and not is_audio_path(args.song):
            raise RehearseError("`timeline fix` corrects a recording: rehearse timeline fix SONG.wav --downbeat S "
                                "--meter A/B")
        raise RehearseError("`timeline fix` needs what you know: --downbeat S (a downbeat, in seconds), --meter A/B, "
                            "--bpm N, or --tap")
    if args.from_measure is not None and args.from_measure < 1:
        raise RehearseError(f"--from-measure {args.from_measure}: measures count from 1")
    if args.bpm is not None and not 20 <= args.bpm <= 400:
        raise RehearseError(f"--bpm {args.bpm:g}: expected quarter notes per minute, 20..400")


def _known_grid(args: argparse.Namespace, song: str) -> tuple[float, str, float | None]:
    """The downbeat (s), meter and tempo (bpm, None: re-fitted) to pin: as given, else tapped (--tap), else
    from the analysis with what was given pinned."""
    downbeat, meter, bpm = args.downbeat, args.meter, args.bpm
    if getattr(args, "tap", False):
        taps = taps_from_terminal(song, play=not args.no_play)
        tapped = reading_from_taps(taps, meter, song)
        log.info(f"{len(taps)} taps: {tapped.text}")
        downbeat = downbeat if downbeat is not None else tapped.downbeat_s
        meter, bpm = meter or tapped.meter, bpm if bpm is not None else tapped.bpm
    if downbeat is None or not meter:
        # what the person did not give comes from the analysis with what they did give pinned
        res = analyse_file(song, meter=meter, bpm=bpm)
        meter = meter or res.meter.split()[0]
        if downbeat is None:
            downbeat = float(max(0.0, next((t for t in res.downbeats_s if t >= 0), 0.0)))
        log.info(f"note: --meter {meter} --downbeat {downbeat:.3f} from the analysis")
    return downbeat, meter, bpm


def run_edit(args: argparse.Namespace) -> int:
    """`timeline edit SONG --edit TEXT ... -o OUT.mid [--changes OUT.md]`: the musician's loop."""
    only_one_stdin(SONG=args.song, **{"--edits": args.edits, "--show": args.show})
    if args.show and is_stdio(args.show) and not args.show_out:
        raise RehearseError("--show -: a show read from stdin has no file to go back to: give --show-out OUT.json "
                            "(or --show-out - for stdout)")
    only_one_stdout(**{"-o -": is_stdio(args.output), "--changes -": is_stdio(args.changes),
                       "--show-out -": bool(args.show) and is_stdio(args.show_out or "")})
    edits = list(args.edit)
    if args.edits:
        text, _ = read_text_arg(args.edits, "text")
        edits += [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    if not edits:
        raise RehearseError("no changes: give --edit \"...\" (repeatable) or --edits FILE")
    if not args.output:
        raise RehearseError("where should the new conductor track go? give -o OUT.mid")
    with readable(args.song) if args.song else contextlib.nullcontext() as song:
        tm = _named(tempo_map_from_args(args, song), args.song)
    _print_warnings(tm)
    exact = quantized_for_midi(tm)
    if exact is not tm:
        log.info("note: tempos rounded to whole microseconds per quarter, as a MIDI file stores them")
    new, notes, emap = apply_edits_mapped(exact, edits)
    data = conductor_bytes(new)
    check = song_from_bytes(data, args.output).tempo_map
    if check != new:  # the promise to the musician: the file is exactly the edited timeline
        raise RehearseError("internal: the written conductor track does not read back to the edited timeline")
    write_bytes(args.output, data)
    _write_change_list(args, change_list(tm, new, notes, "the song" if not args.song or is_stdio(args.song)
                                         else Path(args.song).name))
    if args.show:
        retime_show_file(args.show, args.show_out or args.show, new, emap, notes, args.output)
    return 0


def _write_change_list(args: argparse.Namespace, text: str) -> None:
    """The musician's change list into --changes, else printed (with the messages when stdout holds the MIDI)."""
    wrote = "stdout" if is_stdio(args.output) else args.output
    if args.changes:
        write_bytes(args.changes, text.encode("utf-8"))
        log.info(f"wrote {wrote} and {'stdout' if is_stdio(args.changes) else args.changes}")
        return
    if is_stdio(args.output):  # stdout holds the MIDI: the change list goes with the messages
        log.info(text)
    else:
        print(text)
    log.info(f"wrote {wrote}")


VERBS = {
    "edit": Verb("apply changes asked for in measures: a new conductor track and the musician's change list",
                 add_edit_arguments, run_edit),
    "fix": Verb("pin a recording's downbeat, meter and tempo; write its tempo file", add_fix_arguments, run_fix),
}


def _table(tm: TempoMap, show_all: bool) -> str:
    """The timeline as text: the tempo changes (the first 20 unless ``show_all``), meters, markers, measures."""
    out = [f"{tm.source or 'song'}: {tm.measure_count} measures, {tm.duration_s:.3f} s, "
           f"{tm.ticks_per_beat} ticks per quarter, {len(tm.tempos)} tempo(s), {len(tm.meters)} meter(s), "
           f"{len(tm.markers)} marker(s)"]
    out.append("")
    out.append("tempo       tick      time_s       bpm")
    tempos = tm.tempos if show_all else tm.tempos[:20]
    for t in tempos:
        out.append(f"      {t.tick:>10d} {float(tm.ticks_to_seconds(t.tick)):>11.3f} {t.bpm:>9.3f}")
    if len(tempos) < len(tm.tempos):
        out.append(f"      ... {len(tm.tempos) - len(tempos)} more (--all lists them)")
    out.append("")
    out.append("meter       tick      time_s  measure  meter  grouping")
    for m in tm.meters:
        meas, _ = tm.ticks_to_measure_beat(m.tick)
        out.append(f"      {m.tick:>10d} {float(tm.ticks_to_seconds(m.tick)):>11.3f} {meas:>8d}  {m.text:>5}  "
                   f"{'+'.join(map(str, m.grouping))}")
    if tm.markers:
        out.append("")
        out.append("marker      tick      time_s  measure   beat  text")
        for k in tm.markers:
            meas, beat = tm.ticks_to_measure_beat(k.tick)
            out.append(f"{k.kind:<6}{k.tick:>10d} {float(tm.ticks_to_seconds(k.tick)):>11.3f} {meas:>8d} {beat:>6.2f}  {k.text}")
    out.append("")
    out.append("measure   start_s  duration_s  meter      bpm")
    for ms in tm.measures:
        flag = "  (short)" if ms.short else ""
        out.append(f"{ms.index:>7d} {ms.start_s:>9.3f} {ms.duration_s:>11.3f}  {ms.numerator:>2d}/{ms.denominator:<2d} "
                   f"{ms.bpm:>8.2f}{flag}")
    return "\n".join(out)
