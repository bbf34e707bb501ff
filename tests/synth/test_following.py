"""Following the plan: every measure ends on its absolute target, turns ride on single support, too-fast paths
are named, and locomotion variations mix towards the wanted step."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.library.steps import BUNDLED_BVH
from rehearse.motion import forward_kinematics
from rehearse.motion.contacts import find_feet, single_support
from rehearse.synth.following import (
    HUMAN_SPEED,
    PathTooFast,
    blend_motions,
    choose_variations,
    follow_path,
    follow_path_pose,
    path_speeds,
    root_speeds,
    stage_track,
    turn_on_support,
    wanted_locomotion,
)
from rehearse.synth.joins import _turn_about_up, join, plant_contacts
from rehearse.synth.sequencing import locomotion_array


def clean_clips(salsa):
    """Clips whose captured root stays under 3 m/s at every frame (a capture glitch would mask the edit)."""
    out = []
    for c in salsa.clips():
        xy, _ = stage_track(salsa.motion(c.id), salsa.up, salsa.metres_per_unit)
        if root_speeds(xy, c.frame_time).max() < 3.0:
            out.append(c)
    assert len(out) >= 3
    return out


def two_measure_clips(salsa):
    """The library's two-measure clips (the same length, so they blend frame for frame), by id."""
    out = [c for c in salsa.clips() if c.measure_count == 2]
    assert len(out) >= 2
    return out


def joined(salsa, measures: int):
    """A real joined dance of at least ``measures`` measures, with its output measure boundaries (frames)."""
    clips, total, clean = [], 0, clean_clips(salsa)
    while total < measures:
        c = clean[len(clips) % len(clean)]
        clips.append(c)
        total += c.measure_count
    motions = [salsa.motion(c.id) for c in clips]
    m = join(motions, salsa.up, boundaries=[(c.boundaries[0], c.boundaries[-1]) for c in clips])
    per = np.concatenate([np.diff(c.boundaries) for c in clips])
    return m, np.concatenate([[0.0], np.cumsum(per)])[: measures + 1]


@pytest.fixture(scope="module")
def demo_plan():
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import new_show
    from rehearse.stage.choreography import demo_group_motion
    from rehearse.stage.plan import evaluate

    # the salsa library's tempo, so plan measures and clip measures are one length
    show = new_show(TempoMap.constant(188.6, (4, 4), 16), dancers=8, title="follow")
    demo_group_motion(show)
    return evaluate(show)


def _targets(plan, dancer: int, measures: int):
    poses = [plan.at_measure_end(k) for k in range(measures + 1)]
    pts = np.array([[p[0][dancer, 0], p[0][dancer, 1], np.radians(p[1][dancer])] for p in poses])
    return pts[0], pts[1:]


def test_every_measure_of_a_real_plan_ends_on_its_mark(salsa, demo_plan):
    motion, bounds = joined(salsa, 16)
    src_xy, _ = stage_track(motion, salsa.up, salsa.metres_per_unit)
    assert root_speeds(src_xy, motion.frame_time).max() < 3.0
    b = np.rint(bounds).astype(int).clip(0, motion.frame_count - 1)
    followed = 0
    for d in range(len(demo_plan.dancers)):
        start, targets = _targets(demo_plan, d, 16)
        if (path_speeds(start, targets, b, motion.frame_time) > 3.0).any():
            with pytest.raises(PathTooFast, match=r"measure \d+: .* m/s is danceable"):
                follow_path(motion, bounds, targets, up=salsa.up, metres_per_unit=salsa.metres_per_unit, start=start)
            continue
        out, residual = follow_path(motion, bounds, targets, up=salsa.up, metres_per_unit=salsa.metres_per_unit,
                                    start=start)
        followed += 1
        assert residual.shape == (16,) and (residual <= 0.05).all()
        xy, bearing = stage_track(out, salsa.up, salsa.metres_per_unit)
        assert np.allclose(xy[b[0]], start[:2], atol=0.01)
        turn_error = np.angle(np.exp(1j * (bearing[b[1:]] - targets[:, 2])))
        assert np.abs(np.degrees(turn_error)).max() < 1.0
        assert root_speeds(xy, out.frame_time).max() < HUMAN_SPEED
        # only the root's floor position and yaw changed: height and every other joint are untouched
        root = out.skeleton.roots[0]
        other = np.ones(out.skeleton.channel_count, bool)
        other[list(range(out.skeleton.channel_starts[root], out.skeleton.channel_starts[root] + 6))] = False
        assert np.array_equal(out.values[:, other], motion.values[:, other])
        h = salsa.up[0]
        assert np.allclose(forward_kinematics(out).positions[..., h], forward_kinematics(motion).positions[..., h])
    assert followed >= 4


