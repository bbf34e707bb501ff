"""Shared builders for the synthesis tests: synthetic clips whose joins are known exactly, and a real library."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np

from rehearse.library import BUNDLED_DANCE_TAKES, Clip, StepLibrary
from rehearse.music.timeline import TempoMap
from rehearse.synth import BoundaryFeatures, MotionGraph

# Each pose name is a point far from every other: an end joins a start exactly when their poses agree.
POSE_SPACING = 10.0


def clip(cid: str, step: str, foot: str | None, start: str, end: str, *, take: str | None = None,
         first: int = 1, measures: int = 1) -> Clip:
    """A catalogue entry with no file behind it (the graph only reads its fields)."""
    return Clip(cid, take or cid, first, first + measures - 1, 0, 120 * measures, 1 / 120, 120 * measures + 1,
                f"clips/{cid}.bvh", step, None, foot, start, end)


def pose_graph(clips: list[Clip], *, jitter: float = 0.0, seed: int = 0) -> MotionGraph:
    """The graph over ``clips`` with boundary states at pose points (plus small random jitter)."""
    poses = sorted({c.start_pose for c in clips} | {c.end_pose for c in clips})
    point = {p: np.eye(len(poses))[i] * POSE_SPACING for i, p in enumerate(poses)}
    rng = np.random.default_rng(seed)
    start = np.stack([point[c.start_pose] for c in clips]) + rng.uniform(0, jitter, (len(clips), len(poses)))
    end = np.stack([point[c.end_pose] for c in clips]) + rng.uniform(0, jitter, (len(clips), len(poses)))
    return MotionGraph.build(clips, BoundaryFeatures(start, end, np.zeros(0)), threshold=1.0)


def brute_force(graph: MotionGraph, steps_per_measure: list[str], constraint=None) -> tuple[float, list[int]] | None:
    """The cheapest exact walk by trying every clip sequence (small graphs only)."""
    total = len(steps_per_measure)
    length = [c.last_measure - c.first_measure + 1 for c in graph.clips]
    best: tuple[float, list[int]] | None = None
    for k in range(1, total + 1):
        for walk in itertools.product(range(len(graph.clips)), repeat=k):
            if sum(length[c] for c in walk) != total:
                continue
            steps = [graph.clips[c].step for c in walk for _ in range(length[c])]
            if steps != steps_per_measure or (constraint and not constraint(walk)):
                continue
            cost = sum(graph.cost[a, b] for a, b in zip(walk, walk[1:], strict=False))
            if np.isfinite(cost) and (best is None or cost < best[0]):
                best = (float(cost), list(walk))
    return best


LEAD = ("1-2=step:basic,foot:L,start:closed,end:open; 3=step:turn,foot:R,start:open,end:closed; "
        "4-5=step:basic,foot:L,start:closed,end:open; 6=step:turn,foot:R,start:open,end:closed")
FOLLOW = ("1=step:basic,foot:R,start:open,end:open; 2=step:cross,foot:R,start:open,end:closed; "
          "3-4=step:basic,foot:R,start:closed,end:open; 5=step:cross,foot:L,start:open,end:open; "
          "6=step:turn,foot:L,start:open,end:closed")


def salsa_library(root: Path) -> StepLibrary:
    """The bundled salsa lead and follow cut at a fast count (1.27 s measures) so each take gives 6 measures."""
    return StepLibrary.from_takes(root, TempoMap.constant(188.6, (4, 4), 12),
                                  [(BUNDLED_DANCE_TAKES[0], 0.0, LEAD), (BUNDLED_DANCE_TAKES[1], 0.0, FOLLOW)])
