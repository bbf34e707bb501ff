"""The `rehearse` command line (rehearse/cli.py): fast start, help that teaches, one-line errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from rehearse.cli import COMMANDS, main
from tests.conftest import BUNDLED, REPO

SONG = BUNDLED / "midi" / "music21_test09_6-8_tempo_changes.mid"
ENV = {**os.environ, "PYTHONPATH": str(REPO)}


def rehearse(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([sys.executable, "-m", "rehearse", *args], capture_output=True, text=True, env=ENV, timeout=120)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def test_help_lists_every_command_and_starts_fast():
    p = rehearse("--help")
    for name in COMMANDS:
        assert f"\n  {name} " in p.stdout
    best = min(_timed("--help") for _ in range(3))
    assert best < 0.3, f"`rehearse --help` took {best:.3f} s"


def _timed(*args: str) -> float:
    t0 = time.perf_counter()
    rehearse(*args)
    return time.perf_counter() - t0


def test_help_does_not_import_heavy_libraries():
    code = ("import sys\nfrom rehearse.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('numpy', 'scipy', 'cv2', 'matplotlib', 'PySide6', 'mido') if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=ENV, timeout=60)
    assert p.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_has_help(name):
    p = rehearse(name, "--help")
    assert "usage: rehearse " + name in p.stdout


def test_timeline_json_contract():
    p = rehearse("timeline", str(SONG), "--json")
    d = json.loads(p.stdout)
    types = {"source": str, "ticks_per_beat": int, "duration_s": float, "tempos": list, "meters": list,
             "markers": list, "measures": list}
    for key, t in types.items():
        assert isinstance(d[key], t), key
    assert set(d["tempos"][0]) >= {"tick", "time_s", "bpm"}
    assert set(d["meters"][0]) >= {"tick", "time_s", "measure", "numerator", "denominator"}
    assert d["markers"][0] == {"kind": "marker", "text": "Allegro", "tick": 0, "time_s": 0.0, "measure": 1, "beat": 1.0}
    m = d["measures"][0]
    assert set(m) == {"index", "start_s", "duration_s", "numerator", "denominator", "bpm"}
    assert (m["index"], m["numerator"], m["denominator"]) == (1, 6, 8)
    assert isinstance(m["index"], int) and isinstance(m["bpm"], float)
    assert len(d["measures"]) == 82


def test_timeline_without_midi():
    d = json.loads(rehearse("timeline", "--bpm", "120", "--meter", "7/8", "--measures", "32", "--offset", "0.5",
                            "--json").stdout)
    assert len(d["measures"]) == 32 and d["measures"][0]["start_s"] == 0.5 and d["measures"][1]["start_s"] == 2.25
    assert d["meters"][0]["grouping"] == [2, 2, 3]


def test_timeline_table_and_plot(tmp_path):
    p = rehearse("timeline", str(SONG))
    assert "82 measures" in p.stdout and "6/8" in p.stdout and "Allegro" in p.stdout
    png = tmp_path / "t.png"
    rehearse("timeline", str(SONG), "--plot", str(png))
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_timeline_edit_writes_the_track_and_the_change_list(tmp_path):
    out, changes = tmp_path / "v2.mid", tmp_path / "changes.md"
    rehearse("timeline", "edit", str(SONG), "--edit", "add 2 measures to section 'Allegro'",
             "--edit", "add marker 'hit' at measure 33 beat 4", "-o", str(out), "--changes", str(changes))
    d = json.loads(rehearse("timeline", str(out), "--json").stdout)
    assert len(d["measures"]) == 84
    assert any(k["text"] == "hit" and k["measure"] == 33 and k["beat"] == 4.0 for k in d["markers"])
    assert "Inserted 2 measures" in changes.read_text()


def test_errors_are_one_line_with_exit_2_and_no_traceback(tmp_path):
    bad = rehearse("timeline", str(BUNDLED / "midi" / "midly_PiDamaged_truncated.mid"), check=False)
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1 and "byte" in bad.stderr
    missing = rehearse("timeline", str(tmp_path / "nope.mid"), check=False)
    assert missing.returncode == 2 and "nope.mid" in missing.stderr and "Traceback" not in missing.stderr
    typo = rehearse("timline", check=False)
    assert typo.returncode == 2 and "did you mean timeline" in typo.stderr
    meter = rehearse("click", "--bpm", "90", "--meter", "7/9", "-o", str(tmp_path / "c.wav"), check=False)
    assert meter.returncode == 2 and "power of two" in meter.stderr


def test_click_and_show_commands(tmp_path):
    wav = tmp_path / "c.wav"
    rehearse("click", "--song", str(SONG), "--count-in", "1", "-o", str(wav))
    assert wav.read_bytes()[:4] == b"RIFF"
    mid = tmp_path / "c.mid"
    rehearse("click", "--bpm", "96", "--meter", "7/8", "--grouping", "2+2+3", "--measures", "4", "-o", str(mid))
    assert json.loads(rehearse("timeline", str(mid), "--json").stdout)["meters"][0]["numerator"] == 7
    show = tmp_path / "show.json"
    rehearse("show", "new", "--song", str(SONG), "--dancers", "8", "-o", str(show))
    ok = rehearse("show", "check", str(show))
    assert "8 dancers" in ok.stdout and "82 measures" in ok.stdout
    again = rehearse("show", "new", "--song", str(SONG), "-o", str(show), check=False)
    assert again.returncode == 2 and "--force" in again.stderr
    data = json.loads(show.read_text())
    data["dancers"][2]["id"] = "d1"
    show.write_text(json.dumps(data))
    bad = rehearse("show", "check", str(show), check=False)
    assert bad.returncode == 2 and '$.dancers[2].id: duplicate id "d1"' in bad.stderr


def test_main_in_process_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("rehearse ")
