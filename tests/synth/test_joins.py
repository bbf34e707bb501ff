"""Joins: root alignment on the floor, slerp blend at the boundary, natural continuations reproduced."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.library.locomotion import facing_angles
from rehearse.motion import forward_kinematics
from rehearse.motion.skeleton import Motion
from rehearse.synth.joins import DEFAULT_BLEND_S, JoinError, align_to, join


def _by_id(salsa, suffix):
    return next(c for c in salsa.clips() if c.id.endswith(suffix))


def test_aligned_clip_starts_where_and_as_the_previous_ends(salsa):
    a = salsa.motion(_by_id(salsa, "lead_scaled.m001-002").id)
    b = salsa.motion(_by_id(salsa, "follow_scaled.m003-004").id)
    al = align_to(a, b, salsa.up)
    ga, ya, _ = facing_angles(a, salsa.up)
    gb, yb, _ = facing_angles(al, salsa.up)
    assert np.allclose(gb[0], ga[-1], atol=1e-6)
    assert np.angle(np.exp(1j * (yb[0] - ya[-1]))) == pytest.approx(0.0, abs=1e-6)
    # the clip's own shape is kept: joint positions relative to its first root position, turned, are unchanged
    p0 = forward_kinematics(b).positions
    p1 = forward_kinematics(al).positions
    h = salsa.up[0]
    assert np.allclose(p1[..., h], p0[..., h], atol=1e-6)  # heights untouched
    d0 = np.linalg.norm(p0 - p0[:1, :1], axis=-1)
    d1 = np.linalg.norm(p1 - p1[:1, :1], axis=-1)
    assert np.allclose(d0, d1, atol=1e-6)  # a rigid motion of the whole clip


def test_joining_a_natural_continuation_reproduces_the_take(salsa):
    first, second = _by_id(salsa, "lead_scaled.m001-002"), _by_id(salsa, "lead_scaled.m003")
    a, b = salsa.motion(first.id), salsa.motion(second.id)
    assert first.take == second.take and second.frame_start < first.frame_stop  # the clips overlap in the take
    bounds = [(first.boundaries[0], first.boundaries[-1]), (second.boundaries[0], second.boundaries[-1])]
    joined = join([a, b], salsa.up, boundaries=bounds)
    # output frame o is take frame o: the overlap is dropped and the take comes back unchanged
    take = np.concatenate([a.values, b.values[first.frame_stop + 1 - second.frame_start:]])
    n = joined.frame_count
    assert n == int(np.floor(bounds[0][1] - bounds[0][0] + bounds[1][1] - bounds[1][0])) + 1
    want = forward_kinematics(Motion(a.skeleton, a.frame_time, take[:n])).positions
    assert np.abs(forward_kinematics(joined).positions - want).max() < 1e-6


def test_a_blended_join_is_smoother_than_a_cut_and_ends_on_the_next_clip(salsa):
    a = salsa.motion(_by_id(salsa, "lead_scaled.m001-002").id)
    b = salsa.motion(_by_id(salsa, "follow_scaled.m003-004").id)
    fa = a.frame_count

    def jump(m):
        p = forward_kinematics(m).positions
        return np.linalg.norm(np.diff(p[fa - 3: fa + 15], axis=0), axis=-1).max()

    cut = join([a, b], salsa.up, blend_s=a.frame_time)  # one frame: the pose snaps at the next frame
    blended = join([a, b], salsa.up)
    assert jump(blended) < jump(cut)
    own = np.percentile(np.linalg.norm(np.diff(forward_kinematics(b).positions, axis=0), axis=-1).max(1), 99)
    assert jump(blended) < 3 * own  # within the data's own frame-to-frame change, up to a small factor
    # once the blend is over (the shared frame plus the blend frames), the motion is the aligned next clip itself
    k = round(DEFAULT_BLEND_S / a.frame_time) + 1
    tail = forward_kinematics(blended).positions[fa - 1 + k:]
    assert np.allclose(tail, forward_kinematics(align_to(a, b, salsa.up)).positions[k:], atol=1e-6)
    assert not np.allclose(forward_kinematics(blended).positions[fa], forward_kinematics(align_to(a, b, salsa.up))
                           .positions[1], atol=1e-3)  # and inside the blend it is not: the blend did something


def test_other_frame_rates_are_refused(salsa):
    a = salsa.motion(salsa.clips()[0].id)
    b = Motion(a.skeleton, a.frame_time * 2, a.values)
    with pytest.raises(JoinError, match="frame rate"):
        join([a, b], salsa.up)


def test_measure_boundaries_do_not_drift_over_many_joins(salsa):
    c = _by_id(salsa, "follow_scaled.m003-004")
    m = salsa.motion(c.id)
    b0, b1 = c.boundaries[0], c.boundaries[-1]
    assert b0 % 1 and b1 % 1  # fractional boundaries, so rounding per clip would add up
    n = 7
    joined = join([m] * n, salsa.up, boundaries=[(b0, b1)] * n)
    assert joined.frame_count == int(np.floor(n * (b1 - b0))) + 1  # the last boundary within a frame of its place


def test_a_sequenced_walk_becomes_one_motion_on_the_measures(salsa, salsa_graph):
    from rehearse.synth import parse_spec, sequence, sequence_motion

    seq = sequence(salsa_graph, parse_spec("basic x2; turn; basic x2 [foot:R]; cross"))
    m = sequence_motion(salsa, salsa_graph, seq)
    clips = [salsa_graph.clips[c] for c in seq.clips]
    measure_frames = sum(c.boundaries[-1] - c.boundaries[0] for c in clips)
    assert m.frame_count == int(np.floor(measure_frames)) + 1
    # at every join, the frame-to-frame change stays within the source clips' own p99; the one join that is
    # not a natural continuation is smoother blended than snapped within two frames
    src = [forward_kinematics(salsa.motion(c.id)).positions for c in clips]
    p99 = np.percentile(np.concatenate([np.linalg.norm(np.diff(q, axis=0), axis=-1).max(1) for q in src]), 99)
    ends = np.cumsum([c.boundaries[-1] - c.boundaries[0] for c in clips])[:-1].astype(int)

    def join_steps(motion):
        q = forward_kinematics(motion).positions
        step = np.linalg.norm(np.diff(q, axis=0), axis=-1).max(axis=1)
        return np.array([step[e - 2: e + 4].max() for e in ends])

    blended, snapped = join_steps(m), join_steps(sequence_motion(salsa, salsa_graph, seq, blend_s=m.frame_time))
    natural = np.array([salsa_graph.natural[a, b] for a, b in zip(seq.clips, seq.clips[1:], strict=False)])
    # a natural continuation is the take's own frames (a capture's own jump there is the take's, see
    # test_joining_a_natural_continuation_reproduces_the_take); every other join stays within the p99
    assert (blended[~natural] <= p99).all()
    assert (~natural).any() and (blended[~natural] < snapped[~natural]).all()


def test_a_foot_down_across_a_join_stays_planted(salsa):
    """Foot skate (the metrics measure) right after every real join where a foot is down across it: the blend
    alone drags the foot from one clip's footprint to the other's; planted, it stays within the sources' own."""
    from itertools import permutations

    from rehearse.synth.metrics import foot_skate

    kw = dict(metres_per_unit=salsa.metres_per_unit, up=salsa.up)
    clips = salsa.clips()
    motions = {c.id: salsa.motion(c.id) for c in clips}
    own = [foot_skate(m, **kw) for m in motions.values()]
    source = np.median(np.concatenate([s.speed_cm_s[s.grounded] for s in own]))
    window = round(DEFAULT_BLEND_S / clips[0].frame_time) + 2
    dragged, planted = [], []
    for a, b in permutations(clips, 2):
        bounds = [(a.boundaries[0], a.boundaries[-1]), (b.boundaries[0], b.boundaries[-1])]
        j = int(np.ceil(bounds[0][1] - bounds[0][0] - 1e-9))  # the next clip's first output frame
        loose = join([motions[a.id], motions[b.id]], salsa.up, boundaries=bounds, plant_feet=False)
        s0 = foot_skate(loose, **kw)
        across = s0.grounded[j - 1] & s0.grounded[j]
        if not across.any():
            continue
        s1 = foot_skate(join([motions[a.id], motions[b.id]], salsa.up, boundaries=bounds), **kw)
        w = slice(j - 1, j + window)
        down = s0.grounded[w][:, across]
        dragged.append(s0.speed_cm_s[w][:, across][down])
        planted.append(s1.speed_cm_s[w][:, across][down])
    assert len(dragged) >= 5
    before, after = np.median(np.concatenate(dragged)), np.median(np.concatenate(planted))
    assert before > source  # the problem is real on these clips
    assert after < before and after <= 1.1 * source


