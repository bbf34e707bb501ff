"""Cue JSON -> dataclasses: numeric sorting, every trigger and action kind, errors naming the JSON path, fuzz."""

from __future__ import annotations

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.cues import CueError
from rehearse.cues.cuelist import FloorAction, LookAction, MscAction, OscAction, cue_to_json, parse_cues
from rehearse.errors import RehearseError

FULL = [
    {"number": "10", "label": "end", "trigger": {"type": "go"}, "actions": []},
    {"number": "2", "trigger": {"type": "follow", "wait_s": 1.5}, "actions": [{"type": "msc", "command": "go", "cue": "2", "list": "1"}]},
    {"number": "1.5", "trigger": {"type": "at", "measure": 4, "beat": 2.5},
     "actions": [{"type": "look", "channels": {"1": 255, "17": 0}, "fixtures": {"wash1": {"intensity": 0.5, "colour": "#FF8800"}},
                  "up_s": 3, "down_s": 5, "up_delay_s": 1, "down_delay_s": 0}]},
    {"number": "1", "trigger": {"type": "hang", "wait_s": -0.5}, "actions": [{"type": "osc", "target": "eos", "action": "fire", "cue": "3", "list": "2"},
                                                                             {"type": "osc", "address": "/x", "args": [1, "a"]}]},
    {"number": "3", "actions": [{"type": "floor", "group": "front", "measure": 9}, {"type": "osc", "target": "qlab", "action": "start", "cue": "7"}]},
]  # fmt: skip


def test_sorted_numerically_and_numbers_kept():
    cl = parse_cues(FULL)
    assert [c.number for c in cl] == ["1", "1.5", "2", "3", "10"]
    assert cl.index("1.5") == 1 and cl.index("10.0") == 4


def test_every_kind_parses():
    cl = parse_cues(FULL)
    look = cl[1].actions[0]
    assert isinstance(look, LookAction) and look.channels == {1: 255, 17: 0} and look.fixtures["wash1"].colour == "#ff8800"
    assert look.duration_s == 5 and cl[1].trigger.measure == 4 and cl[1].trigger.beat == 2.5
    assert isinstance(cl[2].actions[0], MscAction) and cl[2].actions[0].command == "GO"
    assert isinstance(cl[0].actions[0], OscAction) and cl[0].trigger.wait_s == -0.5
    assert isinstance(cl[3].actions[0], FloorAction) and cl[3].actions[0].measure == 9


def test_round_trip_through_json():
    cl = parse_cues(FULL)
    again = parse_cues(json.loads(json.dumps([cue_to_json(c) for c in cl])))
    assert again == cl


@pytest.mark.parametrize(
    "bad,where",
    [
        ([{"label": "x"}], r"\$\.cues\[0\]\.number: is missing"),
        ([{"number": "1a.5"}], r"\$\.cues\[0\]\.number"),
        ([{"number": "1"}, {"number": "1.0"}], r"\$\.cues\[1\]\.number: cue '1.0' duplicates \$\.cues\[0\]"),
        ([{"number": "1", "trigger": {"type": "at"}}], r"\$\.cues\[0\]\.trigger\.measure: is missing"),
        ([{"number": "1", "trigger": {"type": "later"}}], r"\$\.cues\[0\]\.trigger\.type"),
        ([{"number": "1", "actions": [{"type": "look", "channels": {"513": 1}}]}], r"actions\[0\]\.channels\.513"),
        ([{"number": "1", "actions": [{"type": "look", "channels": {"1": 256}}]}], r"actions\[0\]\.channels\.1"),
        ([{"number": "1", "actions": [{"type": "look", "up_s": -1}]}], r"actions\[0\]\.up_s"),
        ([{"number": "1", "actions": [{"type": "msc", "command": "JUMP"}]}], r"actions\[0\]\.command"),
        ([{"number": "1", "actions": [{"type": "msc", "cue": "1..2"}]}], r"actions\[0\]: MSC cue"),
        ([{"number": "1", "actions": [{"type": "osc", "target": "grandma"}]}], r"actions\[0\]\.target"),
        ([{"number": "1", "actions": [{"type": "fog"}]}], r"actions\[0\]\.type"),
        ([{"number": "1", "colour": "red"}], r"\$\.cues\[0\]\.colour: unknown field"),
        ({"number": "1"}, r"\$\.cues: expected a list"),
    ],
)
def test_errors_name_the_json_path(bad, where):
    with pytest.raises(CueError, match=where):
        parse_cues(bad)


json_value = st.recursive(
    st.none() | st.booleans() | st.integers(-1000, 100000) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
    max_leaves=20,
)
cue_like = st.fixed_dictionaries(
    {"number": st.sampled_from(["1", "2.5", "x", 3, "10a"])},
    optional={
        "trigger": st.fixed_dictionaries({"type": st.sampled_from(["go", "at", "follow", "hang", "?"])},
                                         optional={"measure": json_value, "beat": json_value, "wait_s": json_value}),
        "actions": st.lists(st.fixed_dictionaries({"type": st.sampled_from(["look", "msc", "osc", "floor", "x"])},
                                                  optional={"channels": json_value, "cue": json_value, "target": json_value,
                                                            "command": json_value, "up_s": json_value, "group": json_value}),
                            max_size=3),
        "label": json_value,
    },
)  # fmt: skip


@settings(max_examples=400, deadline=None)
@given(st.one_of(json_value, st.lists(cue_like, max_size=4)))
def test_fuzz_gives_cue_error_only(data):
    try:
        parse_cues(data)
    except CueError as exc:
        assert isinstance(exc, RehearseError) and str(exc).startswith("$.cues")
