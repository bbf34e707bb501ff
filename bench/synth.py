"""Synthesis benchmarks (issue 4).

1. Sequencing 128 measures over 2,000 clips (target < 100 ms).  The graph is built on
   synthetic clip features: 40 steps x 5 structural variations x 10 locomotion
   variations, each boundary state a pose point plus jitter, so edges join clips
   whose end pose meets the next start pose (about 1 % of all pairs, as in a
   well-connected library).  The specification is a random walk over the steps,
   so an exact match exists.
2. Graph build from those features (all 2,000 x 2,000 boundary distances as one array op).

Run: .venv/bin/python bench/synth.py
"""

from __future__ import annotations

import sys
import time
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


def main() -> int:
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
