"""End-to-end synthesis on the bundled real clips: the demo's 8-dancer show over the bundled song."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from rehearse.library import StepLibrary
from rehearse.motion import forward_kinematics
from rehearse.motion.bvh import read_bvh
from rehearse.motion.resample import sample_at
from rehearse.show.document import load_show
from rehearse.show.model import steps_from_json
from rehearse.show.plan import StoredPlan
from rehearse.synth import metrics
from rehearse.synth.joins import DEFAULT_BLEND_S
from rehearse.synth.sequencing import SpecError, SpecItem
from rehearse.synth.synthesis import (
    MeasureWarning,
    Synthesis,
    SynthesisError,
    dancer_runs,
    load_library,
    synthesize,
    video_references,
)

from .demo_show import build_demo


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    show_path, lib_dir = build_demo(tmp_path_factory.mktemp("demo"))
    lib = StepLibrary.open(lib_dir)
    yield show_path, lib
    lib.close()


@pytest.fixture(scope="module")
def data(demo):
    return load_library(demo[1])


@pytest.fixture(scope="module")
def result(demo, data):
    return synthesize(load_show(demo[0]), demo[1], seed=0, lib_data=data)


def _style(show_path, dancer):
    show = load_show(show_path)
    return next(s.constraints["style"] for s in show.steps if s.group == dancer)


def _dancers(demo, style):
    return [d for d in load_show(demo[0]).dancer_ids if _style(demo[0], d) == style]


def test_every_dancer_gets_the_songs_measures_on_the_librarys_skeleton_and_rate(demo, result, data):
    show = load_show(demo[0])
    tm = show.music.tempo_map
    song_end = (tm.measure_start_s(tm.measure_count + 1) - tm.measure_start_s(1)) * data.fps
    assert set(result.motions) == set(show.dancer_ids) and not result.feedback
    for d, m in result.motions.items():
        assert m.frame_count == int(np.floor(song_end)) + 1
        assert m.frame_time == pytest.approx(1 / data.fps, rel=1e-9)
        assert not demo[1].skeleton.topology_differences(m.skeleton)
        rows = result.report["dancers"][d]["measures"]
        assert [r["measure"] for r in rows] == list(range(1, tm.measure_count + 1))
        assert all(r["step"] == "salsa basic" and r["clip"].startswith("cmu_6") for r in rows)
        # the style asked for is the style danced: the lead's clips for the lead's style
        want = "lead" if _style(demo[0], d) == "lead" else "follow"
        assert all(want in r["clip"] for r in rows)


def test_clip_starts_are_within_one_frame_of_the_measure_starts(result):
    for d, rep in result.report["dancers"].items():
        starts = [r for r in rep["measures"] if "beat_alignment_frames" in r]
        assert len(starts) == len(rep["measures"])  # one-measure clips: a clip starts on every measure
        assert max(abs(r["beat_alignment_frames"]) for r in starts) <= 1.0, d


def test_the_measure_starts_show_the_clips_own_boundary_pose(demo, data):
    """Independent of the report: at the frame of each measure start where the take continues naturally,
    the body's shape is the source clip's pose at its measure boundary, at this tempo,
    to within one output frame of time (joins sample clips on their own frame grid)."""
    show = load_show(demo[0])
    show.plan = None  # no following: the root-relative pose is the clips' own
    res = synthesize(show, demo[1], dancers=["d1"], vary=False, plant=False, lib_data=data)
    m = res.motions["d1"]
    song = metrics.song_boundaries(show.music.tempo_map, data.fps)
    rows = res.report["dancers"]["d1"]["measures"]
    pos = forward_kinematics(m).positions

    def shape(p):  # joint-to-joint distances: the body's pose, whatever way the join turned it
        return np.linalg.norm(p[..., :, None, :] - p[..., None, :, :], axis=-1)

    def error(clip, src, measure, o, shift):
        ratio = (clip.boundaries[1] - clip.boundaries[0]) / (song[measure] - song[measure - 1])
        at = sample_at(src, clip.boundaries[0] + (o - song[measure - 1] + shift) * ratio)
        d = shape(forward_kinematics(at).positions) - shape(pos[o])[None]
        return np.abs(d).max(axis=(1, 2)) * data.metres_per_unit

    checked = 0
    for r in rows:
        if r.get("transition_cost") != 0.0:  # a blended join changes the first frames; a natural one does not
            continue
        clip = demo[1].clip(r["clip"])
        src = data.motions[clip.id]
        o = int(round(song[r["measure"] - 1]))
        near = error(clip, src, r["measure"], o, np.linspace(-1, 1, 41)).min()
        late = error(clip, src, r["measure"], o, np.array([12.0])).min()
        # on the real clips: under 1 mm mostly, 6 mm at worst, against ~20 cm for 12 frames late
        assert near < 0.01 and late > 0.1, (r["measure"], near, late)
        checked += 1
    assert checked >= 10


def test_joins_and_retiming_add_no_foot_skate_to_the_sources(demo, data):
    show = load_show(demo[0])
    show.plan = None
    res = synthesize(show, demo[1], dancers=["d1", "d5"], vary=False, plant=False, lib_data=data)
    for d in ("d1", "d5"):
        rep = res.report["dancers"][d]
        assert rep["foot_skate_cm_s"] <= 1.10 * rep["source_foot_skate_cm_s"], d


def test_demo_show_foot_skate_is_within_ten_percent_of_the_sources(result):
    for d, rep in result.report["dancers"].items():
        assert rep["foot_skate_cm_s"] <= 1.10 * rep["source_foot_skate_cm_s"], d


def _p95s(rep):
    return np.array([r["foot_skate"]["p95_cm_s"] for r in rep["measures"]])


def test_following_alone_slides_the_feet_and_planting_holds_them(demo, data, result):
    """Without planting, moving the root under the feet onto the plan slides the grounded feet (by the standard
    height-only measure, in the measures the plan moves the dancer); planted, no measure slides."""
    loose = synthesize(load_show(demo[0]), demo[1], dancers=["d1"], plant=False, lib_data=data)
    rep = loose.report["dancers"]["d1"]
    assert (_p95s(rep) > 100).sum() >= 10 and rep["sliding_share"] > 0.3
    for d, planted in result.report["dancers"].items():
        named = {m for w in planted["warnings"] if w["kind"] == "skate"
                 for m in range(w["measures"][0], w["measures"][1] + 1)}
        slid = {r["measure"] for r in planted["measures"] if r["foot_skate"]["p95_cm_s"] > metrics.FOLLOWED_P95_CM_S}
        assert slid <= named and len(slid) <= 1, d  # any measure over the line is named, and they are rare
        assert planted["sliding_share"] < 0.05 and planted["foot_skate_cm_s"] <= planted["source_foot_skate_cm_s"]
        assert all(r["foot_skate"]["grounded_frames"] > 0 for r in planted["measures"])  # never a hidden measure


def _followed_or_named(rep, d):
    """Every measure is followed (on its mark within 5 cm, feet held) or named in a warning for its dancer."""
    named = {m for w in rep["warnings"] for m in range(w["measures"][0], w["measures"][1] + 1)}
    for r in rep["measures"]:
        if r["followed"]:
            assert r["path_residual_m"] <= 0.05, (d, r["measure"])
        else:
            assert r["measure"] in named, (d, r["measure"])
    assert rep["followed_measures"] >= len(rep["measures"]) // 2, d


def test_follow_style_dancers_meet_the_speed_join_and_path_targets(demo, result):
    for d in _dancers(demo, "follow"):
        rep = result.report["dancers"][d]
        assert rep["max_root_speed_m_s"] < metrics.MAX_ROOT_SPEED, d
        assert rep["join_discontinuity_max_m"] <= rep["source_change_p95_m"], d
        assert rep["placement"]["following"], d
        _followed_or_named(rep, d)


def test_lead_style_dancers_meet_the_speed_and_path_targets(demo, result):
    for d in _dancers(demo, "lead"):
        rep = result.report["dancers"][d]
        assert rep["max_root_speed_m_s"] < metrics.MAX_ROOT_SPEED, d
        assert rep["placement"]["following"], d
        _followed_or_named(rep, d)


def test_lead_style_dancers_joins_are_within_the_as_danced_source_p95(demo, result):
    """The lead's measure 3 ends mid-swing (5.1-5.8 cm a frame as danced, above the clips' 4.7 cm p95) into
    measure 1's nearly still start: the cross-fade centred on the seam slows the swing before the boundary
    (with a blend that began at the boundary, d8 reached 7.1 cm)."""
    for d in _dancers(demo, "lead"):
        rep = result.report["dancers"][d]
        assert rep["join_discontinuity_max_m"] <= rep["source_change_p95_m"], d


def test_the_source_p95_is_that_of_the_clips_as_danced(demo, data, result):
    """Independent of the report: the dancer's clips, each measure resampled onto the song's measure
    length at the output frame rate, give the reported p95; as recorded they change less per frame,
    by about the speed factor (94 bpm takes on a 138 bpm song)."""
    show = load_show(demo[0])
    song = metrics.song_boundaries(show.music.tempo_map, data.fps)
    per = float(np.mean(np.diff(song)))
    for d in ("d1", "d5"):
        rep = result.report["dancers"][d]
        used = sorted({r["clip"] for r in rep["measures"]})
        danced, recorded, lengths = [], [], []
        for cid in used:
            clip = demo[1].clip(cid)
            src = data.motions[cid]
            b0, b1 = clip.boundaries[0], clip.boundaries[-1]
            n = int(np.floor(per)) + 1
            at = sample_at(src, b0 + np.arange(n) * (b1 - b0) / per)
            danced.append(metrics.frame_change(forward_kinematics(at).positions, data.metres_per_unit))
            own = src.slice(int(np.floor(b0)), int(np.ceil(b1)) + 1)
            recorded.append(metrics.frame_change(forward_kinematics(own).positions, data.metres_per_unit))
            lengths.append(b1 - b0)
        p95 = float(np.percentile(np.concatenate(danced), 95))
        raw = float(np.percentile(np.concatenate(recorded), 95))
        assert rep["source_change_p95_m"] == pytest.approx(p95, rel=1e-6), d
        assert rep["source_change_p95_as_recorded_m"] == pytest.approx(raw, rel=1e-6), d
        assert rep["source_speed_factor"] == pytest.approx(np.mean(lengths) / per, rel=1e-9), d
        assert rep["source_speed_factor"] > 1.4  # the takes dance at 94 bpm, the song at 138
        assert 1.2 * raw < p95 < 1.6 * raw, d


def test_same_seed_same_dance(demo, data, result):
    again = synthesize(load_show(demo[0]), demo[1], dancers=["d2"], seed=0, lib_data=data)
    assert np.array_equal(again.motions["d2"].values, result.motions["d2"].values)


def test_video_references_name_only_the_steps_danced_in_the_measures_asked_for(demo, tmp_path):
    """The to-record list's video lines follow what each dancer dances after precedence: where a dancer's own
    entry replaces the group's, the group's step is not asked for by that dancer."""
    from rehearse.library.footage import VideoClip

    show = load_show(demo[0])
    show.groups[0].subgroups = []
    show.steps = steps_from_json([{"group": "all", "step": "salsa basic", "start_measure": 1, "measures": 6},
                                  {"group": "d1", "step": "salsa turn", "start_measure": 3, "measures": 2}])
    clips = [VideoClip(f"v.m00{i}", "v", i, i, 0.0, 2.0, 20, tmp_path, step=step)
             for i, step in enumerate(["salsa basic", "salsa turn", "cha cha"], 1)]

    def warned(*spans: tuple[str, int, int]) -> Synthesis:
        return Synthesis({}, {}, warnings=[MeasureWarning(d, a, b, "travel", "off the mark", "") for d, a, b in spans])

    assert video_references(show, warned(("d1", 3, 4)), clips) == ["salsa turn: v.m002"]
    assert video_references(show, warned(("d1", 4, 5)), clips) == ["salsa turn: v.m002", "salsa basic: v.m001"]
    assert video_references(show, warned(("d2", 3, 4)), clips) == ["salsa basic: v.m001"]
    assert video_references(show, warned(("d2", 7, 8)), clips) == []  # no step there
    assert "## Video in the library" in warned(("d1", 3, 4)).record_list(["salsa turn: v.m002"])


def test_own_entries_win_over_the_groups_and_gaps_hold_the_last_pose(demo, data):
    show = load_show(demo[0])
    show.plan = None
    n = show.music.tempo_map.measure_count
    show.groups[0].subgroups = []
    show.steps = steps_from_json([{"group": "all", "step": "salsa basic", "start_measure": 1, "measures": 6,
                   "constraints": {"style": "follow"}},
                  {"group": "d1", "step": "salsa basic", "start_measure": 3, "measures": 2,
                   "constraints": {"style": "lead"}},
                  {"group": "all", "step": "salsa basic", "start_measure": 10, "measures": n - 9,
                   "constraints": {"style": "follow"}}])
    runs = dancer_runs(show, "d1", n)
    assert [(r.first, r.last) for r in runs] == [(1, 6), (10, n)]
    assert [(i.measures, i.style) for i in runs[0].items] == [(2, "follow"), (2, "lead"), (2, "follow")]
    res = synthesize(show, demo[1], dancers=["d1", "d2"], vary=False, lib_data=data)
    rows = res.report["dancers"]["d1"]["measures"]
    assert ["lead" in r["clip"] for r in rows[:6]] == [False, False, True, True, False, False]
    assert [r["clip"] for r in rows[6:9]] == ["hold"] * 3 and rows[9]["step"] == "salsa basic"
    # a hold stands still: once the step into it is done (the cross-fade out of measure 6, a last step
    # lengthened onto the held footprint: half a second at most) and until the feet set off for measure 10
    m = res.motions["d1"]
    song = metrics.song_boundaries(show.music.tempo_map, data.fps)
    half = int(np.ceil(DEFAULT_BLEND_S / 2 * data.fps)) + 1
    settle = int(round(0.5 * data.fps))
    still = m.values[int(np.ceil(song[6])) + settle: int(np.floor(song[9])) - settle]
    assert still.shape[0] > 100 and np.ptp(still, axis=0).max() < 1e-9
    assert np.ptp(m.values[int(np.floor(song[9])) - half: int(np.floor(song[9]))], axis=0).max() > 1e-3
    assert all("lead" not in r["clip"] for r in res.report["dancers"]["d2"]["measures"] if r["step"])


def test_feedback_when_no_exact_sequence_exists(demo, data):
    show = load_show(demo[0])
    show.steps = steps_from_json([{"group": "all", "step": "salsa basic", "start_measure": 1, "measures": 4,
                   "constraints": {"style": "follow", "foot": "L"}}])  # the follow steps off on the right foot
    res = synthesize(show, demo[1], dancers=["d1", "d2"], lib_data=data)
    assert res.motions == {} and {f.dancer for f in res.feedback} == {"d1", "d2"}
    fb = res.report["feedback"][0]
    assert fb["measures"] == [1, 4] and "left foot" in fb["summary"]
    assert res.report["dancers"]["d1"]["exact"] is False
    text = res.record_list()
    assert "# To record for d1 (measures 1-4)" in text and "- [ ] record 'salsa basic'" in text


def test_unknown_step_names_the_nearest(demo, data):
    show = load_show(demo[0])
    show.steps[0] = replace(show.steps[0], step="salsa basik")
    with pytest.raises(SpecError, match=r"show.steps\[0\].*no step 'salsa basik'.*nearest: 'salsa basic'"):
        synthesize(show, demo[1], lib_data=data)


def test_a_step_past_the_songs_end_names_the_measure(demo, data):
    show = load_show(demo[0])
    n = show.music.tempo_map.measure_count
    show.steps[0] = replace(show.steps[0], start_measure=n - 1, measures=4)
    with pytest.raises(SynthesisError, match=rf"show.steps\[0\].*from measure {n - 1} runs out of the song at "
                       rf"measure {n + 1}: the song has {n} measures"):
        synthesize(show, demo[1], lib_data=data)


def test_a_dancer_without_steps_is_named(demo, data):
    show = load_show(demo[0])
    show.steps = [s for s in show.steps if s.group != "d3"]
    with pytest.raises(SynthesisError, match=r"d3 has no steps in show.steps"):
        synthesize(show, demo[1], lib_data=data)


def test_an_empty_library_says_how_to_fill_it(demo, tmp_path):
    with StepLibrary.create(tmp_path / "empty") as lib, \
            pytest.raises(SynthesisError, match=r"is empty; fill it with 'rehearse library import"):
        synthesize(load_show(demo[0]), lib)


def test_a_library_with_two_skeletons_is_refused(demo, tmp_path):
    import shutil

    from rehearse.library import BUNDLED_BVH
    from rehearse.motion.bvh import write_bvh

    lib_dir = tmp_path / "two"
    shutil.copytree(demo[1].root, lib_dir)
    with StepLibrary.open(lib_dir) as lib:
        clip = lib.clips()[0]
        walk = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")  # a CMU rig of another shape
        write_bvh(walk.slice(0, 50), lib_dir / clip.file)
        with pytest.raises(SynthesisError, match=rf"holds two skeletons: clip {clip.id}"):
            synthesize(load_show(demo[0]), lib)


def test_constraints_with_unknown_keys_are_named(demo, data):
    show = load_show(demo[0])
    show.steps[2] = replace(show.steps[2], constraints={"colour": "red"})
    with pytest.raises(SynthesisError, match=r"show.steps\[2\].constraints.colour: unknown constraint"):
        synthesize(show, demo[1], lib_data=data)


def test_any_step_timeline_gives_runs_or_one_clear_error():
    """Fuzz: whatever show.steps holds (within the schema), the spec is runs covering the asked measures
    exactly, or a SynthesisError naming the entry; never another exception."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import Group, new_show

    show = new_show(TempoMap.constant(120.0, (4, 4), 12), 3)
    show.groups[0].subgroups = [Group("pair", ["d1", "d2"])]
    entry = st.fixed_dictionaries(
        {"group": st.sampled_from(["all", "pair", "d1", "d2", "d3"]), "step": st.sampled_from(["a", "b"]),
         "start_measure": st.integers(1, 14), "measures": st.integers(1, 6)},
        optional={"constraints": st.dictionaries(st.sampled_from(["foot", "start", "end", "style", "knee"]),
                                                 st.sampled_from(["L", "R", "x", "open"]), max_size=3)})

    @settings(max_examples=200, deadline=None)
    @given(st.lists(entry, max_size=6))
    def check(steps):
        show.steps = steps_from_json(steps)
        for d in show.dancer_ids:
            try:
                runs = dancer_runs(show, d, 12)
            except SynthesisError as exc:
                assert str(exc).startswith("show.steps[") and "\n" not in str(exc)
                return
            covered = [m for r in runs for m in range(r.first, r.last + 1)]
            assert covered == sorted(set(covered)) and all(1 <= m <= 12 for m in covered)
            mine = {m for s in steps if s["group"] in (d, "all") or (s["group"] == "pair" and d != "d3")
                    for m in range(s["start_measure"], s["start_measure"] + s["measures"])}
            assert set(covered) == mine

    check()


