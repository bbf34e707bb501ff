"""Crowd variation on the real salsa clips: boundary-preserving time warps, upper-body amplitude with the
lower body untouched, seeded copies, and upper/lower recombination."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.motion import forward_kinematics
from rehearse.motion.rotations import euler_to_matrix
from rehearse.motion.skeleton import Motion
from rehearse.synth.variation import (
    VariationError,
    crowd_copies,
    recombine,
    scale_upper_body,
    time_warp,
    upper_body_joints,
)


def _clip(salsa, k=0):
    """The k-th two-measure clip of the library and its motion."""
    c = [c for c in salsa.clips() if c.measure_count == 2][k]
    return c, salsa.motion(c.id)


def _lower_columns(m: Motion) -> np.ndarray:
    sk = m.skeleton
    upper = set(upper_body_joints(m).tolist())
    return np.array([sk.channel_starts[j] + k for j in range(sk.joint_count) if j not in upper
                     for k in range(len(sk.channels[j]))])


def test_upper_body_is_the_spine_upwards(salsa):
    _, m = _clip(salsa, 0)
    names = {m.skeleton.names[j] for j in upper_body_joints(m)}
    assert {"abdomen", "chest", "neck", "head", "lShldr", "rHand"} <= names
    assert not names & {"hip", "lThigh", "rShin", "lFoot", "rButtock"}


def test_time_warp_keeps_every_boundary_and_is_smooth_and_monotone(salsa):
    c, m = _clip(salsa, 1)
    b = np.rint(c.boundaries).astype(int).clip(0, m.frame_count - 1)
    warped = time_warp(m, c.boundaries, np.random.default_rng(3), strength=0.05)
    assert np.array_equal(warped.values[b], m.values[b])  # bit for bit on the measure boundaries
    assert not np.allclose(warped.values, m.values)
    # the warp itself, read off a channel that counts frames: monotone, within 5 % of a measure, smooth
    sk = m.skeleton
    col = sk.channel_index(sk.roots[0], "Xposition")
    ramp = m.values.copy()
    ramp[:, col] = np.arange(m.frame_count)
    pos = time_warp(Motion(sk, m.frame_time, ramp), c.boundaries, np.random.default_rng(3), 0.05).values[:, col]
    assert (np.diff(pos) > 0).all()
    assert np.abs(pos - np.arange(m.frame_count)).max() <= 0.05 * np.diff(b).max() + 1e-9
    # no kinks: the slope bends by at most the warp's own bound a frame (4 pi^2 strength / measure length)
    assert np.abs(np.diff(pos, 2)).max() <= 4 * np.pi**2 * 0.05 / np.diff(b).min() + 1e-9
    # and across every inner boundary the slope is 1 on both sides: the warp never speeds up a join there
    inner = b[1:-1]
    assert inner.size >= 1
    assert np.abs(pos[inner + 1] - pos[inner] - 1).max() < 0.01
    assert np.abs(pos[inner] - pos[inner - 1] - 1).max() < 0.01
    # the pose changes smoothly too: no frame jumps further than the clip's own fastest frame, up to a hair
    step = lambda q: np.linalg.norm(np.diff(forward_kinematics(q).positions, axis=0), axis=-1).max()  # noqa: E731
    assert step(warped) < 1.3 * step(m)


def test_time_warp_refuses_a_strength_that_would_fold_time(salsa):
    c, m = _clip(salsa, 0)
    with pytest.raises(VariationError, match="strength"):
        time_warp(m, c.boundaries, np.random.default_rng(0), strength=0.4)


def test_upper_body_amplitude_scales_around_the_mean_and_leaves_the_lower_body(salsa):
    _, m = _clip(salsa, -1)
    lower = _lower_columns(m)
    big = scale_upper_body(m, 1.3)
    assert np.array_equal(big.values[:, lower], m.values[:, lower])  # lower body and root bit for bit
    assert not np.allclose(big.values, m.values)
    assert np.array_equal(scale_upper_body(m, 1.0).values, m.values)
    # around a given mean pose, every upper joint's angle from it is exactly scaled
    mean = m.values[0]
    half = scale_upper_body(m, 0.5, mean_pose=mean)
    sk = m.skeleton
    for name in ("chest", "lShldr", "rForeArm"):
        j = sk.index(name)
        order = sk.rotation_order(j)
        cols = [sk.channel_index(j, f"{x}rotation") for x in order]
        ref = euler_to_matrix(np.radians(mean[cols]), order)

        def angle(v):
            r = ref.T @ euler_to_matrix(np.radians(v[:, cols]), order)  # noqa: B023
            return np.arccos(np.clip((np.trace(r, axis1=-2, axis2=-1) - 1) / 2, -1, 1))

        assert np.allclose(angle(half.values), 0.5 * angle(m.values), atol=1e-7)
    # with the clip's own mean, the arms swing wider: the hands travel further relative to the chest
    hand, chest = sk.index("lHand"), sk.index("chest")

    def reach(q):
        p = forward_kinematics(q).positions
        rel = p[:, hand] - p[:, chest]
        return np.linalg.norm(rel - rel.mean(axis=0), axis=1).mean()

    assert reach(big) > reach(m) > reach(scale_upper_body(m, 0.7))


def test_crowd_copies_are_reproducible_by_seed_and_differ_between_seeds(salsa):
    c, m = _clip(salsa, 0)
    b = np.rint(c.boundaries).astype(int).clip(0, m.frame_count - 1)
    one = crowd_copies(m, c.boundaries, 4, seed=7)
    again = crowd_copies(m, c.boundaries, 4, seed=7)
    other = crowd_copies(m, c.boundaries, 4, seed=8)
    assert len(one) == 4
    assert all(np.array_equal(x.values, y.values) for x, y in zip(one, again, strict=True))
    assert all(not np.allclose(x.values, y.values) for x, y in zip(one, other, strict=True))
    assert not np.allclose(one[0].values, one[1].values)  # copies of one crowd differ from each other
    lower = _lower_columns(m)
    for x in one:
        assert np.array_equal(x.values[b][:, lower], m.values[b][:, lower])  # on the marks at every boundary
    # more copies do not change the first ones: copy i depends on (seed, i) alone
    assert np.array_equal(crowd_copies(m, c.boundaries, 6, seed=7)[2].values, one[2].values)


def test_recombine_takes_the_upper_body_of_one_and_the_lower_body_of_another(salsa):
    _, a = _clip(salsa, 0)
    _, b = _clip(salsa, 1)
    mix = recombine(a, b)
    lower = _lower_columns(a)
    upper = np.setdiff1d(np.arange(a.skeleton.channel_count), lower)
    assert np.array_equal(mix.values[:, lower], b.values[:, lower])
    assert np.array_equal(mix.values[:, upper], a.values[:, upper])
    legs = [a.skeleton.index(n) for n in ("lThigh", "lShin", "lFoot", "rFoot")]
    assert np.allclose(forward_kinematics(mix).positions[:, legs], forward_kinematics(b).positions[:, legs])
    with pytest.raises(VariationError, match="frames"):
        recombine(a, a.slice(0, 100))


def test_one_pass_variation_is_the_warp_then_the_scaling(salsa):
    from rehearse.synth.variation import vary

    c, m = _clip(salsa, 1)
    both = vary(m, c.boundaries, np.random.default_rng(5), scale=1.2)
    two = scale_upper_body(time_warp(m, c.boundaries, np.random.default_rng(5)), 1.2, mean_pose=None)
    # the same warp; the amplitude differs only in which frames its mean is taken over
    lower = _lower_columns(m)
    assert np.allclose(both.values[:, lower], two.values[:, lower], atol=1e-9)
    warped = time_warp(m, c.boundaries, np.random.default_rng(5))
    assert not np.allclose(both.values, warped.values)  # and the upper body is scaled
    assert np.array_equal(vary(m, c.boundaries, np.random.default_rng(5), scale=1.0).values, warped.values)


def test_sampling_and_scaling_in_one_pass_is_the_two_calls(salsa):
    """What `rehearse synth` does to a dancer's walk: resampled to the song (fewer or more frames than the
    walk) and the upper body's amplitude varied, in one quaternion pass."""
    from rehearse.motion import sample_at
    from rehearse.motion.kinematics import forward_kinematics, metres_per_unit, skeleton_height
    from rehearse.synth.variation import sample_scaled

    _, m = _clip(salsa, 1)
    for n in (m.frame_count * 3 // 4, m.frame_count + 37):  # slower and faster than recorded
        pos = np.linspace(0.0, m.frame_count - 1.0, n)
        one = sample_scaled(m, pos, 1.2)
        assert one.frame_count == n
        sampled = sample_at(m, pos)
        lower = _lower_columns(m)
        assert np.allclose(one.values[:, lower], sampled.values[:, lower], atol=1e-9)  # the legs as sampled
        two = scale_upper_body(sampled, 1.2)
        # the mean pose is over the walk's frames rather than the resampled ones: hands within 1 mm
        hands = [m.skeleton.index(j) for j in ("lHand", "rHand")]
        gap = np.linalg.norm(forward_kinematics(one).positions[:, hands] - forward_kinematics(two).positions[:, hands],
                             axis=-1) * metres_per_unit(skeleton_height(m))
        print(f"{n} frames: hands within {gap.max() * 1000:.2f} mm of the two calls'")
        assert gap.max() < 0.001
        assert not np.allclose(one.values, sampled.values)  # and the upper body is scaled
        assert np.array_equal(sample_scaled(m, pos, 1.0).values, sampled.values)
