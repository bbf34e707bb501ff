"""`rehearse show retime`, `rehearse show refit` and `timeline edit --show` (rehearse/commands/show_edit.py)."""

from __future__ import annotations

import json

import pytest

from rehearse.cli import main
from rehearse.cues.headless import default_demo_cues
from rehearse.music.edits import apply_edits_mapped
from rehearse.music.midifile import conductor_bytes, quantized_for_midi
from rehearse.music.tempofile import tempo_map_from_sections
from rehearse.show.document import load_show, new_show, save_show
from rehearse.show.model import StepEntry
from rehearse.stage.choreography import demo_group_motion

SECTIONS = [{"name": "intro", "bpm": 100, "meter": "4/4", "measures": 4},
            {"name": "verse", "bpm": 120, "meter": "4/4", "measures": 8},
            {"name": "chorus", "bpm": 126, "meter": "4/4", "measures": 8},
            {"name": "outro", "bpm": 96, "meter": "3/4", "measures": 4}]


@pytest.fixture
def folder(tmp_path):
    """show.json (the demo's group motion, four steps, the demo cues) and song.mid, its song."""
    tm = quantized_for_midi(tempo_map_from_sections(SECTIONS, ticks_per_beat=480))
    (tmp_path / "song.mid").write_bytes(conductor_bytes(tm))
    s = new_show(tm, 8, "cli", "song.mid")
    demo_group_motion(s)
    s.steps = [StepEntry("all", "walk", 1, 4), StepEntry("all", "salsa basic", 13, 4)]
    s.cues = default_demo_cues(s)
    save_show(s, tmp_path / "show.json")
    return tmp_path


def test_retime_onto_a_new_song_aligns_and_says_so(folder, capsys):
    new, _, _ = apply_edits_mapped(load_show(folder / "show.json").music.tempo_map,
                                   ["add 2 measures to section 'verse'"])
    (folder / "song-v2.mid").write_bytes(conductor_bytes(new))
    rc = main(["show", "retime", str(folder / "show.json"), "--song", str(folder / "song-v2.mid"),
               "-o", str(folder / "v2.json"), "--fps", "5", "--json"])
    assert rc == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["how"] == "aligned" and rep["map"]["inserted"] == [13, 14]
    out = load_show(folder / "v2.json")
    assert out.music.path == "song-v2.mid" and out.music.tempo_map.measure_count == 26
    assert [s.start_measure for s in out.steps] == [1, 15]
    assert out.plan is not None


def test_retime_with_edits_prints_the_report_and_the_diff(folder, capsys):
    rc = main(["show", "retime", str(folder / "show.json"), "--edit", "remove 3 measures from section 'chorus'",
               "-o", str(folder / "v2.json"), "--fps", "5"])
    text = capsys.readouterr().out
    assert rc == 0
    assert text.startswith("edit map from the edit list: 24 -> 21 measures; cut old measures 18-20")
    assert "MOVED OFF A CUT: cue 6 'Hit'" in text
    assert "what changed (rehearse show diff):" in text and "3 measures removed" in text


def test_retime_refuses_to_overwrite_and_needs_a_song_or_edits(folder, capsys):
    assert main(["show", "retime", str(folder / "show.json"), "-o", str(folder / "v2.json")]) == 2
    assert "give --song NEW.mid" in capsys.readouterr().err
    assert main(["show", "retime", str(folder / "show.json"), "--edit", "add 1 measure to section 'intro'",
                 "-o", str(folder / "show.json")]) == 2
    assert "pass --force" in capsys.readouterr().err


def test_refit_to_a_smaller_stage_writes_the_show_and_the_report(folder, capsys):
    rc = main(["show", "refit", str(folder / "show.json"), "--stage", "9.6x6.4", "-o", str(folder / "small.json"),
               "--fps", "5", "--json"])
    rep = json.loads(capsys.readouterr().out)
    assert rc == (0 if rep["kept"] else 1)
    assert rep["stage"]["width"] == 9.6 and all(f["fits"] for f in rep["formations"])
    assert not rep["too_close"] and not [w for w in rep["new_warnings"] if w["kind"] == "speed"]
    assert load_show(folder / "small.json").stage.depth == 6.4


def test_refit_with_a_bad_venue_file_is_one_line(folder, capsys):
    (folder / "v.toml").write_text("[stage]\nwidth = 10\ndepth = \"six\"\n", encoding="utf-8")
    assert main(["show", "refit", str(folder / "show.json"), "--venue", str(folder / "v.toml"), "-o",
                 str(folder / "x.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.endswith("v.toml:3: stage.depth: expected a number of metres, got 'six'") and "\n" not in err


def test_timeline_edit_moves_the_show_with_the_song(folder, capsys):
    show = load_show(folder / "show.json")
    show.segments = []  # steps and cues only: no plan to re-derive, so the test stays quick
    save_show(show, folder / "show.json")
    rc = main(["timeline", "edit", str(folder / "song.mid"), "--edit", "add 2 measures to section 'verse'",
               "-o", str(folder / "song-v2.mid"), "--changes", str(folder / "changes.md"),
               "--show", str(folder / "show.json"), "--show-out", str(folder / "v2.json")])
    assert rc == 0
    out = load_show(folder / "v2.json")
    assert out.music.path == "song-v2.mid" and [s.start_measure for s in out.steps] == [1, 15]
    hit = [c.trigger.measure for c in out.cues if c.label == "Hit"]
    assert hit == [m + 2 for m in (c.trigger.measure for c in show.cues if c.label == "Hit")]
