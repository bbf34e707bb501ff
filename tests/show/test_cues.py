"""Cue JSON -> typed cues (rehearse/show/cues.py): numeric sorting, every trigger and action kind, errors naming
the JSON path, the as-read round trip (byte for byte, and edits writing only what changed), fuzz."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.cues import CueError
from rehearse.cues.checks import check_protocols
from rehearse.errors import RehearseError
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import (
    Cue,
    CueList,
    FixtureLevel,
    FloorAction,
    LookAction,
    MscAction,
    OscAction,
    Trigger,
    cue_to_json,
    cues_from_json,
    parse_cues,
)
from rehearse.show.document import Show, ShowError, new_show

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
        ([{"number": "1", "actions": [{"type": "osc", "target": "grandma"}]}], r"actions\[0\]\.target"),
        ([{"number": "1", "actions": [{"type": "fog"}]}], r"actions\[0\]\.type"),
        ([{"number": "1", "colour": "red"}], r"\$\.cues\[0\]\.colour: unknown field"),
        ({"number": "1"}, r"\$\.cues: expected a list"),
    ],
)
def test_errors_name_the_json_path(bad, where):
    with pytest.raises(CueError, match=where):
        parse_cues(bad)


@pytest.mark.parametrize(
    "bad,where",
    [
        ([{"number": "1", "actions": [{"type": "msc", "command": "JUMP"}]}], r"actions\[0\]\.command"),
        ([{"number": "1", "actions": [{"type": "msc", "cue": "1..2"}]}], r"actions\[0\]: MSC cue"),
        ([{"number": "1"}, {"number": "2", "actions": [{"type": "osc", "target": "qlab", "action": "jump"}]}],
         r"\$\.cues\[1\]\.actions\[0\]: QLab action"),
    ],
)
def test_what_a_device_refuses_is_checked_by_the_cue_layer_naming_the_json_path(bad, where):
    cues = cues_from_json(bad)  # the show layer reads them: structure, types and ranges are right
    with pytest.raises(CueError, match=where):
        check_protocols(cues)


# Cues as a person writes them: ints for floats, keys in their own order, an upper-case colour, time_s for both
# fades, an MSC cue as an integer, optional fields at their defaults (which must stay written) or left out.
AS_WRITTEN = [
    {"label": "preset", "number": "1", "actions": [{"type": "look", "time_s": 3, "fixtures": {"wash1": {"colour": "#FF8800",
                                                                                                    "intensity": 1}}}]},
    {"number": "2", "trigger": {"beat": 1, "type": "at", "measure": 5}, "notes": "", "label": "",
     "actions": [{"type": "msc", "cue": 12, "command": "go", "format": "sound", "device": 127},
                 {"type": "osc", "target": "eos", "action": "fire", "cue": "3"},
                 {"type": "look", "channels": {"17": 255, "2": 0}, "up_s": 0.0, "down_s": 1, "block": False}]},
    {"number": "2.5", "trigger": {"type": "hang"}, "actions": [{"type": "floor", "measure": 9}, {"type": "follow", "head": "mh1"}]},
    {"number": "10a", "trigger": {"type": "follow", "wait_s": 2}, "actions": []},
]  # fmt: skip


def test_cues_as_read_write_back_byte_for_byte():
    cues = cues_from_json(json.loads(json.dumps(AS_WRITTEN)))
    assert json.dumps([c.to_json() for c in cues]) == json.dumps(AS_WRITTEN)
    assert cues[0].actions[0].up_s == 3.0 and cues[0].actions[0].down_s == 3.0  # typed, in seconds
    assert cues[0].actions[0].fixtures["wash1"].colour == "#ff8800" and cues[1].actions[0].cue == "12"


def test_an_edit_writes_only_what_changed_where_it_was():
    cues = cues_from_json(json.loads(json.dumps(AS_WRITTEN)))
    look = cues[0].actions[0]
    slower = replace(cues[0], label="house", actions=(replace(look, up_s=5.0),))
    assert slower.to_json() == {"label": "house", "number": "1", "actions": [
        {"type": "look", "fixtures": {"wash1": {"colour": "#FF8800", "intensity": 1}}, "up_s": 5.0, "down_s": 3.0}]}
    moved = replace(cues[1], trigger=replace(cues[1].trigger, measure=6))
    assert list(moved.to_json()) == list(AS_WRITTEN[1]) and moved.to_json()["trigger"] == {"beat": 1, "type": "at",
                                                                                          "measure": 6}
    assert moved.to_json()["actions"] == AS_WRITTEN[1]["actions"]  # untouched actions keep their text
    noted = replace(cues[3], notes="fog")
    assert noted.to_json() == AS_WRITTEN[3] | {"notes": "fog"}


def test_cues_made_in_python_write_the_canonical_form():
    cue = Cue("4", "warm", Trigger("at", measure=3, beat=2.0),
              (LookAction(fixtures={"wash1": FixtureLevel(intensity=0.5)}, up_s=1.0), MscAction(command="SET", control=3)))
    assert cue.to_json() == cue_to_json(cue) == {
        "number": "4", "label": "warm", "trigger": {"type": "at", "measure": 3, "beat": 2.0},
        "actions": [{"type": "look", "fixtures": {"wash1": {"intensity": 0.5}}, "up_s": 1.0, "down_s": 0.0,
                     "up_delay_s": 0.0, "down_delay_s": 0.0},
                    {"type": "msc", "command": "SET", "cue": "", "list": "", "path": "", "device": 127,
                     "format": "lighting", "control": 3, "value": 0}]}
    assert cues_from_json([cue.to_json()]) == (cue,)


def test_a_show_holds_cues_typed_in_document_order_and_plays_them_in_number_order():
    show = new_show(TempoMap.constant(120, measures=12))
    show.cues = cues_from_json(json.loads(json.dumps(AS_WRITTEN)))[::-1]
    again = Show.from_json(json.loads(json.dumps(show.to_json())))
    assert [c.number for c in again.cues] == ["10a", "2.5", "2", "1"]
    assert isinstance(again.cue_list, CueList) and [c.number for c in again.cue_list] == ["1", "2", "2.5", "10a"]
    assert again.to_json()["cues"] == AS_WRITTEN[::-1]
    show.cues = (*show.cues, replace(show.cues[0], number="2.50"))
    with pytest.raises(CueError, match=r"\$\.cues\[4\]\.number: cue '2.50' duplicates \$\.cues\[1\]"):
        show.cue_list  # noqa: B018 - reading it is the check


@pytest.mark.parametrize("cue,path", [
    ({"number": "2", "trigger": {"type": "at", "measure": 2, "beat": 100}}, r"\$\.cues\[1\]\.trigger\.beat: 100.0 is outside"),
    ({"number": "2", "actions": [{"type": "look", "up_s": 5000}]}, r"\$\.cues\[1\]\.actions\[0\]\.up_s: 5000.0 is outside"),
    ({"number": "1.0"}, r"\$\.cues\[1\]\.number: cue '1.0' duplicates \$\.cues\[0\]"),
])  # fmt: skip
def test_a_bad_cue_is_a_show_error_naming_the_file_and_json_path(cue, path):
    """What the schema lets through and the cue reader refuses: the show does not load."""
    data = new_show(TempoMap.constant(120, measures=4)).to_json()
    data["cues"] = [{"number": "1"}, cue]
    with pytest.raises(ShowError, match=r"^show\.json: " + path):
        Show.from_json(data, "show.json")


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
