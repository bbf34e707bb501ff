"""`cues check`: every class of problem a run would drop or misplace fails the check, one line each naming
the cue, the field and the fix; a list that passes loses nothing when it runs on simulated devices."""

from __future__ import annotations

import json

import pytest

from rehearse.cli import main
from rehearse.cues.checks import check_cue_list, osc_output
from rehearse.cues.outputs import parse_outputs
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import OscAction
from rehearse.show.document import new_show, save_show
from rehearse.show.plan import MeasureEnd, StoredPlan


def show_file(tmp_path, cues, *, meter=(4, 4), measures=8, plan=True, name="show.json"):
    """A saved 4-dancer show with ``cues`` (written as JSON text, so NaN stays NaN) and a stored plan."""
    show = new_show(TempoMap.constant(240, meter=meter, measures=measures), 4, "check test")
    if plan:
        show.plan = StoredPlan.from_json({"dancers": show.dancer_ids, "warnings": [], "measures": [
            {"index": m, "time_s": float(m), "positions": {d: [0.5 * k - 1, 1.0 + 0.25 * m, 0.0]
                                                          for k, d in enumerate(show.dancer_ids)}}
            for m in range(1, measures + 1)]})  # fmt: skip
    path = tmp_path / name
    save_show(show, path)
    data = json.loads(path.read_text())
    data["cues"] = cues
    path.write_text(json.dumps(data))  # json.dumps writes NaN as NaN, which Python's reader takes back
    return path


def look(fixtures=None, **kw):
    return {"type": "look", **({"fixtures": fixtures} if fixtures else {}), **kw}


def check(capsys, path, *extra):
    code = main(["cues", "check", str(path), *extra])
    cap = capsys.readouterr()
    return code, [ln for ln in cap.err.splitlines() if ln.strip()], cap.out


