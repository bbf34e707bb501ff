"""The 2D plan animated, as a video.

  rehearse preview show.json -o plan.mp4            at 30 frames per second
  rehearse preview show.json -o plan.mp4 --fps 25 --scale 80

Dancers are coloured circles with a triangle for their facing and a one-second
trail, on the stage as the house sees it (audience at the bottom).  The caption
shows the clock, the measure and count, and the segments running.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json")
    parser.add_argument("-o", "--output", required=True, metavar="PLAN.mp4")
    parser.add_argument("--fps", type=float, default=30.0, help="frames per second (default 30)")
    parser.add_argument("--scale", type=float, default=60.0, help="pixels per metre (default 60)")
    parser.add_argument("--config", metavar="FILE.toml", help="limits ([dancers] radius)")


def run(args: argparse.Namespace) -> int:
    from ..errors import RehearseError
    from ..show.document import load_show
    from ..stage.plan import evaluate
    from ..stage.preview import write_video
    from .plan import limits_from_config

    if not args.output.lower().endswith(".mp4"):
        raise RehearseError(f"{args.output}: the preview is written as .mp4")
    if not 1 <= args.fps <= 120 or not 10 <= args.scale <= 400:
        raise RehearseError("--fps must be 1..120 and --scale 10..400 pixels per metre")
    show = load_show(args.show)
    plan = evaluate(show, fps=args.fps, limits=limits_from_config(args.config))
    n = write_video(show, plan, args.output, args.scale)
    print(f"{args.show}: {n} frames at {args.fps:g} fps -> {args.output}")
    return 0
