"""`rehearse record`: a take through the simulated studio lands in the library cut into measures."""

from __future__ import annotations

import pytest

from rehearse.cli import main
from rehearse.library import StepLibrary
from tests.conftest import BUNDLED

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"


def test_record_from_sim_into_library(tmp_path, capsys) -> None:
    lib = tmp_path / "lib"
    code = main(["record", "--bpm", "240", "--meter", "3/4", "--measures", "2", "--count-in", "1",
                 "--source", f"sim://{CLIP}", "--sim-latency", "0.02", "--latency", "0.02", "--sim-drop", "0.02",
                 "--take", "walk1", "--library", str(lib)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "count-in beat 1" in err and "measure 2 beat 3" in err
    assert "2 clip(s)" in out and "walk1.m001" in out and "walk1.m002" in out
    assert (lib / "recording" / "walk1.take").is_file()
    with StepLibrary.open(lib) as library:
        rows = library.conn.execute("SELECT first_measure FROM clips ORDER BY first_measure").fetchall()
    assert [r[0] for r in rows] == [1, 2]


@pytest.mark.parametrize("argv, message", [
    (["--source", "ftp://x"], "expected osc://HOST:PORT or sim://CLIP.bvh"),
    (["--source", "sim://nowhere.bvh"], "no such BVH file"),
    (["--source", "osc://127.0.0.1:nope"], "osc://HOST:PORT"),
    (["--source", "osc://127.0.0.1:0"], "no skeleton"),
])
def test_bad_input_is_one_line(tmp_path, capsys, argv, message) -> None:
    code = main(["record", "--bpm", "120", "--measures", "1", "--take", "t", "--library", str(tmp_path / "l"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