def test_two_bone_ik_puts_the_ankle_on_target_and_keeps_the_foot_and_the_rest(salsa):
    from rehearse.motion.contacts import find_feet
    from rehearse.synth.joins import two_bone_ik

    m = salsa.motion(salsa.clips()[0].id)
    sk = m.skeleton
    ankle = find_feet(sk).joints["L"][0]
    frames = np.arange(10, 60)
    before = forward_kinematics(m, rotations=True)
    target = before.positions[frames, ankle] + np.array([0.03, 0.05, 0.02])  # a few cm (within reach)
    out = two_bone_ik(m, frames, ankle, target)
    after = forward_kinematics(out, rotations=True)
    assert np.abs(after.positions[frames, ankle] - target).max() < 1e-6
    assert np.allclose(after.rotations[frames, ankle], before.rotations[frames, ankle], atol=1e-9)  # foot kept
    knee, hip = sk.parents[ankle], sk.parents[sk.parents[ankle]]
    leg = {hip, knee, ankle}
    rest = [j for j in range(sk.joint_count) if j not in leg]
    assert np.allclose(after.positions[:, rest], before.positions[:, rest])
    others = np.setdiff1d(np.arange(m.frame_count), frames)
    assert np.array_equal(out.values[others], m.values[others])
    # the knee still bends forwards: it stays on the same side of the hip-ankle line as before
    def side(p):
        n = np.cross(p[frames, ankle] - p[frames, hip], p[frames, knee] - p[frames, hip])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    assert (np.sum(side(after.positions) * side(before.positions), axis=1) > 0.9).all()


