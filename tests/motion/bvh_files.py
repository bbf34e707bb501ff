"""Where the real BVH files are, and what their provenance file (LICENSES.md) documents about them."""

from __future__ import annotations

from pathlib import Path

BUNDLED_BVH = Path(__file__).resolve().parents[2] / "rehearse" / "data" / "bvh"

# name -> (joints, channels or None, frames) as documented in ../shared/data/LICENSES.md
DOCUMENTED = {
    "dance/cmu_60_10_salsa_lead_scaled.bvh": (43, 132, 1197),
    "dance/cmu_61_10_salsa_follow_scaled.bvh": (43, None, 1197),
    "dance/pirouette_ballet.bvh": (43, None, 592),
    "dance/rokoko_jesse_dance.bvh": (60, 183, 1007),
    "locomotion/cmu_12_01_walk.bvh": (31, None, 524),
    "locomotion/cmu_131_01_start_walk_stop_3dsmax.bvh": (31, None, 994),
    "locomotion/pymo_AV_8Walk_Meredith_HVHA_Rep1.bvh": (23, None, 1064),
    "other/fair1_zombie.bvh": (27, None, 779),
    "other/cmu1_jumping_jacks.bvh": (31, None, 125),
    "other/test_mocapbank.bvh": (19, None, 455),
    "noncommercial/bandai1_dance-short_normal_001.bvh": (22, 132, 1901),
    "edge_cases/bvh_anim_test_simple.bvh": (2, 9, 2),
    "edge_cases/pybvh_full_precision_frame_time.bvh": (2, None, 3),
    "edge_cases/pybvh_rotation_first_root.bvh": (4, 15, 4),
}
REAL = sorted(DOCUMENTED)
BUNDLED = sorted(p.name for p in BUNDLED_BVH.glob("*.bvh"))
