"""`rehearse show check`: what the segments and cues refer to that the show does not have fails the check, one
line per problem with near matches; a show whose references all exist passes as before."""

from __future__ import annotations

import json

import pytest

from rehearse.cli import main
from rehearse.music.timeline import TempoMap
from rehearse.show.checks import check_references
from rehearse.show.cues import cues_from_json
from rehearse.show.document import ShowError, load_show, new_show, save_show
from rehearse.show.model import formations_from_json, segments_from_json

CIRCLE = {"name": "circle", "shape": {"kind": "circle", "centre": [0.0, 4.0], "radius": 2.0}}
LINE = {"name": "line", "shape": {"kind": "line", "from": [-3.0, 2.0], "to": [3.0, 2.0]}}


def show_path(tmp_path, segments, cues=(), formations=(CIRCLE, LINE)):
    show = new_show(TempoMap.constant(120, measures=16), 4, "references")
    show.formations = formations_from_json([dict(f) for f in formations])
    show.segments = segments_from_json(list(segments))
    show.cues = cues_from_json(list(cues))
    path = tmp_path / "show.json"
    save_show(show, path)
    return path


def run_check(capsys, path, *extra):
    code = main(["show", "check", str(path), *extra])
    cap = capsys.readouterr()
    return code, [ln for ln in cap.err.splitlines() if ln.strip()], cap.out


def test_a_misspelt_formation_fails_show_check_with_did_you_mean(tmp_path, capsys):
    segments = [{"type": "fixed", "group": "all", "measures": [1, 4], "formation": "line"},
                {"type": "boundary", "group": "all", "measures": [5, 8], "to": "circel"}]
    code, lines, out = run_check(capsys, show_path(tmp_path, segments))
    assert code == 2 and out == ""
    assert len(lines) == 1
    assert "$.segments[1].to: " in lines[0] and "no formation 'circel'" in lines[0]
    assert "did you mean 'circle'?" in lines[0].split("; fix: ")[1]


def test_every_missing_group_dancer_formation_and_wing_is_named(tmp_path, capsys):
    segments = [
        {"type": "fixed", "group": "everyone", "measures": [1, 4], "formation": "lime"},
        {"type": "boundary", "group": "all", "measures": [5, 8], "to": [{"group": "d1", "formation": "circle"},
                                                                        {"group": "d9", "formation": "cirle"}],
         "exits": ["d5"], "pins": {"dd2": [0.0, 2.0]}, "wing": "SL9"},
    ]  # fmt: skip
    cues = [{"number": "1", "actions": [{"type": "floor", "group": "d44", "measure": 2}]}]
    code, lines, _ = run_check(capsys, show_path(tmp_path, segments, cues), "--out", "spikes=sim")
    fields = [ln.split("error: ", 1)[1].split(": ")[0] for ln in lines]
    assert code == 2
    assert fields[:7] == ["$.segments[0].group", "$.segments[0].formation", "$.segments[1].to[1].formation",
                          "$.segments[1].to[1].group", "$.segments[1].exits[0]", "$.segments[1].pins.dd2",
                          "$.segments[1].wing"]
    assert "did you mean 'line'?" in lines[1] and "did you mean 'circle'?" in lines[2] and "'SL1'" in lines[6]
    # the cue list is checked too, and the show's checks come first
    assert any(ln.split("error: ", 1)[1].startswith("cue 1: $.cues[0].actions[0].group") for ln in lines[7:])
    assert main(["show", "check", str(tmp_path / "show.json"), "--json", "--out", "spikes=sim"]) == 2
    d = json.loads(capsys.readouterr().out)
    assert d["ok"] is False and len(d["problems"]) == len(lines)


def test_nan_in_a_formation_is_named(tmp_path, capsys):
    """In a file, NaN is not JSON: the show reader refuses it at its line and column (issue 16); in a show built
    in Python, the check names the field."""
    nan = [{**CIRCLE, "shape": {**CIRCLE["shape"], "rotation_deg": float("nan")}}]
    show = load_show(show_path(tmp_path, []))
    show.formations = formations_from_json([dict(f) for f in nan])
    with pytest.raises(ShowError, match=r"\$\.formations\[0\]\.shape\.rotation_deg: NaN or infinity cannot be saved"):
        save_show(show, tmp_path / "never.json")  # a show is never written that no reader takes back
    assert not (tmp_path / "never.json").exists()
    path = tmp_path / "show.json"
    data = json.loads(path.read_text())
    data["formations"] = nan
    path.write_text(json.dumps(data))  # as another program might: Python's json writes NaN
    code, lines, out = run_check(capsys, path)
    assert code == 2 and out == "" and len(lines) == 1, lines
    assert "show.json: line " in lines[0] and ", column " in lines[0] and "NaN" in lines[0], lines
    assert [p.field for p in check_references(show)] == ["$.formations[0].shape.rotation_deg"]


def test_a_show_whose_references_exist_passes(tmp_path, capsys):
    segments = [{"type": "fixed", "group": "all", "measures": [1, 4], "formation": "line"},
                {"type": "boundary", "group": "all", "measures": [5, 8], "to": "circle", "exits": ["d4"]}]
    code, lines, out = run_check(capsys, show_path(tmp_path, segments))
    assert code == 0 and lines == [] and "2 formations, 2 segments" in out
