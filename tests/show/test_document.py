"""The show document (rehearse/show/document.py): validation, atomic saves, versions."""

from __future__ import annotations

import json
import os
import re

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.music.midifile import read_tempo_map
from rehearse.music.timeline import TempoMap
from rehearse.show import document as doc
from rehearse.show.document import Group, ShowError, dumps_show, load_show, loads_show, new_show, save_show
from rehearse.show.model import StepEntry
from tests.conftest import BUNDLED


@pytest.fixture
def show():
    tm = read_tempo_map(BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid")
    s = new_show(tm, 8, "Groove", "song.mid")
    s.groups[0].subgroups = [Group("front", ["d1", "d2", "d3"], "Front line", [Group("soloist", ["d1"])]),
                             Group("back", ["d5", "d6"])]
    s.steps = [StepEntry("front", "chassé", 1, 2)]
    return s


def test_round_trip_keeps_everything_and_opens_without_the_midi_file(show, tmp_path):
    path = save_show(show, tmp_path / "show.json")
    back = load_show(path)
    assert back.to_json() == show.to_json()
    assert back.music.tempo_map == show.music.tempo_map
    assert back.music.tempo_map.measure_count == 17
    assert [g.id for g in back.all_groups()] == ["all", "front", "soloist", "back"]
    assert back.group("soloist").members == ["d1"]


def test_save_is_atomic_keeps_a_backup_and_never_writes_an_invalid_show(show, tmp_path):
    path = tmp_path / "show.json"
    save_show(show, path)
    first = path.read_text()
    show.title = "Groove, second draft"
    save_show(show, path)
    assert (tmp_path / "show.json.bak").read_text() == first
    assert "second draft" in path.read_text()
    show.dancers[1].id = show.dancers[0].id  # invalid: duplicate id
    with pytest.raises(ShowError, match="duplicate"):
        save_show(show, path)
    assert "second draft" in path.read_text()
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def _break(show, mutate):
    data = show.to_json()
    mutate(data)
    return json.dumps(data)


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["dancers"][3].__setitem__("id", "d3"), r'^show.json: \$.dancers\[3\].id: duplicate id "d3"'),
    (lambda d: d["dancers"][0].__setitem__("id", 7), r"\$.dancers\[0\].id: expected string"),
    (lambda d: d["groups"][0]["members"].append("d99"), r'\$.groups\[0\].members\[8\]: unknown dancer "d99"'),
    (lambda d: d["groups"][0]["subgroups"][1]["members"].append("d1"), None),
    (lambda d: d["groups"][0]["subgroups"][0]["subgroups"][0]["members"].append("d5"),
     r"subgroups\[0\].subgroups\[0\].members\[1\]: dancer \"d5\" is not in the parent group"),
    (lambda d: d["stage"].__setitem__("width", -3), r"\$.stage.width"),
    (lambda d: d.pop("music"), r"\$: 'music' is missing"),
    (lambda d: d.__setitem__("colour", "red"), r"unknown field"),
    (lambda d: d["steps"][0].__setitem__("group", "middle"), r'\$.steps\[0\].group: unknown group or dancer "middle"'),
    (lambda d: d["music"]["tempo_map"]["meters"][0].__setitem__("denominator", 3), r"tempo_map.meters\[0\].denominator"),
])
def test_errors_name_the_file_and_json_path(show, mutate, message):
    text = _break(show, mutate)
    if message is None:  # a valid change: back has d1 too, which is in the parent "all"
        loads_show(text, "show.json")
        return
    with pytest.raises(ShowError, match=message) as err:
        loads_show(text, "show.json")
    assert "\n" not in str(err.value)


def test_not_json_names_line_and_column():
    with pytest.raises(ShowError, match=r"show.json: line 2, column 1"):
        loads_show('{"version": 1,\n}', "show.json")


