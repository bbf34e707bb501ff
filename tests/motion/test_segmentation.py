"""Cutting takes into measures, and resampling clips between frame rates."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.motion.bvh import format_bvh, parse_bvh, read_bvh
from rehearse.motion.kinematics import forward_kinematics, skeleton_height
from rehearse.motion.resample import resample, sample_at
from rehearse.motion.segmentation import SegmentationError, cut_measures, measure_frames
from rehearse.music.timeline import TempoMap

from .bvh_files import BUNDLED_BVH

SALSA = BUNDLED_BVH / "cmu_60_10_salsa_lead_scaled.bvh"


def test_measure_starts_land_on_the_frames_of_the_song_clock():
    m = read_bvh(SALSA)
    tm = TempoMap.constant(120, meter=(4, 4), measures=20)
    start = 1.3  # the take began 1.3 s into the song
    mf = measure_frames(tm, start, m.frame_time, m.frame_count)
    # 120 bpm 4/4: a measure is 2 s; measure 2 starts at 2.0 s, 0.7 s into the take
    assert mf.measures[0] == 2
    for meas, f0, f1 in zip(mf.measures, mf.start_frames, mf.end_frames, strict=True):
        assert start + f0 * m.frame_time == pytest.approx(tm.measure_start_s(int(meas)), abs=1e-9)
        assert (f1 - f0) * m.frame_time == pytest.approx(2.0, abs=1e-9)
    # whole measures only: the last one ends before the take does
    assert mf.end_frames[-1] <= m.frame_count - 1
    assert start + (m.frame_count - 1) * m.frame_time < tm.measure_start_s(int(mf.measures[-1]) + 2)


def test_clips_span_whole_measures_and_keep_fractional_boundaries():
    m = read_bvh(SALSA)
    tm = TempoMap.constant(96, meter=(3, 4), measures=20)
    clips = cut_measures(m, tm, take_start_s=0.37)
    assert [c.first for c in clips] == list(range(clips[0].first, clips[0].first + len(clips)))
    for c in clips:
        assert c.measure_count == 1
        b = c.boundaries
        assert 0 <= b[0] < 1 and c.motion.frame_count - 2 < b[-1] <= c.motion.frame_count - 1
        assert (b[-1] - b[0]) * m.frame_time == pytest.approx(60 / 96 * 3, abs=1e-9)
        assert np.array_equal(c.motion.values, m.values[c.frame_start: c.frame_stop + 1])
    # consecutive clips share their boundary frame, so a measure graph can join them
    assert all(a.frame_stop >= b.frame_start for a, b in zip(clips, clips[1:], strict=False))


def test_spans_of_several_measures_and_bad_spans():
    m = read_bvh(SALSA)
    tm = TempoMap.constant(120, meter=(2, 4), measures=30)
    clips = cut_measures(m, tm, 0.0, spans=[(2, 3), (4, 7)])
    assert [(c.first, c.last, len(c.boundaries)) for c in clips] == [(2, 3, 3), (4, 7, 5)]
    with pytest.raises(SegmentationError, match="measure 38 is not wholly inside"):
        cut_measures(m, tm, 0.0, spans=[(38, 40)])
    with pytest.raises(SegmentationError, match="no whole measure"):
        cut_measures(m, tm, 100.0)


def test_resampling_keeps_the_pose_and_maps_120_to_30_fps_exactly():
    m = read_bvh(SALSA)
    low = resample(m, 30.0)
    assert low.frame_time == pytest.approx(1 / 30)
    step = (1 / 30) / m.frame_time  # 4.0004... frames: not integer, so slerp is exercised
    assert low.frame_count == int(np.floor((m.frame_count - 1) / step + 1e-9)) + 1
    assert np.array_equal(low.values[0], m.values[0])
    # poses agree with the source at the same instants, to well under a centimetre
    times = np.arange(low.frame_count) * low.frame_time
    nearest = np.round(times / m.frame_time).astype(int)
    p_low = forward_kinematics(low).positions
    p_src = forward_kinematics(m, nearest).positions
    assert np.median(np.abs(p_low - p_src)) < 0.005 * skeleton_height(m)
    # it writes and reads back like any motion
    assert parse_bvh(format_bvh(low)).frame_count == low.frame_count


def test_slerp_halfway_is_between_and_angles_do_not_jump():
    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    mid = sample_at(m, np.arange(m.frame_count - 1) + 0.5)
    p = forward_kinematics(mid).positions
    a = forward_kinematics(m).positions
    # the halfway pose lies close to the average of its neighbours (frame 0 is CMU's T-pose,
    # a jump to frame 1, so start at 1)
    assert np.abs(p - 0.5 * (a[:-1] + a[1:]))[1:].max() < 0.01 * skeleton_height(m)
    # Euler angles stay continuous (no 360 degree flips introduced)
    assert np.abs(np.diff(mid.values, axis=0)).max() <= np.abs(np.diff(m.values, axis=0)).max() + 1.0


def test_resampling_to_the_same_rate_is_the_identity():
    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    assert resample(m, m.fps) is m
    same = sample_at(m, np.arange(m.frame_count, dtype=float))
    assert np.array_equal(same.values, m.values)


def test_measures_resampled_to_a_fixed_frame_count_line_up():
    from rehearse.motion.segmentation import sample_measures

    m = read_bvh(SALSA)
    slow = cut_measures(m, TempoMap.constant(90, meter=(4, 4), measures=10), 0.0, spans=[(1, 2)])[0]
    fast = cut_measures(m, TempoMap.constant(130, meter=(4, 4), measures=12), 0.0, spans=[(2, 3)])[0]
    a = sample_measures(slow.motion, slow.boundaries, 96)
    b = sample_measures(fast.motion, fast.boundaries, 96)
    assert a.frame_count == b.frame_count == 2 * 96 + 1
    assert a.frame_time == pytest.approx(60 / 90 * 4 / 96) and b.frame_time == pytest.approx(60 / 130 * 4 / 96)
    # the first frame is the pose at the downbeat itself (between two captured frames)
    first = sample_at(slow.motion, np.array([slow.boundaries[0]]))
    assert np.array_equal(a.values[0], first.values[0])
    # frame 96 is the second downbeat
    mid = sample_at(slow.motion, np.array([slow.boundaries[1]]))
    assert np.allclose(a.values[96], mid.values[0])
