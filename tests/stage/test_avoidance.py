"""Collision-free, on-time transitions."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.stage.avoidance import smoothstep, steer


def closest(tr):
    n = tr.shape[1]
    d = np.hypot(*(tr[:, :, None] - tr[:, None, :]).transpose(3, 0, 1, 2))
    d[:, np.arange(n), np.arange(n)] = np.inf
    return d.min()


def test_head_on_swap_passes_without_contact_and_arrives():
    a = np.array([[-3.0, 4.0], [3.0, 4.0]])
    times = np.arange(0, 121) / 30
    tr = steer(a, a[::-1], times, 0.35)
    assert closest(tr) >= 0.7
    assert np.allclose(tr[-1], a[::-1]) and np.allclose(tr[0], a)
    # Without avoidance the straight lines would meet in the middle.
    straight = a[None] + smoothstep(times / 4)[:, None, None] * (a[::-1] - a)[None]
    assert closest(straight) < 0.1


def test_scripted_obstacle_is_avoided_by_the_free_dancer():
    times = np.arange(0, 91) / 30
    obstacle = np.tile([[0.0, 4.0]], (len(times), 1, 1))
    tr = steer(np.array([[-3.0, 4.0]]), np.array([[3.0, 4.0]]), times, 0.35, obstacle, 0.35)
    gap = np.hypot(*(tr[:, 0] - obstacle[:, 0]).T).min()
    assert gap >= 0.7
    assert np.allclose(tr[-1, 0], [3, 4])


def test_dancers_starting_and_ending_on_stage_stay_inside_the_bounds():
    rng = np.random.default_rng(2)
    a = rng.uniform([-5, 0.5], [5, 7.5], (12, 2))
    b = a[rng.permutation(12)]
    tr = steer(a, b, np.arange(0, 181) / 30, 0.35, bounds=(-6, 6, 0, 8))
    assert (tr[..., 0] >= -6 - 1e-9).all() and (tr[..., 0] <= 6 + 1e-9).all()
    assert (tr[..., 1] >= -1e-9).all() and (tr[..., 1] <= 8 + 1e-9).all()


@given(n=st.integers(2, 14), seed=st.integers(0, 10_000), seconds=st.floats(2.0, 8.0))
@settings(max_examples=25, deadline=None)
def test_random_swaps_never_overlap_and_always_arrive(n, seed, seconds):
    rng = np.random.default_rng(seed)
    # Feasible ends: a jittered lattice keeps every mark at least two radii from the others.
    cells = rng.choice(60, size=n, replace=False)
    a = np.stack([cells % 10 * 1.1 - 5, cells // 10 * 1.1 + 1], axis=1)
    b = a[rng.permutation(n)]
    times = np.linspace(0, seconds, int(seconds * 30) + 1)
    tr = steer(a, b, times, 0.35, bounds=(-6, 6, 0, 8))
    assert closest(tr) >= 0.7 - 1e-3
    assert np.allclose(tr[-1], b)