# (cues, extra check arguments, the cue, the field (JSON path) and words of the fix the line must name)
BAD = {
    "fixture not in the patch": (
        [{"number": "1", "actions": [look({"wash1": {"intensity": 1}, "wash9": {"intensity": 0.5}})]}], [],
        "1", "$.cues[0].actions[0].fixtures.wash9", "add wash9 to the rig"),
    "parameter the fixture does not have": (
        [{"number": "2", "actions": [look({"special": {"intensity": 1, "colour": "#ff0000"}})]}], [],
        "2", "$.cues[0].actions[0].fixtures.special.colour", "remove colour"),
    "look on an output that is not configured": (
        [{"number": "3", "actions": [look({"wash1": {"intensity": 1}}, output="lx2")]}], [],
        "3", "$.cues[0].actions[0].output", "--out lx2="),
    "MSC with no MSC output": (
        [{"number": "4", "actions": [{"type": "msc", "command": "GO", "cue": "1"}]}], ["--out", "dmx=sim", "--out", "qlab=sim"],
        "4", "$.cues[0].actions[0]", "--out msc=msc:PORT"),
    "QLab OSC with only an Eos output": (
        [{"number": "5", "actions": [{"type": "osc", "target": "qlab", "action": "start", "cue": "5"}]}],
        ["--out", "dmx=sim", "--out", "eos=sim"], "5", "$.cues[0].actions[0]", "--out qlab=osc://"),
    "OSC argument that does not fit 32 bits": (
        [{"number": "6", "actions": [{"type": "osc", "address": "/x", "args": [2**40]}]}], [],
        "6", "$.cues[0].actions[0].args", "32-bit"),
    "beat past the measure (7/8)": (
        [{"number": "7", "trigger": {"type": "at", "measure": 6, "beat": 8}, "actions": []}], [],
        "7", "$.cues[0].trigger.beat", "not including) 8, or measure 7 beat 1"),
    "measure past the song": (
        [{"number": "8", "trigger": {"type": "at", "measure": 12, "beat": 1}}], [],
        "8", "$.cues[0].trigger.measure", "1..8"),
    "floor marks for a group that does not exist": (
        [{"number": "9", "actions": [{"type": "floor", "group": "al", "measure": 3}]}], [],
        "9", "$.cues[0].actions[0].group", "did you mean 'all'"),
    "out-of-range wait": (
        [{"number": "12", "trigger": {"type": "follow", "wait_s": 5000}}], [],
        "12", "$.cues[0].trigger.wait_s", "0..3600"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_every_class_of_problem_fails_the_check_naming_cue_field_and_fix(tmp_path, capsys, case):
    cues, extra, cue, field, fix = BAD[case]
    path = show_file(tmp_path, cues, meter=(7, 8) if "7/8" in case else (4, 4))
    code, lines, out = check(capsys, path, *extra)
    assert code == 2 and out == ""
    assert len(lines) == 1, lines
    assert f"cue {cue}: {field}: " in lines[0] and "; fix: " in lines[0] and fix in lines[0].split("; fix: ")[1], lines


# NaN is not JSON: a show file holding one is refused as it is read, at its line and column (issue 16), before
# any cue is looked at; a cue list built in Python still has each NaN named at its field
NAN = {
    "NaN wait": ([{"number": "10", "trigger": {"type": "follow", "wait_s": float("nan")}}],
                 "$.cues[0].trigger.wait_s"),
    "NaN OSC argument": ([{"number": "11", "actions": [{"type": "osc", "address": "/x", "args": [float("nan")]}]}],
                         "$.cues[0].actions[0].args[0]"),
}


@pytest.mark.parametrize("case", list(NAN))
def test_a_nan_fails_the_check_at_its_line_in_the_file_and_at_its_field_in_python(tmp_path, capsys, case):
    cues, field = NAN[case]
    code, lines, out = check(capsys, show_file(tmp_path, cues))
    assert code == 2 and out == "" and len(lines) == 1, lines
    assert "show.json: line 1, column " in lines[0] and "NaN" in lines[0] and "finite" in lines[0], lines
    problems = check_cue_list(cues)
    assert [p.field for p in problems] == [field] and "finite number" in problems[0].fix, problems


def test_a_beat_inside_the_7_8_measure_passes_and_every_problem_gets_its_own_line(tmp_path, capsys):
    ok = show_file(tmp_path, [{"number": "1", "trigger": {"type": "at", "measure": 6, "beat": 7.5}}], meter=(7, 8))
    assert check(capsys, ok)[0] == 0
    cues = [c for bad in BAD.values() if not bad[1] and "7/8" not in bad for c in bad[0]]
    path = show_file(tmp_path, cues, name="many.json")
    code, lines, _ = check(capsys, path)
    expected = [bad[2] for bad in BAD.values() if not bad[1] and "7/8" not in bad]
    assert code == 2 and [ln.split("cue ", 1)[1].split(":")[0] for ln in lines] == expected
    assert main(["cues", "check", str(path), "--json"]) == 2
    d = json.loads(capsys.readouterr().out)
    assert d["ok"] is False and [p["cue"] for p in d["problems"]] == expected
    assert all(set(p) == {"cue", "field", "problem", "fix"} and p["fix"] for p in d["problems"])


def test_check_reads_the_rig_it_is_given(tmp_path, capsys):
    rig = tmp_path / "rig.toml"
    rig.write_text('[fixtures.front]\naddress = 1\nkind = "dimmer"\n')
    path = show_file(tmp_path, [{"number": "1", "actions": [look({"wash1": {"intensity": 1}})]}])
    assert check(capsys, path)[0] == 0  # the demo patch has wash1
    code, lines, _ = check(capsys, path, "--rig", str(rig))
    assert code == 2 and "fixture 'wash1' is not in the patch (front)" in lines[0]


def test_check_uses_the_outputs_it_is_given():
    cues = [{"number": "1", "actions": [{"type": "osc", "target": "eos", "action": "fire", "cue": "3"}]}]
    assert check_cue_list(cues, outputs=parse_outputs(["eos=sim"])) == []
    assert check_cue_list(cues, outputs=parse_outputs(["osc=osc://127.0.0.1:9000"])) == []  # a plain OSC output
    [p] = check_cue_list(cues, outputs=parse_outputs(["qlab=sim"]))
    assert "no Eos OSC output" in p.problem


def test_osc_routing_never_sends_one_controllers_cue_to_the_other():
    outs = parse_outputs(["eos=sim", "qlab=sim"])
    assert osc_output(outs, OscAction(target="qlab", action="go")).name == "qlab"
    assert osc_output(outs, OscAction(target="eos", action="go")).name == "eos"
    assert osc_output(parse_outputs(["eos=sim"]), OscAction(target="qlab", action="go")) is None
    assert osc_output(outs, OscAction(address="/x")).name == "eos"  # a raw address: the first OSC output


def read_log(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_a_list_that_passes_loses_nothing_when_it_runs(tmp_path, capsys):
    cues = [
        {"number": "1", "actions": [look({"wash1": {"intensity": 0.8, "colour": "#ff8000"}, "special": {"intensity": 1}},
                                         channels={"40": 200}, up_s=0.1)]},
        {"number": "2", "trigger": {"type": "at", "measure": 2, "beat": 3.5},
         "actions": [{"type": "msc", "command": "GO", "cue": "2", "list": "1"},
                     {"type": "osc", "target": "qlab", "action": "start", "cue": "5"},
                     {"type": "osc", "target": "eos", "action": "fire", "cue": "9", "list": "1"},
                     {"type": "osc", "address": "/lights/level", "args": [3, 0.5, "x", True, None]}]},
        {"number": "3", "trigger": {"type": "follow", "wait_s": 0.1},
         "actions": [{"type": "floor", "group": "all", "measure": 4}, {"type": "floor", "group": "d2"}]},
        {"number": "4", "trigger": {"type": "at", "measure": 8, "beat": 4.75}, "actions": [look({"wash2": {"intensity": 0}})]},
    ]  # fmt: skip
    path = show_file(tmp_path, cues)
    code, lines, out = check(capsys, path)
    assert code == 0 and lines == [] and "4 cues ok" in out
    log = tmp_path / "log.jsonl"
    assert main(["cues", "run", str(path), "--headless", "--go-after", "0.1", "--rate", "4", "--log", str(log)]) == 0
    err = capsys.readouterr().err
    fired = [e for e in read_log(log) if e["event"] == "fire"]
    assert [e["number"] for e in fired] == ["1", "2", "3", "4"]
    assert [p for e in fired for p in e["problems"]] == [] and "dropped" not in err
    done = [a for e in fired for a in e["actions"]]
    assert len(done) == 8  # every action played, each on the output the check expected
    assert [a.split(" ")[:3] for a in done if a.startswith(("msc", "osc"))] == [
        ["msc", "msc", "f0"], ["osc", "qlab", "/cue/5/start"], ["osc", "eos", "/eos/cue/1/9/fire"],
        ["osc", "qlab", "/lights/level"]]
    assert sum("-> spikes" in a for a in done) == 2 and all(a.startswith("look") for a in (done[0], done[-1]))


def test_what_the_check_finds_the_run_drops_and_says_so_on_the_console(tmp_path, capsys):
    cues = [{"number": "1", "actions": [look({"wash1": {"intensity": 1}, "wash9": {"intensity": 1}}),
                                        {"type": "msc", "command": "GO", "cue": "1"}]}]
    path = show_file(tmp_path, cues)
    code, lines, _ = check(capsys, path, "--out", "dmx=sim")
    assert code == 2 and len(lines) == 2 and "wash9" in lines[0] and "MSC" in lines[1]
    log = tmp_path / "log.jsonl"
    assert main(["cues", "run", str(path), "--headless", "--go-after", "0.1", "--out", "dmx=sim", "--log", str(log)]) == 0
    err = capsys.readouterr().err
    [fired] = [e for e in read_log(log) if e["event"] == "fire"]
    assert len(fired["problems"]) == 2
    dropped = [ln for ln in err.splitlines() if "dropped: cue 1:" in ln]
    assert len(dropped) == 2 and "wash9" in dropped[0] and "MSC" in dropped[1]
    assert sum("check: cue 1:" in ln for ln in err.splitlines()) == 2  # warned before the first GO too


def test_floor_marks_for_dancers_the_plan_does_not_have_are_named():
    plan = StoredPlan(("d1",), (MeasureEnd(1, 0.0, {"d1": (0.0, 1.0, 0.0)}),))
    cues = [{"number": "1", "actions": [{"type": "floor", "group": "all", "measure": 1}]}]
    groups = {"all": ["d1", "d2"], "d1": ["d1"], "d2": ["d2"]}
    [p] = check_cue_list(cues, groups=groups, plan=plan, outputs=parse_outputs(["spikes=sim"]))
    assert p.field == "$.cues[0].actions[0].group" and p.problem.startswith("d2 of 'all' have no place")
    assert check_cue_list([{"number": "1", "actions": [{"type": "floor", "group": "d1", "measure": 1}]}],
                          groups=groups, plan=plan, outputs=parse_outputs(["spikes=sim"])) == []