def test_alignment_keeps_heights_when_the_root_has_an_offset(salsa):
    """Position channels replace the root's OFFSET (a Rokoko root sits at OFFSET 0 94 0): aligning must not
    subtract it again."""
    from rehearse.motion.skeleton import Skeleton

    clips = salsa.clips()
    a, b = salsa.motion(clips[0].id), salsa.motion(clips[-1].id)  # the lead's first, the follow's last
    sk = a.skeleton
    offsets = sk.offsets.copy()
    offsets[sk.roots[0]] = [0.3, 0.9, -0.2]
    lifted = Skeleton(sk.names, sk.parents, offsets, sk.channels, sk.end_sites)
    a2, b2 = Motion(lifted, a.frame_time, a.values), Motion(lifted, b.frame_time, b.values)
    al = align_to(a2, b2, salsa.up)
    h = salsa.up[0]
    assert np.allclose(forward_kinematics(al).positions[..., h], forward_kinematics(b2).positions[..., h])
    ga, _, _ = facing_angles(a2, salsa.up)
    gb, _, _ = facing_angles(al, salsa.up)
    assert np.allclose(gb[0], ga[-1], atol=1e-6)


def test_a_foot_that_lands_while_its_last_footprint_is_fading_does_not_jump(salsa):
    """A short hop between two footprints the sliding root has put apart: the swing is lengthened into the
    contacts beside it so the foot never moves faster than the swing limit, and it is lifted clear meanwhile
    (on the demo show an ankle once jumped 10-19 cm in one frame where a short hop ended)."""
    from rehearse.motion.contacts import Contacts, find_feet, foot_contacts
    from rehearse.synth.joins import PLANT_FADE_S, plant_contacts

    m = salsa.motion(salsa.clips()[0].id)
    sk = m.skeleton
    n = m.frame_count
    # the left foot's longest real contact, split by a short hop that lands a third of the way into the fade
    down = foot_contacts(m).left
    edges = np.flatnonzero(np.diff(np.concatenate([[0], down.astype(np.int8), [0]])))
    s0, e0 = max(zip(edges[::2], edges[1::2], strict=True), key=lambda r: r[1] - r[0])
    gap = max(2, round(PLANT_FADE_S / m.frame_time) // 3)
    mid = (s0 + e0) // 2
    assert mid - s0 > 10 and e0 - mid - gap > 10
    left = np.zeros(n, dtype=bool)
    left[s0:mid] = True
    left[mid + gap: e0] = True
    v = m.values.copy()
    root = sk.roots[0]
    ground = [sk.channel_index(root, f"{a}position") for i, a in enumerate("XYZ") if i != salsa.up[0]]
    v[:, ground[0]] += 0.001 / salsa.metres_per_unit * np.arange(n)  # the root slides 1 mm a frame under the feet
    slid = Motion(sk, m.frame_time, v)
    contacts = Contacts(left, np.zeros(n, dtype=bool), np.zeros((n, 2)), np.zeros((n, 2)))
    planted = plant_contacts(slid, up=salsa.up, contacts=contacts)
    ankle = find_feet(sk).joints["L"][0]

    def ankle_path(motion):
        return forward_kinematics(motion).positions[:, ankle] * salsa.metres_per_unit

    p, own = ankle_path(planted), ankle_path(slid)
    floor = [i for i in range(3) if i != salsa.up[0]]
    assert np.ptp(p[s0:s0 + 40][:, floor], axis=0).max() < 0.001  # held on its footprint (while the leg reaches)
    # at lift-off the foot is held well away from where the sliding motion puts it ...
    assert np.linalg.norm((p - own)[mid - 1, floor]) > 0.03
    # ... and it goes to the next footprint no faster than the swing limit (the smoothstep's peak over the
    # travelling three fifths of the lengthened swing), never snapping, lifted clear of the floor meanwhile
    from rehearse.motion.kinematics import skeleton_height
    from rehearse.synth.joins import SWING_CATCH_UP, SWING_LIFT

    body = skeleton_height(m, salsa.up) * salsa.metres_per_unit
    step = np.linalg.norm(np.diff(p[:, floor], axis=0), axis=1)
    assert step[s0:e0].max() <= SWING_CATCH_UP * body * m.frame_time * 1.5 / 0.6 * 1.05
    up = salsa.up[0]
    assert p[mid + gap // 2, up] - p[s0:e0, up].min() >= 0.8 * SWING_LIFT * body


def test_the_cross_fade_is_centred_on_the_seam(salsa):
    """Half the blend before the boundary, half after: A is A's own until the fade starts, B is B's own (aligned)
    after it ends."""
    a = salsa.motion(_by_id(salsa, "lead_scaled.m001-002").id)
    b = salsa.motion(_by_id(salsa, "follow_scaled.m003-004").id)
    fa = a.frame_count
    half = round(DEFAULT_BLEND_S / a.frame_time) // 2
    blended = forward_kinematics(join([a, b], salsa.up)).positions
    own_a = forward_kinematics(a).positions
    own_b = forward_kinematics(align_to(a, b, salsa.up)).positions
    assert np.allclose(blended[: fa - 1 - half], own_a[: fa - 1 - half], atol=1e-9)  # before the fade: A itself
    assert not np.allclose(blended[fa - 3], own_a[fa - 3], atol=1e-3)  # the fade began before the seam
    assert np.allclose(blended[fa - 1 + half + 1:], own_b[half + 1:], atol=1e-6)  # after it: B itself


def test_a_leg_coming_back_within_reach_bends_smoothly(salsa):
    """A target pulled in from beyond the leg's reach, a few mm a frame: the knee bends a little each frame
    rather than snapping from locked straight to bent as the target comes within reach (soft IK)."""
    from rehearse.motion.contacts import find_feet
    from rehearse.synth.joins import two_bone_ik

    m = salsa.motion(salsa.clips()[0].id)
    sk = m.skeleton
    ankle = find_feet(sk).joints["L"][0]
    knee, hip = sk.parents[ankle], sk.parents[sk.parents[ankle]]
    frames = np.arange(40, 80)
    p = forward_kinematics(m).positions
    length = np.linalg.norm(p[0, knee] - p[0, hip]) + np.linalg.norm(p[0, ankle] - p[0, knee])
    direction = (p[frames, ankle] - p[frames, hip])
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    reach = np.linspace(1.05, 0.90, frames.size) * length  # from beyond reach to well within, 0.4 % a frame
    out = forward_kinematics(two_bone_ik(m, frames, ankle, p[frames, hip] + direction * reach[:, None])).positions
    thigh, shin = out[frames, hip] - out[frames, knee], out[frames, ankle] - out[frames, knee]
    cos = np.sum(thigh * shin, axis=1) / np.linalg.norm(thigh, axis=1) / np.linalg.norm(shin, axis=1)
    bend = 180.0 - np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert bend.max() > 20.0 and bend.min() < 10.0  # it did go from nearly straight to bent
    assert np.abs(np.diff(bend)).max() < 4.0  # degrees per frame


def test_footprints_hold_each_contact_still_and_a_short_swing_is_lengthened_and_lifted():
    """footprint_offsets: during each contact the foot is exactly on one spot (the mean of where it was
    drawn); between contacts it moves smoothly; a swing too short for the distance between footprints takes
    frames from the contacts beside it, moves no faster than asked, and is marked to lift clear."""
    from rehearse.synth.joins import footprint_offsets

    n = 300
    t = np.arange(n, dtype=float)
    drawn = np.stack([0.01 * t, np.zeros(n)], axis=1)  # a root dragging the foot along at 1 cm a frame
    down = np.ones(n, dtype=bool)
    down[148:151] = False  # a three-frame swing between two long contacts
    move, lift = footprint_offsets(drawn, down)
    foot = drawn + move
    assert np.ptp(foot[:148], axis=0).max() < 1e-12 and np.ptp(foot[151:], axis=0).max() < 1e-12
    assert foot[0, 0] == pytest.approx(drawn[:148, 0].mean()) and not lift.any()
    jump = np.linalg.norm(np.diff(foot, axis=0), axis=1).max()
    assert jump > 0.3  # 1.5 m between the footprints in three frames: what the limit is for
    move, lift = footprint_offsets(drawn, down, max_step=0.03)
    foot = drawn + move
    steps = np.linalg.norm(np.diff(foot, axis=0), axis=1)
    assert steps.max() <= 0.03 * 1.5 / 0.6 + 1e-9  # the smoothstep's peak over the travelling three fifths
    moving = steps > 1e-12
    assert lift[1:][moving].min() > 0 and lift.max() == pytest.approx(1.0)
    assert np.ptp(foot[:40], axis=0).max() < 1e-12 and np.ptp(foot[-40:], axis=0).max() < 1e-12


def test_a_foot_long_in_the_air_keeps_its_lift_off_move_until_its_last_swing():
    """A raised foot held for a second (a pose held mid-step) stays where it was lifted, then goes on to its
    next footprint over the last swing_frames frames only: no jump at lift-off, no drift while held."""
    from rehearse.synth.joins import footprint_offsets

    n = 400
    drawn = np.zeros((n, 2))
    drawn[:, 0] = np.where(np.arange(n) < 100, 0.002 * np.arange(n), 0.2)  # slides, then still
    down = np.zeros(n, dtype=bool)
    down[:100] = True
    down[300:] = True
    move, _ = footprint_offsets(drawn, down, swing_frames=30)
    foot = drawn + move
    steps = np.linalg.norm(np.diff(foot, axis=0), axis=1)
    assert steps[100:269].max() < 1e-12  # held where it lifted off, from lift-off to its last 30 frames
    assert steps[269:300].max() > 0 and steps.max() < 0.2 / 30 * 1.6
