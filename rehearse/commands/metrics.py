"""Measure the quality of a dancer's BVH against the song's measures (and the plan).

  rehearse metrics synth/d1.bvh --song song.mid
  rehearse metrics synth/d1.bvh --song song.mid --plan show.json --dancer d1 --json

The BVH's frame 0 is the first measure's downbeat (as `rehearse synth` writes it).
Measures, all independent of the frame rate:

  foot skate           by the standard definition (PhysDiff, Yuan et al. 2023; GMD; MDM):
                       horizontal speed of each foot joint between adjacent frames while it
                       is within 2 % of body height of its own lowest level (height alone
                       decides contact, so a sliding foot cannot drop out), cm/s: median and
                       p95 for the dancer and per measure, the sliding share (grounded
                       frames over 10 cm/s), the worst measures; the source clips' figures
                       as danced beside them (from synth-report.json)
  join discontinuity   largest joint move into or out of each measure-boundary frame (m),
                       against the as-danced source p95: the 95th percentile of the
                       frame-to-frame change of the clips this dancer uses, retimed as the
                       show dances them (same speed factor, same output frame rate; from
                       synth-report.json beside the BVH, or --report), else of this
                       motion's own change away from the boundaries.  The clips' p95 as
                       recorded (their own tempo and frames) is shown beside it: a take at
                       94 bpm danced at 138 changes ~1.47x as much per frame, joins or not
  path error           root position at each measure end against the plan (m), with
                       --plan SHOW.json --dancer ID (the show's stored plan)
  clip alignment       where each clip starts against its measure start, in frames
                       (clip starts come from the synthesis report)
  root speed           m/s, the fastest frame and the 99.9th percentile; a body does not exceed 6

--json prints one JSON object (the same names as synth-report.json uses).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from ..motion.bvh import read_bvh
from ..motion.kinematics import parse_up_axis
from ..music.timeline import TempoMap
from ..show.document import Show, load_show
from ..synth.quality import MetricsError, QualitySettings, dancer_quality, song_bounds
from .songopts import add_tempo_arguments, tempo_map_from_args
from .streams import is_stdio, only_one_stdin, read_text_arg, readable


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bvh", metavar="DANCER.bvh", help="a dancer's motion, frame 0 on the first downbeat ('-': stdin)")
    add_tempo_arguments(parser)
    parser.add_argument("--plan", metavar="SHOW.json", help="the show whose stored plan gives the targets "
                        "(and its song when --song is not given; - for stdin)")
    parser.add_argument("--dancer", metavar="ID", help="which dancer of --plan this BVH is (default: the file name)")
    parser.add_argument("--report", metavar="synth-report.json",
                        help="the synthesis report (default: synth-report.json beside the BVH, if there; - for stdin)")
    parser.add_argument("--up", metavar="AXIS", help="up axis, e.g. y or -z (default: from the skeleton)")
    parser.add_argument("--scale", type=float, metavar="M", help="metres per file unit (default: from the height)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def compute(args: argparse.Namespace) -> dict[str, Any]:
    """The metrics the options ask for, as plain data."""
    only_one_stdin(bvh=args.bvh, plan=args.plan, song=getattr(args, "song", None), report=args.report)
    with readable(args.bvh, ".bvh") as path:  # `-`: the BVH comes on stdin
        motion = read_bvh(path)
    show = None
    if args.plan:
        with readable(args.plan, ".json") as path:
            show = load_show(path)
    has_song = bool(getattr(args, "song", None)) or args.bpm is not None
    tm = tempo_map_from_args(args) if has_song or show is None else show.music.tempo_map
    try:
        up = parse_up_axis(args.up) if args.up else None
    except ValueError as exc:
        raise MetricsError(f"--up: {exc}") from None
    bounds = song_bounds(motion, tm, str(args.bvh))
    dancer = args.dancer or Path(args.bvh).stem
    synth = _synth_report(args, dancer)
    return dancer_quality(motion, bounds, file=str(args.bvh), dancer=dancer, synth=synth,
                          settings=QualitySettings(up=up, metres_per_unit=args.scale),
                          targets=None if show is None else _targets(args, show, dancer, tm))


def _synth_report(args: argparse.Namespace, dancer: str) -> dict[str, Any] | None:
    """The dancer's entry of --report (default: synth-report.json beside the BVH, if there; ``-``: stdin)."""
    beside = None if is_stdio(args.bvh) else Path(args.bvh).with_name("synth-report.json")  # stdin: no "beside"
    report_path = Path(args.report) if args.report else beside
    if is_stdio(args.report):  # `--report -`: the report's JSON on stdin
        try:
            entry = json.loads(read_text_arg("-", "JSON")[0]).get("dancers", {}).get(dancer)
        except (ValueError, AttributeError):
            raise MetricsError("--report -: <stdin> is not a synthesis report (JSON with \"dancers\")") from None
        return entry
    if report_path is not None and report_path.is_file():
        entry = json.loads(report_path.read_text(encoding="utf-8")).get("dancers", {}).get(dancer)
        return entry
    if args.report:
        raise MetricsError(f"--report {args.report}: no such file")
    return None


