"""Synthesis benchmarks (issue 4).

1. Sequencing 128 measures over 2,000 clips (target < 100 ms).  The graph is built on
   synthetic clip features: 40 steps x 5 structural variations x 10 locomotion
   variations, each boundary state a pose point plus jitter, so edges join clips
   whose end pose meets the next start pose (about 1 % of all pairs, as in a
   well-connected library).  The specification is a random walk over the steps,
   so an exact match exists.
2. Graph build from those features (all 2,000 x 2,000 boundary distances as one array op).
3. Graph build for one hour of 120 Hz mocap (target < 30 s on 2 cores): the bundled salsa
   lead and follow imported like the demo does (beat found from the motion, cut into whole
   measures), each clip repeated with a perturbation (a random constant offset of up to 3
   degrees on every joint rotation, a random slow drift of the root, a random time stretch
   of up to 5 %) until the clips hold 432,000 frames; boundary states (FK, root-aligned
   positions and velocities) and all pairwise distances.
4. Full synthesis of 20 dancers x 3 minutes at 120 fps, BVH written (target < 20 s): a
   constant 138 bpm 4/4 song of 3 minutes, 20 dancers dancing 'salsa basic' (half in
   the lead's style, half in the follow's), the demo's group motion planned for them and
   followed, crowd variation on, the report with every metric, one BVH per dancer; dancers
   synthesized and written in two processes (`rehearse synth --jobs 2`).

Run: .venv/bin/python bench/synth.py [--skip-hour] [--skip-full] [--jobs N (default 2)]
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from timing import best_of  # noqa: E402  (bench/timing.py)

from rehearse.library import Clip  # noqa: E402
from rehearse.synth import BoundaryFeatures, MotionGraph, SpecItem, sequence  # noqa: E402

STEPS, VARIATIONS, LOCOMOTIONS, POSES, DIM = 40, 5, 10, 80, 60
MEASURES = 128


def build_features(seed: int = 0) -> tuple[list[Clip], BoundaryFeatures]:
    """2,000 clips of 1-2 measures with pose-point boundary states (metres-like units)."""
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(POSES, DIM)) * 3.0
    clips, starts, ends = [], [], []
    # every end pose is some variation's start pose, so no walk dead-ends (a library recorded to connect)
    p0s = rng.integers(POSES, size=STEPS * VARIATIONS)
    p1s = rng.choice(p0s, size=STEPS * VARIATIONS)
    for s in range(STEPS):
        for v in range(VARIATIONS):
            p0, p1 = p0s[s * VARIATIONS + v], p1s[s * VARIATIONS + v]
            for k in range(LOCOMOTIONS):
                cid = f"s{s}.v{v}.l{k}"
                n = 1 + (k % 3 == 0)
                clips.append(Clip(cid, cid, 1, n, 0, 120 * n, 1 / 120, 120 * n + 1, f"clips/{cid}.bvh",
                                  f"step{s}", None, "LR"[v % 2], f"pose{p0}", f"pose{p1}"))
                starts.append(centres[p0] + rng.normal(scale=0.02, size=DIM))
                ends.append(centres[p1] + rng.normal(scale=0.02, size=DIM))
    consecutive = np.abs(rng.normal(scale=0.1, size=10_000))
    return clips, BoundaryFeatures(np.array(starts), np.array(ends), consecutive)


def spec_from_walk(graph: MotionGraph, seed: int = 1) -> list[SpecItem]:
    """A specification that some walk satisfies: follow random edges and name the steps danced."""
    rng = np.random.default_rng(seed)
    length = np.array([c.last_measure - c.first_measure + 1 for c in graph.clips])
    c = int(rng.integers(len(graph.clips)))
    steps: list[str] = []
    while True:
        steps.extend([graph.clips[c].step] * int(length[c]))
        nxt = np.flatnonzero(np.isfinite(graph.cost[c]) & (len(steps) + length <= MEASURES))
        if len(steps) >= MEASURES or nxt.size == 0:
            break
        c = int(rng.choice(nxt))
    items: list[SpecItem] = []
    for s in steps:
        if items and items[-1].step == s:
            items[-1] = SpecItem(s, items[-1].measures + 1)
        else:
            items.append(SpecItem(s, 1))
    return items


def demo_library(root: Path):
    """The demo's step library (bundled salsa takes, beat from the motion, annotated) in ``root``."""
    import contextlib
    import io

    from rehearse.commands.demo import _step_library
    from rehearse.library import StepLibrary

    with contextlib.redirect_stderr(io.StringIO()):
        _step_library(root)
    return StepLibrary.open(root)


def hour_of_clips(lib, frames: int = 432_000, seed: int = 0):
    """Perturbed copies of the library's clips until they hold ``frames`` frames: (clips, motions)."""
    import dataclasses

    from rehearse.motion.resample import sample_at

    rng = np.random.default_rng(seed)
    base = lib.clips()
    motions0 = {c.id: lib.motion(c.id) for c in base}
    sk = motions0[base[0].id].skeleton
    rot_cols = np.array([sk.channel_starts[j] + k for j, ch in enumerate(sk.channels)
                         for k, c in enumerate(ch) if c.endswith("rotation")])
    root = sk.roots[0]
    pos_cols = np.array([sk.channel_index(root, f"{a}position") for a in "XZ"])
    clips, motions, total, copy = [], [], 0, 0
    while total < frames:
        for c in base:  # one copy of every take per round: consecutive measures stay natural continuations
            m = motions0[c.id]
            stretch = 1.0 + rng.uniform(-0.05, 0.05)
            n = int((m.frame_count - 1) * stretch) + 1
            mm = sample_at(m, np.linspace(0, m.frame_count - 1, n))
            v = mm.values.copy()
            v[:, rot_cols] += rng.uniform(-3.0, 3.0, rot_cols.size)
            v[:, pos_cols] += np.linspace(0, 1, n)[:, None] * rng.normal(scale=0.05, size=2)
            motions.append(type(m)(sk, m.frame_time, v))
            clips.append(dataclasses.replace(c, id=f"{c.id}.{copy}", take=f"{c.take}.{copy}", frames=n,
                                             boundaries=[b * (n - 1) / (m.frame_count - 1) for b in c.boundaries]))
            total += n
        copy += 1
    return clips, motions, total


