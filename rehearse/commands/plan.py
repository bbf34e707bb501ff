"""Plan the group motion of a show: where every dancer is at every measure end, and what cannot work.

  rehearse plan show.json                 a table per measure and the warnings
  rehearse plan show.json --json          {"dancers", "measures", "warnings"} for other tools
  rehearse plan show.json --fps 60        sample the stored plan at 60 Hz (default 30)

The show's formations and motion segments (fixed formations, boundary
transitions, sketched paths, procedural rules) are evaluated over the song's
measures; the result is written into the show as its derived plan (use
--dry-run to leave the file alone).  Positions are metres from the centre line
(x, stage left positive) and the downstage edge (y); facing is degrees,
0 = the audience, 90 = stage left.  Measure ``index`` m is the end of measure m
(index 0: the downbeat of measure 1, where everyone starts).  Warnings (speed,
collision, near_miss, off_stage, wing) name the dancer, the measure, the value and
the limit; near_miss is clearance between bodies (centre distance minus both radii).
"""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json")
    parser.add_argument("--json", action="store_true", help="print the plan as JSON (dancers, measures, warnings)")
    parser.add_argument("--fps", type=float, default=30.0, help="samples per second of the stored plan (default 30)")
    parser.add_argument("--config", metavar="FILE.toml", help="limits: [dancers] radius, near_miss, max_speed")
    parser.add_argument("--dry-run", action="store_true", help="do not write the plan into the show")


def limits_from_config(path: str | None):
    """Feasibility limits from the configuration's ``[dancers]`` table."""
    from ..config import load_config
    from ..stage.feasibility import Limits

    cfg = load_config(path)
    d = cfg.data.get("dancers", {})
    return Limits(radius=float(d.get("radius", 0.35)), speed_limit=float(d.get("max_speed", 3.0)),
                  near_miss=float(d.get("near_miss", 0.6)))


def run(args: argparse.Namespace) -> int:
    from ..show.document import load_show, save_show
    from ..stage.plan import evaluate, plan_json

    show = load_show(args.show)
    plan = evaluate(show, fps=args.fps, limits=limits_from_config(args.config))
    if not args.dry_run:
        show.plan = plan_json(plan, stored=True)
        save_show(show, args.show)
    out = plan_json(plan)
    if args.json:
        json.dump(out, sys.stdout, separators=(",", ":"))
        sys.stdout.write("\n")
        return 0
    ids = out["dancers"]
    print(f"{args.show}: {len(ids)} dancers, {len(out['measures']) - 1} measures, "
          f"{len(out['warnings'])} warnings" + ("" if args.dry_run else "; plan written into the show"))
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
    return 0
