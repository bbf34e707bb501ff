"""The 2D plan animated, as a video, with the song under it when you give one.

  rehearse preview show.json -o plan.mp4            at 30 frames per second
  rehearse preview show.json -o plan.mp4 --fps 25 --scale 80
  rehearse preview show.json -o plan.mp4 --audio song.wav   with the recording as sound
  rehearse preview show.json -o plan.mp4 --audio song.mid   the MIDI rendered with fluidsynth first
  rehearse preview - -o - < show.json > plan.mp4             stdin and stdout (--audio - too)

Dancers are coloured circles with a triangle for their facing and a one-second
trail, on the stage as the house sees it (audience at the bottom).  The caption
shows the clock, the measure and count, and the segments running.

With --audio the recording (WAV, FLAC, OGG, MP3, ...) or a MIDI file rendered
through fluidsynth and a General MIDI soundfont is muxed in as AAC (ffmpeg),
lined up so that the frame at song time t plays the sound at t; the sound track
is exactly as long as the picture (padded with silence, or cut).

JSON contract (--json): {"show": str, "output": str, "frames": int, "fps": float,
  "duration_s": float, "audio": str | null}
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import tempfile
from collections.abc import Callable
from pathlib import Path

from ..errors import RehearseError
from ..music.formats import MIDI_SUFFIXES
from ..progress import progress
from ..render.plan_video import write_video
from ..render.sound import mux_audio, recording_for
from ..show.document import Show
from ..stage.plan import Plan, evaluate
from .plan import limits_from_config
from .streams import is_stdio, load_show_arg, only_one_stdin, only_one_stdout, readable, writable, writes

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json", help="the show (- for stdin)")
    writes(parser.add_argument("-o", "--output", required=True, metavar="PLAN.mp4", help="the video (- for stdout)"))
    parser.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    parser.add_argument("--scale", type=float, default=60.0, help="pixels per metre (default 60)")
    parser.add_argument("--config", metavar="FILE.toml", help="limits ([dancers] radius; - for stdin)")
    parser.add_argument("--audio", metavar="SONG.wav|SONG.mid",
                        help="mux this recording (or MIDI, rendered with fluidsynth) in as the sound (- for stdin)")
    parser.add_argument("--json", action="store_true", help="print what was written as JSON (contract above)")


def write_preview(show: Show, plan: Plan, output: str | Path, scale: float = 60.0, audio: str | Path | None = None,
                  progress: Callable[[int, int], None] | None = None) -> tuple[str, int]:
    """Write the plan video (MP4) to ``output``, with ``audio`` (a recording or a MIDI file) muxed in.

    Returns a one-line summary and the number of frames; ``progress(frames done, frames)``
    follows the video.  Raises AudioError (one line) for an audio file that cannot be read
    or rendered, before any video is written.
    """
    out = Path(output)
    if audio is None:
        n = write_video(show, plan, out, scale, progress)
        return f"{n} frames at {plan.fps:g} fps -> {out}", n
    with tempfile.TemporaryDirectory(prefix="rehearse-preview-", dir=out.parent if out.parent.is_dir() else None) as tmp:
        if Path(audio).suffix.lower() in MIDI_SUFFIXES and Path(audio).is_file():
            log.info(f"rendering {audio} with fluidsynth ...")
        wav = recording_for(audio, tmp)  # before the video: a bad --audio fails fast
        silent = Path(tmp) / "picture.mp4"
        n = write_video(show, plan, silent, scale, progress)
        first_s = float(plan.times[plan.grid_frame[0]]) if len(plan.grid_frame) else 0.0
        mux_audio(silent, wav, out, offset_s=max(first_s, 0.0), duration_s=n / plan.fps)
    return f"{n} frames at {plan.fps:g} fps with the sound of {audio} -> {out}", n


def run(args: argparse.Namespace) -> int:
    to_stdout = is_stdio(args.output)
    if not to_stdout and not args.output.lower().endswith(".mp4"):
        raise RehearseError(f"{args.output}: the preview is written as .mp4")
    if not 1 <= args.fps <= 120 or not 10 <= args.scale <= 400:
        raise RehearseError("--fps must be 1..120 and --scale 10..400 pixels per metre")
    only_one_stdin(SHOW=args.show, **{"--audio": args.audio, "--config": args.config})
    only_one_stdout(**{"-o -": to_stdout, "--json": args.json})
    show = load_show_arg(args.show)
    name = "<stdin>" if is_stdio(args.show) else args.show
    plan = evaluate(show, fps=args.fps, limits=limits_from_config(args.config))
    with (readable(args.audio) if args.audio else contextlib.nullcontext()) as audio, writable(args.output, ".mp4") as out, \
            progress("preview", total=len(plan.grid_frame), unit="frame") as bar:
        line, frames = write_preview(show, plan, out, args.scale, audio, progress=bar.callback)
    shown = "<stdout>" if to_stdout else args.output
    line = line.replace(str(out), shown)  # the file the user named, not the one written and renamed
    if is_stdio(args.audio):
        line = line.replace(str(audio), "<stdin>")
    if args.json:
        print(json.dumps({"show": name, "output": shown, "frames": frames, "fps": plan.fps,
                          "duration_s": frames / plan.fps, "audio": "<stdin>" if is_stdio(args.audio) else args.audio}))
        return 0
    if to_stdout:
        log.info(f"{name}: {line}")
    else:
        print(f"{name}: {line}")
    return 0

