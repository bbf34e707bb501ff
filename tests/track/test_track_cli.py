"""`rehearse track VIDEO --calib calib.toml [--show SHOW.json] -o tracked.csv` end to end on synthetic video."""

from __future__ import annotations

import csv
import subprocess
import sys
import time

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.errors import RehearseError
from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show, save_show
from rehearse.show.plan import StoredPlan
from rehearse.stage.plan import plan_from_json
from rehearse.track.synthetic import Render, calibration_for, render_plan, write_video

from .plans import crossing_plan, with_measures


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 2 s synthetic clip of the crossing plan, its calib.toml, a show naming the dancers, and the truth."""
    d = tmp_path_factory.mktemp("trackcli")
    ids, times, pos, fac = plan_from_json(crossing_plan())
    r = Render()
    truth = write_video(d / "stage.mp4", render_plan(times, pos, fac, duration=2.0, start=1.0, r=r), r.fps, r.size)
    calibration_for(r.homography(), r.size).save(d / "calib.toml")
    show = new_show(TempoMap.constant(120, measures=4), dancers=len(ids))
    save_show(show, d / "show.json")
    return d, [x.id for x in show.dancers], truth, r.fps


def test_track_writes_rows_named_by_the_show(clip, capsys) -> None:
    d, names, truth, fps = clip
    out = d / "tracked.csv"
    assert main(["track", str(d / "stage.mp4"), "--calib", str(d / "calib.toml"), "--show", str(d / "show.json"),
                 "-o", str(out)]) == 0
    cap = capsys.readouterr()
    # not a terminal: no \r counters, a plain line at the end (and every 10 s on a long run)
    n = truth.shape[0]
    assert f"track: frame {n}/{n}\n" in cap.err and "\r" not in cap.err and "tracked.csv" in cap.out
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == ["time_s", "id", "x", "y", "confidence"]
    assert {r["id"] for r in rows} == set(names)
    err = [np.hypot(float(r["x"]) - truth[round(float(r["time_s"]) * fps), names.index(r["id"]), 0],
                    float(r["y"]) - truth[round(float(r["time_s"]) * fps), names.index(r["id"]), 1]) for r in rows]
    assert len(rows) >= 0.98 * truth.shape[0] * truth.shape[1]
    assert np.sqrt(np.mean(np.square(err))) <= 0.05


def test_track_without_show_names_markers(clip, capsys) -> None:
    d, _, truth, _ = clip
    out = d / "anon.csv"
    assert main(["track", str(d / "stage.mp4"), "--calib", str(d / "calib.toml"), "-o", str(out), "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    ids = {line.split(",")[1] for line in out.read_text().splitlines()[1:]}
    assert ids == {f"m{i}" for i in range(truth.shape[1])}


def test_bad_input_is_one_line(clip, tmp_path, capsys) -> None:
    d, _, _, _ = clip
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"not a video")
    assert main(["track", str(junk), "--calib", str(d / "calib.toml"), "-o", str(tmp_path / "x.csv")]) == 2
    assert main(["track", str(d / "stage.mp4"), "--calib", str(tmp_path / "no.toml"), "-o",
                 str(tmp_path / "x.csv")]) == 2
    small = tmp_path / "small.toml"
    small.write_text((d / "calib.toml").read_text().replace("image_size = [1280, 720]", "image_size = [640, 360]"))
    assert main(["track", str(d / "stage.mp4"), "--calib", str(small), "-o", str(tmp_path / "x.csv")]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 3 and all(line.startswith("rehearse track: error: ") for line in err)
    assert "junk.mp4" in err[0] and "no.toml" in err[1] and "1280×720" in err[2]


def test_help_stays_fast_and_lists_track() -> None:
    t = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "rehearse", "--help"], capture_output=True, text=True, check=True)
    assert time.perf_counter() - t < 1.0  # interpreter start included; the 0.3 s budget is the import's
    assert "track" in out.stdout
    assert "cv2" not in subprocess.run([sys.executable, "-c", "import sys, rehearse.cli, rehearse.commands.track;"
                                        "print(sorted(sys.modules))"], capture_output=True, text=True).stdout


def test_markerless_track_named_by_the_stored_plan(tmp_path, capsys) -> None:
    import cv2

    from rehearse.track.synthetic import empty_stage

    from .test_markerless import parallel_plan

    stored = with_measures(parallel_plan(), 0.5) | {"warnings": []}
    ids, times, pos, fac = plan_from_json(stored)
    r = Render(marker=0.0)
    truth = write_video(tmp_path / "m.mp4", render_plan(times, pos, fac, duration=1.5, start=0.5, r=r), r.fps, r.size)
    calibration_for(r.homography(), r.size).save(tmp_path / "calib.toml")
    cv2.imwrite(str(tmp_path / "empty.png"), empty_stage(r))
    show = new_show(TempoMap.constant(120, measures=2), dancers=len(ids))
    show.plan = StoredPlan.from_json(stored)
    save_show(show, tmp_path / "show.json")
    out = tmp_path / "m.csv"
    assert main(["track", str(tmp_path / "m.mp4"), "--calib", str(tmp_path / "calib.toml"), "--show",
                 str(tmp_path / "show.json"), "--markerless", "--background", str(tmp_path / "empty.png"),
                 "-o", str(out), "--quiet"]) == 0, capsys.readouterr().err
    with out.open() as f:
        rows = list(csv.DictReader(f))
    assert {r_["id"] for r_ in rows} == set(ids)
    err = [np.hypot(float(q["x"]) - truth[round(float(q["time_s"]) * r.fps), ids.index(q["id"]), 0],
                    float(q["y"]) - truth[round(float(q["time_s"]) * r.fps), ids.index(q["id"]), 1]) for q in rows]
    assert np.sqrt(np.mean(np.square(err))) <= 0.05


def test_render_show_then_track_it(tmp_path) -> None:
    """A show with a stored plan rendered to video and calib.toml, tracked by the command, named by the show."""
    from rehearse.track.synthetic import SyntheticError, render_show

    show = new_show(TempoMap.constant(120, measures=2), dancers=8)
    show.plan = StoredPlan.from_json(with_measures(crossing_plan(), 0.5) | {"warnings": []})
    save_show(show, tmp_path / "show.json")
    truth = render_show(tmp_path / "show.json", tmp_path / "s.mp4", tmp_path / "calib.toml", duration=1.0)
    assert truth.shape == (31, 8, 2)
    assert main(["track", str(tmp_path / "s.mp4"), "--calib", str(tmp_path / "calib.toml"), "--show",
                 str(tmp_path / "show.json"), "-o", str(tmp_path / "t.csv"), "--quiet"]) == 0
    rows = (tmp_path / "t.csv").read_text().splitlines()[1:]
    assert len(rows) == 31 * 8 and {r.split(",")[1] for r in rows} == {d.id for d in show.dancers}
    bare = new_show(TempoMap.constant(120, measures=2), dancers=2)
    save_show(bare, tmp_path / "bare.json")
    with pytest.raises(RehearseError, match="no fixed-rate samples"):
        render_show(tmp_path / "bare.json", tmp_path / "x.mp4")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(SyntheticError, match="not JSON"):
        render_show(tmp_path / "bad.json", tmp_path / "x.mp4")


def test_rows_to_stdout_with_the_summary_on_stderr(clip, capsys) -> None:
    d, names, _, _ = clip
    assert main(["track", str(d / "stage.mp4"), "--calib", str(d / "calib.toml"), "--show", str(d / "show.json"),
                 "-o", "-"]) == 0
    cap = capsys.readouterr()
    lines = cap.out.splitlines()
    assert lines[0] == "time_s,id,x,y,confidence" and {ln.split(",")[1] for ln in lines[1:]} == set(names)
    assert "<stdout>: " in cap.err and f"{len(lines) - 1} rows" in cap.err
    assert main(["track", str(d / "stage.mp4"), "--calib", str(d / "calib.toml"), "-o", "-", "--annotate", "-"]) == 2
    assert "both write stdout" in capsys.readouterr().err
