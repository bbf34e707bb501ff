"""The show document (rehearse/show/document.py): validation, atomic saves, versions."""

from __future__ import annotations

import json
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.music.midifile import read_tempo_map
from rehearse.music.timeline import TempoMap
from rehearse.show import document as doc
from rehearse.show.document import Group, ShowError, load_show, loads_show, new_show, save_show
from tests.conftest import BUNDLED


@pytest.fixture
def show():
    tm = read_tempo_map(BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid")
    s = new_show(tm, 8, "Groove", "song.mid")
    s.groups[0].subgroups = [Group("front", ["d1", "d2", "d3"], "Front line", [Group("soloist", ["d1"])]),
                             Group("back", ["d5", "d6"])]
    s.steps = [{"group": "front", "step": "chassé", "start_measure": 1, "measures": 2}]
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