def test_errors_do_not_add_up_when_the_library_steps_short(salsa):
    # a straight line of 1 m per measure: far more than the salsa travels by itself
    motion, bounds = joined(salsa, 10)
    targets = np.array([[0.0, 1.0 + k, 0.0] for k in range(1, 11)])
    out, residual = follow_path(motion, bounds, targets, up=salsa.up, metres_per_unit=salsa.metres_per_unit,
                                start=np.array([0.0, 1.0, 0.0]))
    assert (residual <= 0.05).all()
    xy, _ = stage_track(out, salsa.up, salsa.metres_per_unit)
    assert xy[-1, 1] == pytest.approx(11.0, abs=0.05)  # the last mark, not the sum of ten measures' errors


def test_the_followed_pose_handed_to_planting_is_the_followed_motions_fk(salsa):
    # following turns and moves each frame rigidly, so its FK gives the edited motion's without a second pass
    motion, bounds = joined(salsa, 6)
    targets = np.array([[0.3 * k, 1.0 + 0.5 * k, 20.0 * k] for k in range(1, 7)])
    targets[:, 2] = np.radians(targets[:, 2])
    out, residual, pose = follow_path_pose(motion, bounds, targets, up=salsa.up,
                                           metres_per_unit=salsa.metres_per_unit, start=np.array([0.0, 1.0, 0.0]))
    again, residual2 = follow_path(motion, bounds, targets, up=salsa.up, metres_per_unit=salsa.metres_per_unit,
                                   start=np.array([0.0, 1.0, 0.0]))
    assert np.array_equal(out.values, again.values) and np.array_equal(residual, residual2)
    fk = forward_kinematics(out)
    assert np.abs(pose.positions - fk.positions).max() < 1e-9
    assert np.abs(pose.end_sites - fk.end_sites).max() < 1e-9
    planted = plant_contacts(out, up=salsa.up, pose=pose)
    assert np.abs(planted.values - plant_contacts(out, up=salsa.up).values).max() < 1e-6
    assert not np.array_equal(planted.values, out.values)  # there was something to plant


