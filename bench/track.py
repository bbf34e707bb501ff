"""Tracking benchmarks: 1280×720 overhead video of 10 dancers (marker and markerless paths), and PETS 2009.

  .venv/bin/python bench/track.py            # throughput + latency, then PETS S2.L1 View_001 (if ../shared/data)
  .venv/bin/python bench/track.py --no-pets

Throughput and latency run on one core (the process is pinned to one CPU and
OpenCV to one thread).  *Latency* is frame-to-position: from a decoded frame in
memory to the tracker's positions for it (detection + tracking), per frame,
p50/p99/max.  *Throughput* is frames per second of the same work over the clip,
and end to end with MP4 decoding (drivers.camera) included.  The peer for PETS is
the naive baseline: the same MOG2 foot points with nearest-neighbour identities.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from bench.timing import best_timed  # noqa: E402

DANCERS = 10
SECONDS = 10.0
FPS = 30.0


def ten_dancer_plan() -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    """10 dancers on a 3 m circle crossing to the far side through centre stage, turning (times, pos, facing)."""
    t = np.arange(int(SECONDS * FPS) + 1) / FPS
    a = 2 * np.pi * np.arange(DANCERS) / DANCERS
    s = np.clip((t[:, None] - 1.0 - 0.4 * np.arange(DANCERS)) / 3.0, 0, 1)[..., None]
    s = s * s * (3 - 2 * s)
    start = np.stack([3.0 * np.cos(a), 4.0 + 3.0 * np.sin(a)], -1)
    end = np.stack([3.0 * np.cos(a + np.pi + 0.3), 4.0 + 3.0 * np.sin(a + np.pi + 0.3)], -1)
    bend = np.stack([-np.sin(a), np.cos(a)], -1) * 0.8 * np.sin(np.pi * s)
    pos = start * (1 - s) + end * s + bend
    facing = (np.degrees(a)[None] + 270 * s[..., 0]) % 360
    return [f"d{i + 1}" for i in range(DANCERS)], t, pos, facing


def run_path(frames: list[np.ndarray], times: np.ndarray, make) -> tuple[np.ndarray, list]:
    """Per-frame seconds of detect + track over ``frames`` with a fresh (detector, tracker) from ``make``."""
    det, tracker = make()
    lat = np.empty(len(frames))
    out = []
    for k, (t, img) in enumerate(zip(times, frames, strict=True)):
        t0 = time.perf_counter()
        out.append(tracker.step(float(t), det.detect(img)))
        lat[k] = time.perf_counter() - t0
    return lat, out


def throughput(args: argparse.Namespace) -> list[str]:
    import cv2

    from rehearse.drivers.camera import Camera
    from rehearse.track.detection import BlobDetector, MarkerDetector
    from rehearse.track.synthetic import Render, calibration_for, empty_stage, render_plan, write_video
    from rehearse.track.tracking import Tracker, score

    cv2.setNumThreads(1)
    ids, t, pos, fac = ten_dancer_plan()
    lines = []
    for path, marker in (("marker", 0.36), ("markerless", 0.0)):
        r = Render(marker=marker, noise=2.0)
        cal = calibration_for(r.homography(), r.size)
        clip = list(render_plan(t, pos, fac, r=r))
        frames, truth = [c[1] for c in clip], np.array([c[2] for c in clip])
        bg = empty_stage(r)
        plan_at = lambda s: np.array([np.interp(s, t, pos[:, j, k]) for j in range(DANCERS) for k in (0, 1)]).reshape(-1, 2)  # noqa: E731

        def make(marker=marker, cal=cal, bg=bg, plan_at=plan_at):
            if marker > 0:
                return MarkerDetector(cal, max_id=DANCERS - 1), Tracker(names=ids)
            return BlobDetector(cal, background=bg), Tracker(names=ids, plan_at=plan_at)

        # the least disturbed of the runs (the shared machine's other work lands in some of them)
        lat, out = min((run_path(frames, t, make) for _ in range(max(1, args.repeat))), key=lambda r: r[0].sum())
        fps = len(frames) / lat.sum()
        sc = score(truth, ids, out)
        with tempfile.TemporaryDirectory() as d:
            video = Path(d) / "clip.mp4"
            write_video(video, iter(clip), r.fps, r.size)

            def end_to_end(video=video, make=make) -> int:
                det, tracker = make()
                n = 0
                with Camera(str(video)) as cam:
                    for f in cam.frames():
                        tracker.step(f.time_s, det.detect(f.image))
                        n += 1
                return n

            e2e, n = best_timed(end_to_end, repeat=max(1, args.repeat // 2))
        p50, p99, mx = (np.percentile(lat, 50) * 1e3, np.percentile(lat, 99) * 1e3, lat.max() * 1e3)
        lines.append(f"| {path} | {fps:.0f} | {n / e2e:.0f} | {p50:.1f} | {p99:.1f} | {mx:.1f} | "
                     f"{sc['rms_m'] * 100:.1f} | {sc['swaps']} |")
        print(lines[-1], flush=True)
    return lines


def pets(data: Path) -> list[str]:
    from rehearse.track.pets import evaluate

    r = evaluate(data)
    lines = []
    for k in ("ours", "baseline"):
        v = r[k]
        lines.append(f"| {k} | {v['mota']:.3f} | {v['idf1']:.3f} | {v['motp']:.2f} | {v['switches']} | "
                     f"{v['false_positives']} | {v['misses']} | {v['objects']} |")
        print(lines[-1], flush=True)
    return lines


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--no-pets", action="store_true")
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs for the speed figures")
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})  # one core
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1/5/15 min)")
    if not args.no_speed:
        print("| path | fps (in memory) | fps (MP4 decode included) | latency p50 ms | p99 ms | max ms | "
              "RMS error cm | swaps |")
        print("|---|---|---|---|---|---|---|---|")
        throughput(args)
    data = Path(__file__).resolve().parents[2] / "shared" / "data" / "video"
    if not args.no_pets and data.is_dir():
        print("\nPETS 2009 S2.L1 View_001 (795 frames, 480×360), ground plane, match within 1 m")
        print("| tracker | MOTA | IDF1 | MOTP m | ID switches | false positives | misses | objects |")
        print("|---|---|---|---|---|---|---|---|")
        pets(data)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