def test_no_joint_jumps_further_in_a_frame_than_in_the_sources_as_danced(demo, data, result):
    """The largest move of any joint in one frame, anywhere in a dancer's motion, is within 1.25x the largest in
    the clips the dancer uses (retimed to the song's measures).  Joins, following, planting and crowd variation
    all act on it; before planting carried a fading footprint into the next contact, an ankle landing from a
    short hop snapped up to 11 cm in a frame (1.4x the sources')."""
    show = load_show(demo[0])
    song = metrics.song_boundaries(show.music.tempo_map, data.fps)
    per = float(np.mean(np.diff(song)))
    index = {c.id: i for i, c in enumerate(data.graph.clips)}
    for d, m in result.motions.items():
        used = {r["clip"] for r in result.report["dancers"][d]["measures"] if r["step"]}
        src = max(metrics.frame_change(forward_kinematics(data.retimed(index[c], per)).positions,
                                       data.metres_per_unit).max() for c in used)
        out = metrics.frame_change(forward_kinematics(m).positions, data.metres_per_unit).max()
        assert out <= 1.25 * src, (d, out, src)


def _travelling_copy(data, i, forward_m, left_m, name):
    """Clip ``i`` of the demo library as a locomotion variation: its root carried ``forward_m`` / ``left_m``
    further per measure in its starting facing, and its locomotion annotated from the result."""
    import dataclasses

    from rehearse.library.locomotion import facing_angles, measure_locomotion
    from rehearse.motion.skeleton import Motion

    c = data.graph.clips[i]
    m = data.motions[c.id]
    _, yaw, _ = facing_angles(m, data.up)
    b = np.asarray(c.boundaries)
    th = float(np.interp(b[0], np.arange(m.frame_count), yaw))
    f = np.array([np.cos(th), np.sin(th)])
    per = (forward_m * f + left_m * np.array([-f[1], f[0]])) / data.metres_per_unit
    ramp = (np.arange(m.frame_count) - b[0]) / ((b[-1] - b[0]) / c.measure_count)
    sk = m.skeleton
    cols = [sk.channel_index(sk.roots[0], f"{a}position") for a in "XYZ"]
    v = m.values.copy()
    v[:, cols[(data.up[0] + 1) % 3]] += ramp * per[0]
    v[:, cols[(data.up[0] + 2) % 3]] += ramp * per[1]
    moved = Motion(sk, m.frame_time, v)
    return dataclasses.replace(c, id=f"{c.id}.{name}", take=f"{c.take}.{name}",
                               locomotion=measure_locomotion(moved, b, data.metres_per_unit, data.up)), moved


