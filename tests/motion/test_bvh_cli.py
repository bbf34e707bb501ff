"""`rehearse bvh info|fk|convert`: the command-line contract."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.motion.bvh import read_bvh

from .bvh_files import BUNDLED, BUNDLED_BVH, REAL

REFERENCE = Path(__file__).parent / "reference"


def run_json(capsys, *argv: str) -> dict:
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def check_info(capsys, path: Path) -> None:
    d = run_json(capsys, "bvh", "info", str(path), "--json")
    assert set(d) == {"roots", "joints", "end_sites", "channels", "frames", "frame_time", "rotation_orders",
                      "height", "up_axis", "glitches"}
    text = path.read_text(encoding="latin-1")
    # counted independently from the text of the file
    assert d["roots"] == re.findall(r"^\s*ROOT\s+(.+?)\s*$", text, re.M)
    assert d["joints"] == len(re.findall(r"^\s*(?:ROOT|JOINT)\s", text, re.M))
    assert d["end_sites"] == len(re.findall(r"^\s*End\s+Site", text, re.M | re.I))
    assert d["channels"] == sum(int(n) for n in re.findall(r"CHANNELS\s+(\d+)", text))
    assert d["frames"] == int(re.search(r"Frames:\s*(\d+)", text).group(1))
    assert d["frame_time"] == float(re.search(r"Frame Time:\s*(\S+)", text).group(1))
    first = re.search(r"(?:ROOT|JOINT)\s+(.+?)\s*\n\s*\{\s*\n\s*OFFSET[^\n]*\n\s*CHANNELS\s+\d+\s+([^\n]+)", text)
    order = "".join(c[0] for c in first.group(2).split() if c.lower().endswith("rotation"))
    assert d["rotation_orders"][first.group(1)] == order
    assert d["up_axis"] in ("y", "z") and d["height"] > 0


@pytest.mark.parametrize("name", BUNDLED)
def test_info_json_on_bundled_clips(capsys, name):
    check_info(capsys, BUNDLED_BVH / name)


@pytest.mark.shared_data
@pytest.mark.parametrize("name", REAL)
def test_info_json_on_real_files(capsys, shared_data, name):
    check_info(capsys, shared_data / "bvh" / name)


def test_fk_json_matches_blender(capsys):
    path = BUNDLED_BVH / "cmu_12_01_walk.bvh"
    ref = json.loads((REFERENCE / "cmu_12_01_walk.json").read_text())
    frames = ",".join(ref["frames"])
    d = run_json(capsys, "bvh", "fk", str(path), "--frames", frames, "--json")
    assert d["joints"] == ref["joints"]
    assert set(d["frames"]) == set(ref["frames"])
    for f, pos in d["frames"].items():
        assert np.abs(np.array(pos) - np.array(ref["frames"][f])).max() < 1e-3


def test_fk_table_and_bad_frames(capsys):
    path = str(BUNDLED_BVH / "bvh_anim_test_simple.bvh")
    assert main(["bvh", "fk", path, "--frames", "1"]) == 0
    assert "End" in capsys.readouterr().out
    assert main(["bvh", "fk", path, "--frames", "0,7"]) == 2
    err = capsys.readouterr().err
    assert "7" in err and "0..1" in err and len(err.strip().splitlines()) == 1


def test_bad_file_is_one_line_with_place(capsys, tmp_path):
    bad = tmp_path / "bad.bvh"
    data = (BUNDLED_BVH / "bvh_anim_test_simple.bvh").read_bytes().replace(b"1.0 1.0 1.0 1.0", b"1.0 nan 1.0 1.0")
    bad.write_bytes(data)
    assert main(["bvh", "info", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and re.search(r"bad\.bvh:20:5: ", err) and "Traceback" not in err


def test_lenient_keeps_complete_frames_with_a_warning(capsys, tmp_path):
    bad = tmp_path / "short.bvh"
    bad.write_bytes((BUNDLED_BVH / "bvh_anim_test_simple.bvh").read_bytes().replace(b"Frames: 2", b"Frames: 5"))
    assert main(["bvh", "info", str(bad), "--json"]) == 2
    capsys.readouterr()
    assert main(["bvh", "info", str(bad), "--json", "--lenient"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["frames"] == 2 and "warning" in out.err


def test_convert_fps_scale_and_precision(capsys, tmp_path):
    src = BUNDLED_BVH / "cmu_12_01_walk.bvh"
    exact = tmp_path / "same.bvh"
    assert main(["bvh", "convert", str(src), str(exact)]) == 0
    a, b = read_bvh(src), read_bvh(exact)
    assert np.array_equal(a.values, b.values) and a.frame_time == b.frame_time
    out = tmp_path / "w30.bvh"
    assert main(["bvh", "convert", str(src), str(out), "--fps", "30", "--scale", "0.5", "--precision", "3"]) == 0
    c = read_bvh(out)
    assert c.frame_time == pytest.approx(1 / 30, rel=1e-9)
    assert np.allclose(c.skeleton.offsets, a.skeleton.offsets * 0.5, atol=5e-4)
    assert out.stat().st_size < exact.stat().st_size / 3
    capsys.readouterr()
    auto = tmp_path / "m.bvh"
    assert main(["bvh", "convert", str(src), str(auto), "--scale", "auto"]) == 0
    capsys.readouterr()
    height = run_json(capsys, "bvh", "info", str(auto), "--json")["height"]
    assert 1.2 < height < 2.1  # metres
    assert main(["bvh", "convert", str(src), str(auto), "--scale", "-1"]) == 2


def test_up_axis_override(capsys):
    path = str(BUNDLED_BVH / "cmu_12_01_walk.bvh")
    estimated = run_json(capsys, "bvh", "info", path, "--json")
    forced = run_json(capsys, "bvh", "info", path, "--json", "--up-axis", "z")
    assert estimated["up_axis"] == "y" and forced["up_axis"] == "z"
    assert forced["height"] < estimated["height"]  # a walker is shorter front to back than tall
    assert main(["bvh", "info", path, "--up-axis", "w"]) == 2


def test_stdin_and_stdout_with_dash(capsys, tmp_path, monkeypatch):
    import io
    import sys

    src = BUNDLED_BVH / "cmu_12_01_walk.bvh"
    by_name = run_json(capsys, "bvh", "info", str(src), "--json")
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(src.read_bytes())))
    assert run_json(capsys, "bvh", "info", "-", "--json") == by_name
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(src.read_bytes())))
    assert main(["bvh", "convert", "-", "-", "--fps", "30"]) == 0
    out = capsys.readouterr()
    assert out.out.startswith("HIERARCHY") and "wrote stdout: " in out.err
    (tmp_path / "w30.bvh").write_text(out.out)
    assert main(["bvh", "convert", str(src), str(tmp_path / "f30.bvh"), "--fps", "30"]) == 0
    capsys.readouterr()
    assert (tmp_path / "w30.bvh").read_text() == (tmp_path / "f30.bvh").read_text()
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(b"HIERARCHY\nROOT Hips\n{\n")))
    assert main(["bvh", "info", "-"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rehearse bvh: error: <stdin>:") and len(err.splitlines()) == 1
