"""Procedural rules and sketched trajectories."""

import numpy as np
import pytest

from rehearse.stage.errors import StageError
from rehearse.stage.rules import Rule, mirror, simulate
from rehearse.stage.trajectories import catmull_rom, group_along_path, interpolate_facing, travel_facing

BOUNDS = (-6.0, 6.0, 0.0, 8.0)
TIMES = np.arange(0, 8 * 30 + 1) / 30.0


def start_block(n=6):
    return np.array([[x, y] for y in (2.0, 3.2) for x in np.linspace(-3, 3, n // 2)])


def min_gap(pos):
    n = pos.shape[1]
    d = np.hypot(*(pos[:, :, None] - pos[:, None, :]).transpose(3, 0, 1, 2))
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d.min()


def test_attractor_gathers_the_group_around_the_point_without_overlap():
    p0 = start_block()
    pos, _ = simulate(p0, np.zeros(6), TIMES, [Rule("attract", point=(0, 5), strength=1.5)], bounds=BOUNDS)
    before = np.hypot(*(p0 - [0, 5]).T).mean()
    after = np.hypot(*(pos[-1] - [0, 5]).T).mean()
    assert after < 0.6 * before
    assert min_gap(pos) >= 0.7 - 1e-3


def test_repel_and_flee_push_away_from_the_point():
    p0 = np.array([[-0.5, 4.0], [0.6, 4.2], [0.0, 3.4]])
    for kind in ("repel", "flee"):
        pos, _ = simulate(p0, np.zeros(3), TIMES, [Rule(kind, point=(0, 4), strength=1.0)], bounds=BOUNDS)
        assert (np.hypot(*(pos[-1] - [0, 4]).T) > np.hypot(*(p0 - [0, 4]).T) + 0.5).all()


def test_spread_fills_the_stage_and_stays_on_it():
    p0 = np.array([[x, y] for x in (-0.4, 0.4) for y in (3.6, 4.4)] + [[0, 5.2]])
    pos, _ = simulate(p0, np.zeros(5), TIMES, [Rule("spread", strength=2.0)], bounds=BOUNDS)
    spread0 = np.hypot(*(p0 - p0.mean(0)).T).mean()
    spread1 = np.hypot(*(pos[-1] - pos[-1].mean(0)).T).mean()
    assert spread1 > 2 * spread0
    assert (np.abs(pos[..., 0]) <= 6 - 0.35 + 1e-9).all() and (pos[..., 1] >= 0.35 - 1e-9).all()


def test_seek_arrives_and_cohesion_draws_together():
    p0 = start_block()
    pos, _ = simulate(p0, np.zeros(6), TIMES, [Rule("seek", point=(4, 6), strength=2.0)], bounds=BOUNDS)
    assert np.hypot(*(pos[-1].mean(0) - [4, 6])) < np.hypot(*(p0.mean(0) - [4, 6])) - 2
    pos, _ = simulate(p0, np.zeros(6), TIMES, [Rule("cohesion", radius=10, strength=1.0)], bounds=BOUNDS)
    assert np.hypot(*(pos[-1] - pos[-1].mean(0)).T).mean() < np.hypot(*(p0 - p0.mean(0)).T).mean()


def test_wander_is_seeded_and_deterministic():
    p0 = start_block()
    rules = [Rule("wander", strength=1.0), Rule("separation", radius=1.2)]
    a, _ = simulate(p0, np.zeros(6), TIMES, rules, bounds=BOUNDS, seed=3)
    b, _ = simulate(p0, np.zeros(6), TIMES, rules, bounds=BOUNDS, seed=3)
    c, _ = simulate(p0, np.zeros(6), TIMES, rules, bounds=BOUNDS, seed=4)
    assert np.array_equal(a, b) and not np.allclose(a, c)
    assert np.hypot(*(a[-1] - p0).T).mean() > 0.5  # they did wander


def test_alignment_turns_velocities_towards_the_neighbours():
    p0 = start_block()
    rules = [Rule("seek", point=(5, 2), strength=0.5), Rule("alignment", radius=3, strength=2.0)]
    pos, fac = simulate(p0, np.zeros(6), TIMES, rules, bounds=BOUNDS)
    v = np.diff(pos[-30:], axis=0).sum(axis=0)
    heading = np.arctan2(v[:, 1], v[:, 0])
    assert np.ptp(heading) < 1.0


def test_cross_over_swaps_the_two_sides_through_each_other_without_contact():
    p0 = np.array([[-3, 2.0], [-3, 3.5], [-3, 5.0], [3, 2.0], [3, 3.5], [3, 5.0]])
    pos, _ = simulate(p0, np.zeros(6), TIMES, [Rule("cross_over")], bounds=BOUNDS)
    assert np.allclose(pos[-1], mirror(p0, ((0, 0), (0, 1))))
    assert min_gap(pos) >= 0.7 - 1e-3
    with pytest.raises(StageError, match="cannot be combined"):
        simulate(p0, np.zeros(6), TIMES, [Rule("cross_over"), Rule("wander")], bounds=BOUNDS)


def test_unknown_rule_is_an_error():
    with pytest.raises(StageError, match="unknown rule 'dance'"):
        simulate(start_block(), np.zeros(6), TIMES, [Rule("dance")], where="segment 's' (measures 1-2): ")


def test_group_along_path_translates_or_rotates_the_formation():
    p0 = np.array([[-1.0, 4.0], [1.0, 4.0], [0.0, 5.0]])
    path = np.array([[0.0, 13 / 3], [3.0, 13 / 3], [3.0, 7.0]])
    times = np.linspace(0, 4, 121)
    pos, fac = group_along_path(p0, np.zeros(3), path, times, "translate")
    assert np.allclose(pos[-1] - pos[-1].mean(0), p0 - p0.mean(0))
    assert np.allclose(pos[-1].mean(0), [3, 7]) and np.allclose(fac, 0)
    pos, fac = group_along_path(p0, np.zeros(3), path, times, "rotate")
    # The path turned 90 degrees left (from heading stage left to heading upstage): so did the formation.
    rel0, rel1 = p0 - p0.mean(0), pos[-1] - pos[-1].mean(0)
    ang = np.degrees(np.arctan2(rel1[1, 1], rel1[1, 0]) - np.arctan2(rel0[1, 1], rel0[1, 0]))
    assert ang == pytest.approx(90, abs=8)
    assert fac[-1, 0] == pytest.approx(ang, abs=1e-6)
    # And never spins: the turn per frame stays small.
    assert np.abs(np.diff(fac[:, 0])).max() < 5


def test_spline_passes_through_the_sketch_points():
    pts = np.array([[0, 2], [2, 3], [3, 5], [1, 6.5]], float)
    c = catmull_rom(pts)
    for p in pts:
        assert np.hypot(*(c - p).T).min() < 1e-9


def test_facing_along_the_path_and_interpolated():
    times = np.linspace(0, 4, 121)
    pos = np.stack([np.linspace(-2, 2, 121), np.full(121, 4.0)], axis=1)[:, None, :]
    f = travel_facing(pos, times, np.array([0.0]), np.array([0.0]))
    assert f[60, 0] == pytest.approx(90, abs=1)  # moving to stage left: faces stage left mid-way
    assert f[0, 0] == pytest.approx(0) and f[-1, 0] == pytest.approx(0)
    g = interpolate_facing(np.array([170.0]), np.array([-170.0]), np.linspace(0, 1, 11))
    assert np.all(np.abs(g[:, 0]) >= 169.999)  # the short way round, through 180


def test_rotating_formation_has_no_speed_spike_at_unevenly_spaced_samples():
    # Measure ends fall between frames, so the plan's clock has a few short steps; turning
    # the formation must follow time, not sample count.
    p0 = np.array([[-2.0, 4.0], [2.0, 4.0], [0.0, 6.0], [0.0, 2.0]])
    path = np.array([[0.0, 4.0], [1.0, 4.5], [2.0, 4.0]])
    times = np.unique(np.concatenate([np.linspace(0, 4, 121), [1.2345, 2.5001, 3.0002]]))
    pos, _ = group_along_path(p0, np.zeros(4), path, times, "rotate", spline=True)
    speed = np.hypot(*np.diff(pos, axis=0).transpose(2, 0, 1)) / np.diff(times)[:, None]
    smooth = np.hypot(*np.diff(pos[::6], axis=0).transpose(2, 0, 1)).max() / np.diff(times[::6]).min()
    assert speed.max() < 1.5 * smooth
