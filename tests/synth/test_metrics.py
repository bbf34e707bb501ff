"""Synthesis metrics on the bundled real clips: skate independent of frame rate, cuts seen, stage frame shared."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.library import BUNDLED_DANCE_TAKES
from rehearse.motion import forward_kinematics
from rehearse.motion.bvh import read_bvh
from rehearse.motion.kinematics import metres_per_unit, skeleton_height, up_axis
from rehearse.motion.resample import resample
from rehearse.motion.skeleton import Motion
from rehearse.music.timeline import TempoMap
from rehearse.synth import metrics
from rehearse.synth.following import stage_track
from rehearse.synth.synthesis import place_on_stage


@pytest.fixture(scope="module")
def follow():
    m = read_bvh(BUNDLED_DANCE_TAKES[1])
    up = up_axis(m)
    return m, up, metres_per_unit(skeleton_height(m, up))


def _slid(m: Motion, mpu: float, speed_m_s: float, frames: slice) -> Motion:
    """``m`` frozen on one pose, its root moved along the floor (BVH x) at ``speed_m_s`` over ``frames``:
    every grounded foot slides at that speed, as a plan followed without planted feet makes it slide."""
    v = np.repeat(m.values[100:101], m.frame_count, axis=0)
    t = np.arange(m.frame_count) * m.frame_time
    x = np.zeros(m.frame_count)
    x[frames] = (t[frames] - t[frames][0]) * speed_m_s / mpu
    x[frames.stop:] = x[frames.stop - 1]
    col = m.skeleton.channel_index(m.skeleton.roots[0], "Xposition")
    v[:, col] += x
    return Motion(m.skeleton, m.frame_time, v)


def test_foot_skate_is_the_standard_definition_and_a_fast_slide_cannot_hide(follow):
    """Contact by height alone: a foot sliding at 2 m/s (faster than any speed-based contact detector lets
    through) counts as grounded and reads 200 cm/s; a still foot reads 0, at any frame rate."""
    m, up, mpu = follow
    slid = _slid(m, mpu, 2.0, slice(240, 480))
    for motion in (slid, resample(slid, 30.0)):
        sk = metrics.foot_skate(motion, metres_per_unit=mpu, up=up)
        per = sk.per_measure(np.array([0, 240, 480, 720, 960]) * motion.fps / m.fps)
        assert per[0]["median_cm_s"] == 0.0 and per[0]["grounded_frames"] > 0
        assert per[1]["median_cm_s"] == pytest.approx(200.0, rel=0.02) and per[1]["sliding_share"] > 0.9
        assert per[3]["p95_cm_s"] < 1e-9
    # the old detector-based reading (slow AND low) did not see the slide at all
    from rehearse.motion.contacts import foot_contacts

    assert not foot_contacts(slid).both[300:420].any()


def test_a_measure_in_the_air_reports_zero_with_no_grounded_frames_not_none(follow):
    m, up, mpu = follow
    sk = metrics.foot_skate(m, metres_per_unit=mpu, up=up)
    sk.grounded[:] = False
    assert sk.stats() == {"median_cm_s": 0.0, "p95_cm_s": 0.0, "sliding_share": 0.0, "grounded_frames": 0}


def test_a_still_pose_has_no_skate_and_no_frame_change(follow):
    m, up, mpu = follow
    still = Motion(m.skeleton, m.frame_time, np.repeat(m.values[100:101], 240, axis=0))
    sk = metrics.foot_skate(still, metres_per_unit=mpu, up=up)
    assert sk.grounded.any() and sk.median() == 0.0
    assert np.all(metrics.frame_change(forward_kinematics(still).positions, mpu) == 0.0)


def test_a_cut_is_a_discontinuity_and_the_take_itself_is_not(follow):
    m, up, mpu = follow
    # measure boundaries every 240 frames; a cut at 480 jumps from frame 480 to frame 800 of the take
    cut = Motion(m.skeleton, m.frame_time, np.concatenate([m.values[:480], m.values[800:1100]]))
    bounds = np.array([0.0, 240.0, 480.0, 720.0])
    for motion, worst_ratio in ((m.slice(0, 780), 1.5), (cut, None)):
        change = metrics.frame_change(forward_kinematics(motion).positions, mpu)
        p95 = np.percentile(metrics.frame_change(forward_kinematics(m).positions, mpu), 95)
        joins = metrics.join_discontinuity(change, bounds[1:-1])
        if worst_ratio is not None:
            assert joins.max() <= worst_ratio * p95
        else:
            assert joins[1] > 5 * p95 and joins[0] <= 1.5 * p95  # the cut at 480, not the boundary at 240


def test_stage_pose_uses_the_stage_frame_of_following_and_placement_hits_it(follow):
    m, up, mpu = follow
    placed = place_on_stage(m, 50, (1.5, 3.0, 135.0), up=up, metres_per_unit=mpu)
    pose = metrics.stage_pose(placed, np.array([50.0, 400.0]), metres_per_unit=mpu, up=up)
    assert pose[0] == pytest.approx([1.5, 3.0, 135.0], abs=1e-6)
    xy, bearing = stage_track(placed, up, mpu)
    assert pose[1, :2] == pytest.approx(xy[400], abs=1e-9)
    assert (pose[1, 2] - np.degrees(bearing[400]) + 180) % 360 - 180 == pytest.approx(0.0, abs=1e-6)


def test_path_errors_take_the_short_way_round():
    pos, turn = metrics.path_errors(np.array([[0.0, 0.0, 179.0], [1.0, 1.0, 10.0]]),
                                    np.array([[0.0, 0.03, -179.0], [1.0, 1.0, 10.0]]))
    assert pos == pytest.approx([0.03, 0.0]) and turn == pytest.approx([2.0, 0.0])


def test_a_root_teleport_is_faster_than_a_body(follow):
    m, up, mpu = follow
    v = m.values.copy()
    root = m.skeleton.roots[0]
    col = m.skeleton.channel_index(root, "Xposition")
    v[600:, col] += 1.0 / mpu  # one metre in one frame
    speed = metrics.root_speed(Motion(m.skeleton, m.frame_time, v), metres_per_unit=mpu)
    assert speed.max() > 50.0 and int(np.argmax(speed)) in (599, 600)
    assert metrics.root_speed(m.slice(300, 1100), metres_per_unit=mpu).max() < metrics.MAX_ROOT_SPEED


def test_song_boundaries_are_frames_from_the_first_downbeat():
    tm = TempoMap.constant(120.0, (4, 4), 8, offset_s=0.5)
    b = metrics.song_boundaries(tm, 120.0)
    assert b == pytest.approx(np.arange(9) * 240.0)
    assert metrics.alignment_frames([240.0, 481.0], b[1:3]) == pytest.approx([0.0, 1.0])


def test_placement_holds_for_a_root_with_an_offset(follow):
    import dataclasses

    m, up, mpu = follow
    sk = m.skeleton
    offsets = sk.offsets.copy()
    offsets[sk.roots[0]] = [0.3 / mpu, 0.0, -0.2 / mpu]  # a rig whose root OFFSET is not the origin
    moved = Motion(dataclasses.replace(sk, offsets=offsets), m.frame_time, m.values)
    placed = place_on_stage(moved, 0, (-2.0, 1.0, -60.0), up=up, metres_per_unit=mpu)
    pose = metrics.stage_pose(placed, np.array([0.0]), metres_per_unit=mpu, up=up)
    assert pose[0] == pytest.approx([-2.0, 1.0, -60.0], abs=1e-6)
