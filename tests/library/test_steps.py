"""The step library: import takes cut into measures, one skeleton, annotations, locomotion, the catalogue."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from rehearse.library import AnnotationError, LibraryError, StepLibrary, parse_annotations
from rehearse.motion.bvh import read_bvh
from rehearse.motion.glitches import repair_glitches
from rehearse.motion.kinematics import forward_kinematics
from rehearse.motion.resample import resample
from rehearse.motion.skeleton import Motion
from rehearse.music.timeline import TempoMap

BUNDLED = Path(__file__).resolve().parents[2] / "rehearse" / "data" / "bvh"
LEAD = BUNDLED / "cmu_60_10_salsa_lead_scaled.bvh"
FOLLOW = BUNDLED / "cmu_61_10_salsa_follow_scaled.bvh"
WALK = BUNDLED / "cmu_12_01_walk.bvh"


@pytest.fixture
def lib(tmp_path):
    with StepLibrary.create(tmp_path / "lib") as library:
        yield library


def test_a_take_becomes_one_clip_per_whole_measure(lib):
    tm = TempoMap.constant(120, meter=(4, 4), measures=12)
    clips = lib.import_take(LEAD, tm, take_start_s=0.5)
    take = read_bvh(LEAD)
    # cleaned on import: 4 glitchy first frames (3 impossible, 1 ramp) held at the first good pose, two short runs
    # at 2.6-3.0 s interpolated
    cleaned = repair_glitches(take)
    assert lib.take(clips[0].take)["cleaning"] == cleaned.summary() and cleaned.held_start == 4
    # 10 s take starting 0.5 s into the song: measures of 2 s at 2, 4, 6, 8 -> measures 2..5 are whole
    assert [c.first_measure for c in clips] == [2, 3, 4, 5]
    whole = forward_kinematics(take).positions
    for c in clips:
        m = lib.motion(c.id)
        assert m.skeleton == take.skeleton
        # clip frames are numbered as in the take, and hold the cleaned take's values
        assert np.array_equal(m.values, cleaned.motion.values[c.frame_start: c.frame_stop + 1])
        repaired = [f for a, b in cleaned.interpolated for f in range(a, b + 1)]
        same = [f for f in range(c.frame_start, c.frame_stop + 1) if f not in repaired]
        pos = forward_kinematics(m).positions
        assert np.abs(pos[np.array(same) - c.frame_start] - whole[same]).max() < 1e-6  # a written BVH's rounding
        assert (c.boundaries[-1] - c.boundaries[0]) * c.frame_time == pytest.approx(2.0)
        assert len(c.locomotion) == 1
    assert [c.id for c in lib.clips()] == [c.id for c in clips]


def test_annotated_spans_carry_their_fields(lib):
    tm = TempoMap.constant(100, meter=(4, 4), measures=12)
    ann = parse_annotations("2-3=step:pas de bourree,foot:l,start:plie,end:sous-sus; 1=step:preparation,style:soft")
    clips = lib.import_take(LEAD, tm, -0.1, ann)
    by_id = {c.id: c for c in lib.clips()}
    assert len(by_id) == 2
    span = by_id[clips[0].id]
    assert (span.step, span.foot, span.start_pose, span.end_pose) == ("pas de bourree", "L", "plie", "sous-sus")
    assert span.measure_count == 2 and len(span.locomotion) == 2
    assert lib.clips(step="preparation")[0].style == "soft"


def test_another_skeleton_is_refused_naming_the_joints(lib):
    tm = TempoMap.constant(120, measures=12)
    first = lib.import_take(LEAD, tm, 0.0)
    with pytest.raises(LibraryError) as err:
        lib.import_take(WALK, tm, 0.0)
    assert "only in the library: hip, abdomen" in str(err.value)
    assert "only in the new take: Hips, LHipJoint" in str(err.value)
    # one renamed joint is named precisely
    lead = read_bvh(LEAD)
    sk = lead.skeleton
    names = tuple("lToe" if n == "lFoot" else n for n in sk.names)
    other = Motion(type(sk)(names, sk.parents, sk.offsets, sk.channels, sk.end_sites), lead.frame_time, lead.values)
    with pytest.raises(LibraryError, match=r"lFoot \(only in the library\); lToe \(only in the new take\)"):
        lib.import_take(other, tm, 0.0, name="renamed")
    assert len(lib.clips()) == len(first)  # nothing half-imported


def test_takes_at_other_frame_rates_are_resampled_to_the_library_rate(lib):
    tm = TempoMap.constant(120, measures=12)
    lib.import_take(LEAD, tm, 0.0)
    slow = resample(read_bvh(FOLLOW), 30.0)
    clips = lib.import_take(slow, tm, 0.0, name="follow30")
    assert all(c.frame_time == pytest.approx(read_bvh(LEAD).frame_time) for c in clips)
    assert lib.motion(clips[0].id).fps == pytest.approx(lib.fps)


def test_locomotion_is_computed_in_the_dancers_facing_frame(lib):
    walk = read_bvh(WALK)
    tm = TempoMap.constant(120, meter=(2, 4), measures=10)
    with StepLibrary.create(lib.root.parent / "walk") as wl:
        clips = wl.import_take(walk, tm, 0.0)
        scale = wl.metres_per_unit
    # independent check: root travel over each clip, from FK, against forward + left
    for c in clips:
        m = read_bvh(wl.root / c.file)
        p = forward_kinematics(m).positions[:, 0]
        b = np.array(c.boundaries)
        start = np.array([np.interp(b[0], np.arange(len(p)), p[:, k]) for k in range(3)])
        end = np.array([np.interp(b[-1], np.arange(len(p)), p[:, k]) for k in range(3)])
        travel = np.linalg.norm((end - start)[[0, 2]]) * scale
        loco = c.locomotion[0]
        assert np.hypot(loco.forward_m, loco.left_m) == pytest.approx(travel, rel=1e-6)
        # a straight walk: mostly forward, little sideways, little turning, at walking speed
        assert loco.forward_m > 0.5 and abs(loco.left_m) < 0.2 * loco.forward_m and abs(loco.turn_deg) < 15


def test_annotate_remove_and_rebuild(lib):
    tm = TempoMap.constant(120, measures=12)
    clips = lib.import_take(LEAD, tm, 0.0)
    c = lib.annotate(clips[0].id, step="basic", foot="r", start_pose="closed")
    assert (c.step, c.foot, c.start_pose, c.style) == ("basic", "R", "closed", None)
    with pytest.raises(AnnotationError):
        lib.annotate(clips[0].id, foot="X")
    with pytest.raises(LibraryError, match="did you mean"):
        lib.clip(clips[0].id + "x")
    lib.remove(clips[1].id)
    assert not (lib.root / clips[1].file).exists() and len(lib.clips()) == len(clips) - 1
    # the locomotion cache rebuilds from the files to the same numbers
    before = {c.id: c.locomotion for c in lib.clips()}
    lib.conn.execute("DELETE FROM locomotion")
    lib.conn.commit()
    assert lib.rebuild() == len(before)
    after = {c.id: c.locomotion for c in lib.clips()}
    for k, v in before.items():
        assert [round(x.turn_deg, 9) for x in v] == [round(x.turn_deg, 9) for x in after[k]]


def test_catalogue_is_sqlite_in_wal_mode_and_reopens(lib):
    tm = TempoMap.constant(120, measures=12)
    ids = [c.id for c in lib.import_take(LEAD, tm, 0.0)]
    lib.close()
    conn = sqlite3.connect(lib.root / "catalogue.sqlite")
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    with StepLibrary.open(lib.root) as again:
        assert [c.id for c in again.clips()] == ids
        assert again.skeleton == read_bvh(LEAD).skeleton
        with pytest.raises(LibraryError, match="already in"):
            again.import_take(LEAD, tm, 0.0)
    with pytest.raises(LibraryError, match="not a step library"):
        StepLibrary.open(lib.root / "clips")


@pytest.mark.parametrize("bad", ["1-2", "2-1=step:x", "1=colour:red", "1-2=step:a; 2-3=step:b", "0=step:x",
                                 "1=foot:M"])
def test_bad_annotations_are_refused(bad):
    with pytest.raises(AnnotationError):
        parse_annotations(bad)


def test_a_joint_map_lets_a_renamed_rig_join(lib):
    tm = TempoMap.constant(120, measures=12)
    lib.import_take(LEAD, tm, 0.0)
    lead = read_bvh(LEAD)
    sk = lead.skeleton
    renamed = Motion(sk.renamed({"lFoot": "LeftFoot", "hip": "Hips"}), lead.frame_time, lead.values)
    with pytest.raises(LibraryError, match="LeftFoot"):
        lib.import_take(renamed, tm, 0.0, name="other_rig")
    clips = lib.import_take(renamed, tm, 0.0, name="other_rig", joint_map={"LeftFoot": "lFoot", "Hips": "hip"})
    assert lib.motion(clips[0].id).skeleton == sk
    with pytest.raises(LibraryError, match="no joint named 'Nope'"):
        lib.import_take(renamed, tm, 0.0, name="again", joint_map={"Nope": "hip"})


def test_a_small_library_from_the_bundled_dance_takes(tmp_path):
    from rehearse.library import BUNDLED_DANCE_TAKES

    tm = TempoMap.constant(100, meter=(4, 4), measures=8)
    takes = [(BUNDLED_DANCE_TAKES[0], -0.1, "1-2=step:basic,foot:L; 3=step:turn"), (BUNDLED_DANCE_TAKES[1], -0.1)]
    with StepLibrary.from_takes(tmp_path / "demo", tm, takes) as lib:
        clips = lib.clips()
        assert {c.take for c in clips} == {p.stem for p in BUNDLED_DANCE_TAKES}
        assert [c.step for c in clips if c.take == BUNDLED_DANCE_TAKES[0].stem] == ["basic", "turn"]
        assert all(len(c.locomotion) == c.measure_count for c in clips)
        assert all((lib.root / c.file).is_file() for c in clips)


def test_the_library_keeps_one_up_axis_for_every_clip(lib):
    from rehearse.library import measure_locomotion

    tm = TempoMap.constant(120, measures=12)
    clips = lib.import_take(LEAD, tm, 0.0)
    root = lib.root
    lib.close()
    with StepLibrary.open(root) as again:
        assert again.up == (1, 1.0)  # the salsa take stands on y, and the library remembers it
        for c in clips:
            m = again.motion(c.id)
            mine = measure_locomotion(m, np.array(c.boundaries), again.metres_per_unit, again.up)
            assert again.clip(c.id).locomotion == mine
            # judged with another up axis the same clip would travel differently
            other = measure_locomotion(m, np.array(c.boundaries), again.metres_per_unit, (2, 1.0))
            assert other != mine


def test_clips_never_inherit_a_teleport_and_a_take_that_cannot_be_repaired_is_refused(lib, tmp_path):
    from rehearse.motion.glitches import GlitchError, find_glitches

    tm = TempoMap.constant(120, meter=(4, 4), measures=12)
    clips = lib.import_take(LEAD, tm, take_start_s=-0.5)
    take = read_bvh(LEAD)
    limit = find_glitches(take).root_limit_mps
    for c in clips:
        p = forward_kinematics(lib.motion(c.id)).positions[:, 0]  # metres: the salsa file is in metres
        assert (np.linalg.norm(np.diff(p, axis=0), axis=1) / c.frame_time).max() <= limit
    # the root leaves for 2.5 s, 2 m away: no interpolation can make that a body's motion
    v = take.values.copy()
    v[400:700, 0] += 2.0
    bad = Motion(take.skeleton, take.frame_time, v, source="jumpy.bvh")
    with pytest.raises(GlitchError, match=r"jumpy.bvh: frame 400 \(3.333 s\): root speed"):
        lib.import_take(bad, tm, 0.0, name="jumpy")
    assert {c.take for c in lib.clips()} == {LEAD.stem}
    assert not list((lib.root / "clips").glob("jumpy*"))


def test_a_trimmed_start_keeps_frames_and_measures_on_the_take_clock(tmp_path):
    tm = TempoMap.constant(120, meter=(4, 4), measures=12)
    take = read_bvh(LEAD)
    v = take.values.copy()
    v[:60, 0] += 2.0  # the first half second 2 m away: dropped, not held
    bad = Motion(take.skeleton, take.frame_time, v, source="late.bvh")
    with StepLibrary.create(tmp_path / "a") as a, StepLibrary.create(tmp_path / "b") as b:
        plain = {c.first_measure: c for c in a.import_take(LEAD, tm, 0.5)}
        cut = {c.first_measure: c for c in b.import_take(bad, tm, 0.5, name="late")}
        # the step at 59 -> 60 leaves frame 60 in doubt: it goes too
        assert "trimmed frames 0-60 (0.508 s) at the start" in b.take("late")["cleaning"]
        assert b.take("late")["frames"] == take.frame_count and b.take("late")["start_s"] == 0.5
        assert set(cut) == set(plain)  # 0.5 s lost lies before measure 2's start (2 s on the song)
        for m, c in cut.items():
            assert (c.frame_start, c.frame_stop) == (plain[m].frame_start, plain[m].frame_stop)
            assert np.array_equal(b.motion(c.id).values, a.motion(plain[m].id).values)
