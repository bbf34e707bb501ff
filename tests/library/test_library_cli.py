"""`rehearse library ...`: the command-line contract, end to end on the bundled clips."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rehearse.cli import main

DATA = Path(__file__).resolve().parents[2] / "rehearse" / "data"
LEAD = str(DATA / "bvh" / "cmu_60_10_salsa_lead_scaled.bvh")
FOLLOW = str(DATA / "bvh" / "cmu_61_10_salsa_follow_scaled.bvh")
WALK = str(DATA / "bvh" / "cmu_12_01_walk.bvh")
SONG = str(DATA / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid")


def ok(capsys, *argv: str) -> str:
    code = main(list(argv))
    out = capsys.readouterr()
    assert code == 0, out.err
    return out.out


def fails(capsys, *argv: str) -> str:
    assert main(list(argv)) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    return err


def test_the_whole_library_workflow(capsys, tmp_path):
    lib = str(tmp_path / "steps")
    ok(capsys, "library", "init", lib)
    out = ok(capsys, "library", "import", lib, LEAD, "--bpm", "100", "--meter", "4/4", "--offset", "-0.1",
             "--annotate", "1-2=step:pas de bourree,foot:L,start:plie,end:sous-sus; 3=step:basic,style:sharp")
    assert "imported 2 clip(s)" in out
    clips = json.loads(ok(capsys, "library", "list", lib, "--json"))
    assert [(c["first_measure"], c["last_measure"], c["step"]) for c in clips] == [(1, 2, "pas de bourree"),
                                                                                    (3, 3, "basic")]
    first = clips[0]
    assert first["foot"] == "L" and first["start_pose"] == "plie" and first["end_pose"] == "sous-sus"
    assert len(first["locomotion"]) == 2 and {"forward_m", "left_m", "turn_deg"} <= set(first["locomotion"][0])
    shown = json.loads(ok(capsys, "library", "show", lib, first["id"], "--json"))
    assert shown["source"]["file"] == LEAD and shown["source"]["clock"]["bpm"] == 100
    assert (Path(lib) / shown["file"]).is_file()

    ok(capsys, "library", "annotate", lib, clips[1]["id"], "--step", "cross body lead", "--foot", "R",
       "--end-pose", "open")
    again = json.loads(ok(capsys, "library", "show", lib, clips[1]["id"], "--json"))
    assert (again["step"], again["foot"], again["end_pose"], again["style"]) == ("cross body lead", "R", "open",
                                                                                 "sharp")
    assert "cross body lead" in ok(capsys, "library", "list", lib)

    # the partner's take joins (same skeleton), timed by the song's MIDI file
    ok(capsys, "library", "import", lib, FOLLOW, "--song", SONG, "--offset", "2.5")
    assert len(json.loads(ok(capsys, "library", "list", lib, "--json"))) > 2

    err = fails(capsys, "library", "import", lib, WALK, "--bpm", "120", "--offset", "0")
    assert "another skeleton" in err and "Hips" in err

    ok(capsys, "library", "remove", lib, clips[1]["id"])
    assert clips[1]["id"] not in ok(capsys, "library", "list", lib)
    assert "no clip" in fails(capsys, "library", "show", lib, clips[1]["id"])
    assert "rebuilt" in ok(capsys, "library", "rebuild", lib)


def test_detect_beat_reports_confidence_and_overrides(capsys, tmp_path):
    lib = str(tmp_path / "steps")
    ok(capsys, "library", "init", lib)
    code = main(["library", "import", lib, WALK, "--detect-beat", "--meter", "2/4", "--json"])
    out = capsys.readouterr()
    assert code == 0 and "confidence" in out.err
    clips = json.loads(out.out)
    assert clips and all(c["measures"] == 1 for c in clips)
    shown = json.loads(ok(capsys, "library", "show", lib, clips[0]["id"], "--json"))
    assert shown["source"]["clock"]["detected"] is True
    # --bpm with --detect-beat fixes the tempo; only the phase is estimated
    out = ok(capsys, "library", "import", lib, WALK, "--detect-beat", "--bpm", "90", "--name", "walk2", "--json")
    c = json.loads(out)[0]
    assert (c["boundaries"][1] - c["boundaries"][0]) * c["frame_time"] == pytest.approx(4 * 60 / 90)


@pytest.mark.parametrize("argv", [
    ["--bpm", "120"],  # no --offset
    ["--song", SONG],  # no --offset
    ["--bpm", "120", "--song", SONG, "--offset", "0"],
    [],
])
def test_timing_options_must_describe_one_clock(capsys, tmp_path, argv):
    lib = str(tmp_path / "steps")
    ok(capsys, "library", "init", lib)
    fails(capsys, "library", "import", lib, LEAD, *argv)


def test_not_a_library_and_bad_annotation(capsys, tmp_path):
    assert "not a step library" in fails(capsys, "library", "list", str(tmp_path))
    lib = str(tmp_path / "steps")
    ok(capsys, "library", "init", lib)
    assert "already" in fails(capsys, "library", "init", lib)
    assert "foot" in fails(capsys, "library", "import", lib, LEAD, "--bpm", "100", "--offset", "0",
                           "--annotate", "1=step:x,foot:middle")


def test_joint_map_option(capsys, tmp_path):
    lib = str(tmp_path / "steps")
    ok(capsys, "library", "init", lib)
    ok(capsys, "library", "import", lib, LEAD, "--bpm", "120", "--offset", "0")
    text = Path(FOLLOW).read_text().replace("ROOT hip", "ROOT pelvis")
    other = tmp_path / "other.bvh"
    other.write_text(text)
    assert "pelvis" in fails(capsys, "library", "import", lib, str(other), "--bpm", "120", "--offset", "0")
    ok(capsys, "library", "import", lib, str(other), "--bpm", "120", "--offset", "0", "--joint-map", "pelvis=hip")
    mapping = tmp_path / "map.json"
    mapping.write_text(json.dumps({"pelvis": "hip"}))
    ok(capsys, "library", "import", lib, str(other), "--bpm", "120", "--offset", "0", "--joint-map", str(mapping),
       "--name", "third")
    assert "joint-map" in fails(capsys, "library", "import", lib, str(other), "--bpm", "120", "--offset", "0",
                                "--joint-map", "pelvis", "--name", "fourth")


def test_import_prints_and_keeps_what_cleaning_did(capsys, tmp_path):
    lib = str(tmp_path / "lib")
    ok(capsys, "library", "init", lib)
    assert main(["library", "import", lib, LEAD, "--bpm", "120", "--offset", "0"]) == 0
    err = capsys.readouterr().err
    assert "cleaning " in err and "interpolated frames 307-319" in err and "held frame 4's pose over glitch frames 0-3" in err
    clip = json.loads(ok(capsys, "library", "list", lib, "--json"))[0]["id"]
    shown = json.loads(ok(capsys, "library", "show", lib, clip, "--json"))
    assert "interpolated frames 307-319" in shown["source"]["cleaning"]
    assert "cleaning on import: " in ok(capsys, "library", "show", lib, clip)


def test_a_take_from_stdin_needs_a_name(capsys, tmp_path, monkeypatch):
    import io
    import sys

    lib = str(tmp_path / "lib")
    ok(capsys, "library", "init", lib)
    assert "--name" in fails(capsys, "library", "import", lib, "-", "--bpm", "120", "--offset", "0")
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(Path(LEAD).read_bytes())))
    clips = json.loads(ok(capsys, "library", "import", lib, "-", "--bpm", "120", "--offset", "0", "--name", "piped",
                          "--json"))
    assert clips and all(c["take"] == "piped" for c in clips)
    assert set(clips[0]) == {"id", "take", "first_measure", "last_measure", "measures", "frame_start", "frame_stop",
                             "frame_time", "fps", "frames", "file", "meter", "step", "style", "foot", "start_pose",
                             "end_pose", "boundaries", "locomotion"}  # the contract in `library --help`
    by_file = json.loads(ok(capsys, "library", "import", lib, LEAD, "--bpm", "120", "--offset", "0", "--json"))
    assert [c["frames"] for c in clips] == [c["frames"] for c in by_file]
    assert json.loads(ok(capsys, "library", "show", lib, clips[0]["id"], "--json"))["source"]["file"] == "<stdin>"


def test_list_and_show_only_read_even_with_an_interrupted_take_waiting(capsys, tmp_path):
    lib = tmp_path / "lib"
    ok(capsys, "library", "init", str(lib))
    ok(capsys, "library", "import", str(lib), LEAD, "--bpm", "120", "--offset", "0")
    (lib / "recording").mkdir()
    (lib / "recording" / "cut.take").write_bytes(b"not a whole take log")  # what a crash may leave
    before = {p: p.read_bytes() for p in lib.rglob("*") if p.is_file() and not p.name.endswith(("-wal", "-shm"))}
    assert main(["library", "list", str(lib)]) == 0
    err = capsys.readouterr().err
    assert "1 interrupted take(s) waiting" in err and "record --recover" in err
    after = {p: p.read_bytes() for p in lib.rglob("*") if p.is_file() and not p.name.endswith(("-wal", "-shm"))}
    assert after == before  # not imported, not marked unrecoverable: a read command never writes
    # a command that writes the library still recovers (here: notes the log cannot be recovered)
    ok(capsys, "library", "rebuild", str(lib))
    assert (lib / "recording" / "cut.take.unrecoverable").is_file()