def test_a_forward_and_a_sideways_variation_mix_into_the_planned_diagonal(data):
    """Paper 5.1.2: a library with the follow's basic recorded travelling forward and travelling to the left,
    and a plan that goes diagonally: each measure is danced as a mix of the two, whose own travel is within a
    few cm of the plan's, where either clip alone is 35 cm off and following would have to make up the rest."""
    from rehearse.synth import MotionGraph
    from rehearse.synth.synthesis import LibraryData, Run, synthesize_dancer

    i = next(k for k, c in enumerate(data.graph.clips) if c.style == "follow")
    own = data.graph.clips[i].locomotion[0]
    made = [_travelling_copy(data, i, 0.5 - own.forward_m, -own.left_m, "forward"),
            _travelling_copy(data, i, -own.forward_m, 0.5 - own.left_m, "left")]
    clips = [c for c, _ in made]
    assert [round(c.locomotion[0].forward_m, 3) for c in clips] == [0.5, 0.0]
    motions = {c.id: m for c, m in made}
    graph = MotionGraph.from_motions(clips, [motions[c.id] for c in clips], metres_per_unit=data.metres_per_unit,
                                     up=data.up)
    lib = LibraryData(graph, motions, data.fps, data.up, data.metres_per_unit)
    n = 8
    song = np.arange(n + 1) * (clips[0].boundaries[-1] - clips[0].boundaries[0])
    run = Run(1, (SpecItem("salsa basic", n, style="follow"),), (0,), (None,))
    k = np.arange(n + 1)
    plan = np.stack([0.25 * k, -0.25 * k, np.zeros(n + 1)], axis=1)  # facing bearing 0: 25 cm forward, 25 cm left
    reports = {}
    for blend in (False, True):
        _, rep, _ = synthesize_dancer("d1", [run], lib, song, plan, np.random.default_rng(0), vary=False,
                                      blend=blend)
        reports[blend] = rep
        assert rep["path_error_max_m"] <= 0.05  # on every mark either way: following makes up the rest
    alone, mixed = reports[False]["measures"], reports[True]["measures"]
    assert all("blend" not in r for r in alone)
    assert min(r["travel_correction_m"] for r in alone) > 0.3
    for r in mixed:
        w = r["blend"]
        assert set(w) == {c.id for c in clips} and min(w.values()) > 0.3, r
        assert r["travel_correction_m"] < 0.08, r


