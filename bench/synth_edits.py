"""Benchmarks of the per-dancer edits of synthesis (issue 4): following the plan, planted feet, crowd variation.

One dancer's 3-minute dance at the library's 120 fps (the bundled salsa clips whose root
stays under 3 m/s, joined), then, best of 3 runs each:

1. ``follow_path`` onto a 141-measure path (a slow spiral with turns, under 3 m/s);
2. ``plant_contacts`` on the result (foot-skate cleanup by leg IK);
3. ``crowd_copies(n=1)``: one time-warped, upper-body-scaled copy;
4. ``blend_motions`` of two 2-measure clips (per measure of a blended locomotion).

The full-synthesis target (20 dancers x 3 minutes, BVH written, under 20 s) covers these
per dancer; the figure printed is the sum x 20.  Quality on the real clips is printed too:
foot skate (the metrics measure) at joins where a foot is down, with and without planting,
and after following with and without the contact cleanup, against the source clips' own.

Run: .venv/bin/python bench/synth_edits.py
"""

from __future__ import annotations

import itertools
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from timing import best_of  # noqa: E402  (bench/timing.py)

from rehearse.synth.following import blend_motions, follow_path, root_speeds, stage_track  # noqa: E402
from rehearse.synth.joins import DEFAULT_BLEND_S, join, plant_contacts  # noqa: E402
from rehearse.synth.metrics import foot_skate  # noqa: E402
from rehearse.synth.variation import crowd_copies  # noqa: E402
from tests.synth.helpers import salsa_library  # noqa: E402  (the bundled salsa pair, annotated)

MEASURES = 141  # 3 minutes of 1.27 s measures (188.6 bpm, 4/4)


def dance(lib, measures: int):
    """A joined dance of ``measures`` measures from the clean clips, and its boundaries (frames)."""
    clean = []
    for c in lib.clips():
        xy, _ = stage_track(lib.motion(c.id), lib.up, lib.metres_per_unit)
        if root_speeds(xy, c.frame_time).max() < 3.0:
            clean.append(c)
    clips, total = [], 0
    while total < measures:
        c = clean[len(clips) % len(clean)]
        clips.append(c)
        total += c.measure_count
    m = join([lib.motion(c.id) for c in clips], lib.up, boundaries=[(c.boundaries[0], c.boundaries[-1]) for c in clips])
    per = np.concatenate([np.diff(c.boundaries) for c in clips])
    return m, np.concatenate([[0.0], np.cumsum(per)])[: measures + 1], clean


def spiral(measures: int) -> tuple[np.ndarray, np.ndarray]:
    """A start pose and per-measure targets: three slow laps of a 2 m circle, facing along the path."""
    ang = np.linspace(0, 6 * np.pi, measures + 1)
    pts = np.stack([2 * np.sin(ang), 4 + 2 * np.cos(ang), ang + np.pi / 2], 1)
    return pts[0], pts[1:]


def skate_at_joins(lib, kw) -> tuple[float, float, int]:
    """Median grounded-foot skate (cm/s) just after every join of two clips where a foot is down across it."""
    clips = lib.clips()
    motions = {c.id: lib.motion(c.id) for c in clips}
    window = round(DEFAULT_BLEND_S / clips[0].frame_time) + 2
    loose, planted = [], []
    for a, b in itertools.permutations(clips, 2):
        bounds = [(a.boundaries[0], a.boundaries[-1]), (b.boundaries[0], b.boundaries[-1])]
        j = int(np.ceil(bounds[0][1] - bounds[0][0] - 1e-9))
        s0 = foot_skate(join([motions[a.id], motions[b.id]], lib.up, boundaries=bounds, plant_feet=False), **kw)
        across = s0.grounded[j - 1] & s0.grounded[j]
        if not across.any():
            continue
        s1 = foot_skate(join([motions[a.id], motions[b.id]], lib.up, boundaries=bounds), **kw)
        w = slice(j - 1, j + window)
        down = s0.grounded[w][:, across]
        loose.append(s0.speed_cm_s[w][:, across][down])
        planted.append(s1.speed_cm_s[w][:, across][down])
    return float(np.median(np.concatenate(loose))), float(np.median(np.concatenate(planted))), len(loose)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        lib = salsa_library(Path(tmp) / "lib")
        kw = dict(metres_per_unit=lib.metres_per_unit, up=lib.up)
        motion, bounds, clean = dance(lib, MEASURES)
        start, targets = spiral(MEASURES)
        print(f"one dancer: {motion.frame_count} frames at {motion.fps:.0f} fps ({motion.duration_s:.0f} s), "
              f"{MEASURES} measures; load {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
        out, residual = follow_path(motion, bounds, targets, start=start, **kw)
        two = [c for c in lib.clips() if c.measure_count == 2][:2]
        pair = [lib.motion(c.id) for c in two]
        times = {
            "follow_path": best_of(lambda: follow_path(motion, bounds, targets, start=start, **kw), 3),
            "plant_contacts": best_of(lambda: plant_contacts(out, up=lib.up), 3),
            "crowd_copies(n=1)": best_of(lambda: crowd_copies(out, bounds, 1, seed=1), 3),
        }
        blend = best_of(lambda: blend_motions(pair, np.array([0.5, 0.5]), up=lib.up), 3)
        for name, t in times.items():
            print(f"  {name:18s} {t:6.2f} s")
        print(f"  blend_motions of two 2-measure clips: {blend * 1e3:.0f} ms")
        print(f"per dancer {sum(times.values()):.2f} s; x 20 dancers {20 * sum(times.values()):.1f} s "
              "(part of the 20 s full-synthesis target)")
        xy, _ = stage_track(out, lib.up, lib.metres_per_unit)
        print(f"path: residual max {residual.max() * 100:.2g} cm, root speed max {root_speeds(xy, out.frame_time).max():.2f} m/s")

        own = [foot_skate(lib.motion(c.id), **kw) for c in clean]
        source = float(np.median(np.concatenate([s.speed_cm_s[s.grounded] for s in own])))
        loose, planted, n = skate_at_joins(lib, kw)
        followed = foot_skate(out, **kw).median()
        cleaned = foot_skate(plant_contacts(out, up=lib.up), **kw).median()
        print(f"foot skate (cm/s, median while grounded): source clips {source:.1f}; "
              f"right after {n} joins with a foot down: {loose:.1f} blended, {planted:.1f} planted; "
              f"followed path {followed:.1f}, after plant_contacts {cleaned:.1f}")


if __name__ == "__main__":
    main()
