"""`rehearse plan`: reading the plan never changes the show; --write and -o store it (rehearse/commands/plan.py)."""

from __future__ import annotations

import io
import json
import sys

import pytest

from rehearse.cli import main
from rehearse.music.timeline import TempoMap
from rehearse.show.document import load_show, loads_show, new_show, save_show
from rehearse.stage.choreography import demo_group_motion


@pytest.fixture
def show_path(tmp_path):
    show = new_show(TempoMap.constant(138, measures=16), dancers=8, title="plan")
    demo_group_motion(show)
    path = tmp_path / "show.json"
    save_show(show, path)
    return path


def test_plan_json_leaves_the_show_byte_identical(show_path, capsys):
    before = show_path.read_bytes()
    assert main(["plan", str(show_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"dancers", "measures", "warnings"} and len(out["measures"]) == 17
    assert set(out["measures"][1]) == {"index", "time_s", "positions"} and len(out["measures"][1]["positions"]["d1"]) == 3
    assert main(["plan", str(show_path)]) == 0
    assert "written" not in capsys.readouterr().out
    assert show_path.read_bytes() == before and sorted(p.name for p in show_path.parent.iterdir()) == ["show.json"]


def test_write_stores_the_plan_and_keeps_the_old_show(show_path, capsys):
    before = show_path.read_bytes()
    assert main(["plan", str(show_path), "--write", "--fps", "10"]) == 0
    assert f"plan written into {show_path}" in capsys.readouterr().out
    stored = load_show(show_path).plan.to_json()
    assert stored["fps"] == 10 and len(stored["measures"]) == 17 and "frames" in stored
    assert (show_path.parent / "show.json.bak").read_bytes() == before


def test_output_elsewhere_or_to_stdout_and_a_show_from_stdin(show_path, capsys, monkeypatch, tmp_path):
    before = show_path.read_bytes()
    assert main(["plan", str(show_path), "-o", str(tmp_path / "planned.json")]) == 0
    assert load_show(tmp_path / "planned.json").plan is not None and show_path.read_bytes() == before
    capsys.readouterr()
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(before)))
    assert main(["plan", "-", "-o", "-"]) == 0
    piped = loads_show(capsys.readouterr().out)
    assert piped.plan.to_json()["measures"] == load_show(tmp_path / "planned.json").plan.to_json()["measures"]


def test_writes_that_cannot_be_are_one_line(show_path, capsys):
    for args, says in ((["-", "--write"], "came from stdin"), ([str(show_path), "--write", "-o", "x.json"], "one of them"),
                       ([str(show_path), "-o", "-", "--json"], "both write stdout"),
                       ([str(show_path), "--dry-run", "--write"], "writes nothing")):
        assert main(["plan", *args]) == 2
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1, (args, err)
    assert main(["plan", str(show_path), "--dry-run"]) == 0  # old scripts' spelling of the default
