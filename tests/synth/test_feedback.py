"""Feedback: when nothing matches exactly, say what to record -- and recording it must make the list danceable."""

from __future__ import annotations

import pytest

from rehearse.synth import NoSequenceError, explain, nearest, parse_spec, sequence

from .helpers import brute_force, clip, pose_graph

BASE = [clip("ch1", "chassé", "R", "fifth", "fourth"), clip("ch2", "chassé", "R", "fourth", "fourth"),
        clip("pi1", "pirouette", "R", "plié", "fifth"), clip("pi2", "pirouette", "L", "plié", "fifth")]


def test_missing_join_names_both_fixes_and_each_fix_works():
    g = pose_graph(BASE)
    spec = parse_spec("chassé x2; pirouette")
    with pytest.raises(NoSequenceError) as e:
        sequence(g, spec)
    msg = str(e.value)
    assert "\n" not in msg
    assert "no way from 'chassé' ending in fourth (right foot) into 'pirouette' from plié" in msg
    assert "record 'chassé' ending in plié" in msg and "'pirouette' starting from fourth" in msg
    # the feedback is right: either recording it asks for makes the specification danceable
    fix_a = BASE + [clip("ch3", "chassé", "R", "fourth", "plié")]
    fix_b = BASE + [clip("pi3", "pirouette", "R", "fourth", "fifth")]
    for clips in (fix_a, fix_b):
        got = sequence(pose_graph(clips), spec)
        assert [c.split("-")[0] for c in got.clip_ids][-1].startswith("pi")


def test_missing_variation_asks_for_exactly_that_variation():
    g = pose_graph(BASE)
    fb = explain(g, parse_spec("chassé [foot:L]; pirouette"))
    assert any("record 'chassé' (1 measure, left foot)" in s for s in fb.suggestions)
    assert "right foot" in fb.problems[0]


def test_nearest_sequence_has_the_fewest_measures_off_the_list():
    g = pose_graph(BASE)
    spec = parse_spec("chassé x2; pirouette")
    near = nearest(g, spec)
    assert near is not None and len(near.per_measure) == 3
    # no exact walk exists, so the best is one measure off; check against every walk
    assert brute_force(g, ["chassé", "chassé", "pirouette"]) is None
    assert len(near.mismatches) == 1
    fb = explain(g, spec)
    assert fb.nearest and fb.nearest[0].clip_ids == near.clip_ids
    md = fb.to_record_list()
    assert md.startswith("# To record") and "- [ ] record 'chassé'" in md


def test_a_count_the_clips_cannot_fill_asks_for_a_take_of_that_length():
    clips = [clip("b2", "basic", "L", "closed", "closed", measures=2), clip("t", "turn", "R", "closed", "closed")]
    g = pose_graph(clips)
    spec = parse_spec("basic x3; turn")
    fb = explain(g, spec)
    assert "cannot be joined to fill 3 measures" in fb.problems[0] and "2 measures long" in fb.problems[0]
    assert fb.suggestions == ["record 'basic' (3 measures) in one take"]
    # recording what it asks for makes the list danceable
    fixed = pose_graph(clips + [clip("b3", "basic", "L", "closed", "closed", measures=3)])
    assert sequence(fixed, spec).clip_ids == ["b3", "t"]
