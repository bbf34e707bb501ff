"""A small stored plan (the dict ``plan_from_json`` reads) with crossings, stops and turns, for tracking tests."""

from __future__ import annotations

import numpy as np


def crossing_plan(n: int = 8, seconds: float = 4.0, fps: float = 30.0) -> dict:
    """``n`` dancers on a circle of 2.5 m swapping to the opposite side through the centre region, then holding.

    Every path crosses others near centre stage (bodies overlap there); speeds up to ≈ 3.7 m/s, turns on the way.
    """
    t = np.arange(int(seconds * fps) + 1) / fps
    a = 2 * np.pi * np.arange(n) / n
    start = np.stack([2.5 * np.cos(a), 4.0 + 2.5 * np.sin(a)], -1)
    end = np.stack([2.5 * np.cos(a + np.pi + 0.4), 4.0 + 2.5 * np.sin(a + np.pi + 0.4)], -1)
    go = 0.3 + 0.2 * np.arange(n)  # staggered departures (s), so the centre is not one pile of bodies
    s = np.clip((t[:, None] - go[None, :]) / 2.0, 0, 1)[:, :, None]
    s = s * s * (3 - 2 * s)  # ease in and out, stopping dead at both ends
    bend = np.stack([-np.sin(a), np.cos(a)], -1) * 0.6 * np.sin(np.pi * s)  # curved, not straight through
    pos = start * (1 - s) + end * s + bend
    facing = (np.degrees(a)[None, :] + 200 * s[..., 0]) % 360
    frames = {f"d{i + 1}": np.c_[pos[:, i], facing[:, i]].round(4).tolist() for i in range(n)}
    return {"dancers": list(frames), "fps": fps, "t0_s": 0.0, "frames": frames}


def with_measures(plan: dict, every_s: float = 0.5) -> dict:
    """``plan`` plus ``measures`` (index, time_s, positions) every ``every_s`` seconds, as the plan stores them."""
    fps = plan["fps"]
    n = len(next(iter(plan["frames"].values())))
    step = int(round(every_s * fps))
    plan = dict(plan)
    plan["measures"] = [{"index": m, "time_s": f / fps, "positions": {d: plan["frames"][d][f] for d in plan["dancers"]}}
                        for m, f in enumerate(range(0, n, step))]
    return plan
