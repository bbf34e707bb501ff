"""BVH parsing against bvhio, and forward kinematics at scale.

    .venv/bin/python bench/bvh.py [--data ../shared/data] [--repeat 3]

1. Parse the 1.5 MB CMU salsa file and a 10-minute file (the salsa frames repeated)
   with rehearse and with bvhio (readAsBvh, its lightest reader) in the same run;
   the target is rehearse at least 5x faster.
2. Forward kinematics for 100,000 frames x 60 joints (the Rokoko take's skeleton,
   its frames repeated); the target is under 1 s (float64, the default; float32,
   Blender's precision, is shown too).
Times are the best of --repeat runs (bvhio on the long file: one run, it is slow).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from timing import best_of as best  # noqa: E402  (bench/timing.py)

from rehearse.motion.bvh import format_bvh, read_bvh  # noqa: E402
from rehearse.motion.kinematics import forward_kinematics  # noqa: E402
from rehearse.motion.skeleton import Motion  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    import bvhio

    salsa = args.data / "bvh" / "dance" / "cmu_60_10_salsa_lead_scaled.bvh"
    rokoko = args.data / "bvh" / "dance" / "rokoko_jesse_dance.bvh"
    ok = True
    with tempfile.TemporaryDirectory() as tmp:
        m = read_bvh(salsa)
        reps = int(np.ceil(600.0 / m.duration_s))
        long_motion = Motion(m.skeleton, m.frame_time, np.tile(m.values, (reps, 1)))
        long_path = Path(tmp) / "salsa_10min.bvh"
        long_path.write_text(format_bvh(long_motion))
        for label, path, peer_repeat in (("salsa 1.5 MB", salsa, args.repeat), ("10-minute file", long_path, 1)):
            size = path.stat().st_size / 1e6
            ours = best(lambda p=path: read_bvh(p), args.repeat)
            theirs = best(lambda p=path: bvhio.readAsBvh(str(p)), peer_repeat)
            ratio = theirs / ours
            ok &= ratio >= 5
            print(f"parse {label} ({size:.1f} MB, {read_bvh(path).frame_count} frames): "
                  f"rehearse {ours:.3f} s, bvhio {theirs:.3f} s -> {ratio:.1f}x {'OK' if ratio >= 5 else 'BELOW 5x'}")

    r = read_bvh(rokoko)
    n = 100_000
    big = Motion(r.skeleton, r.frame_time, np.tile(r.values, (int(np.ceil(n / r.frame_count)), 1))[:n])
    fk = best(lambda: forward_kinematics(big), args.repeat)
    fk32 = best(lambda: forward_kinematics(big, dtype=np.float32), args.repeat)
    fk_rot = best(lambda: forward_kinematics(big, rotations=True), 1)
    ok &= fk < 1.0
    print(f"forward kinematics {n} frames x {r.skeleton.joint_count} joints: float64 {fk:.3f} s "
          f"({'OK' if fk < 1.0 else 'OVER 1 s'}), float32 {fk32:.3f} s; "
          f"float64 with world rotations returned too: {fk_rot:.3f} s")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