def test_the_upper_body_of_one_style_on_the_lower_body_of_another(demo, data):
    """Recombination (paper 5.2.1): constraints {"style": "follow", "upper": "lead"} dance the follow's steps and
    floor path with the lead's arms and torso; an upper style the library lacks is refused, naming what it has."""
    from rehearse.synth.variation import upper_body_joints

    show = load_show(demo[0])
    show.plan = None
    n = show.music.tempo_map.measure_count
    show.steps = steps_from_json([{"group": "d1", "step": "salsa basic", "start_measure": 1, "measures": n,
                   "constraints": {"style": "follow"}}])
    plain = synthesize(show, demo[1], dancers=["d1"], vary=False, plant=False, lib_data=data)
    show.steps[0] = replace(show.steps[0], constraints={**show.steps[0].constraints, "upper": "lead"})
    mixed = synthesize(show, demo[1], dancers=["d1"], vary=False, plant=False, lib_data=data)
    rows = mixed.report["dancers"]["d1"]["measures"]
    assert all("follow" in r["clip"] and "lead" in r["upper_body_from"] for r in rows)
    a, b = plain.motions["d1"], mixed.motions["d1"]
    sk = a.skeleton
    upper = np.array([sk.channel_starts[j] + i for j in upper_body_joints(a) for i in range(len(sk.channels[j]))])
    lower = np.setdiff1d(np.arange(sk.channel_count), upper)
    # the steps and the path are the follow's (the cross-fades at seams mix the lead's arms in too)
    assert np.abs(b.values[:, lower] - a.values[:, lower]).max() < 1e-6
    assert np.abs(b.values[:, upper] - a.values[:, upper]).max() > 5.0  # degrees: other arms
    show.steps[0] = replace(show.steps[0], constraints={**show.steps[0].constraints, "upper": "ballet"})
    with pytest.raises(SynthesisError, match="style 'ballet'.*the library has follow, lead"):
        synthesize(show, demo[1], dancers=["d1"], vary=False, lib_data=data)


