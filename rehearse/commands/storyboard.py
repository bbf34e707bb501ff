"""Storyboard and spike sheets of a show's group motion.

  rehearse storyboard show.json -o board.pdf          one PDF: the running order, a page per section,
                                                      a spike sheet per dancer
  rehearse storyboard show.json -o board.pdf --png    and the same pages as board-01.png, board-02.png, ...
  rehearse storyboard show.json -o board.png          only the PNG pages
  rehearse storyboard show.json -o - > board.pdf      the PDF on stdout (SHOW.json may be - too)

Each section page shows the stage from above with the audience at the bottom
(stage left on the right, as the house sees it): wings, the centre line and a
1 m spike grid; dancers as coloured circles with a triangle for their facing;
their paths with a dot on every count and the measure number on each downbeat.
Each spike sheet lists a dancer's marks: measure and count, metres from the
centre line and the downstage edge, facing, and where to go next.  The plan
is re-evaluated from the show's formations and segments.

JSON contract (--json): {"show": str, "files": [path, ...] (the PDF first), "pages": int,
  "sections": int, "spike_sheets": int, "warnings": int (feasibility warnings of the plan)}
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
from collections.abc import Iterator
from pathlib import Path

from ..errors import RehearseError
from ..files import output_file, staging
from ..progress import progress
from ..render.storyboard import render
from ..stage.plan import evaluate
from .plan import limits_from_config
from .streams import is_stdio, load_show_arg, only_one_stdin, only_one_stdout, writable, writes

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json", help="the show (- for stdin)")
    writes(parser.add_argument("-o", "--output", required=True, metavar="BOARD.pdf|BOARD.png",
                        help="the storyboard: PDF, or PNG pages; - for the PDF on stdout"))
    parser.add_argument("--png", action="store_true", help="also write every page as PNG beside the PDF")
    parser.add_argument("--dpi", type=int, default=110, help="PNG resolution (default 110)")
    parser.add_argument("--config", metavar="FILE.toml", help="limits for the warnings ([dancers]; - for stdin)")
    parser.add_argument("--json", action="store_true", help="print what was written as JSON (contract above)")


def run(args: argparse.Namespace) -> int:
    to_stdout = is_stdio(args.output)
    if not to_stdout and not args.output.lower().endswith((".pdf", ".png")):
        raise RehearseError(f"{args.output}: the storyboard is written as .pdf or .png")
    if to_stdout and args.png:
        raise RehearseError("-o - writes the PDF to stdout; --png pages need a file name (-o board.pdf --png)")
    only_one_stdout(**{"-o -": to_stdout, "--json": args.json})
    only_one_stdin(SHOW=args.show, **{"--config": args.config})
    show = load_show_arg(args.show)
    name = "<stdin>" if is_stdio(args.show) else args.show
    if not show.segments:
        raise RehearseError(f"{name}: no motion segments to draw; add formations and segments first")
    plan = evaluate(show, limits=limits_from_config(args.config))
    with _pages_into(args.output) as out, progress("storyboard", unit="page") as bar:
        files = render(show, plan, out, png=args.png, dpi=args.dpi, progress=bar.callback)
    if not to_stdout:
        files = [Path(args.output).with_name(f.name) for f in files]
    shown = ["<stdout>"] if to_stdout else [str(f) for f in files]
    pages = 1 + len(show.segments) + len(show.dancers)
    if args.json:
        print(json.dumps({"show": name, "files": shown, "pages": pages, "sections": len(show.segments),
                          "spike_sheets": len(show.dancers), "warnings": len(plan.warnings)}))
        return 0
    line = (f"{name}: running order, {len(show.segments)} section pages, {len(show.dancers)} spike sheets -> "
            + ", ".join(shown[:3]) + (f" ... ({len(shown)} files)" if len(shown) > 3 else ""))
    if to_stdout:
        log.info(line)
    else:
        print(line)
    return 0


@contextlib.contextmanager
def _pages_into(output: str) -> Iterator[str]:
    """Where :func:`render` writes: for a named file, a temporary folder beside it whose pages (the PDF
    and ``NAME-NN.png``) are moved into place only when every page is drawn; an error leaves none."""
    if is_stdio(output):
        with writable(output, ".pdf") as out:
            yield out
        return
    target = output_file(output)
    with staging(target.parent) as tmp:  # every page, or none: a full disk leaves no half board
        yield str(tmp / target.name)