def test_turns_ride_on_single_support_about_the_supporting_foot(salsa):
    # the two-measure clip with the most single support in its poorer measure: enough to carry the turns
    def support_frames(c):
        ss = np.zeros(c.frames, bool)
        for p in single_support(salsa.motion(c.id)):
            ss[p.start:p.stop] = True
        b = np.rint(c.boundaries).astype(int)
        return min(ss[b[k]:b[k + 1]].sum() for k in range(len(b) - 1))

    c = max(two_measure_clips(salsa), key=support_frames)
    assert support_frames(c) >= 40  # 45 degrees at the 270 deg/s cap needs 20 frames at 120 fps
    motion = salsa.motion(c.id)
    bounds = np.array(c.boundaries)
    phases = single_support(motion)
    _, bearing0 = stage_track(motion, salsa.up, salsa.metres_per_unit)
    kw = dict(up=salsa.up, metres_per_unit=salsa.metres_per_unit)
    out = turn_on_support(motion, bounds, np.radians([45.0, -30.0]), **kw)
    _, bearing = stage_track(out, salsa.up, salsa.metres_per_unit)
    b = np.rint(bounds).astype(int).clip(0, motion.frame_count - 1)
    assert np.degrees(bearing[b] - bearing0[b]) == pytest.approx([0.0, 45.0, 15.0], abs=1e-6)
    added = np.diff(bearing - bearing0)
    ss = np.zeros(motion.frame_count, bool)
    for p in phases:
        ss[p.start:p.stop] = True
    turning = np.abs(added) > 1e-9
    assert turning.any() and ss[1:][turning].all()  # the turn happens only while one foot carries the weight
    assert np.degrees(np.abs(added)).max() / out.frame_time <= 270.0 + 1e-6  # never faster than MAX_TURN_RATE

    # the supporting foot stays where it is while the body turns about it: each frame's step of the foot is its
    # own step, turned with the body; turning about the root would swing it round
    feet = find_feet(motion.skeleton)
    floor = [i for i in range(3) if i != salsa.up[0]]
    yaw = bearing - bearing0

    def added_slide(m):
        pose = forward_kinematics(m)
        total = 0.0
        for ph in phases:
            s = feet.joints[ph.foot], feet.end_sites[ph.foot]
            centre = np.concatenate([pose.positions[:, s[0]], pose.end_sites[:, s[1]]], axis=1).mean(axis=1)
            src = forward_kinematics(motion)
            c0 = np.concatenate([src.positions[:, s[0]], src.end_sites[:, s[1]]], axis=1).mean(axis=1)
            f = np.arange(ph.start + 1, ph.stop)
            turned = np.einsum("fij,fj->fi", np.stack([_turn_about_up(salsa.up, a) for a in yaw[f - 1]]),
                               c0[f] - c0[f - 1])
            total += np.linalg.norm((centre[f] - centre[f - 1] - turned)[:, floor], axis=1).sum()
        return total

    about_root = turn_on_support(motion, bounds, np.radians([45.0, -30.0]), turn_about="root", **kw)
    assert added_slide(out) < 1e-6 and added_slide(about_root) > 0.05


def test_a_path_too_fast_to_dance_names_the_measure_and_what_it_needs(salsa):
    motion, bounds = joined(salsa, 4)
    targets = np.array([[0.0, 1.0, 0.0], [0.0, 2.0, 0.0], [5.0, 2.0, 0.0], [5.0, 3.0, 0.0]])
    with pytest.raises(PathTooFast) as err:
        follow_path(motion, bounds, targets, up=salsa.up, metres_per_unit=salsa.metres_per_unit,
                    start=np.zeros(3), first_measure=9)
    (problem,) = err.value.problems
    assert problem.measure == 11 and problem.distance_m == pytest.approx(5.0)
    assert "measure 11: 5.0 m in one measure" in str(err.value) and "give it 2 measures" in str(err.value)


def test_wanted_locomotion_reads_the_plan_in_the_dancers_facing():
    # facing the audience (bearing 0 faces -y): a step towards the audience is forward, towards +x is left
    start = np.array([0.0, 5.0, 0.0])
    targets = np.array([[0.0, 4.0, 0.0], [1.0, 4.0, np.radians(90)]])
    w = wanted_locomotion(start, targets)
    assert np.allclose(w, [[1.0, 0.0, 0.0], [0.0, 1.0, 90.0]])


def test_forward_and_sideways_mix_into_a_diagonal():
    fwd, side, back = np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]), np.array([[-1.0, 0.0, 0.0]])
    w = choose_variations([fwd, side, back], np.array([[0.5, 0.5, 0.0]]))
    assert np.allclose(w, [0.5, 0.5, 0.0], atol=1e-6)
    assert np.allclose(choose_variations([fwd, side, back], np.array([[1.2, 0.0, 0.0]])), [1, 0, 0], atol=1e-6)
    # the diagonal from a back step and a side step, whatever the order the candidates come in
    w = choose_variations([side, fwd, back], np.array([[-0.3, 0.7, 0.0]]))
    assert np.allclose(w, [0.7, 0.0, 0.3], atol=1e-6)
    assert (w >= 0).all() and w.sum() == pytest.approx(1.0)