def test_the_upper_constraint_is_read_like_every_other_constraint(demo):
    """Constraint names are case-blind and 'upper_style' is 'upper': the recombination style comes through
    whatever way the show spells it, and it does not constrain sequencing."""
    show = load_show(demo[0])
    n = show.music.tempo_map.measure_count
    show.steps = steps_from_json([{"group": "d1", "step": "salsa basic", "start_measure": 1, "measures": 2,
                   "constraints": {"Style": "follow", "Upper": "lead"}},
                  {"group": "d1", "step": "salsa basic", "start_measure": 3, "measures": n - 2,
                   "constraints": {"upper_style": "follow"}}])
    (run,) = dancer_runs(show, "d1", n)
    assert run.upper == ("lead", "follow")
    assert [i.style for i in run.items] == ["follow", None]
    assert run.upper_at(2) == "lead" and run.upper_at(3) == "follow"


def _plan_rows(show, dancer):
    """The stored plan's (x, y, bearing) of ``dancer`` per boundary, and a function writing them back."""
    data = show.plan.to_json()
    rows = data["measures"]

    def put(xyb):
        for k, r in enumerate(rows):
            r["positions"][dancer] = [float(v) for v in xyb[k]]
        show.plan = StoredPlan.from_json(data)  # the plan is typed: a new one with the rows changed
    return np.array([r["positions"][dancer] for r in rows], dtype=float), put


