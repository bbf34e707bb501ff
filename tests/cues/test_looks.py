"""Looks (rehearse/cues/looks.py): rigs and patches, parameters to channels, a partly bad look that drops only
its bad part, and older show documents whose looks keep their meaning."""

from __future__ import annotations

import json

import pytest

from rehearse.config import DEVICE_RIGS
from rehearse.cues import CueError
from rehearse.cues.clocks import InternalClock
from rehearse.cues.looks import Fixture, default_patch, load_rig, look_channels, tracked_channels
from rehearse.cues.outputs import parse_outputs
from rehearse.cues.player import Player
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import FixtureLevel, LookAction, cue_to_json, parse_cues
from rehearse.show.document import SHOW_VERSION, loads_show, new_show


def run(cues, patch=None):
    outputs = parse_outputs(["dmx=sim"])
    p = Player(parse_cues(cues), TempoMap.constant(120, measures=4), InternalClock(), outputs, patch=patch,
               min_go_interval_s=0.0, realtime=False)  # fmt: skip
    p.start()
    try:
        for _ in cues:
            p.go()
        p.render_once()
    finally:
        p.close()
    return p, outputs.by_name["dmx"].device.channels()


def test_the_demo_rig_patches_real_fixture_models():
    patch, heads = load_rig(DEVICE_RIGS / "demo-rig.toml")
    assert {f.layout.name for f in patch.values()} == {
        "Martin/RUSH Par 1 RGBW/5-Channel", "Robert Juliat/D'Artagnan 934SNX/1 (1 channel)",
        "Stagg/Headbanger 10/12 Channel", "Martin/MAC Aura/Standard Mode"}  # fmt: skip
    assert patch["special"].address == 17 and [h.name for h in heads] == ["mh1", "mh2"]
    assert (heads[1].tilt_range_deg, heads[1].address) == (232, 121)  # the Aura's own range, from its profile
    # no two fixtures share a channel
    used = [c for f in patch.values() for c in range(f.address, f.address + len(f.layout.channels))]
    assert len(used) == len(set(used))


def test_rig_errors_name_the_fixture(tmp_path):
    cases = {
        '[fixtures.a]\naddress = 1\nprofile = "Acme/Nothing/x"\n': r"fixtures\.a: fixture Acme/Nothing: not in",
        '[fixtures.a]\naddress = 1\nkind = "drgb"\ncolour = "red"\n': r"fixtures\.a: unknown key 'colour'",
        '[fixtures.a]\naddress = 510\nprofile = "Martin/RUSH Par 1 RGBW/5-Channel"\n': r"address 510 does not fit its 5",
        '[fixtures.a]\naddress = 1\nprofile = "missing.qxf"\nmode = "x"\n': r"fixtures\.a: .*missing\.qxf: No such file",
        '[fixtures.a]\naddress = 1\n[[heads]]\nfixture = "b"\n': r"heads\[0\]: fixture 'b' is not in the rig",
    }
    for text, want in cases.items():
        (tmp_path / "rig.toml").write_text(text, encoding="utf-8")
        with pytest.raises(CueError, match=want):
            load_rig(tmp_path / "rig.toml")


def test_the_built_in_kinds_still_patch():
    fx = Fixture("w", 1, "rgbw")
    assert fx.parameters == ("intensity", "colour")
    assert fx.channels_for({"intensity": 0.5, "colour": "#ff8040"}) == {1: 128, 2: 64, 3: 32, 4: 32}
    assert look_channels(LookAction(fixtures={"wash1": FixtureLevel(0.5, "#ff0000")}), default_patch()) == {
        1: 128, 2: 255, 3: 0, 4: 0}  # fmt: skip


def test_a_look_naming_a_fixture_not_in_the_patch_drops_only_that_fixture():
    cues = [{"number": "1", "actions": [{"type": "look", "fixtures": {
        "wash1": {"intensity": 1.0, "colour": "#ff0000"}, "wash9": {"intensity": 1.0}, "wash2": {"intensity": 0.5},
        "special": {"pan": 20.0}}, "channels": {"40": 7}}]}]  # fmt: skip
    p, frame = run(cues)
    assert frame[:8] == bytes([255, 255, 0, 0, 128, 255, 255, 255]) and frame[39] == 7  # the valid parts played
    (problem,) = p.log[0].problems
    assert "dropped fixture 'wash9': not in the patch (wash1, wash2, wash3, wash4, special)" in problem
    assert "dropped fixture 'special' (rehearse/dimmer/dimmer) has no pan" in problem
    assert "the rest of the look played: look" in problem and not p.log[0].actions


def test_a_parameter_outside_the_fixtures_range_is_dropped_alone(tmp_path):
    (tmp_path / "rig.toml").write_text('[fixtures.mh]\naddress = 1\nprofile = "Martin/MAC Aura/Standard Mode"\n',
                                       encoding="utf-8")  # fmt: skip
    patch, _ = load_rig(tmp_path / "rig.toml")
    values, carried, problems = tracked_channels(patch, {}, {("mh", "tilt"): 150.0, ("mh", "pan"): 270.0})
    assert problems == ["dropped fixture 'mh': tilt 150° is outside its ±116°"]
    assert values[4] == 255 and values[5] == 255  # pan +270° is the end of its 540°: played
    assert ("mh", "tilt") in carried and carried[("mh", "tilt")] == 0.0  # the head woke with its tilt at home


