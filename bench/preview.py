"""The stick-figure preview at show scale: 8 dancers x 1 minute at 30 fps, 1280 x 720.

    .venv/bin/python bench/preview.py [--repeat 2]

Dancers are the bundled CMU salsa lead, tiled to 60 s and spread over a 12 x 8 m stage
in two rows; the song is 30 measures of 4/4 at 120 bpm, so a PNG is written at each
of its 30 measure starts.  Prints the wall time (best of --repeat) and this process's CPU
time (drawing + the encoder thread), which a loaded shared machine does not inflate, with
the time OpenCV's mp4v encoder alone takes on the same frames (the peer: a floor no
drawing can go below).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from rehearse.library import BUNDLED_DANCE_TAKES  # noqa: E402
from rehearse.motion.bvh import read_bvh  # noqa: E402
from rehearse.motion.skeleton import Motion  # noqa: E402
from rehearse.music.timeline import TempoMap  # noqa: E402
from rehearse.render.preview import render_preview  # noqa: E402
from rehearse.show.document import Stage  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    import cv2

    lead = read_bvh(BUNDLED_DANCE_TAKES[0])
    n = int(round(60.0 / lead.frame_time))
    motions = {}
    for i in range(8):
        v = np.tile(lead.values, (int(np.ceil(n / lead.frame_count)), 1))[:n].copy()
        v[:, 0] += (i - 3.5) * 1.4  # across the stage
        v[:, 2] -= 2.0 + (i % 2) * 2.0  # two rows, 2 and 4 m up-stage (stage y = -BVH z)
        motions[f"d{i + 1}"] = Motion(lead.skeleton, lead.frame_time, v)
    tm = TempoMap.constant(120, (4, 4), 30)
    print(f"load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory() as tmp:
        best_wall, best_cpu, paths = np.inf, np.inf, []
        for _ in range(max(1, args.repeat)):
            t, c = time.perf_counter(), time.process_time()
            paths = render_preview(motions, Path(tmp) / "show.mp4", tempo_map=tm, stage=Stage.default())
            best_wall = min(best_wall, time.perf_counter() - t)
            best_cpu = min(best_cpu, time.process_time() - c)
        cap = cv2.VideoCapture(str(paths[0]))
        frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        ok, img = cap.read()
        cap.release()
        # the peer: the same number of frames through the same encoder, nothing drawn
        still = cv2.imread(str(paths[1]))
        writer = cv2.VideoWriter(str(Path(tmp) / "encode.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 30.0, (1280, 720))
        t, c = time.perf_counter(), time.process_time()
        for k in range(frames):
            still[700:710, k % 1270:k % 1270 + 10] = k % 255  # a changing corner, so frames differ
            writer.write(still)
        writer.release()
        enc_wall, enc_cpu = time.perf_counter() - t, time.process_time() - c
    print(f"preview 8 dancers x 60 s at 30 fps, 1280x720: {frames} frames, {len(paths) - 1} PNGs: "
          f"wall {best_wall:.2f} s, CPU {best_cpu:.2f} s (best of {args.repeat}); "
          f"mp4v encoding alone: wall {enc_wall:.2f} s, CPU {enc_cpu:.2f} s")
    print(f"load average {os.getloadavg()[0]:.2f}")
    return 0 if ok and frames == 1800 else 1


if __name__ == "__main__":
    raise SystemExit(main())
