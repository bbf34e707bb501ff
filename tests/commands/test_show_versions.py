"""`rehearse show diff` and `rehearse show merge`: exit codes, the --json contracts, sheets, merged files."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from rehearse.cli import main
from rehearse.music.timeline import TempoMap
from rehearse.show.document import Show, load_show, new_show, save_show
from rehearse.stage.choreography import demo_group_motion
from rehearse.stage.plan import evaluate, stored_plan


def _save(show: Show, path) -> str:
    save_show(show, path)
    return str(path)


@pytest.fixture(scope="module")
def base() -> Show:
    """Four dancers in the demo's group motion on 16 measures, two cues, the plan stored (as `plan --write`)."""
    show = new_show(TempoMap.constant(120, measures=16), 4, "Versions")
    data = show.to_json()
    data["cues"] = [{"number": "1", "label": "Up", "trigger": {"type": "at", "measure": 1, "beat": 1}, "actions": []},
                    {"number": "2", "label": "Chorus", "trigger": {"type": "at", "measure": 9, "beat": 1},
                     "actions": []}]
    show = Show.from_json(data)
    demo_group_motion(show)
    show.plan = stored_plan(evaluate(show))
    return show


def _edit(show: Show, fn) -> Show:
    data = show.to_json()
    fn(data)
    return Show.from_json(data)


def _cue_to(number: str, measure: int):
    return lambda d: next(c for c in d["cues"] if c["number"] == number)["trigger"].update(measure=measure)


def test_show_diff_of_a_show_with_itself_says_no_change_and_exits_0(base, tmp_path, capsys):
    a = _save(base, tmp_path / "a.json")
    assert main(["show", "diff", a, a]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("marks: old show's stored plan")
    assert out[1:] == [f"{d}: no change" for d in base.dancer_ids] + ["no change"]


def test_show_diff_json_follows_the_contract_and_exits_1(base, tmp_path, capsys):
    a = _save(base, tmp_path / "a.json")
    b = _save(_edit(base, _cue_to("2", 10)), tmp_path / "b.json")
    assert main(["show", "diff", a, b, "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert set(d) == {"same", "marks", "song", "dancers", "cues", "formations", "segments", "other"}
    assert d["same"] is False and d["song"]["changes"] == [] and d["song"]["matched_by"] == "identity"
    assert d["cues"] == [{"number": "2", "kind": "moved", "label": "Chorus", "measure": 10, "old": "at m9 beat 1",
                          "new": "at m10 beat 1", "what": [], "text": "cue 2 'Chorus' moved: at m9 beat 1 -> at m10 beat 1"}]
    assert set(d["dancers"]) == set(base.dancer_ids) and all(v["changes"] == [] for v in d["dancers"].values())


def test_show_diff_sheets_writes_a_page_per_dancer(base, tmp_path, capsys):
    moved = _edit(base, lambda d: next(f for f in d["formations"] if f["name"] == "ring")["shape"].update(
        centre=[0.0, 5.1]))
    moved.plan = None  # no stored plan: `show diff` evaluates one and says so
    a, b = _save(base, tmp_path / "a.json"), _save(moved, tmp_path / "b.json")
    sheets = str(tmp_path / "sheets")
    assert main(["show", "diff", a, b, "--sheets", sheets, "--dancer", "d1", "--dpi", "30", "--json"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["marks"] == {"old": "stored", "new": "evaluated"}
    assert sorted(p.rsplit("/", 1)[1] for p in d["sheets"]) == ["d1.pdf", "d1.png", "stage-manager.pdf",
                                                                 "stage-manager.png"]
    marks = [c for v in d["dancers"].values() for c in v["changes"] if c["kind"] == "mark"]
    assert marks and all(set(c) >= {"measure", "old_measure", "kind", "text", "old", "new", "moved_m"} for c in marks)


def test_show_merge_of_disjoint_edits_writes_the_merged_show_and_exits_0(base, tmp_path, capsys):
    base = replace(base, plan=None)  # quick to read and write; --no-plan: none is evaluated
    paths = [_save(s, tmp_path / f"{n}.json") for n, s in (
        ("base", base), ("mine", _edit(base, _cue_to("2", 10))), ("theirs", _edit(base, _cue_to("1", 2))))]
    out = tmp_path / "merged.json"
    assert main(["show", "merge", *paths, "-o", str(out), "--no-plan", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["conflicts"] == [] and report["unresolved"] == 0 and report["problems"] == []
    merged = json.loads(out.read_text())
    assert {c["number"]: c["trigger"]["measure"] for c in merged["cues"]} == {"1": 2, "2": 10}
    load_show(out)  # a valid show


def test_show_merge_lists_conflicts_keeps_the_base_and_exits_1(base, tmp_path, capsys):
    base = replace(base, plan=None)
    paths = [_save(s, tmp_path / f"{n}.json") for n, s in (
        ("base", base), ("mine", _edit(base, _cue_to("2", 10))), ("theirs", _edit(base, _cue_to("2", 11))))]
    out = tmp_path / "merged.json"
    assert main(["show", "merge", *paths, "-o", str(out), "--no-plan"]) == 1
    cap = capsys.readouterr()
    assert "1 conflicts, 1 left at the base's version" in cap.out
    assert "conflict: cue 2 (measure 10): mine changed: 'Chorus' at m10 beat 1; theirs changed: 'Chorus' at m11" in cap.err
    assert {c["number"]: c["trigger"]["measure"] for c in json.loads(out.read_text())["cues"]}["2"] == 9
    assert main(["show", "merge", *paths, "-o", str(out), "--no-plan", "--prefer", "mine", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["conflicts"][0]["resolved"] == "mine"


def test_show_merge_that_leaves_a_dangling_reference_writes_nothing_and_exits_2(base, tmp_path, capsys):
    """Mine drops the wedge (and its transition), theirs gives d1 a solo in the wedge: both merge, and the
    result would name a formation it no longer has."""
    base = replace(base, plan=None)

    def drop_wedge(d):
        d["formations"] = [f for f in d["formations"] if f["name"] != "wedge"]
        d["segments"] = [s for s in d["segments"] if s.get("to") != "wedge"]

    def solo(d):
        d["segments"].append({"id": "solo", "type": "fixed", "group": "d1", "measures": [5, 5], "formation": "wedge"})

    paths = [_save(s, tmp_path / f"{n}.json") for n, s in (
        ("base", base), ("mine", _edit(base, drop_wedge)), ("theirs", _edit(base, solo)))]
    out = tmp_path / "merged.json"
    assert main(["show", "merge", *paths, "-o", str(out), "--no-plan", "--json"]) == 2
    cap = capsys.readouterr()
    assert json.loads(cap.out)["output"] is None and not out.exists()
    assert "merged show: $.segments" in cap.err and "no formation 'wedge'" in cap.err
