"""Foot contacts and single-support phases on the real clips."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.motion.bvh import read_bvh
from rehearse.motion.contacts import find_feet, foot_contacts, single_support
from rehearse.motion.kinematics import forward_kinematics, skeleton_height, up_axis

from .bvh_files import BUNDLED_BVH, REAL

FIGURES = [n for n in REAL if not n.startswith("edge_cases/")]
WALKS = ["locomotion/cmu_12_01_walk.bvh", "locomotion/pymo_AV_8Walk_Meredith_HVHA_Rep1.bvh", "other/fair1_zombie.bvh"]


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[::2], edges[1::2], strict=True))


@pytest.mark.shared_data
@pytest.mark.parametrize("name", FIGURES)
def test_contacts_are_physically_consistent_on_every_real_clip(shared_data, name):
    m = read_bvh(shared_data / "bvh" / name)
    feet = find_feet(m.skeleton)
    c = foot_contacts(m)
    height = skeleton_height(m)
    axis, _ = up_axis(m)
    pose = forward_kinematics(m)
    # a dancer is on the floor some of the time (the markerless Rokoko take floats and
    # kicks: about an eighth of its frames have a foot down)
    assert (c.left | c.right).mean() > 0.1
    for side, flags in (("L", c.left), ("R", c.right)):
        assert feet.joints[side]
        ankle = pose.positions[:, feet.joints[side][0]]
        for a, b in runs(flags):
            # no flicker: a contact lasts at least 50 ms (unless cut by the clip's ends),
            # and the foot does not slide far in it
            assert (b - a) * m.frame_time >= 0.05 - 1e-9 or a == 0 or b == m.frame_count
            ground = np.delete(ankle[a:b], axis, axis=1)
            assert np.linalg.norm(ground.max(axis=0) - ground.min(axis=0)) < 0.2 * height


@pytest.mark.shared_data
@pytest.mark.parametrize("name", WALKS)
def test_walks_alternate_feet_and_always_stand(shared_data, name):
    m = read_bvh(shared_data / "bvh" / name)
    c = foot_contacts(m)
    assert (c.left | c.right).mean() > 0.95
    assert (c.left & ~c.right).mean() > 0.15 and (c.right & ~c.left).mean() > 0.15
    phases = single_support(m)
    feet = [p.foot for p in phases]
    assert "L" in feet and "R" in feet
    if "zombie" not in name:  # the zombie drags its feet, so it lifts one clear of the other rarely
        # a walk has a single-support phase every step: about one per 0.3-1.2 s, feet taking turns
        assert m.duration_s / 1.2 < len(phases) < m.duration_s / 0.3
        assert all(a.foot != b.foot for a, b in zip(phases, phases[1:], strict=False))


def test_feet_are_found_by_topology_and_named_sides():
    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    feet = find_feet(m.skeleton)
    assert [m.skeleton.names[j] for j in feet.joints["L"]] == ["LeftFoot", "LeftToeBase"]
    assert [m.skeleton.names[j] for j in feet.joints["R"]] == ["RightFoot", "RightToeBase"]
    salsa = read_bvh(BUNDLED_BVH / "cmu_60_10_salsa_lead_scaled.bvh")
    assert [salsa.skeleton.names[j] for j in find_feet(salsa.skeleton).joints["L"]] == ["lFoot"]


@pytest.mark.shared_data
def test_jumping_jacks_land_on_both_feet_together(shared_data):
    m = read_bvh(shared_data / "bvh" / "other" / "cmu1_jumping_jacks.bvh")
    c = foot_contacts(m)
    assert (c.left & c.right).mean() > 0.4
    assert (c.left ^ c.right).mean() < 0.2
    assert (~c.left & ~c.right).mean() > 0.05  # in the air between landings


def test_single_support_phases_follow_the_paper_rules():
    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    c = foot_contacts(m)
    phases = single_support(m, contacts=c)
    sep = np.abs(c.heights[:, 0] - c.heights[:, 1])
    for p in phases:
        assert p.stop - p.start >= 10
        above = sep[p.start: p.stop] > 0.2 * sep.max()
        assert above[0] and above[-1]
        # inside a phase the feet come closer only briefly (one swing merged across a dip)
        assert all((b - a) * m.frame_time < 0.15 + 1e-9 for a, b in runs(~above))
        lifted = 0 if p.foot == "R" else 1
        assert c.heights[p.start: p.stop, lifted].mean() > c.heights[p.start: p.stop, 1 - lifted].mean()
    assert len(single_support(m, min_frames=40, contacts=c)) < len(phases)


@given(st.lists(st.booleans(), max_size=80), st.booleans(), st.integers(0, 6))
@settings(max_examples=300, deadline=None)
def test_short_runs_inside_are_flipped_and_nothing_else(bits, value, k):
    """Flicker removal (`_fill_short`): every run of ``value`` shorter than k frames that touches neither end of
    the take is flipped; every other frame is kept."""
    from rehearse.motion.contacts import _fill_short

    mask = np.array(bits, dtype=bool)
    out = _fill_short(mask, value, k)
    runs = []  # (start, stop, value) of the input
    for i, b in enumerate(bits):
        if runs and runs[-1][2] == b:
            runs[-1][1] = i + 1
        else:
            runs.append([i, i + 1, b])
    for a, b, v in runs:
        flip = k > 1 and v == value and b - a < k and a > 0 and b < len(bits)
        assert (out[a:b] == (not v if flip else v)).all()