def test_blending_two_real_variations_mixes_their_locomotion(salsa):
    from rehearse.library.locomotion import measure_locomotion

    a, b = two_measure_clips(salsa)[:2]
    ma, mb = salsa.motion(a.id), salsa.motion(b.id)
    la, lb = locomotion_array(a.locomotion), locomotion_array(b.locomotion)
    w = choose_variations([la, lb], 0.5 * (la + lb))
    assert np.allclose(w, [0.5, 0.5], atol=1e-3)
    mix = blend_motions([ma, mb], w, up=salsa.up)
    assert mix.frame_count == ma.frame_count
    got = locomotion_array(measure_locomotion(mix, np.array(a.boundaries), salsa.metres_per_unit, salsa.up))
    # the mix travels between the two (root paths mix linearly; facing is read off the averaged pelvis)
    assert np.abs(got[:, :2] - 0.5 * (la[:, :2] + lb[:, :2])).max() < 0.1
    assert blend_motions([ma, mb], np.array([0.0, 1.0]), up=salsa.up) is mb
    # joint rotations are a proper mean: halfway, each joint's rotation is the geodesic midpoint of the two
    from rehearse.motion.rotations import euler_to_matrix

    j = ma.skeleton.index("lThigh")
    cols = [ma.skeleton.channel_index(j, f"{x}rotation") for x in ma.skeleton.rotation_order(j)]
    r = [euler_to_matrix(np.radians(m.values[:, cols]), ma.skeleton.rotation_order(j)) for m in (ma, mb, mix)]

    def angle(x, y):
        return np.arccos(np.clip((np.einsum("fij,fij->f", x, y) - 1) / 2, -1, 1))

    assert np.allclose(angle(r[2], r[0]), angle(r[2], r[1]), atol=1e-6)
    assert np.allclose(angle(r[2], r[0]), angle(r[0], r[1]) / 2, atol=1e-6)


def test_planting_contacts_after_following_brings_the_skate_back_within_the_sources(salsa, demo_plan):
    """Moving the root to the marks drags planted feet; the contact cleanup holds them on their footprints."""
    from rehearse.synth.joins import plant_contacts
    from rehearse.synth.metrics import foot_skate

    kw = dict(metres_per_unit=salsa.metres_per_unit, up=salsa.up)
    own = [foot_skate(salsa.motion(c.id), **kw) for c in clean_clips(salsa)]
    source = np.median(np.concatenate([s.speed_cm_s[s.grounded] for s in own]))
    motion, bounds = joined(salsa, 16)
    start, targets = _targets(demo_plan, 0, 16)
    out, residual = follow_path(motion, bounds, targets, up=salsa.up, metres_per_unit=salsa.metres_per_unit,
                                start=start)
    followed = foot_skate(out, **kw).median()
    planted = plant_contacts(out, up=salsa.up)
    after = foot_skate(planted, **kw).median()
    assert followed > 1.1 * source  # following the plan alone skates more than the captures do
    assert after < followed and after <= 1.1 * source
    root = planted.skeleton.roots[0]
    cols = slice(planted.skeleton.channel_starts[root], planted.skeleton.channel_starts[root] + 6)
    assert np.array_equal(planted.values[:, cols], out.values[:, cols])  # the marks are still hit: root untouched


def test_bad_targets_are_refused_with_the_measure_named(salsa):
    from rehearse.errors import RehearseError
    from rehearse.synth.following import FollowError

    motion, bounds = joined(salsa, 3)
    kw = dict(up=salsa.up, metres_per_unit=salsa.metres_per_unit)
    good = np.array([[0.0, 1.0, 0.0], [0.0, 1.5, 0.0], [0.0, 2.0, 0.0]])
    bad = good.copy()
    bad[1, 0] = np.nan
    with pytest.raises(FollowError, match="measure 6: target"):
        follow_path(motion, bounds, bad, first_measure=5, **kw)
    with pytest.raises(RehearseError, match="3 targets need 4 boundaries"):
        follow_path(motion, bounds[:3], good, **kw)
    with pytest.raises(FollowError, match="M x 3"):
        follow_path(motion, bounds, good[:, :2], **kw)
    with pytest.raises(FollowError, match="increase"):
        follow_path(motion, np.array([0, 10, 10, 30]), good, **kw)


@pytest.fixture(scope="module")
def six_measures(salsa):
    return joined(salsa, 6)


