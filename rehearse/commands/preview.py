"""The 2D plan animated, as a video, with the song under it when you give one.

  rehearse preview show.json -o plan.mp4            at 30 frames per second
  rehearse preview show.json -o plan.mp4 --fps 25 --scale 80
  rehearse preview show.json -o plan.mp4 --audio song.wav   with the recording as sound
  rehearse preview show.json -o plan.mp4 --audio song.mid   the MIDI rendered with fluidsynth first

Dancers are coloured circles with a triangle for their facing and a one-second
trail, on the stage as the house sees it (audience at the bottom).  The caption
shows the clock, the measure and count, and the segments running.

With --audio the recording (WAV, FLAC, OGG, MP3, ...) or a MIDI file rendered
through fluidsynth and a General MIDI soundfont is muxed in as AAC (ffmpeg),
lined up so that the frame at song time t plays the sound at t; the sound track
is exactly as long as the picture (padded with silence, or cut).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json")
    parser.add_argument("-o", "--output", required=True, metavar="PLAN.mp4")
    parser.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    parser.add_argument("--scale", type=float, default=60.0, help="pixels per metre (default 60)")
    parser.add_argument("--config", metavar="FILE.toml", help="limits ([dancers] radius)")
    parser.add_argument("--audio", metavar="SONG.wav|SONG.mid",
                        help="mux this recording (or MIDI, rendered with fluidsynth) in as the sound")


def write_preview(show, plan, output: str | Path, scale: float = 60.0, audio: str | Path | None = None) -> str:
    """Write the plan video (MP4) to ``output``, with ``audio`` (a recording or a MIDI file) muxed in.

    Returns a one-line summary.  Raises AudioError (one line) for an audio file
    that cannot be read or rendered, before any video is written.
    """
    import sys
    import tempfile

    from ..music.audio import mux_audio, recording_for
    from ..music.song import MIDI_SUFFIXES
    from ..stage.preview import write_video

    out = Path(output)
    if audio is None:
        n = write_video(show, plan, out, scale)
        return f"{n} frames at {plan.fps:g} fps -> {out}"
    with tempfile.TemporaryDirectory(prefix="rehearse-preview-", dir=out.parent if out.parent.is_dir() else None) as tmp:
        if Path(audio).suffix.lower() in MIDI_SUFFIXES and Path(audio).is_file():
            print(f"rendering {audio} with fluidsynth ...", file=sys.stderr)
        wav = recording_for(audio, tmp)  # before the video: a bad --audio fails fast
        silent = Path(tmp) / "picture.mp4"
        n = write_video(show, plan, silent, scale)
        first_s = float(plan.times[plan.grid_frame[0]]) if len(plan.grid_frame) else 0.0
        mux_audio(silent, wav, out, offset_s=max(first_s, 0.0), duration_s=n / plan.fps)
    return f"{n} frames at {plan.fps:g} fps with the sound of {audio} -> {out}"


def run(args: argparse.Namespace) -> int:
    from ..errors import RehearseError
    from ..show.document import load_show
    from ..stage.plan import evaluate
    from .plan import limits_from_config

    if not args.output.lower().endswith(".mp4"):
        raise RehearseError(f"{args.output}: the preview is written as .mp4")
    if not 1 <= args.fps <= 120 or not 10 <= args.scale <= 400:
        raise RehearseError("--fps must be 1..120 and --scale 10..400 pixels per metre")
    show = load_show(args.show)
    plan = evaluate(show, fps=args.fps, limits=limits_from_config(args.config))
    print(f"{args.show}: {write_preview(show, plan, args.output, args.scale, args.audio)}")
    return 0