def test_a_hold_the_plan_moves_does_not_glide(demo, data):
    """Measures without a step hold a pose: where the plan carries the dancer 3 m over them, the feet stay
    planted (no grounded foot slides) and the measures are named, with what to record, instead of a frozen
    pose gliding along the floor."""
    show = load_show(demo[0])
    n = show.music.tempo_map.measure_count
    show.steps = steps_from_json([{"group": "d1", "step": "salsa basic", "start_measure": 1, "measures": 4,
                   "constraints": {"style": "follow"}},
                  {"group": "d1", "step": "salsa basic", "start_measure": 7, "measures": n - 6,
                   "constraints": {"style": "follow"}}])
    xyb, put = _plan_rows(show, "d1")
    xyb[:, :2] = xyb[0, :2]
    xyb[:, 2] = 0.0
    xyb[6:, 0] += 3.0  # measures 5-6 (boundaries 4 -> 6) carry the dancer 3 m to stage left
    put(xyb)
    res = synthesize(show, demo[1], dancers=["d1"], vary=False, lib_data=data)
    rep = res.report["dancers"]["d1"]
    rows = rep["measures"]
    assert [r["clip"] for r in rows[4:6]] == ["hold", "hold"]
    assert max(r["foot_skate"]["p95_cm_s"] for r in rows) <= metrics.FOLLOWED_P95_CM_S
    held = [w for w in res.warnings if w.kind == "travel" and w.first <= 6 and w.last >= 5]
    assert held and "hold a pose" in held[0].record and "left" in held[0].record
    assert not rows[4]["followed"] and not rows[5]["followed"]
    assert rows[1]["followed"] and rows[1]["path_residual_m"] <= 0.05
    assert "hold a pose" in res.record_list()


