"""Markerless path: MOG2 silhouettes on the synthetic stage, tracks named by the plan."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.stage.plan import plan_from_json
from rehearse.track.detection import BlobDetector
from rehearse.track.synthetic import Render, calibration_for, empty_stage, render_plan, sample_plan
from rehearse.track.tracking import Tracker, score


def parallel_plan(n: int = 8, seconds: float = 3.0, fps: float = 30.0) -> dict:
    """``n`` dancers in two lines travelling and curving together (never closer than 1.4 m), then stopping."""
    t = np.arange(int(seconds * fps) + 1) / fps
    start = np.stack([np.tile(np.arange(n // 2) * 1.6 - 2.4, 2), np.repeat([2.5, 4.5], n // 2)], -1)
    s = np.clip((t - 0.5) / 2.0, 0, 1)[:, None, None]
    move = np.concatenate([1.5 * s, 1.0 * np.sin(np.pi * s)], axis=2)  # (F, 1, 2)
    pos = start[None] + move
    frames = {f"d{i + 1}": np.c_[pos[:, i], np.full(len(t), 0.0)].round(4).tolist() for i in range(n)}
    return {"dancers": list(frames), "fps": fps, "t0_s": 0.0, "frames": frames}


def test_blob_tracking_named_by_the_plan() -> None:
    ids, times, pos, fac = plan_from_json(parallel_plan())
    r = Render(marker=0.0)
    det = BlobDetector(calibration_for(r.homography(), r.size), background=empty_stage(r))
    tracker = Tracker(names=ids, plan_at=lambda t: sample_plan(np.array([t]), times, pos, fac)[0][0])
    out, truth = [], []
    for t, img, p in render_plan(times, pos, fac, r=r):
        d = det.detect(img)
        assert len(d.labels) == len(ids)
        out.append(tracker.step(t, d))
        truth.append(p)
    s = score(np.array(truth), ids, out)
    assert s["rms_m"] <= 0.05 and s["swaps"] == 0 and s["wrong_id"] == 0  # measured ≈ 1.3 cm RMS, 4 cm max
    assert s["missed"] <= 3 * len(ids)  # the frames before a track is confirmed


def test_foot_point_and_bad_point(tmp_path) -> None:
    r = Render(marker=0.0)
    cal = calibration_for(r.homography(), r.size)
    ids, times, pos, fac = plan_from_json(parallel_plan(2))
    _, img, p = next(render_plan(times, pos, fac, r=r, duration=0))
    feet = BlobDetector(cal, background=empty_stage(r), point="foot").detect(img)
    order = np.argsort(feet.points[:, 1])  # d1 downstage of d2
    # the bottom of the disc's box is one radius downstage of the centre (the image's y grows downstage)
    np.testing.assert_allclose(feet.points[order], p + [0.0, -r.radius], atol=0.03)
    with pytest.raises(ValueError, match="centroid or foot"):
        BlobDetector(cal, point="head")


@pytest.mark.shared_data
def test_pets_silhouette_foot_points_on_the_ground_plane(shared_data) -> None:
    """Naive markerless baseline on real video (PETS 2009 S2.L1 View_001, 480×360): MOG2 foot points through Tsai.

    Each ground-truth position (m) against the nearest detection of its frame; measured median 0.49 m,
    51 % within 0.5 m, 74 % within 1 m (merged and split silhouettes in a crowd).
    """
    from rehearse.drivers.camera import Camera
    from rehearse.track.calibration import TsaiCamera

    v = shared_data / "video"
    cam = TsaiCamera.from_xml(v / "gt" / "View_001_calibration_tsai.xml")
    det = BlobDetector(cam.ground_mapper((480, 360)), point="foot", min_area_px=150, learning_rate=0.005)
    with Camera(str(v / "vtest_pets2009_s2l1_view001_480x360.mp4")) as c:
        found = {f.index: det.detect(f.image).points for f in c.frames()}
    assert len(found) == 795
    gt = np.loadtxt(v / "gt" / "trajnet_PETS09-S2L1_groundplane.txt")
    d = np.array([np.linalg.norm(found[int(f)] - (x, y), axis=1).min() if len(found.get(int(f), ())) else np.inf
                  for f, _, x, y in gt])
    assert np.median(d) < 0.7 and np.mean(d < 1.0) > 0.65