def test_newer_versions_are_refused_and_older_ones_migrate(show, monkeypatch):
    data = show.to_json()
    data["version"] = doc.SHOW_VERSION + 1
    with pytest.raises(ShowError, match="newer rehearse"):
        loads_show(json.dumps(data), "show.json")
    # A version-0 document (hypothetical older layout: "name" instead of "title") upgrades through the hook.
    old = show.to_json()
    old["version"] = 0
    old["name"] = old.pop("title")
    with pytest.raises(ShowError, match="no migration from version 0"):
        loads_show(json.dumps(old), "show.json")
    monkeypatch.setitem(doc.MIGRATIONS, 0, lambda d: {**{k: v for k, v in d.items() if k != "name"}, "title": d["name"]})
    assert loads_show(json.dumps(old), "show.json").title == "Groove"


def test_new_show_defaults(show):
    assert [d.id for d in show.dancers] == [f"d{i}" for i in range(1, 9)]
    assert len({d.colour for d in show.dancers}) == 8
    assert show.stage.width == 12.0 and show.stage.depth == 8.0
    assert any(w.x > 6 for w in show.stage.wings) and any(w.x < -6 for w in show.stage.wings)


def test_unknown_group_suggests_names(show):
    with pytest.raises(ShowError, match="did you mean 'front'"):
        show.group("frnt")


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=8), c, max_size=4), max_leaves=12)


@settings(max_examples=150, deadline=2000,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])  # to_json() is fresh per example
@given(st.data())
def test_fuzz_mutated_show_json_gives_only_the_documented_error(show, data):
    d = show.to_json()
    for _ in range(data.draw(st.integers(1, 4))):
        node = d
        path = []
        while isinstance(node, (dict, list)) and node and data.draw(st.booleans()):
            key = data.draw(st.sampled_from(sorted(node) if isinstance(node, dict) else list(range(len(node)))))
            path.append(key)
            parent, node = node, node[key]
        if path:
            parent[path[-1]] = data.draw(JSON)
    text = json.dumps(d)
    if data.draw(st.booleans()):
        cut = data.draw(st.integers(0, len(text)))
        text = text[:cut]
    try:
        loads_show(text, "fuzz.json")
    except ShowError as exc:
        assert str(exc).startswith("fuzz.json") and "\n" not in str(exc)


def test_a_tempo_map_snapshot_survives_json(tmp_path):
    from rehearse.music.timeline import Marker

    base = TempoMap.constant(96, (7, 8), 12, offset_s=0.48, grouping=(3, 2, 2))
    # a recording's map carries suggested sections; a show on it must save
    tm = TempoMap.from_events(base.ticks_per_beat, [(t.tick, t.us_per_quarter) for t in base.tempos],
                              [(m.tick, m.numerator, m.denominator, m.grouping) for m in base.meters],
                              [Marker("suggestion", "section B?", 3360)], base.end_tick, base.offset_s)
    s = new_show(tm, 3)
    back = load_show(save_show(s, tmp_path / "s.json"))
    assert back.music.tempo_map == tm and back.music.tempo_map.meters[0].grouping == (3, 2, 2)


def test_the_show_schema_is_a_valid_json_schema():
    """The schema is not checked on every open (it costs 0.3 s of the GUI's start): here instead."""
    import jsonschema

    from rehearse.show.document import SCHEMA_PATH

    schema = json.loads(SCHEMA_PATH.read_text(encoding="utf-8"))
    jsonschema.validators.validator_for(schema).check_schema(schema)


# -- hostile numbers and nesting (issue 16) ------------------------------------------------------------------


def _place(text: str, needle: str) -> str:
    at = text.index(needle)
    return f"line {text.count(chr(10), 0, at) + 1}, column {at - (text.rfind(chr(10), 0, at) + 1) + 1}"


@pytest.mark.parametrize("literal, reason", [
    ("NaN", "NaN is not a number a show can hold (only finite numbers)"),
    ("Infinity", "Infinity is not a number a show can hold (only finite numbers)"),
    ("-Infinity", "-Infinity is not a number a show can hold (only finite numbers)"),
    ("1e400", "1e400 is out of range (only finite numbers)"),
    ("-2.5E+999", "-2.5E+999 is out of range (only finite numbers)"),
])
def test_numbers_that_are_not_finite_are_refused_with_their_place(show, literal, reason):
    # "width": NaN passed `show check` (json.loads takes NaN and Infinity by default)
    text = dumps_show(show).replace('"width": 12.0', f'"width": {literal}', 1)
    with pytest.raises(ShowError) as err:
        loads_show(text, "show.json")
    assert str(err.value) == f"show.json: {_place(text, literal)}: {reason}"


