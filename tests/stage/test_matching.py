"""Matching: optimality against brute force, constraints, and the paper's equal distances."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.stage.errors import StageError
from rehearse.stage.matching import distance_matrix, match

coords = st.floats(-5, 5, allow_nan=False, width=32)


def brute(a, b):
    D = distance_matrix(a, b)
    perms = [np.array(p) for p in itertools.permutations(range(len(a)))]
    tot = min(D[np.arange(len(a)), p].sum() for p in perms)
    worst = min(D[np.arange(len(a)), p].max() for p in perms)
    return tot, worst


@given(st.integers(2, 6).flatmap(lambda n: st.tuples(
    st.lists(st.tuples(coords, coords), min_size=n, max_size=n),
    st.lists(st.tuples(coords, coords), min_size=n, max_size=n))))
@settings(max_examples=40, deadline=None)
def test_min_total_and_bottleneck_are_optimal(ab):
    a, b = np.array(ab[0], float), np.array(ab[1], float)
    tot, worst = brute(a, b)
    assert match(a, b, "min_total").total == pytest.approx(tot, abs=1e-6)
    bn = match(a, b, "bottleneck")
    assert bn.longest == pytest.approx(worst, abs=1e-6)
    # Among the matchings with that longest distance, the bottleneck mode takes the minimal total.
    D = distance_matrix(a, b)
    best = min(D[np.arange(len(a)), p].sum() for p in itertools.permutations(range(len(a)))
               if D[np.arange(len(a)), p].max() <= worst + 1e-9)
    assert bn.total == pytest.approx(best, abs=1e-6)
    assert sorted(bn.mark) == list(range(len(a)))


@given(n=st.integers(4, 12), spacing=st.floats(0.8, 1.5), reach=st.floats(3.0, 5.0), seed=st.integers(0, 99))
@settings(max_examples=40, deadline=None)
def test_equal_distances_spread_less_than_min_total_on_a_figure_12_case(n, spacing, reach, seed):
    # Figure 12: a huddle at stage right (a) opens into an arc across the stage (b).  Min-total
    # sends the nearest dancers a short way and the others far; equal distances evens it out.
    rng = np.random.default_rng(seed)
    k = int(np.ceil(np.sqrt(n)))
    a = np.array([(i % k, i // k) for i in range(n)], float) * spacing + [-5, 1] + rng.normal(0, 0.01, (n, 2))
    ang = np.radians(np.linspace(-70, 70, n))
    b = np.stack([reach * np.sin(ang), 7 - reach * np.cos(ang)], axis=1)
    mt, eq = match(a, b, "min_total"), match(a, b, "equal")
    assert eq.spread < mt.spread
    assert eq.total >= mt.total - 1e-9  # it pays for fairness in total distance


def test_pins_and_restrictions_are_respected():
    a = np.array([[0, 0], [1, 0], [2, 0], [3, 0]], float)
    b = a.copy()
    allowed = np.ones((4, 4), bool)
    allowed[0] = False
    allowed[0, 3] = True  # pin dancer 0 to mark 3
    allowed[1:, 3] = False
    allowed[2, :2] = False  # dancer 2 restricted to marks 2-3 (its sub-formation)
    r = match(a, b, "min_total", allowed)
    assert r.mark[0] == 3 and r.mark[2] == 2
    for mode in ("equal", "bottleneck"):
        r = match(a, b, mode, allowed)
        assert r.mark[0] == 3 and r.mark[2] in (2, 3)


def test_impossible_constraints_and_unequal_counts_are_errors():
    a = np.zeros((3, 2))
    with pytest.raises(StageError, match="3 dancers but 2 marks"):
        match(a, np.zeros((2, 2)), where="segment 'x' (measures 3-4): ")
    allowed = np.ones((3, 3), bool)
    allowed[:, 0] = False
    for mode in ("min_total", "equal", "bottleneck"):
        with pytest.raises(StageError, match="no way to give every dancer a mark"):
            match(a, np.arange(6.0).reshape(3, 2), mode, allowed)


def test_matching_is_deterministic():
    rng = np.random.default_rng(1)
    a, b = rng.uniform(0, 5, (30, 2)), rng.uniform(0, 5, (30, 2))
    for mode in ("min_total", "equal", "bottleneck"):
        assert np.array_equal(match(a, b, mode).mark, match(a, b, mode).mark)
