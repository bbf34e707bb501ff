"""Group motion at scale: matching, a collision-free transition, the plan of a whole show.

    .venv/bin/python bench/stage.py [--repeat 5]

1. Matching 200 dancers to 200 marks (random positions on a 20 x 14 m floor):
   minimal total (scipy's linear_sum_assignment) under 5 ms, bottleneck (exact,
   with the minimal total among bottleneck matchings) under 50 ms.  The equal-
   distances mode (two assignments) is shown for reference.
2. A 16-measure transition (120 bpm, 4/4: 32 s) for 100 dancers at 30 Hz, from a
   block (100 of an 11 x 11 grid at 1 m) to a staggered disc on a 20 x 15 m floor, bottleneck matching;
   target under 1 s, and it must be collision-free and on its marks.
3. The plan of a 3-minute show (90 measures at 120 bpm) for 20 dancers on the
   default 12 x 8 m stage: every kind of segment, feasibility included; target
   under 2 s.  Reported warm (best of --repeat) and cold (the first run in this
   process, paying the scipy imports).
Times are the best of --repeat runs unless said otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from timing import best_timed as best  # noqa: E402  (bench/timing.py)

from rehearse.music.timeline import TempoMap  # noqa: E402
from rehearse.show.document import Group, new_show  # noqa: E402
from rehearse.show.model import formations_from_json, segments_from_json  # noqa: E402
from rehearse.stage.avoidance import steer  # noqa: E402
from rehearse.stage.formations import Formation, Shape, layout  # noqa: E402
from rehearse.stage.matching import match  # noqa: E402


def three_minute_show(dancers: int = 20):
    """A 90-measure show for ``dancers`` dancers using every segment type."""
    show = new_show(TempoMap.constant(120, measures=90), dancers=dancers, title="Three minutes")
    ids = show.dancer_ids
    show.groups[0].subgroups = [Group("front", ids[: dancers // 2]), Group("back", ids[dancers // 2:])]
    show.formations = formations_from_json([
        {"name": "rows", "shape": {"kind": "block", "centre": [0, 3.5], "width": 9.5, "depth": 2.2}, "pattern": "grid"},
        {"name": "ring", "shape": {"kind": "circle", "centre": [0, 4.2], "radius": 3.3}, "facing": "centre"},
        {"name": "arc", "shape": {"kind": "arc", "centre": [0, 7.6], "radius": 5.8, "start_deg": -72,
                                  "end_deg": 72}, "facing": {"towards": [0, 7.6]}},
        {"name": "field", "shape": {"kind": "block", "centre": [0, 4], "width": 10, "depth": 6.5},
         "pattern": "poisson", "spacing": 1.2, "seed": 2},
        {"name": "diamond", "shape": {"kind": "polygon", "points": [[0, 0.8], [4.5, 4], [0, 7.2], [-4.5, 4]]},
         "pattern": "diagonal", "mirror": [[0, 0], [0, 8]]},
    ])
    segs, m = [], 1

    def add(span: int, **body) -> None:
        nonlocal m
        segs.append({"id": f"s{len(segs) + 1}", "group": body.pop("group", "all"), "measures": [m, m + span - 1],
                     **body})
        m += span

    add(4, type="boundary", to="rows", matching="min_total")
    add(2, type="fixed", formation="rows")
    cycle = [("ring", "equal"), ("arc", "bottleneck"), ("field", "min_total"), ("diamond", "equal"),
             ("rows", "bottleneck")]
    k = 0
    while m + 10 <= 90:
        f, mode = cycle[k % len(cycle)]
        add(4, type="boundary", to=f, matching=mode)
        add(2, type="fixed", formation=f)
        if k % 3 == 0:
            add(4, type="procedural", rules=[{"kind": "cross_over"}])
        elif k % 3 == 1:
            add(4, type="procedural", seed=k, rules=[{"kind": "attract", "point": [0, 4.5], "strength": 1.0},
                                                      {"kind": "separation", "radius": 1.5, "strength": 1.0}])
        else:
            # A small sway drawn from wherever the formation stands (sketches are absolute stage points).
            c = layout(next(x for x in show.formations if x.name == f), dancers)
            cx, cy = c.positions.mean(axis=0)
            add(4, type="sketch", path=[[cx, cy], [cx + 0.3, cy + 0.3], [cx - 0.3, cy + 0.2], [cx, cy]], spline=True)
        k += 1
    add(90 - m + 1, type="boundary", to="rows", matching="min_total")
    show.segments = segments_from_json(segs)
    return show


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    ok = True
    from rehearse.stage.plan import evaluate

    t = time.perf_counter()
    cold_plan = evaluate(three_minute_show())
    cold = time.perf_counter() - t

    rng = np.random.default_rng(0)
    a = rng.uniform([-10, 0], [10, 14], (200, 2))
    b = rng.uniform([-10, 0], [10, 14], (200, 2))
    print("1. matching 200 dancers")
    for mode, target in (("min_total", 0.005), ("bottleneck", 0.050), ("equal", None)):
        dt, r = best(lambda mode=mode: match(a, b, mode), args.repeat)
        verdict = "" if target is None else ("  ok" if dt < target else "  MISSED")
        ok &= target is None or dt < target
        print(f"   {mode:<10} {dt * 1e3:7.2f} ms  total {r.total:7.1f} m, longest {r.longest:.2f} m, "
              f"spread {r.spread:.2f} m" + (f"  (target < {target * 1e3:.0f} ms)" if target else "") + verdict)

    print("2. 16-measure transition, 100 dancers, 30 Hz")
    block = layout(Formation("block", Shape("block", centre=(0, 6.5), width=10.5, depth=10.5), pattern="grid",
                             spacing=1.0), 100).positions
    disc = layout(Formation("disc", Shape("circle", centre=(0, 7.5), radius=6.8), pattern="diagonal"), 100).positions
    tm = TempoMap.constant(120, measures=16)
    times = np.arange(0, int(tm.measure_start_s(17) * 30) + 1) / 30.0
    goal = disc[match(block, disc, "bottleneck").mark]
    dt, tr = best(lambda: steer(block, goal, times, 0.35, bounds=(-10, 10, 0, 15)), max(1, args.repeat // 2))
    d = np.hypot(*(tr[:, :, None] - tr[:, None, :]).transpose(3, 0, 1, 2))
    d[:, np.arange(100), np.arange(100)] = np.inf
    on_marks = bool(np.allclose(tr[-1], goal))
    ok &= dt < 1.0 and d.min() >= 0.7 - 1e-3 and on_marks
    print(f"   {len(times)} frames: {dt:.3f} s (target < 1 s){'  ok' if dt < 1.0 else '  MISSED'}; closest pair "
          f"{d.min():.3f} m (two radii 0.70 m), on marks: {on_marks}")

    print("3. plan of a 3-minute show, 20 dancers")
    show = three_minute_show()
    dt, plan = best(lambda: evaluate(show), max(1, args.repeat // 2))
    kinds: dict[str, int] = {}
    for w in plan.warnings:
        kinds[w.kind] = kinds.get(w.kind, 0) + 1
    ok &= dt < 2.0
    print(f"   {len(show.segments)} segments, {len(plan.times)} samples: {dt:.3f} s warm, {cold:.3f} s cold "
          f"(target < 2 s){'  ok' if dt < 2.0 else '  MISSED'}; warnings {dict(sorted(kinds.items()))}")
    assert len(cold_plan.warnings) == len(plan.warnings)  # deterministic
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
