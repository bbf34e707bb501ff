"""Venues from TOML and from --stage (rehearse/stage/venue.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.stage.venue import VenueError, load_venue, venue_from_size, venue_from_text

GOOD = """\
name = "Town hall"

[stage]
width = 10.0
depth = 6

[[wing]]
name = "SL1"
x = 5.6
y = 1.5
width = 1.2
depth = 1.0

[[wing]]
name = "SR1"
x = -5.6
y = 1.5
width = 1.2
depth = 1.0

[[obstacle]]
name = "pit edge"
kind = "rect"
x = 0.0
y = 0.2
width = 10.0
depth = 0.4

[[obstacle]]
name = "pillar"
kind = "circle"
x = 3.0
y = 4.0
radius = 0.4
"""


def test_a_venue_file_gives_the_stage_its_wings_and_obstacles():
    v = venue_from_text(GOOD, "hall.toml")
    assert (v.stage.width, v.stage.depth, v.name) == (10.0, 6.0, "Town hall")
    assert [(w.name, w.x, w.y) for w in v.stage.wings] == [("SL1", 5.6, 1.5), ("SR1", -5.6, 1.5)]
    assert [o.name for o in v.obstacles] == ["pit edge", "pillar"]
    assert v.blocked(np.array([[0.0, 0.1], [3.0, 4.3], [0.0, 3.0]])).tolist() == [True, True, False]
    assert v.blocked(np.array([[0.0, 0.7]]), clearance=0.35).tolist() == [True]  # a body's radius from the pit
    assert "10 m x 6 m, 2 wing(s)" in v.describe() and "pillar" in v.describe()


def test_without_named_wings_they_are_spaced_evenly():
    v = venue_from_text("[stage]\nwidth = 9\ndepth = 7\nwings_per_side = 2\nwing_width = 1.0\n", "v.toml")
    assert [w.name for w in v.stage.wings] == ["SL1", "SL2", "SR1", "SR2"]
    assert v.stage.wings[0].x == pytest.approx(5.0)


def test_a_size_on_the_command_line():
    v = venue_from_size("10x6", 2)
    assert (v.stage.width, v.stage.depth, len(v.stage.wings)) == (10.0, 6.0, 4)
    with pytest.raises(VenueError, match="expected WIDTHxDEPTH"):
        venue_from_size("10 by 6")


@pytest.mark.parametrize("text, message", [
    ("[stage]\nwidth = 10\n", r"^v.toml:1: stage.depth: missing"),
    ("[stage]\nwidth = 10\ndepth = \"six\"\n", r"^v.toml:3: stage.depth: expected a number of metres, got 'six'"),
    ("[stage]\nwidth = -2\ndepth = 6\n", r"^v.toml:2: stage.width: expected a positive number"),
    ("[stage]\nwidth = 10\ndepth = 6\nwidht = 3\n", r"^v.toml:4: stage.widht: unknown field"),
    ("[stage]\nwidth = 10\ndepth = 6\n[[wing]]\nname = \"A\"\nx = 1\ny = 1\nwidth = 1\n",
     r"^v.toml:4: wing\[0\].depth: missing"),
    ("[stage]\nwidth = 10\ndepth = 6\n[[obstacle]]\nkind = \"star\"\nx = 0\ny = 0\n",
     r"^v.toml:5: obstacle\[0\].kind: expected one of rect, circle"),
    ("width = 10\n", r"^v.toml:1: width: unknown field"),
    ("[stage\nwidth = 10\n", r"^v.toml:1:\d+: .*not valid TOML"),
    ("[stage]\nwidth = nan\ndepth = 6\n", r"^v.toml:2:\d+: stage.width: nan is not a finite number"),
])
def test_a_mistake_is_one_line_naming_file_line_and_field(text, message):
    with pytest.raises(VenueError, match=message) as err:
        venue_from_text(text, "v.toml")
    assert "\n" not in str(err.value)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(VenueError, match=r"nowhere\.toml: cannot read: No such file"):
        load_venue(tmp_path / "nowhere.toml")


_KEYS = st.sampled_from(["name", "width", "depth", "x", "y", "radius", "kind", "wings_per_side", "wing_width", "nmae"])
_VALUES = st.one_of(st.integers(-10**30, 10**30), st.floats(allow_nan=True, allow_infinity=True),
                    st.text(max_size=8), st.booleans(), st.sampled_from(["rect", "circle", "[1, 2]", "{a = 1}"]))


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return v if v.startswith(("[", "{")) else '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else "-inf" if v == float("-inf") else repr(v))
    return str(v)


@settings(max_examples=150, deadline=2000)
@given(st.lists(st.tuples(st.sampled_from(["", "[stage]", "[[wing]]", "[[obstacle]]", "[other]"]),
                          st.lists(st.tuples(_KEYS, _VALUES), max_size=5)), max_size=4))
def test_fuzzed_venue_files_read_or_fail_in_one_line(tables):
    text = "".join(f"{header}\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in body) for header, body in tables)
    try:
        v = venue_from_text(text, "fuzz.toml")
    except VenueError as exc:
        msg = str(exc)
        assert msg.startswith("fuzz.toml") and "\n" not in msg
        return
    assert v.stage.width > 0 and v.stage.depth > 0


@settings(max_examples=150, deadline=2000)
@given(st.text(max_size=200))
def test_any_text_reads_or_fails_in_one_line(text):
    try:
        venue_from_text("[stage]\nwidth = 8\ndepth = 6\n" + text, "any.toml")
    except VenueError as exc:
        assert str(exc).startswith("any.toml") and "\n" not in str(exc)
