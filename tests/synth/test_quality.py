"""rehearse/synth/quality.py: one dancer's figures against the song's measures and the synthesis report."""

from __future__ import annotations

import pytest

from rehearse.music.timeline import TempoMap
from rehearse.synth.quality import SOURCE_FIGURES, MetricsError, clip_alignment, dancer_quality, song_bounds
from tests.motion.test_kinematic_beats import synthetic


def test_a_motion_shorter_than_the_song_is_refused_with_the_measures_it_holds():
    motion = synthetic(0.5, 0.1, seconds=5.0)  # 5 s at 120 fps
    with pytest.raises(MetricsError, match=r"take.bvh: 600 frames at 120 fps hold 2 of the song's 4 measures"):
        song_bounds(motion, TempoMap.constant(120, (4, 4), 4), "take.bvh")


def test_clip_starts_are_measured_against_their_measures_on_the_motions_frame_grid():
    bounds = song_bounds(synthetic(0.5, 0.1, seconds=5.0), TempoMap.constant(120, (4, 4), 2), "take.bvh")
    assert bounds[:3].tolist() == [0.0, 240.0, 480.0]  # 2 s measures at 120 fps
    synth = {"measures": [{"measure": 1, "clip": "a", "clip_start_frame": 0.2},
                          {"measure": 2, "clip": "b", "clip_start_frame": 241.7}, {"measure": 3}]}
    got = clip_alignment(synth, bounds)
    assert got["clip_alignment_frames"] == [{"measure": 1, "clip": "a", "frames": 0.0},
                                            {"measure": 2, "clip": "b", "frames": 2.0}]  # as written: whole frames
    assert got["clip_alignment_max_frames"] == 2.0


def test_the_reports_source_figures_stand_beside_the_motions_own():
    motion = synthetic(0.5, 0.1, seconds=5.0)
    bounds = song_bounds(motion, TempoMap.constant(120, (4, 4), 2), "take.bvh")
    synth = {name: 0.5 + k for k, name in enumerate(SOURCE_FIGURES)} | {"measures": []}
    got = dancer_quality(motion, bounds, file="take.bvh", dancer="d1", synth=synth)
    assert (got["file"], got["dancer"], got["measures"]) == ("take.bvh", "d1", 2)
    assert {name: got[name] for name in SOURCE_FIGURES} == {name: synth[name] for name in SOURCE_FIGURES}
    assert got["reference_change_p95_m"] == synth["source_change_p95_m"]  # the joins are judged against the sources
    alone = dancer_quality(motion, bounds, file="take.bvh", dancer="d1")
    assert not set(SOURCE_FIGURES) & set(alone) and "clip_alignment_frames" not in alone
