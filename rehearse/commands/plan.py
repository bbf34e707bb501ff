"""Plan the group motion of a show: where every dancer is at every measure end, and what cannot work.

  rehearse plan show.json                 a table per measure and the warnings
  rehearse plan show.json --json          {"dancers", "measures", "warnings"} for other tools
  rehearse plan show.json --write         store the plan in show.json (the old file kept as show.json.bak)
  rehearse plan show.json -o planned.json the show with its plan, into another file (- for stdout)
  rehearse plan show.json --fps 60 --write   store the plan sampled at 60 Hz (default 30)

The show's formations and motion segments (fixed formations, boundary
transitions, sketched paths, procedural rules) are evaluated over the song's
measures.  Reading the plan never changes the show: it is stored (as the show's
derived plan, which `compare`, `track --live` and the interface read) only with
--write or -o.  SHOW.json may be - (stdin).  Positions are metres from the centre line
(x, stage left positive) and the downstage edge (y); facing is degrees,
0 = the audience, 90 = stage left.  Measure ``index`` m is the end of measure m
(index 0: the downbeat of measure 1, where everyone starts).  Warnings (speed,
collision, near_miss, off_stage, wing) name the dancer, the measure, the value and
the limit; near_miss is clearance between bodies (centre distance minus both radii).

JSON contract (--json): {"dancers": [id, ...], "measures": [{"index": int, "time_s": float,
  "positions": {id: [x_m, y_m, facing_deg]}}], "warnings": [{"kind", "dancer", "measure", "value",
  "limit", "message"}]}
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

from ..errors import RehearseError
from ..show.document import Show, dumps_show, save_show, validate
from ..stage.feasibility import Limits
from ..stage.plan import Plan, evaluate, plan_json, stored_plan
from .streams import is_stdio, load_config_arg, load_show_arg, only_one_stdin, only_one_stdout, write_bytes, writes

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json", help="the show (- for stdin)")
    parser.add_argument("--json", action="store_true", help="print the plan as JSON (contract above)")
    parser.add_argument("--fps", type=float, default=30.0, help="samples per second of the stored plan (default 30)")
    parser.add_argument("--config", metavar="FILE.toml",
                        help="limits: [dancers] radius, near_miss, max_speed (- for stdin)")
    parser.add_argument("--write", action="store_true", help="store the plan in SHOW.json (the old file as .bak)")
    writes(parser.add_argument("-o", "--output", metavar="OUT.json", help="write the show with its plan here (- for stdout)"))
    parser.add_argument("--dry-run", action="store_true", help=argparse.SUPPRESS)  # the default now; old scripts


def limits_from_config(path: str | None) -> Limits:
    """Feasibility limits from the configuration's ``[dancers]`` table (radius and near_miss m, max_speed m/s)."""
    cfg = load_config_arg(path)  # `-`: the TOML on stdin
    d = cfg.data.get("dancers", {})
    return Limits(radius=float(d.get("radius", 0.35)), speed_limit=float(d.get("max_speed", 3.0)),
                  near_miss=float(d.get("near_miss", 0.6)))


def run(args: argparse.Namespace) -> int:
    if args.write and is_stdio(args.show):
        raise RehearseError("--write stores the plan in the show file, and this show came from stdin: use -o FILE or -o -")
    if args.write and args.output:
        raise RehearseError("--write stores the plan in SHOW.json itself; -o writes another file: give one of them")
    if args.dry_run and (args.write or args.output):
        raise RehearseError("--dry-run writes nothing; it cannot go with --write or -o")
    to_stdout = is_stdio(args.output)
    only_one_stdout(**{"-o -": to_stdout, "--json": args.json})
    only_one_stdin(SHOW=args.show, **{"--config": args.config})
    show = load_show_arg(args.show)
    t0 = time.perf_counter()
    plan = evaluate(show, fps=args.fps, limits=limits_from_config(args.config))
    log.debug(f"evaluated the plan in {time.perf_counter() - t0:.2f} s: {len(plan.times)} samples at {args.fps:g} fps")
    written = _store(show, plan, args.show if args.write else args.output) if args.write or args.output else ""
    out = plan_json(plan)
    if args.json:
        json.dump(out, sys.stdout, separators=(",", ":"))
        sys.stdout.write("\n")
        return 0
    if to_stdout:  # the show went to stdout; the table would spoil it
        return 0
    _print_table(out, "<stdin>" if is_stdio(args.show) else args.show, written)
    return 0


def _store(show: Show, plan: Plan, path: str) -> str:
    """The show with its plan written to ``path`` (``-``: stdout); returns where it went."""
    show.plan = stored_plan(plan)
    if is_stdio(path):
        text = dumps_show(show)
        validate(json.loads(text), "<stdout>")
        write_bytes("-", text.encode("utf-8"))
        return "stdout"
    written = str(save_show(show, path))
    log.info(f"wrote {written}: the show with its plan")
    return written


def _print_table(out: dict, name: str, written: str) -> None:
    """The plan as a table: every dancer's x,y@facing at every measure end, then the warnings."""
    ids = out["dancers"]
    print(f"{name}: {len(ids)} dancers, {len(out['measures']) - 1} measures, "
          f"{len(out['warnings'])} warnings" + (f"; plan written into {written}" if written else ""))
    width = max((len(d) for d in ids), default=2)
    print(f"{'end of':>7} {'time':>8}  " + "  ".join(f"{d:>{max(width, 17)}}" for d in ids))
    col = max(width, 17)

    def cell(x: float, y: float, f: float) -> str:
        return f"{x:+.2f},{y:.2f}@{f:4.0f}"

    for m in out["measures"]:
        cells = "  ".join(f"{cell(*m['positions'][d]):>{col}}" for d in ids)
        print(f"{m['index']:>7} {m['time_s']:>7.2f}s  {cells}")
    for w in out["warnings"]:
        print(f"warning: {w['kind']}: {w['message']}")
