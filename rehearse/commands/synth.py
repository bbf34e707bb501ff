"""Synthesize every dancer's motion from the show's step timeline and the step library.

  rehearse synth show.json --library steps/ --out synth/
  rehearse synth show.json --library steps/ --out synth/ --dancers d1,d2 --seed 3
  rehearse synth show.json --library steps/ --out synth/ --feedback record-list.md

For each dancer, the steps of show.steps that apply to them (their own entries
win over their groups', an inner group's over an outer one's) are matched exactly,
measure for measure, on the library's motion graph; where the library holds
locomotion variations of a clip (same step, foot, poses and style, travelling
differently) and a mix of them travels clearly nearer the plan, the clip is danced
as that mix (forward + sideways -> diagonal); with a step's constraint
"upper": STYLE, the upper body comes from that style's clip of the step
(recombination).  Clips are joined, retimed onto the song's measures, placed on
the plan's mark at every measure end (the show's stored plan, or one evaluated
from its formations and segments), every foot contact held on its footprint, and
varied a little per dancer (seeded by --seed).  Measures without a step hold the
last pose.

Writes into --out:
  DANCER.bvh         one per dancer: the library's skeleton and frame rate, one frame per
                     song frame from the first downbeat to the end of the last measure
  preview.mp4        with --preview: every dancer as a stick figure seen from the house,
                     and preview-mNNN.png at each measure start
  synth-report.json  per dancer and measure: the clip danced, transition cost, path
                     residual (m), foot skate (cm/s), join discontinuity (m), where the
                     clip starts against the measure start (frames); and any feedback

Feet stay planted: travel the plan adds to a clip goes into its swings, each grounded foot
holding its footprint (grounded by height, as the foot-skate measure reads it), within a
stride limit a dancer could do (the hip passes at most half a leg length further over a
planted foot than in the clip).  A measure that needs more is followed only as far as that
allows; the rest of the show is still followed (marks are absolute).  Each such measure, and
any measure whose grounded feet slide (p95 over 30 cm/s), is a warning: printed here, listed
in synth-report.json ("warnings", and per measure "followed": false), and in the --feedback
record list ("record 'salsa basic' travelling about 1.1 m forward-left per measure,
measures 2-3").

Exit status:
  0  every dancer synthesized and every measure followed
  1  some dancer's steps cannot be danced from the library (no BVH for them; see the
     record list), or --strict and some measure has a warning
  3  every dancer synthesized, but some measures have warnings (BVH written; the warnings
     say which dancer and measures, and what to record or change)
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..files import staging, write_atomic
from ..library import StepLibrary
from ..motion.bvh import format_bvh, format_frames
from ..motion.skeleton import Motion
from ..progress import progress
from ..record.recovery import recover_pending
from ..render.preview import render_preview
from ..show.document import Show, load_show, save_show
from ..show.model import StepEntry
from ..stage.plan import evaluate, stored_plan
from ..synth.synthesis import Synthesis, synthesize, video_references
from .streams import STDOUT_NAME, is_stdio, only_one_stdout, readable, write_bytes, writes

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("show", metavar="SHOW.json", help="the show: its steps (show.steps) and plan ('-': stdin)")
    parser.add_argument("--library", required=True, metavar="FOLDER", help="the step library (rehearse library init/import)")
    parser.add_argument("--out", required=True, metavar="FOLDER", help="folder for DANCER.bvh and synth-report.json")
    parser.add_argument("--dancers", metavar="d1,d2", help="only these dancers (default: all)")
    parser.add_argument("--seed", type=int, default=0, help="crowd variation seed (default 0): same seed, same dance")
    writes(parser.add_argument("--feedback", metavar="FILE.md",
                        help="write what to record as a Markdown list here (- for stdout; the summary then goes "
                             "to stderr)"))
    parser.add_argument("--no-variation", action="store_true", help="every dancer dances the clips exactly")
    parser.add_argument("--no-blend", action="store_true",
                        help="dance each sequenced clip as recorded: no mix of its locomotion variations toward the plan")
    parser.add_argument("--preview", action="store_true",
                        help="also render preview.mp4 (3D stick figures of every dancer on the stage) and a PNG per measure")
    parser.add_argument("--jobs", type=int, default=1, metavar="N",
                        help="dancers synthesized and written in N processes at once (default 1)")
    parser.add_argument("--strict", action="store_true",
                        help="a measure with a warning (not followed, feet sliding) fails the run: exit 1")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object: per dancer the summary figures, and every warning and feedback")


def _with_plan(show: Show) -> Show:
    """The show with a plan: its stored one, else one evaluated from formations and segments (not saved)."""
    if show.plan is None and show.segments:
        show.plan = stored_plan(evaluate(show), samples=False)
    return show


def bvh_bytes(motion: Motion, decimals: int = 5) -> bytes:
    """``motion`` as BVH with ``decimals`` decimals per channel value (1e-5 degree, 1e-5 file unit).

    The hierarchy is :func:`rehearse.motion.bvh.format_bvh`'s; the frames are
    :func:`rehearse.motion.bvh.format_frames` (all values formatted at once, about twice as
    fast as a printf format per row for the 20-dancer, 3-minute shows the synthesis writes).
    """
    head = format_bvh(motion.slice(0, 0))
    head = head[: head.index("MOTION\n")]
    text = f"{head}MOTION\nFrames: {motion.frame_count}\nFrame Time: {motion.frame_time!r}\n"
    return text.encode("ascii") + format_frames(motion.values, decimals)


@dataclass(frozen=True)
class BvhWriter:
    """A synthesis ``sink``: writes a dancer's motion as ``out/DANCER.bvh`` (atomically, fsynced) where it was
    synthesized, so the file is written in the worker while the other works on, and returns the path."""

    out: Path

    def __call__(self, dancer: str, motion: Motion) -> Path:
        path = self.out / f"{dancer}.bvh"
        write_atomic(path, bvh_bytes(motion))
        return path


def _write_bvh(item: tuple[Path, Motion]) -> Path:
    """Write one ``(path, motion)`` as BVH; returns the path."""
    write_atomic(item[0], bvh_bytes(item[1]))
    return item[0]


_FORKED_ITEMS: list[tuple[Path, Motion]] = []


def _write_forked(i: int) -> Path:
    """Item ``i`` of the list the parent set before forking: a worker reads the motion from its inherited
    memory instead of unpickling 20 MB per dancer."""
    return _write_bvh(_FORKED_ITEMS[i])


def write_outputs(result: Synthesis, out: Path, feedback_path: Path | None = None, *, workers: int = 1,
                  references: list[str] | None = None) -> list[Path]:
    """Write one BVH per synthesized dancer and synth-report.json into ``out`` (atomically); returns the paths.

    ``workers`` > 1 formats and writes the BVH files in that many processes.  Dancers a :class:`BvhWriter`
    sink already wrote (``result.sunk``) are not written again; their paths are in the list."""
    out.mkdir(parents=True, exist_ok=True)
    items = [(out / f"{d}.bvh", m) for d, m in result.motions.items()]
    if workers > 1 and len(items) > 1:
        global _FORKED_ITEMS
        _FORKED_ITEMS = items
        try:
            with ProcessPoolExecutor(min(workers, len(items)), mp_context=mp.get_context("fork")) as pool:
                paths = list(pool.map(_write_forked, range(len(items))))
        finally:
            _FORKED_ITEMS = []
    else:
        paths = [_write_bvh(i) for i in items]
    paths = [Path(str(p)) for p in result.sunk.values()] + paths
    report = out / "synth-report.json"
    write_atomic(report, (json.dumps(result.report, indent=1) + "\n").encode("utf-8"))
    paths.append(report)
    if feedback_path is not None:
        text = result.record_list(references or ()) or "# To record\n\nNothing: every dancer's steps can be danced exactly.\n"
        if is_stdio(feedback_path):  # `--feedback -`: the list is what goes to stdout
            write_bytes("-", text.encode("utf-8"))
        else:
            write_atomic(feedback_path, text.encode("utf-8"))
            paths.append(feedback_path)
    return paths


def write_preview(result: Synthesis, show: Show, library: StepLibrary, out: Path) -> list[Path]:
    """preview.mp4 and a PNG per measure of every synthesized dancer in ``out``; returns the paths."""
    if not result.motions:
        return []
    colours = {d.id: d.colour for d in show.dancers}
    return render_preview(result.motions, out / "preview.mp4", tempo_map=show.music.tempo_map,
                          stage=show.stage, colours=colours, up=library.up, scale=library.metres_per_unit)


def run(args: argparse.Namespace) -> int:
    feedback_out = is_stdio(args.feedback)
    only_one_stdout(**{"--feedback -": feedback_out, "--json": args.json})
    with readable(args.show, ".json") as path:  # `-`: the show comes on stdin
        show = _with_plan(load_show(path))
    dancers = [d.strip() for d in args.dancers.split(",") if d.strip()] if args.dancers else None
    out = Path(args.out)
    with StepLibrary.open(args.library, recover=recover_pending) as lib, staging(out) as stage:
        # every file is written into `stage` and moved into `out` at the end: a full disk or a crash half-way
        # leaves the last run's set as it was, never some dancers new and some old
        result = _synthesize(args, show, lib, dancers, stage)
        # steps asked for that only video shows; only the to-record list names them
        references = video_references(show, result, lib.video_clips()) if args.feedback else None
        write_outputs(result, stage, Path(args.feedback) if args.feedback else None, workers=max(1, args.jobs),
                      references=references)
        if args.preview:
            log.info("preview: rendering ...")
            files = write_preview(result, show, lib, stage)
            log.info(f"preview: {len(files)} files -> {out}/preview.mp4")
    where = (f"; the to-record list is in {STDOUT_NAME if feedback_out else args.feedback}" if args.feedback
             else "; --feedback FILE writes a to-record list")
    for w in result.warnings:  # warnings stay on the console even with -q
        log.warning(f"{w.line().removeprefix('warning: ')}\n  to record: {w.record}")
    if args.json:
        print(json.dumps(summary_json(result), separators=(",", ":")))
    else:
        summary = sys.stderr if feedback_out else sys.stdout  # stdout holds the to-record list
        print(f"{len(result.motions) + len(result.sunk)} dancer(s) -> {out}/ (BVH per dancer, synth-report.json)",
              file=summary)
        for line in worst_measures(result.report):
            print(line, file=summary)
    return _exit_status(result, where, args.strict)


def _synthesize(args: argparse.Namespace, show: Show, lib: StepLibrary, dancers: list[str] | None,
                stage: Path) -> Synthesis:
    """The synthesis with a bar per dancer done; each BVH is written into ``stage`` where its dancer is
    synthesized (the preview needs the motions here instead)."""
    total = len(dancers) if dancers else len(show.dancer_ids)
    with progress("synth", total=total, unit="dancer") as bar:
        def said(msg: str) -> None:
            log.info(msg)
            if msg.startswith("["):  # one line per dancer done
                bar.advance(1)

        return synthesize(show, lib, dancers=dancers, seed=args.seed, vary=not args.no_variation,
                          blend=not args.no_blend, workers=max(1, args.jobs), progress=said,
                          sink=None if args.preview else BvhWriter(stage))


def _exit_status(result: Synthesis, where: str, strict: bool) -> int:
    """1 when some dancer cannot be danced exactly (or, with ``strict``, any warning), 3 for warnings, else 0;
    the summary of what went wrong is logged (``where``: where the to-record list is)."""
    if result.warnings:
        who = sorted({w.dancer for w in result.warnings})
        log.warning(f"{len(result.warnings)} warning(s) for {', '.join(who)}: measures danced, but not as "
                    f"planned{where}")
    if result.feedback:
        for f in result.feedback:
            log.error(f"{f.dancer} (measures {f.first}-{f.last}): {f.feedback.summary}")
        log.error(f"{len({f.dancer for f in result.feedback})} dancer(s) cannot be danced exactly from the "
                  f"library{where}")
        return 1
    if result.warnings:
        return 1 if strict else 3
    return 0


def worst_measures(report: dict, most: int = 3) -> list[str]:
    """Per dancer one line: grounded-foot speed (median, p95) against the sources as danced, and the ``most``
    worst measures by grounded-foot p95 (cm/s), with how many measures were followed."""
    lines = []
    for d, rep in report["dancers"].items():
        if not rep.get("exact"):
            continue
        rows = sorted(rep["measures"], key=lambda r: -r["foot_skate"]["p95_cm_s"])[:most]
        worst = ", ".join(f"m{r['measure']} {r['foot_skate']['p95_cm_s']:.0f}" for r in rows)
        lines.append(f"  {d}: grounded feet {rep['foot_skate_cm_s']:.1f} cm/s median, {rep['foot_skate_p95_cm_s']:.1f} "
                     f"p95 (sources {rep['source_foot_skate_cm_s']:.1f}, {rep['source_foot_skate_p95_cm_s']:.1f}); "
                     f"worst p95 {worst}; {rep['followed_measures']}/{len(rep['measures'])} measures followed; root "
                     f"p99.9 {rep['root_speed_p999_m_s']:.1f} m/s")
    return lines


def summary_json(result: Synthesis) -> dict:
    """What ``rehearse synth --json`` prints: per dancer the summary figures (the names synth-report.json uses),
    and every warning and feedback item."""
    keys = ("frames", "foot_skate_cm_s", "foot_skate_p95_cm_s", "sliding_share", "source_foot_skate_cm_s",
            "source_foot_skate_p95_cm_s", "source_sliding_share", "root_speed_p999_m_s", "max_root_speed_m_s",
            "path_error_max_m", "join_discontinuity_max_m", "followed_measures")
    rep = result.report
    return {"dancers": {d: {k: r.get(k) for k in keys} | {"measures": len(r.get("measures", [])), "exact": r["exact"]}
                        for d, r in rep["dancers"].items()},
            "warnings": rep.get("warnings", []), "feedback": rep.get("feedback", [])}


def demo_steps(show: Show, library: StepLibrary) -> list[StepEntry]:
    """The demo's steps: every dancer dances the library's 'salsa basic' over the whole song, the first
    half of the dancers in the lead's style, the others in the follow's (when the library has both)."""
    styles = sorted({c.style for c in library.clips() if c.step == "salsa basic" and c.style})
    n = show.music.tempo_map.measure_count
    ids = show.dancer_ids
    return [StepEntry(d, "salsa basic", 1, n,
                      {"style": styles[min(len(styles) - 1, i * len(styles) // max(1, len(ids)))]} if styles else {})
            for i, d in enumerate(ids)]


def demo_synthesis(show_path: Path, library_dir: Path, out_dir: Path) -> str:
    """The demo's synthesis stage: give every dancer of ``show_path`` the demo steps (saved into the show)
    when it has none, synthesize all dancers from ``library_dir``, write BVH + report + preview.mp4 (and a
    PNG per measure) into ``out_dir``; returns a one-line summary."""
    show = load_show(show_path)
    with StepLibrary.open(library_dir) as lib:
        if not show.steps:
            show.steps = demo_steps(show, lib)
            save_show(show, show_path)
        result = synthesize(_with_plan(show), lib, seed=0)
        write_outputs(result, Path(out_dir),
                      Path(out_dir) / "record-list.md" if result.feedback or result.warnings else None)
        previews = write_preview(result, show, lib, Path(out_dir))
    per = result.report["dancers"]
    done = [d for d in per.values() if d.get("exact")]
    if not done:
        return f"synthesis: no dancer can be danced exactly; see {out_dir}/record-list.md"
    skate = float(np.median([d["foot_skate_cm_s"] for d in done]))
    src = float(np.median([d["source_foot_skate_cm_s"] for d in done]))
    p95 = max(d["foot_skate_p95_cm_s"] for d in done)
    followed = [r for d in done for r in d["measures"] if r["followed"]]
    path = max((r.get("path_residual_m") or 0.0 for r in followed), default=0.0)
    align = max(d["beat_alignment_max_frames"] for d in done)
    frames = done[0]["frames"]
    total = sum(len(d["measures"]) for d in done)
    lines = [f"synthesis: {len(result.motions)} dancers x {frames} frames, grounded feet {skate:.1f} cm/s median "
             f"(sources as danced {src:.1f}), worst dancer p95 {p95:.1f} cm/s; {len(followed)}/{total} dancer-measures "
             f"followed, worst path error there {path * 100:.1f} cm; clip starts within {align:.2f} frame of the "
             f"measure -> {Path(out_dir).name}/ (BVH per dancer, synth-report.json"
             + (f", preview.mp4 + {len(previews) - 1} PNGs" if previews else "")
             + (", record-list.md)" if result.warnings else ")")]
    lines += worst_measures(result.report)
    lines += [w.line() for w in result.warnings]
    return "\n".join(lines)
