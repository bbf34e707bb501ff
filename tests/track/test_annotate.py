"""`rehearse track --annotate out.mp4`: the tracked video has the stage grid and each dancer's marker drawn on it."""

from __future__ import annotations

import numpy as np

from rehearse.cli import main
from rehearse.music.timeline import TempoMap
from rehearse.show.document import new_show, save_show
from rehearse.stage.plan import plan_from_json
from rehearse.track.annotate import _colour
from rehearse.track.synthetic import Render, calibration_for, render_plan, write_video

from .plans import crossing_plan


def test_annotated_video_shows_tracks_and_grid(tmp_path, capsys) -> None:
    import cv2

    ids, times, pos, fac = plan_from_json(crossing_plan())
    r = Render()
    truth = write_video(tmp_path / "in.mp4", render_plan(times, pos, fac, duration=1.0, r=r), r.fps, r.size)
    cal = calibration_for(r.homography(), r.size)
    cal.save(tmp_path / "calib.toml")
    save_show(new_show(TempoMap.constant(120, measures=2), dancers=len(ids)), tmp_path / "show.json")
    assert main(["track", str(tmp_path / "in.mp4"), "--calib", str(tmp_path / "calib.toml"), "--show",
                 str(tmp_path / "show.json"), "-o", str(tmp_path / "t.csv"), "--annotate", str(tmp_path / "a.mp4"),
                 "--quiet"]) == 0, capsys.readouterr().err
    cap = cv2.VideoCapture(str(tmp_path / "a.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(truth)
    src = cv2.VideoCapture(str(tmp_path / "in.mp4"))
    for _ in range(20):
        ok, img = cap.read()
        ok2, raw = src.read()
    assert ok and ok2 and img.shape == raw.shape
    # each dancer (track id = dancer id) is a filled disc of its own colour at its true position in frame 19
    px = np.round(cal.stage_to_image(truth[19])).astype(int)
    for name, (u, v) in zip(ids, px, strict=True):
        got = img[v - 2:v + 3, u - 2:u + 3].reshape(-1, 3).mean(axis=0)
        assert np.abs(got - _colour(name)).max() < 60, (name, got, _colour(name))
    # the stage grid: the line x = -5 m is drawn where the floor is plain
    u, v = np.round(cal.stage_to_image(np.array([-5.0, 0.5]))).astype(int)
    assert np.abs(img[v, u].astype(int) - raw[v, u].astype(int)).max() > 30
    assert np.abs(img[v, u + 6].astype(int) - raw[v, u + 6].astype(int)).max() < 20  # beside the line: untouched
