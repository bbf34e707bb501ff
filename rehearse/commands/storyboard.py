"""Storyboard and spike sheets of a show's group motion.

  rehearse storyboard show.json -o board.pdf          one PDF: the running order, a page per section,
                                                      a spike sheet per dancer
  rehearse storyboard show.json -o board.pdf --png    and the same pages as board-01.png, board-02.png, ...
  rehearse storyboard show.json -o board.png          only the PNG pages

Each section page shows the stage from above with the audience at the bottom
(stage left on the right, as the house sees it): wings, the centre line and a
1 m spike grid; dancers as coloured circles with a triangle for their facing;
their paths with a dot on every count and the measure number on each downbeat.
Each spike sheet lists a dancer's marks: measure and count, metres from the
centre line and the downstage edge, facing, and where to go next.  The plan
is re-evaluated from the show's formations and segments.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json")
    parser.add_argument("-o", "--output", required=True, metavar="BOARD.pdf|BOARD.png")
    parser.add_argument("--png", action="store_true", help="also write every page as PNG beside the PDF")
    parser.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    parser.add_argument("--config", metavar="FILE.toml", help="limits for the warnings ([dancers])")


def run(args: argparse.Namespace) -> int:
    from ..errors import RehearseError
    from ..show.document import load_show
    from ..stage.plan import evaluate
    from ..stage.storyboard import render
    from .plan import limits_from_config

    if not args.output.lower().endswith((".pdf", ".png")):
        raise RehearseError(f"{args.output}: the storyboard is written as .pdf or .png")
    show = load_show(args.show)
    if not show.segments:
        raise RehearseError(f"{args.show}: no motion segments to draw; add formations and segments first")
    plan = evaluate(show, limits=limits_from_config(args.config))
    files = render(show, plan, args.output, png=args.png, dpi=args.dpi)
    print(f"{args.show}: running order, {len(show.segments)} section pages, {len(show.dancers)} spike sheets -> "
          + ", ".join(str(f) for f in files[:3]) + (f" ... ({len(files)} files)" if len(files) > 3 else ""))
    return 0