def _targets(args: argparse.Namespace, show: Show, dancer: str, tm: TempoMap) -> np.ndarray:
    """The plan's (x, y, bearing) of ``dancer`` at every measure boundary of --plan's show."""
    if dancer not in show.dancer_ids:
        raise MetricsError(f"--plan {args.plan}: no dancer {dancer!r}; give --dancer (dancers: "
                           f"{', '.join(show.dancer_ids[:8])})")
    targets = show.plan.marks(dancer, tm.measure_count) if show.plan is not None else None
    if targets is None:
        raise MetricsError(f"--plan {args.plan}: the show has no stored plan for {dancer}; run `rehearse plan {args.plan} --write`")
    return targets


def run(args: argparse.Namespace) -> int:
    out = compute(args)
    if args.json:
        print(json.dumps(out, separators=(",", ":")))
        return 0
    ref = out["reference_change_p95_m"]
    print(f"{out['file']}: {out['frames']} frames at {out['fps']:g} fps, {out['measures']} measures")
    src, src95 = out.get("source_foot_skate_cm_s"), out.get("source_foot_skate_p95_cm_s")
    print(f"  foot skate          {out['foot_skate_cm_s']:.1f} cm/s median, {out['foot_skate_p95_cm_s']:.1f} p95, "
          f"{out['sliding_share']:.1%} of grounded frames over 10 cm/s"
          + (f" (sources as danced {src:.1f}, {src95:.1f} p95)" if src is not None and src95 is not None else ""))
    rows = sorted(enumerate(out["foot_skate_per_measure"], start=1), key=lambda r: -r[1]["p95_cm_s"])[:3]
    print("  worst measures      " + ", ".join(f"{m}: {r['p95_cm_s']:.1f} p95, {r['median_cm_s']:.1f} median"
                                             for m, r in rows) + " (cm/s)")
    line = f"  worst join          {out['join_discontinuity_max_m'] * 100:.1f} cm"
    if ref:
        raw, factor = out.get("source_change_p95_as_recorded_m"), out.get("source_speed_factor")
        also = f"; as recorded {raw * 100:.1f} cm, danced {factor:.2f}x as fast" if raw and factor else ""
        line += f" (p95 of {out['reference']}: {ref * 100:.1f} cm{also})"
    print(line)
    print(f"  root speed          {out['max_root_speed_m_s']:.2f} m/s at most, {out['root_speed_p999_m_s']:.2f} p99.9 "
          f"(a body: < {out['root_speed_limit_m_s']:g})")
    if "path_error_max_m" in out:
        print(f"  worst path error    {out['path_error_max_m'] * 100:.1f} cm at a measure end")
    if "clip_alignment_max_frames" in out:
        print(f"  clip starts         within {out['clip_alignment_max_frames']:.2f} frame of their measure")
    return 0