def test_one_measure_too_fast_degrades_that_measure_only_and_says_so(demo, data):
    """A plan that asks 8 m in measure 3 once left the whole dancer unfollowed, on the first mark, silently;
    now measure 3 goes as far as planted feet allow and is named, and the marks well after it are met."""
    show = load_show(demo[0])
    xyb, put = _plan_rows(show, "d1")
    xyb[:, :2] = xyb[0, :2]
    xyb[:, 2] = 0.0
    xyb[3:, 0] += 8.0
    xyb[3:, 0] -= 8.0 * np.clip((np.arange(len(xyb) - 3)) / 6.0, 0, 1)  # and back over six measures
    put(xyb)
    res = synthesize(show, demo[1], dancers=["d1"], vary=False, lib_data=data)
    rep = res.report["dancers"]["d1"]
    assert rep["placement"]["following"]
    rows = {r["measure"]: r for r in rep["measures"]}
    assert not rows[3]["followed"] and "limited" in rows[3]
    assert any(w.first <= 3 <= w.last and w.dancer == "d1" for w in res.warnings)
    late = [r for m, r in rows.items() if m >= 24]
    assert late and all(r["followed"] and r["path_residual_m"] <= 0.05 for r in late)
    assert rows[3]["path_residual_m"] > 1.0 and rows[2]["path_residual_m"] < 0.3
    slid = [m for m, r in rows.items() if r["foot_skate"]["p95_cm_s"] > metrics.FOLLOWED_P95_CM_S]
    named = {m for w in res.warnings if w.kind == "skate" for m in range(w.first, w.last + 1)}
    assert set(slid) <= named and len(slid) <= 2  # a stance stretched to its limit may slip: never silently


