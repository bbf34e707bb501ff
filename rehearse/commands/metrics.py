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

from ..errors import RehearseError
from .songopts import add_tempo_arguments, tempo_map_from_args


class MetricsError(RehearseError, ValueError):
    """Metrics that cannot be computed as asked (a BVH shorter than the song's measures, unknown dancer)."""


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


def compute(args: argparse.Namespace) -> dict:
    """The metrics the options ask for, as plain data."""
    import numpy as np

    from ..motion.bvh import read_bvh
    from ..motion.kinematics import metres_per_unit, parse_up_axis, skeleton_height, up_axis
    from ..synth import metrics
    from ..synth.synthesis import plan_targets
    from .streams import only_one_stdin, readable

    only_one_stdin(bvh=args.bvh, plan=args.plan, song=getattr(args, "song", None), report=args.report)
    with readable(args.bvh, ".bvh") as path:  # `-`: the BVH comes on stdin
        motion = read_bvh(path)
    show = None
    if args.plan:
        from ..show.document import load_show

        with readable(args.plan, ".json") as path:
            show = load_show(path)
    has_song = bool(getattr(args, "song", None)) or args.bpm is not None
    tm = tempo_map_from_args(args) if has_song or show is None else show.music.tempo_map
    try:
        up = parse_up_axis(args.up) if args.up else up_axis(motion)
    except ValueError as exc:
        raise MetricsError(f"--up: {exc}") from None
    mpu = args.scale or metres_per_unit(skeleton_height(motion, up))
    bounds = metrics.song_boundaries(tm, motion.fps)
    if bounds[-1] > motion.frame_count - 1 + 0.5:
        have = int(np.searchsorted(bounds, motion.frame_count - 1 + 0.5)) - 1
        raise MetricsError(f"{args.bvh}: {motion.frame_count} frames at {motion.fps:g} fps hold {max(have, 0)} of "
                           f"the song's {tm.measure_count} measures")
    from .streams import is_stdio, read_text_arg

    beside = None if is_stdio(args.bvh) else Path(args.bvh).with_name("synth-report.json")  # stdin: no "beside"
    report_path = Path(args.report) if args.report else beside
    dancer = args.dancer or Path(args.bvh).stem
    synth = None
    if is_stdio(args.report):  # `--report -`: the report's JSON on stdin
        try:
            synth = json.loads(read_text_arg("-", "JSON")[0]).get("dancers", {}).get(dancer)
        except (ValueError, AttributeError):
            raise MetricsError("--report -: <stdin> is not a synthesis report (JSON with \"dancers\")") from None
    elif report_path is not None and report_path.is_file():
        synth = json.loads(report_path.read_text(encoding="utf-8")).get("dancers", {}).get(dancer)
    elif args.report:
        raise MetricsError(f"--report {args.report}: no such file")
    targets = None
    if show is not None:
        if dancer not in show.dancer_ids:
            raise MetricsError(f"--plan {args.plan}: no dancer {dancer!r}; give --dancer (dancers: "
                               f"{', '.join(show.dancer_ids[:8])})")
        targets = plan_targets(show, dancer, tm.measure_count)
        if targets is None:
            raise MetricsError(f"--plan {args.plan}: the show has no stored plan for {dancer}; run `rehearse plan {args.plan} --write`")
    ref = synth.get("source_change_p95_m") if synth else None
    out = {"file": str(args.bvh), "dancer": dancer,
           **metrics.summarize(motion, bounds, metres_per_unit=mpu, up=up, targets=targets, source_change_p95=ref)}
    if synth:
        rows = [r for r in synth.get("measures", []) if "clip_start_frame" in r]
        starts = [r["clip_start_frame"] for r in rows]
        # the clip starts as written, against the song's measure starts on this file's frame grid
        off = metrics.alignment_frames(np.rint(starts), bounds[[r["measure"] - 1 for r in rows]])
        out["clip_alignment_frames"] = [{"measure": r["measure"], "clip": r["clip"], "frames": float(o)}
                                        for r, o in zip(rows, off, strict=True)]
        out["clip_alignment_max_frames"] = float(np.abs(off).max()) if off.size else 0.0
        out["source_foot_skate_cm_s"] = synth.get("source_foot_skate_cm_s")
        out["source_foot_skate_p95_cm_s"] = synth.get("source_foot_skate_p95_cm_s")
        out["source_sliding_share"] = synth.get("source_sliding_share")
        out["source_change_p95_m"] = synth.get("source_change_p95_m")
        out["source_change_p95_as_recorded_m"] = synth.get("source_change_p95_as_recorded_m")
        out["source_speed_factor"] = synth.get("source_speed_factor")
    return out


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