def test_any_danceable_path_is_followed_exactly(salsa, six_measures):
    """Random marks and facings within the danceable speed: every measure ends on its mark and facing, and no
    frame of the root goes faster than a body can."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    motion, bounds = six_measures
    dur = np.diff(bounds) * motion.frame_time
    steps = st.tuples(st.floats(0.0, 2.9), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi))

    @settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.lists(steps, min_size=6, max_size=6), st.floats(-np.pi, np.pi))
    def check(moves, facing0):
        start = np.array([0.0, 4.0, facing0])
        pts, at = [], start[:2].copy()
        for (speed, heading, facing), d in zip(moves, dur, strict=True):
            at = at + speed * d * np.array([np.cos(heading), np.sin(heading)])
            pts.append([at[0], at[1], facing])
        targets = np.array(pts)
        out, residual = follow_path(motion, bounds, targets, up=salsa.up, metres_per_unit=salsa.metres_per_unit,
                                    start=start)
        assert (residual <= 0.05).all()
        xy, bearing = stage_track(out, salsa.up, salsa.metres_per_unit)
        b = np.rint(bounds).astype(int).clip(0, motion.frame_count - 1)
        assert np.abs(np.angle(np.exp(1j * (bearing[b[1:]] - targets[:, 2])))).max() < np.radians(1.0)
        assert root_speeds(xy, out.frame_time).max() < HUMAN_SPEED

    check()


def test_a_walk_faces_where_it_goes_and_follows_a_path_in_other_units():
    """The CMU walk (inch-like units, 0.056 m per unit): on the stage its bearing points along its travel, as
    rehearse.stage's convention has it (bearing b faces (sin b, -cos b)), and it follows a path with turns."""
    from rehearse.motion import read_bvh
    from rehearse.motion.kinematics import metres_per_unit, skeleton_height, up_axis

    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    up = up_axis(m)
    mpu = metres_per_unit(skeleton_height(m, up))
    xy, bearing = stage_track(m, up, mpu)
    travel = xy[-1] - xy[0]
    mean = np.angle(np.exp(1j * bearing).mean())
    assert np.linalg.norm(travel) > 3.0
    assert np.dot(travel / np.linalg.norm(travel), [np.sin(mean), -np.cos(mean)]) > 0.95
    b = np.linspace(0, m.frame_count - 1, 5)
    targets = np.array([[0.0, -1.0, 0.0], [1.0, -1.5, np.radians(90)], [2.0, -1.5, np.radians(90)],
                        [2.5, -2.5, 0.0]])
    out, residual = follow_path(m, b, targets, up=up, metres_per_unit=mpu, start=np.zeros(3))
    assert (residual <= 0.05).all()
    got, facing = stage_track(out, up, mpu)
    at = np.rint(b[1:]).astype(int)
    assert np.abs(np.degrees(np.angle(np.exp(1j * (facing[at] - targets[:, 2]))))).max() < 1.0
    assert root_speeds(got, out.frame_time).max() < HUMAN_SPEED


def test_choosing_with_the_turn_inserted_reads_the_clip_as_follow_path_will_make_it_travel():
    from rehearse.motion import read_bvh
    from rehearse.motion.kinematics import metres_per_unit, skeleton_height, up_axis

    fwd, diag = np.array([[1.0, 0.0, 0.0]]), np.array([[0.71, 0.71, 0.0]])
    wanted = np.array([[0.71, 0.71, 90.0]])  # a diagonal step that also turns a quarter to the left
    assert np.allclose(choose_variations([fwd, diag], wanted), [0, 1], atol=1e-6)  # as recorded: the diagonal
    # with the quarter turn added over the measure, the forward step bends to the left by about half of it
    assert np.allclose(choose_variations([fwd, diag], wanted, insert_turns=True), [1, 0], atol=1e-6)
    # "about half" on a real walk: a quarter turn added over one measure turns its travel by 30-50 degrees
    m = read_bvh(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    up = up_axis(m)
    mpu = metres_per_unit(skeleton_height(m, up))
    b = np.array([60, 200, 340])
    out = turn_on_support(m, b, np.radians([90.0, 0.0]), up=up, metres_per_unit=mpu)
    d0, d1 = (np.diff(stage_track(x, up, mpu)[0][b[:2]], axis=0)[0] for x in (m, out))
    bend = np.degrees(np.arctan2(d1[1], d1[0]) - np.arctan2(d0[1], d0[0]))
    assert 30.0 < bend < 50.0