def test_a_four_four_clip_is_not_stretched_into_a_seven_eight_measure(demo, data):
    """The library's salsa basics were recorded in 4/4; a song in 7/8 gets no motion for them but the
    feedback to record the step in 7/8, naming the measures."""
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import new_show

    tm = TempoMap.constant(138.0, meter=(7, 8), measures=4, grouping=(2, 2, 3))
    show = new_show(tm, 1, "7/8")
    show.steps = steps_from_json([{"group": "all", "step": "salsa basic", "start_measure": 1, "measures": 4}])
    res = synthesize(show, demo[1], lib_data=data)
    assert not res.motions and res.feedback
    fb = res.feedback[0].feedback
    assert "7/8" in fb.summary and any("record 'salsa basic' in 7/8 (grouping 2+2+3)" in s for s in fb.suggestions)
    assert "in 7/8" in res.record_list()
    assert all(c.meter == "4/4 1+1+1+1" for c in data.graph.clips)


def test_a_step_without_a_style_keeps_one_style_through_the_phrase(demo, data):
    """The library holds the basic in the lead's and the follow's style; a show that names no style gets one
    of them for the whole phrase, not a switch between the two partners' steps from measure to measure."""
    show = load_show(demo[0])
    show.plan = None
    show.steps = steps_from_json([{"group": "d1", "step": "salsa basic", "start_measure": 1, "measures": 12}])
    res = synthesize(show, demo[1], dancers=["d1"], vary=False, lib_data=data)
    rows = [r for r in res.report["dancers"]["d1"]["measures"] if r["step"]]
    styles = {data.graph.clips[data.clip_index[r["clip"]]].style for r in rows}
    assert len(rows) == 12 and len(styles) == 1
