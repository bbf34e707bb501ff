"""The `rehearse` command line (rehearse/cli.py): fast start, help that teaches, one-line errors."""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tomllib

import pytest

from rehearse.cli import COMMANDS, command_paths, main, parser_for
from rehearse.show.cues import cues_from_json
from rehearse.show.model import formations_from_json, segments_from_json
from tests.conftest import BUNDLED, REPO

SONG = BUNDLED / "midi" / "music21_test09_6-8_tempo_changes.mid"
ENV = {**os.environ, "PYTHONPATH": str(REPO)}


def rehearse(*args: str, check: bool = True, cwd=None) -> subprocess.CompletedProcess:
    p = subprocess.run([sys.executable, "-m", "rehearse", *args], capture_output=True, text=True, env=ENV, timeout=120,
                       cwd=cwd)
    if check:
        assert p.returncode == 0, p.stderr
    return p


def rehearse_bytes(*args: str, stdin: bytes = b"", cwd=None) -> subprocess.CompletedProcess:
    """`rehearse ARGS` with ``stdin`` piped in, stdout kept as bytes (for `-`)."""
    return subprocess.run([sys.executable, "-m", "rehearse", *args], input=stdin, capture_output=True, env=ENV,
                          timeout=120, cwd=cwd)


def test_help_lists_every_command_and_starts_fast():
    p = rehearse("--help")
    for name in COMMANDS:
        assert f"\n  {name} " in p.stdout
    best = min(_cpu_s("--help") for _ in range(3))
    assert best < 0.3, f"`rehearse --help` took {best:.3f} CPU s"


