"""Glitches a body cannot make, on the real CMU salsa lead, and Euler flips that are not glitches."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.motion.bvh import read_bvh
from rehearse.motion.glitches import (
    GlitchError,
    find_glitches,
    repair_glitches,
    unwrap_euler,
)
from rehearse.motion.kinematics import forward_kinematics, metres_per_unit, skeleton_height
from rehearse.motion.skeleton import Motion

from .bvh_files import BUNDLED_BVH

LEAD = BUNDLED_BVH / "cmu_60_10_salsa_lead_scaled.bvh"
FOLLOW = BUNDLED_BVH / "cmu_61_10_salsa_follow_scaled.bvh"


def speeds(m: Motion) -> tuple[np.ndarray, np.ndarray]:
    """Root speed and the fastest joint relative to the root per transition, m/s, computed here from FK."""
    s = metres_per_unit(skeleton_height(m))
    p = forward_kinematics(m).positions * s
    root = np.linalg.norm(np.diff(p[:, 0], axis=0), axis=-1) / m.frame_time
    rel = np.linalg.norm(np.diff(p - p[:, :1], axis=0), axis=-1).max(axis=1) / m.frame_time
    return root, rel


def check_lead(path):
    m = read_bvh(path)
    root, _ = speeds(m)
    jump = int(root.argmax())  # the root's teleport: ~9 cm in one 1/120 s frame
    rep = find_glitches(m)
    assert root[jump] > 2.5 * rep.root_limit_mps
    hits = [g for g in rep.glitches if g.kind == "root speed" and g.frame_start <= jump + 1 <= g.frame_end]
    assert len(hits) == 1 and hits[0].value == pytest.approx(root[jump])
    assert rep.mask[jump + 1] and rep.mask.sum() < 0.05 * m.frame_count  # a few runs, not the take
    # the limit is 6 m/s for a 1.75 m figure, scaled to this one's height
    assert rep.root_limit_mps == pytest.approx(6.0 * skeleton_height(m) * metres_per_unit(skeleton_height(m)) / 1.75)

    fixed = repair_glitches(m)
    after_root, after_joint = speeds(fixed.motion)
    assert after_root.max() <= rep.root_limit_mps and after_joint.max() <= rep.joint_limit_mps
    assert not find_glitches(fixed.motion).glitches
    # the glitch near the start (2.6-3.0 s) is interpolated; the T-pose-like first frames are trimmed,
    # but so few that the first good pose is held over them and the take keeps its length and clock
    # (frame 3 still moves a joint 4x faster than the take's median: the glitch's ramp, held too)
    assert fixed.held_start == 4 and fixed.trimmed_start == fixed.trimmed_end == 0
    assert any(a <= jump + 1 <= b for a, b in fixed.interpolated)
    assert all((b - a + 1) * m.frame_time <= 0.25 for a, b in fixed.interpolated)
    assert fixed.motion.frame_count == m.frame_count
    assert np.array_equal(fixed.motion.values[:4], np.repeat(fixed.motion.values[4:5], 4, axis=0))
    # frames outside the repaired runs are the take's own (positions unchanged by unwrapping)
    keep = np.ones(m.frame_count, bool)
    keep[:4] = False
    for a, b in fixed.interpolated:
        keep[a:b + 1] = False
    before = forward_kinematics(m).positions[keep]
    now = forward_kinematics(fixed.motion).positions[keep]
    assert np.abs(before - now).max() < 1e-9
    assert "interpolated frames" in fixed.summary() and "held frame 4's pose over glitch frames 0-3" in fixed.summary()


def test_the_salsa_lead_root_jump_is_found_and_repaired():
    check_lead(LEAD)


@pytest.mark.shared_data
def test_the_shared_salsa_lead_too(shared_data):
    check_lead(shared_data / "bvh" / "dance" / "cmu_60_10_salsa_lead_scaled.bvh")


@pytest.mark.shared_data
@pytest.mark.parametrize("name", ["dance/rokoko_jesse_dance.bvh", "locomotion/cmu_131_01_start_walk_stop_3dsmax.bvh",
                                  "other/cmu1_jumping_jacks.bvh", "dance/pirouette_ballet.bvh"])
def test_clean_real_takes_keep_every_interior_frame(shared_data, name):
    m = read_bvh(shared_data / "bvh" / name)
    fixed = repair_glitches(m)
    assert not fixed.interpolated and not (fixed.trimmed_start or fixed.trimmed_end or fixed.held_end)
    assert fixed.held_start <= 2
    h = fixed.held_start
    assert np.abs(forward_kinematics(fixed.motion).positions[h:]
                  - forward_kinematics(m).positions[h:]).max() < 1e-9 * skeleton_height(m)


def test_a_360_degree_wrap_and_a_branch_flip_are_unwrapped_not_glitches():
    m = read_bvh(FOLLOW)
    sk = m.skeleton
    v = m.values.copy()
    j = sk.index("rThigh")
    cols = [sk.channel_starts[j] + k for k, c in enumerate(sk.channels[j]) if c.endswith("rotation")]
    v[500:, cols[0]] += 360.0  # a whole turn: same pose
    a, b, c = v[600:650, cols].T.copy()
    v[600:650, cols[0]], v[600:650, cols[1]], v[600:650, cols[2]] = a + 180, 180 - b, c + 180  # same rotation
    flipped = Motion(sk, m.frame_time, v)
    pos = forward_kinematics(flipped).positions
    assert np.abs(pos - forward_kinematics(m).positions).max() < 1e-9  # the body did not move
    clean, flips = unwrap_euler(flipped)
    kinds = {(g.kind, g.frame_start) for g in flips}
    assert ("euler wrap (rThigh)", 499) in kinds
    assert ("euler branch (rThigh)", 599) in kinds and ("euler branch (rThigh)", 649) in kinds
    assert np.abs(np.diff(clean.values[:, cols], axis=0)).max() < 60  # continuous again
    assert np.abs(forward_kinematics(clean).positions - pos).max() < 1e-9
    # none of it is a speed glitch
    assert not [g for g in find_glitches(flipped).glitches if g.frame_start > 10]


def _moved(m: Motion, frames: slice, metres: float) -> Motion:
    v = m.values.copy()
    col = m.skeleton.channel_index(0, "Xposition")
    v[frames, col] += metres / metres_per_unit(skeleton_height(m))
    return Motion(m.skeleton, m.frame_time, v)


def test_a_short_interior_spike_is_interpolated():
    m = read_bvh(FOLLOW)
    spiky = _moved(m, slice(400, 405), 1.0)
    rep = find_glitches(spiky)
    root_runs = [(g.frame_start, g.frame_end) for g in rep.glitches if g.kind == "root speed"]
    assert root_runs == [(400, 404)]
    assert np.flatnonzero(rep.mask[10:]).tolist() == [390, 391, 392, 393, 394]  # 400-404, offset 10
    fixed = repair_glitches(spiky)
    assert fixed.interpolated == ((400, 404),)
    v = fixed.motion.values
    t0 = fixed.trimmed_start
    x0, x1 = v[399 - t0, 0], v[405 - t0, 0]
    assert np.allclose(v[400 - t0:405 - t0, 0], x0 + (x1 - x0) * np.arange(1, 6) / 6)  # linear root
    assert speeds(fixed.motion)[0].max() <= rep.root_limit_mps


def test_a_spike_with_a_ramp_is_repaired_over_the_ramp_too():
    # a tracking spike in the shin (impossible speeds) entered and left through one frame each that moves the
    # foot ~4.5x faster than the take's median but below the hard limit: those frames are part of the glitch
    m = read_bvh(FOLLOW)
    col = m.skeleton.channel_index(m.skeleton.names.index("rShin"), "Xrotation")
    v = m.values.copy()
    v[400:405, col] += 60.0
    v[399, col] += 13.0
    v[405, col] += 16.0
    spiky = Motion(m.skeleton, m.frame_time, v)
    rep = find_glitches(spiky)
    assert [(g.frame_start, g.frame_end) for g in rep.glitches if "rFoot" in g.kind] == [(400, 404)]
    worst = speeds(spiky)[1]
    assert worst[398] < rep.joint_limit_mps and worst[405] < rep.joint_limit_mps  # the ramp breaks no limit
    fixed = repair_glitches(spiky)
    assert (399, 405) in fixed.interpolated
    after = speeds(fixed.motion)[1]
    assert after[395:408].max() < 4.0 * np.median(worst)  # nothing left far above the take's own pace there
    # the take's own fast moves elsewhere are not widened into: only runs the hard limits found are repaired
    assert all(b - a <= 8 for a, b in fixed.interpolated)


def test_glitches_at_the_end_are_trimmed_or_held_when_few():
    m = read_bvh(FOLLOW)
    n = m.frame_count
    fixed = repair_glitches(_moved(m, slice(n - 30, None), 2.0))  # 0.25 s: dropped
    assert fixed.trimmed_end == 30 and fixed.motion.frame_count == n - 30
    assert "trimmed the last 30 frame(s) (0.250 s)" in fixed.summary()
    few = repair_glitches(_moved(m, slice(n - 5, None), 2.0))  # 5 frames: the last good pose held over them
    assert few.held_end == 5 and few.trimmed_end == 0 and few.motion.frame_count == n
    assert np.array_equal(few.motion.values[-6:], np.repeat(few.motion.values[-6:-5], 6, axis=0))


def test_a_long_interior_run_is_refused_naming_frames_and_seconds():
    m = read_bvh(FOLLOW)
    with pytest.raises(GlitchError) as err:
        repair_glitches(_moved(m, slice(400, 700), 2.0))  # 2 m in 0.25 s would still be 8 m/s
    msg = str(err.value)
    assert "frame 400 (3.333 s): root speed" in msg and "too long" in msg and "\n" not in msg


def test_bvh_info_json_gains_glitches(capsys):
    assert main(["bvh", "info", str(LEAD), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    roots = [g for g in d["glitches"] if g["kind"] == "root speed"]
    assert roots and all(g["value"] > g["limit"] for g in roots)
    assert {"frame_start", "frame_end", "kind", "value", "limit"} == set(roots[0])
    assert main(["bvh", "info", str(LEAD)]) == 0
    assert "root speed" in capsys.readouterr().out


def test_two_figures_in_one_file_are_judged_each_on_its_own():
    from rehearse.motion.skeleton import Skeleton

    m = read_bvh(FOLLOW)
    sk = m.skeleton
    j = sk.joint_count
    # the follow twice: the second figure 3 m away, both dancing the same (a duo in one file)
    two = Skeleton(sk.names + tuple(n + "_2" for n in sk.names), sk.parents + tuple(p + j if p >= 0 else -1
                   for p in sk.parents), np.concatenate([sk.offsets, sk.offsets]), sk.channels + sk.channels,
                   sk.end_sites + tuple(type(e)(e.parent + j, e.offset) for e in sk.end_sites))
    v = np.concatenate([m.values, m.values], axis=1)
    v[:, sk.channel_count] += 3.0  # the second root's X position
    duo = Motion(two, m.frame_time, v)
    assert [g for g in find_glitches(duo).glitches if g.frame_start > 10] == []  # 3 m apart is not a speed
    v[400:405, sk.channel_count] += 1.0  # the second figure's root spikes
    hits = [g for g in find_glitches(Motion(two, m.frame_time, v)).glitches if g.frame_start > 10]
    assert [(g.frame_start, g.frame_end, g.kind) for g in hits][0] == (400, 404, "root speed")


def test_a_rig_without_height_keeps_the_adult_limits():
    from rehearse.motion.skeleton import Skeleton

    sk = Skeleton(("root",), (-1,), np.zeros((1, 3)), (("Xposition", "Yposition", "Zposition"),))
    walk = np.zeros((240, 3))
    walk[:, 0] = np.arange(240) * 1.5 / 120  # 1.5 m/s along x for 2 s
    rep = find_glitches(Motion(sk, 1 / 120, walk), scale=1.0)
    assert rep.root_limit_mps == 6.0 and not rep.glitches
    walk[100:103, 0] += 1.0
    assert [g.kind for g in find_glitches(Motion(sk, 1 / 120, walk), scale=1.0).glitches] == ["root speed"]
