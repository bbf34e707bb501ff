"""Planned versus tracked, measure by measure: who was off their mark, who was late, who swapped.

  rehearse compare show.json tracked.csv -o report/
  rehearse compare show.json tracked.csv -o report/ --offset 12.5 --tolerance 0.4
  rehearse track ... -o - | rehearse compare show.json - -o report/ --json      (- : stdin)

SHOW.json must hold a plan (`rehearse plan SHOW.json --write`); tracked.csv is what
`rehearse track ... --show SHOW.json` writes (time_s,id,x,y,confidence, ids =
the show's dancer ids).  --offset says where the video starts on the show's
clock (s): tracked time 0 is show time OFFSET; --offset auto finds it by laying
the tracks over the plan (for videos from elsewhere).  Rows tracked from a cue run's
footage (`rehearse cues run --camera SOURCE --video FOLDER`, then `rehearse track FOLDER`) carry
show_s, the show time of each frame from the clock that fired the cues: those need no offset,
and "timing: the video's show-clock stamps" is said (an --offset given still shifts them).
Each dancer's lag_s is how far behind the plan they ran (s, negative = early), which only
the stamps measure absolutely: --offset auto takes the cast's average lag for the video's start.

For every dancer at every measure end: the offset from the planned mark (m), the
lateness (how long after the measure end the mark was reached), swaps (two
dancers on each other's marks) and near-misses (two dancers closer than --near
where the plan keeps them apart).

The report folder gets index.html (open it in a browser: summary table, the
paths over the stage, error over time per dancer, measure-by-measure grid),
the PNGs it shows, and compare.json with the numbers; --json prints the same object on stdout.

JSON contract (compare.json, --json):
  {"dancers": {"d1": {"mean_error_m", "max_error_m", "late_measures": [...], ...}},
   "measures": [{"index", "time_s", "errors": {"d1": m}, "late": [...]}], "swaps": [...], "near_misses": [...],
   "settings": {"tolerance_m", "late_s", "max_gap_s", "near_m", ...}}
"""

from __future__ import annotations

import argparse
import json
import logging
import math

from ..progress import progress
from ..show.plan import StoredPlan
from ..track.compare import CompareError, Track, estimate_offset, read_tracked_csv, tracked_on_show_clock
from ..track.report import build_report, summary
from .streams import is_stdio, load_show_arg, only_one_stdin, readable

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json", help="the show, with its plan stored (- for stdin)")
    parser.add_argument("tracked", metavar="tracked.csv", help="time_s,id,x,y[,confidence] rows (- for stdin)")
    parser.add_argument("-o", "--out", required=True, metavar="FOLDER", help="folder for index.html, PNGs, compare.json (e.g. report/)")
    parser.add_argument("--offset", default=None, metavar="S|auto",
                        help="show time (s) of tracked time 0 (default: the video's show-clock stamps when the rows "
                             "have show_s, else 0: the video starts with the show); "
                             "'auto' finds the offset that lays the tracks over the plan best")
    parser.add_argument("--tolerance", type=float, default=0.3, metavar="M",
                        help="how close (m) counts as on the mark (default 0.3)")
    parser.add_argument("--late", type=float, default=0.25, metavar="S",
                        help="reaching a mark more than S seconds after its measure end is late (default 0.25)")
    parser.add_argument("--near", type=float, default=0.5, metavar="M",
                        help="two dancers closer than M metres, where the plan keeps them apart, is a near-miss")
    parser.add_argument("--max-gap", type=float, default=0.5, metavar="S",
                        help="a tracking gap longer than S seconds leaves a mark unknown (default 0.5)")
    parser.add_argument("--json", action="store_true", help="print compare.json's numbers on stdout (contract above)")


def _offset(text: str | None, plan: StoredPlan, tracked: dict[str, Track], stamped: bool = False) -> tuple[float, str, str]:
    """``--offset``: seconds, ``auto`` (estimated from the tracks and the show's ``plan``), or None (the rows'
    show-clock stamps when ``stamped``, else 0).  Returns (offset s, timing kind, the line that says it)."""
    if text is None:
        if stamped:
            return 0.0, "stamps", "timing: the video's show-clock stamps"
        return 0.0, "offset", "timing: --offset 0 (the video starts with the show)"
    if text.strip().lower() == "auto":
        offset, err = estimate_offset(plan, tracked)
        return offset, "auto", (f"timing: --offset auto: {offset:.3f} s, found by laying the tracks over the plan "
                                f"(mean distance {err * 100:.0f} cm there)" + ("; the rows' show-clock stamps are not used" if stamped else ""))
    try:
        v = float(text)
    except ValueError:
        raise CompareError(f"--offset {text!r}: expected seconds or auto") from None
    if not math.isfinite(v):
        raise CompareError(f"--offset {text!r}: expected a finite number of seconds")
    return v, "offset", f"timing: --offset {v:g} s" + (" on top of the rows' show-clock stamps" if stamped else "")


def run(args: argparse.Namespace) -> int:
    for name, v in (("--tolerance", args.tolerance), ("--near", args.near), ("--max-gap", args.max_gap)):
        if not v > 0:
            raise CompareError(f"{name}: expected a positive number, got {v}")
    if not args.late >= 0:
        raise CompareError(f"--late: expected seconds ≥ 0, got {args.late}")
    only_one_stdin(SHOW=args.show, **{"tracked.csv": args.tracked})
    show = load_show_arg(args.show)
    name = "<stdin>" if is_stdio(args.show) else args.show
    if not show.plan:
        raise CompareError(f"{name}: no plan stored; run `rehearse plan {args.show} --write` first")
    log.info(f"compare: reading {args.tracked}")
    with readable(args.tracked, ".csv") as path:
        tracked = read_tracked_csv(path)
        stamped = tracked_on_show_clock(path)
    offset, timing, said = _offset(args.offset, show.plan, tracked, stamped)
    log.info(f"compare: {said}")
    log.info(f"compare: {len(tracked)} tracks; drawing the report")
    with progress("compare", unit="step") as bar:
        res = build_report(show, tracked, args.out, offset_s=offset, progress=bar.callback, tolerance_m=args.tolerance,
                           late_s=args.late, max_gap_s=args.max_gap, near_m=args.near, timing=timing)
    line = f"{args.out}: {summary(res)}; {said}; open {args.out.rstrip('/')}/index.html"
    if args.json:
        print(json.dumps(res))
        log.info(line)
    else:
        print(line)
    return 0