def _cpu_s(*args: str) -> float:
    """CPU seconds (user + system) the command took: what it costs, whatever else the machine is doing
    (wall time on a busy machine measures the other programs)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    rehearse(*args)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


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


# -- every command and sub-command has its own, correct --help ----------------------------------------

PATHS = sorted(command_paths())


def test_the_walk_reaches_every_nested_subcommand():
    nested = {("timeline", "edit"), ("timeline", "fix"), ("show", "new"), ("show", "check"), ("bvh", "info"),
              ("bvh", "fk"), ("bvh", "convert"), ("library", "init"), ("library", "import"), ("library", "list"),
              ("library", "show"), ("library", "annotate"), ("library", "remove"), ("library", "rebuild"),
              ("cues", "list"), ("cues", "check"), ("cues", "run"), ("cues", "demo"), ("record", "calibrate"),
              ("track", "calibrate")}
    assert nested <= set(PATHS)
    assert {(name,) for name in COMMANDS} <= set(PATHS)


@pytest.mark.parametrize("path", PATHS, ids=" ".join)
def test_every_subcommand_prints_its_own_help(path, capsys):
    with pytest.raises(SystemExit) as done:
        main([*path, "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: rehearse " + " ".join(path) + " "), out[:200]
    # every option of this parser is in the text, and the shared -v/-q
    for action in parser_for(path)._actions:
        longest = max(action.option_strings, key=len, default=None)
        if longest and action.help != "==SUPPRESS==":
            assert longest in out, (path, longest)
    assert "--verbose" in out and "--quiet" in out


@pytest.mark.parametrize("path,own,other", [
    (("track", "calibrate"), "--markers", "--markerless"),
    (("track",), "--markerless", "--markers"),
    (("record", "calibrate"), "--method", "--recover"),
    (("record",), "--recover", "--method"),
    (("timeline", "edit"), "--changes", "--downbeat"),
    (("timeline", "fix"), "--downbeat", "--changes"),
    (("timeline",), "--plot", "--edit"),
    (("show", "check"), "--json", "--dancers"),
])
def test_a_verb_shows_its_options_not_its_siblings(path, own, other, capsys):
    with pytest.raises(SystemExit):
        main([*path, "--help"])
    usage = capsys.readouterr().out.split("\n\n")[0]  # the usage block lists every option the parser takes
    assert own in usage and other not in usage


# -- -v / -q: logging on stderr, before or after the command's name -----------------------------------


def test_quiet_silences_info_and_verbose_shows_debug(tmp_path):
    args = ["click", "--bpm", "100", "--measures", "2"]
    plain = rehearse(*args, "-o", str(tmp_path / "a.mid"))
    assert plain.stderr.startswith("wrote ") and "debug" not in plain.stderr
    for quiet in (["-q", *args], [*args, "-q"], [*args, "--quiet"]):
        p = rehearse(*quiet, "-o", str(tmp_path / "b.mid"))
        assert p.stderr == "", quiet
    for verbose in (["-v", *args], [*args, "-v"], ["--verbose", *args]):
        p = rehearse(*verbose, "-o", str(tmp_path / "c.mid"))
        assert "wrote " in p.stderr and "rehearse click: debug: finished in " in p.stderr, verbose


def test_quiet_keeps_warnings_and_errors_and_applies_after_a_subcommand(tmp_path):
    p = rehearse("show", "new", "--bpm", "120", "--measures", "4", "-o", str(tmp_path / "s.json"), "-q")
    assert p.stderr == "" and (tmp_path / "s.json").is_file()
    again = rehearse("-qq", "show", "new", "--bpm", "120", "-o", str(tmp_path / "s.json"), check=False)
    assert again.returncode == 2 and "--force" in again.stderr and len(again.stderr.splitlines()) == 1
    bad = BUNDLED / "bvh" / "bvh_anim_test_simple.bvh"
    text = bad.read_text()
    lenient = rehearse_bytes("bvh", "info", "-", "--lenient", "-q", stdin=text.replace("Frames: 2", "Frames: 3").encode())
    assert lenient.returncode == 0 and b"rehearse bvh: warning: " in lenient.stderr


def test_verbose_debug_lines_come_from_the_command(tmp_path):
    show = tmp_path / "show.json"
    rehearse("show", "new", "--bpm", "120", "--measures", "4", "--dancers", "2", "-o", str(show))
    p = rehearse("-v", "plan", str(show))
    assert "rehearse plan: debug: evaluated the plan in " in p.stderr


# -- `-` is stdin or stdout wherever a file is named ---------------------------------------------------


def test_timeline_reads_stdin_and_plots_to_stdout_not_a_file_named_dash(tmp_path):
    by_name = json.loads(rehearse("timeline", str(SONG), "--json").stdout)
    piped = rehearse_bytes("timeline", "-", "--json", stdin=SONG.read_bytes())
    d = json.loads(piped.stdout)
    assert d["source"] == "<stdin>" and d["measures"] == by_name["measures"] and d["markers"] == by_name["markers"]
    png = rehearse_bytes("timeline", str(SONG), "--plot", "-", cwd=tmp_path)
    assert png.returncode == 0 and png.stdout[:8] == b"\x89PNG\r\n\x1a\n"
    assert list(tmp_path.iterdir()) == []  # no "-.png", no "-"
    both = rehearse("timeline", str(SONG), "--plot", "-", "--json", check=False)
    assert both.returncode == 2 and "both write stdout" in both.stderr


def test_timeline_edit_and_click_write_midi_to_stdout():
    edited = rehearse_bytes("timeline", "edit", "-", "--edit", "add 2 measures to section 'Allegro'", "-o", "-",
                            stdin=SONG.read_bytes())
    assert edited.returncode == 0 and edited.stdout[:4] == b"MThd" and b"Inserted 2 measures" in edited.stderr
    d = json.loads(rehearse_bytes("timeline", "-", "--json", stdin=edited.stdout).stdout)
    assert len(d["measures"]) == 84
    click = rehearse_bytes("click", "--song", "-", "--count-in", "1", "-o", "-", "--format", "wav",
                           stdin=SONG.read_bytes())
    assert click.returncode == 0 and click.stdout[:4] == b"RIFF" and click.stdout[8:12] == b"WAVE"
    no_format = rehearse("click", "--bpm", "100", "-o", "-", check=False)
    assert no_format.returncode == 2 and "--format" in no_format.stderr


def test_show_new_to_stdout_and_show_check_from_stdin_with_json(tmp_path):
    new = rehearse_bytes("show", "new", "--bpm", "120", "--measures", "16", "--dancers", "4", "-o", "-", cwd=tmp_path)
    assert new.returncode == 0 and json.loads(new.stdout)["version"] == 2
    assert list(tmp_path.iterdir()) == []
    check = rehearse_bytes("show", "check", "-", "--json", stdin=new.stdout)
    d = json.loads(check.stdout)
    assert d == {"file": "<stdin>", "ok": True, "version": 2, "title": "Untitled show", "dancers": 4, "groups": 1,
                 "measures": 16, "steps": 0, "formations": 0, "segments": 0, "cues": 0, "plan": False}
    bad = json.loads(new.stdout)
    bad["dancers"][1]["id"] = "d1"
    refused = rehearse_bytes("show", "check", "-", "--json", stdin=json.dumps(bad).encode())
    assert refused.returncode == 2 and refused.stdout == b""
    assert refused.stderr.decode().strip().startswith("rehearse show: error: <stdin>: $.dancers[1].id")


def test_two_inputs_cannot_both_be_stdin():
    p = rehearse("align", "-", "-", check=False)
    assert p.returncode == 2 and "both read stdin" in p.stderr and "Traceback" not in p.stderr


# -- read commands never write --------------------------------------------------------------------------


def _snapshot(folder) -> dict:
    return {str(p.relative_to(folder)): (p.read_bytes(), p.stat().st_mtime_ns) for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_read_commands_leave_every_file_as_it_was(tmp_path, capsys, monkeypatch):
    from rehearse.library import StepLibrary
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import new_show, save_show
    from rehearse.stage.choreography import demo_group_motion

    show = new_show(TempoMap.constant(138, measures=16), dancers=8, title="read only")
    demo_group_motion(show)
    show.cues = cues_from_json([{"number": "1", "label": "house to half"}])
    save_show(show, tmp_path / "show.json")
    take = BUNDLED / "bvh" / "cmu_60_10_salsa_lead_scaled.bvh"
    (tmp_path / "take.bvh").write_bytes(take.read_bytes())
    (tmp_path / "song.mid").write_bytes(SONG.read_bytes())
    StepLibrary.from_takes(tmp_path / "steps", TempoMap.constant(100), [(take, 0.0)]).close()
    monkeypatch.chdir(tmp_path)
    before = _snapshot(tmp_path)
    assert len(before) > 5
    s = str(tmp_path / "show.json")
    for args in (["plan", s], ["plan", s, "--json"], ["show", "check", s], ["show", "check", s, "--json"],
                 ["cues", "list", s], ["cues", "list", s, "--json"], ["cues", "check", s, "--json"],
                 ["bvh", "info", str(tmp_path / "take.bvh"), "--json"], ["library", "list", str(tmp_path / "steps")],
                 ["library", "list", str(tmp_path / "steps"), "--json"], ["timeline", str(tmp_path / "song.mid")]):
        assert main(args) == 0, capsys.readouterr().err
        assert _snapshot(tmp_path) == before, args
    # the plan is stored only when asked
    capsys.readouterr()
    assert main(["plan", s, "--write"]) == 0
    assert "plan written into" in capsys.readouterr().out
    assert (tmp_path / "show.json.bak").read_bytes() == before["show.json"][0]


# -- every file argument takes `-`; every folder argument says FOLDER and refuses `-` ---------------------

# Every option and argument that names a file or a folder, by command: "in" reads stdin for `-`, "out" writes
# stdout for `-`, "folder" names a folder (metavar FOLDER: `-` is a one-line error, never a folder named "-"),
# "refused" cannot take `-` and its help says why ("not -: ...").  A new file or folder argument missing here
# fails test_every_file_and_folder_argument_is_listed; its help must then say what `-` does.
FILE_ARGS = {
    ("align", "SONG.wav"): "in", ("align", "SONG.mid"): "in", ("align", "--output"): "out",
    ("bvh convert", "IN"): "in", ("bvh convert", "OUT"): "out", ("bvh convert", "--config"): "in",
    ("bvh fk", "FILE"): "in", ("bvh info", "FILE"): "in", ("bvh info", "--config"): "in",
    ("click", "--song"): "in", ("click", "--output"): "out",
    ("compare", "SHOW.json"): "in", ("compare", "tracked.csv"): "in", ("compare", "--out"): "folder",
    ("cues check", "SHOW.json"): "in", ("cues check", "--rig"): "in",
    ("cues demo", "SHOW.json"): "in", ("cues demo", "--out"): "folder",
    ("cues list", "SHOW.json"): "in",
    ("cues run", "SHOW.json"): "in", ("cues run", "--log"): "out", ("cues run", "--passcode-file"): "in",
    ("cues run", "--rig"): "in", ("cues run", "--trace"): "out", ("cues run", "--calib"): "in",
    ("cues run", "--video"): "folder",
    ("demo", "--out"): "folder", ("demo", "--song"): "refused",
    ("gui", "SHOW.json"): "in", ("gui", "--library"): "folder", ("gui", "--screenshot"): "folder",
    **{(" ".join(path), "FOLDER"): "folder" for path in PATHS if path[0] == "library" and len(path) == 2},  # its DIR
    ("library import", "TAKE.bvh"): "in", ("library import", "--song"): "refused",
    ("library import", "--joint-map"): "in",
    ("metrics", "DANCER.bvh"): "in", ("metrics", "--song"): "in", ("metrics", "--plan"): "in",
    ("metrics", "--report"): "in",
    ("plan", "SHOW.json"): "in", ("plan", "--config"): "in", ("plan", "--output"): "out",
    ("preview", "SHOW.json"): "in", ("preview", "--output"): "out", ("preview", "--config"): "in",
    ("preview", "--audio"): "in",
    **{(f"record{verb}", opt): "in" for verb in ("", " take", " calibrate") for opt in ("--song", "--skeleton")},
    **{(f"record{verb}", "--library"): "folder" for verb in ("", " take", " calibrate")},
    ("record", "--config"): "in", ("record take", "--config"): "in", ("record calibrate", "--config"): "out",
    ("show check", "SHOW.json"): "in", ("show check", "--rig"): "in",
    ("show diff", "OLD.json"): "in", ("show diff", "NEW.json"): "in", ("show diff", "--sheets"): "folder",
    ("show merge", "BASE.json"): "in", ("show merge", "MINE.json"): "in", ("show merge", "THEIRS.json"): "in",
    ("show merge", "--output"): "out",
    ("show retime", "SHOW.json"): "in", ("show retime", "--song"): "refused", ("show retime", "--edits"): "in",
    ("show retime", "--config"): "in", ("show retime", "--output"): "out",
    ("show refit", "SHOW.json"): "in", ("show refit", "--venue"): "in", ("show refit", "--config"): "in",
    ("show refit", "--output"): "out",
    ("show new", "--song"): "refused", ("show new", "--config"): "in", ("show new", "--output"): "out",
    ("storyboard", "SHOW.json"): "in", ("storyboard", "--output"): "out", ("storyboard", "--config"): "in",
    ("synth", "SHOW.json"): "in", ("synth", "--library"): "folder", ("synth", "--out"): "folder",
    ("synth", "--feedback"): "out",
    ("timeline", "SONG"): "in", ("timeline", "--plot"): "out",
    ("timeline edit", "SONG"): "in", ("timeline edit", "--edits"): "in", ("timeline edit", "--output"): "out",
    ("timeline edit", "--changes"): "out", ("timeline edit", "--show"): "in", ("timeline edit", "--show-out"): "out",
    ("timeline fix", "SONG.wav"): "in", ("timeline fix", "--output"): "out",
    ("track", "VIDEO|CAMERA"): "in", ("track", "--calib"): "in", ("track", "--show"): "in", ("track", "--out"): "out",
    ("track", "--background"): "in", ("track", "--annotate"): "out",
    ("track calibrate", "IMAGE|VIDEO"): "in", ("track calibrate", "--out"): "out", ("track calibrate", "--markers"): "in",
    ("track calibrate", "--lens"): "in", ("track calibrate", "--tsai"): "in",
    ("track calibrate-latency", "--rig"): "in", ("track calibrate-latency", "--config"): "out",
}
# rehearse/commands/cues.py (where these are defined, `show check --rig` too) is another change of this round;
# they still read only a named file.  Strict: once they take `-`, these fail until removed from here.

_PATHLIKE = re.compile(r"\.\w+\b|/$|\b(FILE|PATH|DIR|FOLDER|SONG|IN|OUT|IMAGE|VIDEO|MAP)\b")  # a metavar naming a file
_NAMES_A_FILE = {"song", "out", "output", "config", "file", "input", "show", "library"}  # ... or a dest, without one
_DASH = re.compile(r"(?<![\w-])['\"]?-['\"]?(?=[ :);,])")  # a lone "-" in a help text


def _file_actions() -> dict:
    """(command, its longest option string or metavar) -> the argparse action, for every file or folder."""
    found = {}
    for path in PATHS:
        for a in parser_for(path)._actions:
            if a.nargs == 0 or isinstance(a, (argparse._SubParsersAction, argparse._HelpAction)):
                continue
            metavar = a.metavar or ""
            if _PATHLIKE.search(metavar) or (not metavar and a.dest in _NAMES_A_FILE):
                found[(" ".join(path), max(a.option_strings, key=len, default=metavar or a.dest))] = (path, a)
    return found


FILE_ACTIONS = _file_actions()


def test_every_file_and_folder_argument_is_listed():
    unlisted = sorted(set(FILE_ACTIONS) - set(FILE_ARGS))
    assert not unlisted, ("new file or folder arguments: make `-` work (rehearse/commands/streams.py) or say in "
                          f"the help why it cannot, and list them in FILE_ARGS: {unlisted}")
    assert not set(FILE_ARGS) - set(FILE_ACTIONS), sorted(set(FILE_ARGS) - set(FILE_ACTIONS))  # nothing stale


@pytest.mark.parametrize("key", sorted(FILE_ARGS), ids=lambda k: " ".join(k))
def test_the_help_says_what_dash_does(key):
    kind = FILE_ARGS[key]
    _path, action = FILE_ACTIONS[key]
    text = " ".join((action.help or "").split())
    if kind == "folder":
        assert action.metavar == "FOLDER", (key, action.metavar)
    elif kind == "refused":
        assert "not -: " in text, (key, text)  # and why
    else:
        assert _DASH.search(text) and ("stdin" if kind == "in" else "stdout") in text, (key, text)


def _argv_with_dash_for(path: tuple[str, ...], target: argparse.Action) -> list[str]:
    """`rehearse PATH ...` with `-` for ``target`` and a placeholder for every other required argument."""
    argv = list(path)
    parser = parser_for(path)
    # one option of each required either-or group (`show refit --stage | --venue`): the target's, or the first
    chosen = [next((a for a in g._group_actions if a.dest == target.dest), g._group_actions[0])
              for g in parser._mutually_exclusive_groups if g.required]
    for a in parser._actions:  # a parser built anew: its actions are told apart by their dest
        if a.nargs == 0 or isinstance(a, (argparse._SubParsersAction, argparse._HelpAction)):
            continue
        is_target = a.dest == target.dest and a.option_strings == target.option_strings
        if is_target or a.required or a in chosen or (not a.option_strings and a.nargs not in ("?", "*")):
            argv += [max(a.option_strings, key=len)] if a.option_strings else []
            argv.append("-" if is_target else "x")
    return argv


@pytest.mark.parametrize("key", sorted(k for k, kind in FILE_ARGS.items() if kind == "folder"), ids=" ".join)
def test_dash_for_a_folder_is_one_line_not_a_folder_named_dash(key, tmp_path, monkeypatch, capsys):
    path, action = FILE_ACTIONS[key]
    monkeypatch.chdir(tmp_path)
    assert main(_argv_with_dash_for(path, action)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a folder cannot be stdin or stdout; name the folder" in err, err
    assert list(tmp_path.iterdir()) == []


def test_record_reads_its_song_rig_and_configuration_from_stdin_and_calibrate_writes_stdout(tmp_path):
    from tests.record.test_calibration import jumping_clip

    hop = jumping_clip(tmp_path / "hop.bvh")
    sim = f"sim://{tmp_path / 'hop.bvh'}"
    work = tmp_path / "cwd"
    work.mkdir()
    # calibrate --config -: the configuration to stdout, the report line to stderr, no file named "-"
    cal = rehearse_bytes("record", "calibrate", "--bpm", "240", "--measures", "3", "--count-in", "1", "--source", sim,
                         "--sim-latency", "0.037", "--config", "-", cwd=work)
    assert cal.returncode == 0, cal.stderr
    latency = tomllib.loads(cal.stdout.decode())["record"]["latency_s"]
    assert abs(latency - 0.037) < hop.frame_time and b"stored in <stdout>" in cal.stderr
    assert list(work.iterdir()) == []
    # a take reads that configuration from stdin and takes the latency off
    lib = str(tmp_path / "lib")
    take = rehearse_bytes("record", "--bpm", "240", "--measures", "1", "--source", sim, "--sim-latency", "0.037",
                          "--config", "-", "--take", "after", "--library", lib, stdin=cal.stdout, cwd=work)
    assert take.returncode == 0, take.stderr
    assert f"latency {latency * 1000:.1f} ms taken off".encode() in take.stdout
    # the song on stdin: a MIDI file, its tempo the take's (no --bpm)
    groove = BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"
    walk = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"
    song = rehearse_bytes("record", "--song", "-", "--measures", "1", "--source", f"sim://{walk}", "--take", "groove",
                          "--library", lib, stdin=groove.read_bytes(), cwd=work)
    assert song.returncode == 0, song.stderr
    assert b"1 clip(s) into" in song.stdout
    # the rig on stdin: read as a BVH, and its errors name <stdin>
    rig = rehearse_bytes("record", "--bpm", "240", "--measures", "1", "--source", "osc://127.0.0.1:0",
                         "--skeleton", "-", "--take", "rig", "--library", lib, stdin=b"HIERARCHY\nROOT x {", cwd=work)
    assert rig.returncode == 2 and rig.stderr.count(b"\n") == 1 and b"<stdin>" in rig.stderr, rig.stderr
    assert b"rehearse-stdin" not in rig.stderr
    both = rehearse_bytes("record", "--song", "-", "--config", "-", "--source", sim, "--take", "x", "--library", lib)
    assert both.returncode == 2 and b"both read stdin" in both.stderr
    assert list(work.iterdir()) == []


def test_gui_opens_a_show_from_stdin_untitled_and_unsaved(tmp_path):
    """`rehearse show new -o - | rehearse gui -`: the show, with no file behind it, so Ctrl+S asks where and
    closing asks first; nothing is written beside it.  Its own process: Qt's event loop runs until it closes."""
    script = (
        "import sys\n"
        "from PySide6.QtCore import QTimer\n"
        "from PySide6.QtWidgets import QApplication\n"
        "from rehearse.cli import main\n"
        "app = QApplication([])\n"
        "def look():\n"
        "    w = [w for w in QApplication.topLevelWidgets() if type(w).__name__ == 'MainWindow'][0]\n"
        "    print(w.windowTitle()); print(w.editor.path, w.editor.dirty, len(w.editor.show.dancers))\n"
        "    w.editor.undo.setClean(); w.close()\n"
        "QTimer.singleShot(500, look)\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    new = rehearse_bytes("show", "new", "--bpm", "120", "--measures", "8", "--dancers", "3", "--title", "piped",
                         "-o", "-")
    assert new.returncode == 0, new.stderr
    env = {**ENV, "QT_QPA_PLATFORM": "offscreen"}
    run = subprocess.run([sys.executable, "-c", script, "gui", "-"], input=new.stdout, capture_output=True, env=env,
                         timeout=120, cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    title, state = run.stdout.decode().splitlines()[-2:]
    assert title.startswith("untitled •") and "piped" in title, title
    assert state == "None True 3"  # no file, unsaved, the piped show's dancers
    assert list(tmp_path.iterdir()) == []
    bad = subprocess.run([sys.executable, "-m", "rehearse", "gui", "-"], input=b'{"version": 2}', capture_output=True,
                         env=env, timeout=120, cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.count(b"\n") == 1 and b"<stdin>" in bad.stderr, bad.stderr
    assert b"rehearse-stdin" not in bad.stderr


def test_a_configuration_on_stdin():
    walk = str(BUNDLED / "bvh" / "cmu_12_01_walk.bvh")
    z = rehearse_bytes("bvh", "info", walk, "--json", "--config", "-", stdin=b'[motion]\nup_axis = "z"\n')
    assert z.returncode == 0, z.stderr
    assert json.loads(z.stdout)["up_axis"] == "z"  # the file alone says y
    bad = rehearse_bytes("bvh", "info", walk, "--config", "-", stdin=b"[motion\n")
    assert bad.returncode == 2 and bad.stderr.count(b"\n") == 1 and b"<stdin>" in bad.stderr, bad.stderr
    for argv in (["bvh", "info", "-", "--config", "-"], ["plan", "-", "--config", "-"]):
        both = rehearse_bytes(*argv, stdin=b"x")
        assert both.returncode == 2 and b"both read stdin" in both.stderr, (argv, both.stderr)


def test_a_synthesis_report_and_a_joint_map_on_stdin(tmp_path):
    walk = str(BUNDLED / "bvh" / "cmu_12_01_walk.bvh")
    report = {"dancers": {"w": {"source_foot_skate_cm_s": 1.5, "measures": []}}}
    m = rehearse_bytes("metrics", walk, "--bpm", "120", "--measures", "2", "--dancer", "w", "--report", "-", "--json",
                       stdin=json.dumps(report).encode())
    assert m.returncode == 0, m.stderr
    assert json.loads(m.stdout)["source_foot_skate_cm_s"] == 1.5  # the figure came from stdin
    bad = rehearse_bytes("metrics", walk, "--bpm", "120", "--measures", "2", "--report", "-", stdin=b"[1, 2]")
    assert bad.returncode == 2 and bad.stderr.count(b"\n") == 1 and b"not a synthesis report" in bad.stderr
    lib = str(tmp_path / "lib")
    rehearse("library", "init", lib)
    ok = rehearse_bytes("library", "import", lib, walk, "--bpm", "120", "--offset", "0", "--joint-map", "-",
                        stdin=b'{"Hips": "Hips"}')
    assert ok.returncode == 0, ok.stderr
    bad = rehearse_bytes("library", "import", lib, walk, "--bpm", "120", "--offset", "0", "--name", "w2", "--joint-map", "-",
                         stdin=b'{"Hips": 3}')
    assert bad.returncode == 2 and b"--joint-map -: expected a JSON object" in bad.stderr, bad.stderr


def test_a_rig_and_a_passcode_on_stdin(tmp_path):
    """`cues check --rig -` reads the patch from stdin (a look on a fixture only that rig has passes; without
    it the check names the fixture); `cues run --passcode-file -` takes the first line; stdin is read once."""
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import new_show, save_show

    show = new_show(TempoMap.constant(240, measures=4), 2, "rig on stdin")
    show.cues = cues_from_json([{"number": "1", "actions": [{"type": "look", "fixtures": {"side9": {"intensity": 0.5}}}]}])
    path = tmp_path / "show.json"
    save_show(show, path)
    rig = b'[fixtures.side9]\naddress = 40\nprofile = "Martin/RUSH Par 1 RGBW/5-Channel"\n'
    ok = rehearse_bytes("cues", "check", str(path), "--rig", "-", "--json", stdin=rig, cwd=tmp_path)
    assert ok.returncode == 0 and json.loads(ok.stdout)["ok"] is True, ok.stderr
    missing = rehearse_bytes("cues", "check", str(path), "--json", cwd=tmp_path)
    assert missing.returncode == 2 and b"side9" in missing.stdout + missing.stderr
    bad = rehearse_bytes("cues", "check", str(path), "--rig", "-", stdin=b"[fixtures.side9\n", cwd=tmp_path)
    assert bad.returncode == 2 and bad.stderr.count(b"\n") == 1 and b"<stdin>" in bad.stderr, bad.stderr
    both = rehearse_bytes("cues", "check", "-", "--rig", "-", stdin=path.read_bytes(), cwd=tmp_path)
    assert both.returncode == 2 and b"both read stdin" in both.stderr, both.stderr
    empty = rehearse_bytes("cues", "run", str(path), "--headless", "--control", "127.0.0.1:0", "--passcode-file", "-",
                           stdin=b"\n", cwd=tmp_path)
    assert empty.returncode == 2 and b"first line is empty" in empty.stderr, empty.stderr


def _argv_with(path: tuple[str, ...], target: argparse.Action, value: str) -> list[str]:
    return [value if a == "-" else a for a in _argv_with_dash_for(path, target)]


OUTPUTS = sorted(k for k, kind in FILE_ARGS.items() if kind == "out")


@pytest.mark.parametrize("key", OUTPUTS, ids=" ".join)
def test_a_folder_given_for_an_output_file_is_one_line_before_any_work(key, tmp_path, monkeypatch, capsys):
    path, action = FILE_ACTIONS[key]
    from rehearse.commands.streams import _WRITES

    assert getattr(action, _WRITES, False), f"{key}: mark it with rehearse.commands.streams.writes"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "taken").mkdir()
    assert main(_argv_with(path, action, "taken")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"error: {key[1]}: taken: is a folder; name a file to write" in err, err
    assert [p.name for p in tmp_path.iterdir()] == ["taken"] and not any((tmp_path / "taken").iterdir())


@pytest.mark.parametrize("key", sorted(k for k, kind in FILE_ARGS.items() if kind == "folder"), ids=" ".join)
def test_a_file_given_for_a_folder_is_one_line(key, tmp_path, monkeypatch, capsys):
    path, action = FILE_ACTIONS[key]
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a-file").write_text("keep me\n")
    assert main(_argv_with(path, action, "a-file")) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a-file: is a file; name a folder" in err, err
    assert (tmp_path / "a-file").read_text() == "keep me\n"


WALK = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"
FUNK = BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"


@pytest.fixture
def board_show(tmp_path):
    from rehearse.music.timeline import TempoMap
    from rehearse.show.document import new_show, save_show

    show = new_show(TempoMap.constant(240, measures=2), dancers=2, title="outputs")
    show.formations = formations_from_json([{"name": "line", "shape": {"kind": "line", "from": [-2.0, 2.0], "to": [2.0, 2.0]},
                        "pattern": "even", "facing": "audience"}])
    show.segments = segments_from_json([{"id": "in", "group": "all", "measures": [1, 2], "type": "boundary", "to": "line",
                      "matching": "min_total", "facing": "path"}])
    save_show(show, tmp_path / "show.json")
    return tmp_path / "show.json"


# commands that write files: argv with {out} for the folder their output goes into
WRITERS = {
    "bvh convert": ["bvh", "convert", str(WALK), "{out}/walk.bvh"],
    "timeline --plot": ["timeline", str(FUNK), "--plot", "{out}/timeline.png"],
    "show new": ["show", "new", "--bpm", "120", "--measures", "4", "-o", "{out}/show.json"],
    "click": ["click", "--bpm", "120", "--measures", "2", "-o", "{out}/click.wav"],
    "storyboard": ["storyboard", "{show}", "-o", "{out}/board.png", "--dpi", "20"],
    "plan": ["plan", "{show}", "-o", "{out}/plan.json"],
    "preview": ["preview", "{show}", "-o", "{out}/plan.mp4", "--fps", "10", "--scale", "20"],
}


def _writer_argv(name: str, out, show) -> list[str]:
    return [a.format(out=out, show=show) for a in WRITERS[name]]


@pytest.mark.parametrize("name", WRITERS)
def test_a_missing_output_folder_is_created(name, tmp_path, board_show, capsys):
    out = tmp_path / "not" / "yet"
    assert main(_writer_argv(name, out, board_show)) == 0, capsys.readouterr().err
    assert [p for p in out.iterdir() if not p.name.startswith(".")] and not [
        p for p in out.iterdir() if p.name.startswith(".")]  # written, and no temporary file left


@pytest.mark.parametrize("name", WRITERS)
def test_a_full_disk_is_one_line_exit_2_and_nothing_left(name, full_disk, board_show, capfd):
    assert main(_writer_argv(name, full_disk, board_show)) == 2
    err = capfd.readouterr().err  # the file descriptor: what OpenCV's encoder says is stderr too
    ours = [x for x in err.splitlines() if x.startswith("rehearse ")]
    assert len(ours) == 1 and "error: " in ours[0] and "disk full" in ours[0], err
    assert "nothing was written" in ours[0] or "frames in the file" in ours[0], err
    assert "Traceback" not in err and str(full_disk) in err
    assert [p.name for p in full_disk.iterdir()] == [".filler"]  # nothing partial: no temporary file, no page


def test_a_full_disk_stops_the_cue_log_not_the_show(tmp_path, capsys):
    from tests.conftest import fill_disk, small_disk
    from tests.cues.test_cli import demo_show

    _, path = demo_show(tmp_path)
    with small_disk(tmp_path / "disk", fill=False) as disk:
        log = disk / "cues.jsonl"
        earlier = json.dumps({"event": "earlier run", "pad": "x" * 3000}) + "\n"
        log.write_text(earlier)  # its page has ~1 KB left: the log fills it half-way through the run
        fill_disk(disk)
        code = main(["cues", "run", str(path), "--headless", "--go-after", "0.05", "--rate", "8", "--log", str(log),
                     "--timeout", "60"])
        captured = capsys.readouterr()
        assert code == 1  # degraded: the log is not the whole run
        assert captured.out.count("fired ") == 9  # every cue still fired
        assert "event log stopped at" in captured.err and f"{log}: disk full; the show goes on" in captured.err
        assert f"--log is incomplete: {log}: disk full" in captured.err and "Traceback" not in captured.err
        text = log.read_text()
        assert text.startswith(earlier) and len(text) > len(earlier) + 200  # the earlier run and this one's start kept
        assert all(json.loads(x) for x in text.splitlines())  # cut at a record, never inside one