def test_a_4301_digit_integer_is_a_show_error(show):
    # int() refuses 4,301 digits with a ValueError that escaped as a traceback
    big = "7" * 4301
    text = dumps_show(show).replace('"version": 2', f'"version": {big}', 1)
    with pytest.raises(ShowError) as err:
        loads_show(text, "show.json")
    assert str(err.value) == f"show.json: {_place(text, big)}: an integer of 4,301 digits (at most {doc.MAX_INT_DIGITS})"
    # the same digits inside a string are only text
    title = dumps_show(show).replace('"title": "Groove"', f'"title": "{big}"', 1)
    assert loads_show(title).title == big
    # a 20-digit integer (a 64-bit seed) is still a number
    seeded = dumps_show(show).replace('"measures": 2', '"measures": ' + "1" * doc.MAX_INT_DIGITS, 1)
    assert loads_show(seeded).steps[0].measures == int("1" * doc.MAX_INT_DIGITS)


def nested_groups(levels: int) -> list[dict]:
    top = g = {"id": "g0", "name": "", "members": ["d1"], "subgroups": []}
    for i in range(1, levels):
        child = {"id": f"g{i}", "name": "", "members": ["d1"], "subgroups": []}
        g["subgroups"].append(child)
        g = child
    return [top]


def test_subgroups_400_deep_are_a_show_error_not_a_recursion_error(show):
    d = show.to_json()
    d["groups"] = nested_groups(400)
    text = json.dumps(d)
    with pytest.raises(ShowError) as err:
        loads_show(text, "show.json")
    # the first bracket past the bound: a group at depth 3 + 2k, so the opening '[' of level 65
    assert re.fullmatch(rf"show\.json: line 1, column \d+: JSON nested more than {doc.MAX_JSON_DEPTH} deep",
                        str(err.value))
    col = int(str(err.value).split("column ")[1].split(":")[0])
    assert text[col - 1] in "[{" and text[:col - 1].count("[") + text[:col - 1].count("{") >= doc.MAX_JSON_DEPTH


def test_groups_30_levels_deep_load(show):
    d = show.to_json()
    d["groups"], d["steps"] = nested_groups(30), []
    assert len(list(loads_show(json.dumps(d)).all_groups())) == 30


def test_brackets_inside_strings_do_not_count_as_nesting(show):
    text = dumps_show(show).replace('"title": "Groove"', '"title": "' + "[{" * 500 + '\\"' + '"', 1)
    assert loads_show(text).title == "[{" * 500 + '"'


def test_a_very_deep_array_is_a_show_error(show):
    text = dumps_show(show).rstrip().rstrip("}") + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}"
    with pytest.raises(ShowError, match=r"line \d+, column \d+: JSON nested more than 64 deep"):
        loads_show(text, "show.json")


HOSTILE = st.sampled_from(["NaN", "Infinity", "-Infinity", "1e309", "-1E+400", "9" * 21, "-" + "1" * 30,
                           "[" * 70 + "]" * 70, "{\"a\":" * 70 + "0" + "}" * 70])


@settings(max_examples=60, deadline=3000,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.data())
def test_hostile_literals_anywhere_give_a_show_error_with_line_and_column(show, data):
    text = dumps_show(show)
    # a value position: after a ': ' or a '[' outside strings (the pretty-printed text has both)
    spots = [m.end() for m in re.finditer(r'": |\[\n *', text)]
    at = data.draw(st.sampled_from(spots))
    end = re.compile(r'"(?:[^"\\]|\\.)*"|[-\w.+]+|\{|\[').match(text, at)
    if end is None or end.group() in "[{":
        return
    literal = data.draw(HOSTILE)
    bad = text[:at] + literal + text[end.end():]
    with pytest.raises(ShowError) as err:
        loads_show(bad, "fuzz.json")
    assert re.match(r"fuzz\.json: line \d+, column \d+: ", str(err.value)), str(err.value)
