"""The vectorised BVH frame writer (rehearse.motion.bvh.format_frames): printf's layout, values re-read within precision."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rehearse.motion.bvh import format_frames, parse_bvh


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 9)),
              elements=st.floats(-99999.0, 99999.0, allow_nan=False)),
       st.integers(0, 6))
def test_values_read_back_within_half_a_last_decimal(values, decimals):
    text = format_frames(values, decimals).decode("ascii")
    rows = text.split("\n")
    assert rows[-1] == "" and len(rows) == values.shape[0] + 1
    back = np.array([[float(t) for t in r.split(" ")] for r in rows[:-1]])
    assert np.all(np.abs(back - values) <= 0.5 * 10.0**-decimals * (1 + 1e-9) + 1e-9 * np.abs(values))
    for r in rows[:-1]:  # exactly the decimals asked, no "-0"
        for t in r.split(" "):
            assert (len(t.split(".")[1]) if "." in t else 0) == decimals
            assert not (t.startswith("-") and float(t) == 0.0)


def test_same_text_as_printf_away_from_ties():
    rng = np.random.default_rng(3)
    v = np.concatenate([rng.normal(scale=100, size=(200, 5)), rng.normal(scale=1e-4, size=(200, 5))], axis=1)
    v[0, :3] = [0.0, -0.0, -4e-6]
    expected = "".join(" ".join(f"{x:.5f}" for x in np.round(r, 5) + 0.0) + "\n" for r in v)
    assert format_frames(v, 5).decode() == expected


def test_frames_parse_as_a_bvh_motion_section():
    head = ("HIERARCHY\nROOT Hips\n{\n\tOFFSET 0 0 0\n\tCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
            "Yrotation\n\tEnd Site\n\t{\n\t\tOFFSET 0 1 0\n\t}\n}\nMOTION\nFrames: 3\nFrame Time: 0.008333\n")
    v = np.array([[1.5, -2.25, 100.0, 179.99999, -0.0, 3e-6], [0, 0, 0, 0, 0, 0], [-12345.678901, 1, 2, 3, 4, 5]])
    m = parse_bvh(head.encode() + format_frames(v, 5))
    assert np.abs(m.values - v).max() <= 5e-6


@pytest.mark.parametrize("bad", [np.array([[np.nan]]), np.array([[np.inf, 1.0]]), np.array([[2e7]]), np.zeros(3)])
def test_refuses_what_it_cannot_write(bad):
    with pytest.raises(ValueError):
        format_frames(bad)


def test_no_frames_and_no_channels():
    assert format_frames(np.zeros((0, 4))) == b""
    assert format_frames(np.zeros((2, 0))) == b"\n\n"
