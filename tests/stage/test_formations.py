"""Formations: shapes, patterns, spacing, symmetry and facing."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.stage.errors import StageError
from rehearse.stage.formations import (
    Formation,
    Shape,
    bearing_to_vector,
    layout,
    vector_to_bearing,
)


def pair_min(p):
    d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    return d.min()


def test_bearing_convention_audience_is_minus_y_and_90_is_stage_left():
    assert np.allclose(bearing_to_vector(0), [0, -1])
    assert np.allclose(bearing_to_vector(90), [1, 0])
    assert np.allclose(bearing_to_vector(180), [0, 1], atol=1e-12)
    assert vector_to_bearing(np.array([-1.0, 0.0])) == pytest.approx(-90)


def test_circle_even_marks_lie_on_the_circle_equally_spaced():
    m = layout(Formation("ring", Shape("circle", centre=(1, 4), radius=2.0), facing="centre"), 8)
    r = np.hypot(*(m.positions - [1, 4]).T)
    assert np.allclose(r, 2.0, atol=1e-3)
    gaps = np.hypot(*np.diff(np.vstack([m.positions, m.positions[:1]]), axis=0).T)
    assert np.ptp(gaps) < 1e-2
    # Facing the centre: the facing vector points from the mark to the centre.
    v = bearing_to_vector(m.facing)
    to_c = ([1, 4] - m.positions) / 2.0
    assert np.allclose(v, to_c, atol=1e-3)


def test_line_even_includes_both_ends_and_faces_the_audience():
    m = layout(Formation("l", Shape("line", points=((-3, 2), (3, 2)))), 4)
    assert np.allclose(m.positions[:, 0], [-3, -1, 1, 3])
    assert np.allclose(m.facing, 0)


@pytest.mark.parametrize("pattern", ["grid", "diagonal"])
def test_area_pattern_with_spacing_keeps_the_spacing_inside_the_shape(pattern):
    f = Formation("b", Shape("block", centre=(0, 4), width=5, depth=3), pattern=pattern, spacing=1.0)
    m = layout(f, 9)
    assert pair_min(m.positions) >= 1.0 - 1e-9
    assert f.shape.contains(m.positions).all()


def test_diagonal_rows_are_staggered():
    f = Formation("b", Shape("block", centre=(0, 4), width=6, depth=4), pattern="diagonal", spacing=1.0)
    p = layout(f, 12).positions
    rows = {}
    for x, y in np.round(p, 6):
        rows.setdefault(y, []).append(x)
    xs = [sorted(v) for _, v in sorted(rows.items()) if len(v) > 1]
    offsets = {round(r[0] % 1.0, 3) for r in xs}
    assert len(offsets) == 2  # two interleaved sets of columns, half a spacing apart


def test_density_sets_the_grid_spacing():
    f = Formation("b", Shape("block", centre=(0, 4), width=8, depth=6), pattern="grid", density=0.25)
    assert pair_min(layout(f, 9).positions) == pytest.approx(2.0)


def test_too_many_marks_for_the_spacing_is_a_one_line_error():
    f = Formation("tight", Shape("line", points=((-1, 2), (1, 2))), spacing=1.0)
    with pytest.raises(StageError, match="more marks than space allows") as e:
        layout(f, 5, where="segment 'x' (measures 1-2): ")
    assert "\n" not in str(e.value) and "segment 'x'" in str(e.value)


def test_marks_closer_than_two_radii_are_rejected():
    f = Formation("ring", Shape("circle", centre=(0, 4), radius=0.5))
    with pytest.raises(StageError, match="closer than two"):
        layout(f, 8)


@given(n=st.integers(2, 11), kind=st.sampled_from(["circle", "line", "arc", "v", "block"]))
@settings(max_examples=30, deadline=None)
def test_mirror_symmetry_pairs_and_one_on_the_axis(n, kind):
    shapes = {
        "circle": Shape("circle", centre=(0, 4), radius=3.0),
        "line": Shape("line", points=((-5, 2), (5, 2))),
        "arc": Shape("arc", centre=(0, 7), radius=5, start_deg=-60, end_deg=60),
        "v": Shape("v", points=((0, 1.5),), arm=5, opening_deg=100),
        "block": Shape("block", centre=(0, 4), width=6, depth=5),
    }
    pattern = "grid" if kind == "block" else "even"
    f = Formation("m", shapes[kind], pattern=pattern, mirror=((0, 0), (0, 8)), facing="along")
    try:
        m = layout(f, n)
    except StageError:
        return  # a narrow V cannot hold every count; that is reported, not faked
    p = m.positions
    mirrored = p * [-1, 1]
    d = np.hypot(*(mirrored[:, None] - p[None]).transpose(2, 0, 1)).min(axis=1)
    assert d.max() < 1e-6
    on_axis = np.abs(p[:, 0]) < 1e-6
    assert on_axis.sum() == n % 2


def test_poisson_is_seeded_and_keeps_its_minimum_spacing():
    f = Formation("p", Shape("circle", centre=(0, 4), radius=3.0), pattern="poisson", spacing=1.1, seed=3)
    a, b = layout(f, 10).positions, layout(f, 10).positions
    assert np.array_equal(a, b)
    assert pair_min(a) >= 1.1 - 1e-9
    other = Formation("p", f.shape, pattern="poisson", spacing=1.1, seed=4)
    assert not np.allclose(layout(other, 10).positions, a)


def test_area_without_spacing_uses_the_widest_spacing_that_fits():
    f = Formation("b", Shape("block", centre=(0, 4), width=4, depth=4), pattern="grid")
    p = layout(f, 4).positions
    assert pair_min(p) > 1.5  # four marks in a 4 m square spread out, not huddled


def test_explicit_points_with_facings():
    f = Formation("x", Shape("points", points=((0, 1), (1, 2))), facings=(10.0, 200.0))
    m = layout(f, 2)
    assert np.allclose(m.facing, [10, -160])
    with pytest.raises(StageError, match="2 explicit points for 3 dancers"):
        layout(f, 3)


@pytest.mark.parametrize("n", [4, 6, 8, 9])
def test_grid_blocks_are_balanced_on_the_shape_centre(n):
    f = Formation("b", Shape("block", centre=(1, 4), width=6, depth=4), pattern="grid", spacing=1.0)
    p = layout(f, n).positions
    assert np.allclose(p.mean(axis=0), [1, 4])
    assert pair_min(p) == pytest.approx(1.0)


@pytest.mark.parametrize("mirror", [None, ((0, 0), (0, 8))])
def test_poisson_without_spacing_spreads_over_the_shape(mirror):
    f = Formation("p", Shape("circle", centre=(0, 4), radius=3.5), pattern="poisson", mirror=mirror, seed=1)
    p = layout(f, 15).positions
    assert len(p) == 15 and pair_min(p) >= 0.7
    assert f.shape.contains(p).all()
    assert np.hypot(*(p - [0, 4]).T).max() > 2.0  # spread out, not huddled in the middle
    if mirror:
        d = np.hypot(*((p * [-1, 1])[:, None] - p[None]).transpose(2, 0, 1)).min(axis=1)
        assert d.max() < 1e-9


def test_formation_from_positions_round_trips_through_json():
    from rehearse.stage.document import formation_from_json, formation_from_positions, formation_to_json

    f = formation_from_positions("now", [[0, 2], [1.5, 3]], [0, 90])
    m = layout(f, 2)
    assert np.allclose(m.positions, [[0, 2], [1.5, 3]]) and np.allclose(m.facing, [0, 90])
    assert formation_from_json(formation_to_json(f)) == f


@pytest.mark.parametrize("shape", [
    {"kind": "circle", "centre": [0, 4], "radius": 2},
    {"kind": "arc", "centre": [0, 6], "radius": 3, "start_deg": -50, "end_deg": 40},
    {"kind": "v", "apex": [0, 2], "arm": 3, "opening_deg": 80, "pointing_deg": 10},
    {"kind": "block", "centre": [1, 4], "width": 4, "depth": 2, "rotation_deg": 15},
    {"kind": "line", "from": [-3, 2], "to": [3, 3]},
    {"kind": "polygon", "points": [[0, 1], [3, 4], [0, 7], [-3, 4]]},
    {"kind": "polyline", "points": [[-4, 2], [0, 5], [4, 2]]},
])
def test_every_shape_round_trips_through_json(shape):
    from rehearse.stage.document import formation_from_json, formation_to_json

    f = formation_from_json({"name": "x", "shape": shape, "spacing": 0.9, "mirror": [[0, 0], [0, 8]],
                             "facing": {"towards": [0, 4]}})
    assert formation_from_json(formation_to_json(f)) == f