def test_cue_json_round_trips_the_tracking_fields():
    cues = parse_cues([{"number": "1", "actions": [{"type": "look", "block": True, "all_fade": True, "fixtures": {
        "mh1": {"pan": -30.5, "tilt": 45, "zoom": 0.25, "focus": 1}, "wash1": {"colour": "#00FF00"}}}]}])  # fmt: skip
    look = cues[0].actions[0]
    assert look.block and look.all_fade and look.fixtures["wash1"] == FixtureLevel(colour="#00ff00")
    assert look.fixtures["mh1"].values() == {"pan": -30.5, "tilt": 45.0, "zoom": 0.25, "focus": 1.0}
    assert parse_cues([cue_to_json(c) for c in cues]) == cues
    with pytest.raises(CueError, match=r"fixtures\.mh1\.tilt: 200.0 is outside -180\.\.180"):
        parse_cues([{"number": "1", "actions": [{"type": "look", "fixtures": {"mh1": {"tilt": 200}}}]}])


def test_a_version_1_show_keeps_what_its_looks_meant():
    show = new_show(TempoMap.constant(120, measures=4), 2, "old")
    data = show.to_json()
    data["version"] = 1
    data["cues"] = [{"number": "1", "actions": [
        {"type": "look", "fixtures": {"wash1": {"colour": "#ff0000"}, "wash2": {"intensity": 0.4}}}]}]  # fmt: skip
    loaded = loads_show(json.dumps(data), "old.json")
    # version 1: an entry without intensity meant full; written out, it still does under tracking
    assert loaded.cues[0].to_json()["actions"][0]["fixtures"] == {"wash1": {"colour": "#ff0000", "intensity": 1.0},
                                                        "wash2": {"intensity": 0.4}}  # fmt: skip
    assert loaded.to_json()["version"] == SHOW_VERSION == 2
    _, frame = run([c.to_json() for c in loaded.cues])
    assert frame[:4] == bytes([255, 255, 0, 0])


WHITE_PAR = """<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE FixtureDefinition>
<FixtureDefinition xmlns="http://www.qlcplus.org/FixtureDefinition">
 <Manufacturer>Acme</Manufacturer>
 <Model>PAR 64 W/WW</Model>
 <Channel Name="Dimmer" Preset="IntensityMasterDimmer"/>
 <Channel Name="White" Preset="IntensityWhite"/>
 <Mode Name="2ch"><Channel Number="0">Dimmer</Channel><Channel Number="1">White</Channel></Mode>
 <Mode Name="1ch"><Channel Number="0">White</Channel></Mode>
</FixtureDefinition>
"""


def test_a_white_only_fixture_found_by_a_model_name_with_a_slash(tmp_path, monkeypatch):
    from rehearse.cues import fixtures

    (tmp_path / "Acme").mkdir()
    (tmp_path / "Acme" / "Acme-PAR-64-W-WW.qxf").write_text(WHITE_PAR, encoding="utf-8")
    monkeypatch.setenv("REHEARSE_FIXTURES", str(tmp_path))
    fixtures._find_file.cache_clear()
    (tmp_path / "rig.toml").write_text('[fixtures.a]\naddress = 1\nprofile = "Acme/PAR 64 W/WW/2ch"\n'
                                       '[fixtures.b]\naddress = 3\nprofile = "Acme/PAR 64 W/WW"\nmode = "1ch"\n',
                                       encoding="utf-8")  # fmt: skip
    patch, _ = load_rig(tmp_path / "rig.toml")
    fixtures._find_file.cache_clear()
    assert patch["a"].parameters == ("intensity",) and patch["b"].parameters == ("intensity",)
    _, frame = run([{"number": "1", "actions": [{"type": "look", "fixtures": {"a": {"intensity": 0.5},
                                                                             "b": {"intensity": 0.5}}}]}], patch)  # fmt: skip
    assert frame[:3] == bytes([128, 255, 128])  # the white emitter is the lamp: full behind a dimmer, dimmed alone


def test_a_look_after_a_floor_cue_moves_the_head_the_floor_cue_aimed(tmp_path):
    """A floor cue sets a head's channels outside tracking; a later look's value for it is a move even when
    it equals what the looks had tracked (the head lit by the floor cue goes dark)."""
    (tmp_path / "rig.toml").write_text('[fixtures.mh1]\naddress = 101\nprofile = "Stagg/Headbanger 10/12 Channel"\n'
                                       '[[heads]]\nfixture = "mh1"\nposition = [0.0, 4.0, 6.0]\n', encoding="utf-8")
    patch, heads = load_rig(tmp_path / "rig.toml")
    plan = {"dancers": ["d1"], "measures": [{"index": 1, "time_s": 0.0, "positions": {"d1": [1.0, 2.0, 0.0]}}], "warnings": []}
    cues = [{"number": "1", "actions": [{"type": "look", "fixtures": {"mh1": {"intensity": 0.0}}}]},
            {"number": "2", "actions": [{"type": "floor", "group": "d1", "measure": 1}]},
            {"number": "3", "actions": [{"type": "look", "fixtures": {"mh1": {"intensity": 0.0}}}]}]  # fmt: skip
    outputs = parse_outputs(["dmx=sim", "spikes=sim"])
    p = Player(parse_cues(cues), TempoMap.constant(120, measures=4), InternalClock(), outputs, patch=patch,
               heads=heads, plan=plan, groups={"d1": ["d1"]}, min_go_interval_s=0.0, realtime=False)  # fmt: skip
    p.start()
    try:
        p.go()
        p.go()
        p.render_once()
        lit = outputs.by_name["dmx"].device.channels()
        assert lit[104] == 255 and heads[0].floor_point(*heads[0].dmx_to_angles(
            {c: lit[c - 1] for c in range(101, 113)})) == pytest.approx((1.0, 2.0), abs=0.01)  # fmt: skip
        p.go()
        p.render_once()
        dark = outputs.by_name["dmx"].device.channels()
    finally:
        p.close()
    assert dark[104] == 0 and dark[100:104] == lit[100:104]  # dark where the floor cue aimed it