def bench_hour(lib) -> None:
    from rehearse.synth import MotionGraph

    clips, motions, total = hour_of_clips(lib)
    t0 = time.perf_counter()
    g = MotionGraph.from_motions(clips, motions, metres_per_unit=lib.metres_per_unit or 1.0, up=lib.up)
    dt = time.perf_counter() - t0
    edges = int(np.isfinite(g.cost).sum())
    print(f"graph build, one hour of {lib.fps:g} Hz mocap ({total:,} frames, {len(clips)} clips, {edges:,} edges, "
          f"{g.scc_count} strongly connected components): {dt:.1f} s (target < 30 s)")


def bench_full(lib, out: Path, dancers: int = 20, minutes: float = 3.0, jobs: int = 2) -> None:
    from rehearse.commands.synth import BvhWriter, demo_steps, write_outputs
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import new_show
    from rehearse.stage.choreography import demo_group_motion
    from rehearse.stage.plan import evaluate, stored_plan
    from rehearse.synth.synthesis import load_library, synthesize

    measures = int(minutes * 60 / (4 * 60 / 138.0))
    show = new_show(TempoMap.constant(138.0, (4, 4), measures), dancers, "bench")
    # the demo's group motion is laid out for up to ~10 dancers a formation: two halves dance it side by side
    from rehearse.show.document import Group

    ids = show.dancer_ids
    show.groups[0].subgroups = [Group("a", ids[: dancers // 2]), Group("b", ids[dancers // 2:])]
    demo_group_motion(show, "a")
    first = show.segments
    demo_group_motion(show, "b")
    show.segments = first + [replace(s, id=f"{s.id} (b)") for s in show.segments]
    show.plan = stored_plan(evaluate(show), samples=False)
    show.steps = demo_steps(show, lib)
    data = load_library(lib)  # the library's graph: built once per library, not per show
    cpu0 = _cpu_s()
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    # as `rehearse synth` does: each BVH written (fsynced) in the worker that synthesized the dancer
    result = synthesize(show, lib, lib_data=data, workers=jobs, sink=BvhWriter(out))
    t1 = time.perf_counter()
    write_outputs(result, out, workers=jobs)
    t2 = time.perf_counter()
    cpu = _cpu_s() - cpu0
    done = [r for r in result.report["dancers"].values() if r.get("exact")]
    assert len(result.sunk) == len(done) == dancers, "every dancer synthesized and written"
    frames = sum(r["frames"] for r in done)
    followed = sum(bool(r.get("placement", {}).get("following")) for r in result.report["dancers"].values())
    print(f"full synthesis, {len(done)} dancers x {measures} measures ({frames // max(1, len(done)):,} "
          f"frames each at {data.fps:g} fps, {followed} following the plan, {jobs} process(es)): {t2 - t0:.1f} s "
          f"(synthesis + BVH written {t1 - t0:.1f} s, report written {t2 - t1:.1f} s; target < 20 s); "
          f"{cpu:.1f} CPU s in all, {cpu / max(1, len(done)):.2f} CPU s per dancer (the figure that does not "
          "depend on the shared machine's load)")


def _cpu_s() -> float:
    """User + system CPU seconds of this process and its finished worker processes."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> int:
    import os
    import tempfile

    print(f"load: {os.getloadavg()[0]:.2f} (1 min) on {os.cpu_count()} cores")
    if "--skip-hour" not in sys.argv or "--skip-full" not in sys.argv:
        with tempfile.TemporaryDirectory() as tmp:
            lib = demo_library(Path(tmp) / "steps")
            if "--skip-hour" not in sys.argv:
                bench_hour(lib)
            if "--skip-full" not in sys.argv:
                jobs = int(sys.argv[sys.argv.index("--jobs") + 1]) if "--jobs" in sys.argv else 2
                bench_full(lib, Path(tmp) / "out", jobs=jobs)
            lib.close()
    clips, feats = build_features()
    t_build = best_of(lambda: MotionGraph.build(clips, feats), repeat=3)
    graph = MotionGraph.build(clips, feats)
    edges = int(np.isfinite(graph.cost).sum())
    spec = spec_from_walk(graph)
    measures = sum(i.measures for i in spec)
    t0 = time.perf_counter()
    result = sequence(graph, spec)  # cold: includes the graph's one-off edge list and field codes
    t_cold = time.perf_counter() - t0
    t_seq = best_of(lambda: sequence(graph, spec))
    print(f"graph: {len(clips)} clips, {edges} edges ({edges / len(clips) ** 2:.2%} of pairs), "
          f"threshold {graph.threshold:.3f}, built in {t_build * 1e3:.0f} ms")
    print(f"sequencing {measures} measures ({len(spec)} spec items) over {len(clips)} clips: "
          f"{t_seq * 1e3:.1f} ms warm, {t_cold * 1e3:.1f} ms cold (target < 100 ms), {len(result.clips)} clips, cost {result.total_cost:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
