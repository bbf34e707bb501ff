"""Synthetic stage video of a plan, ArUco detection and Kalman/Hungarian tracking against its exact ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from rehearse.stage.plan import plan_from_json
from rehearse.track.calibration import apply_homography
from rehearse.track.detection import Detections, MarkerDetector, diagonal_centres
from rehearse.track.synthetic import Render, calibration_for, render_plan, sample_plan, write_video
from rehearse.track.tracking import Tracker, TrackPoint, score

from .plans import crossing_plan


@pytest.fixture(scope="module")
def plan():
    return plan_from_json(crossing_plan())


def test_sample_plan_interpolates_and_wraps_facing() -> None:
    pt = np.array([0.0, 1.0])
    pos = np.array([[[0.0, 0.0]], [[2.0, 4.0]]])
    fac = np.array([[350.0], [10.0]])
    p, f = sample_plan(np.array([0.5, -1.0, 3.0]), pt, pos, fac)
    np.testing.assert_allclose(p[:, 0], [[1.0, 2.0], [0.0, 0.0], [2.0, 4.0]])
    np.testing.assert_allclose(f[:, 0], [0.0, 350.0, 10.0], atol=1e-9)


def test_diagonal_centre_of_a_perspective_quad() -> None:
    H = np.array([[1.2, 0.1, 30], [0.05, 0.9, 40], [0.001, 0.0005, 1]])
    sq = np.array([[[-1, -1], [1, -1], [1, 1], [-1, 1]]], float) * 10 + 50
    c = diagonal_centres(apply_homography(H, sq))
    np.testing.assert_allclose(c, apply_homography(H, np.array([[50.0, 50.0]])), atol=1e-9)
    assert np.linalg.norm(c - apply_homography(H, sq).mean(axis=1)) > 0.01  # not just the corner mean


def test_rendered_frame_markers_are_found_where_the_truth_is(plan, out_dir) -> None:
    ids, times, pos, fac = plan
    r = Render()
    t, img, truth = next(render_plan(times, pos, fac, duration=0.0, start=0.1, r=r))
    cv2.imwrite(str(out_dir / "frame.png"), img)
    assert img.shape == (720, 1280, 3)
    det = MarkerDetector(calibration_for(r.homography(), r.size), max_id=len(ids) - 1).detect(img)
    assert sorted(det.labels) == list(range(len(ids)))
    order = np.argsort(det.labels)
    px_err = np.linalg.norm(det.pixels[order] - apply_homography(r.homography(), truth), axis=1)
    assert px_err.max() < 0.5, px_err  # sub-pixel
    assert np.linalg.norm(det.points[order] - truth, axis=1).max() < 0.01


def _track(frames, ids, r):
    det = MarkerDetector(calibration_for(r.homography(), r.size), max_id=len(ids) - 1)
    tracker = Tracker(names=ids)
    out, truth = [], []
    for t, img, p in frames:
        out.append(tracker.step(t, det.detect(img)))
        truth.append(p)
    return np.array(truth), out


def test_marker_tracking_of_crossings_meets_targets(plan) -> None:
    """4 s at 30 fps, 720p, 8 dancers crossing: ≤ 5 cm RMS and no identity swaps (measured ≈ 0.3 cm)."""
    ids, times, pos, fac = plan
    r = Render()
    truth, out = _track(render_plan(times, pos, fac, r=r), ids, r)
    s = score(truth, ids, out)
    assert s["rms_m"] <= 0.05 and s["swaps"] == 0 and s["wrong_id"] == 0
    assert s["missed"] <= 0.02 * truth.shape[0] * truth.shape[1]


def test_marker_tracking_through_a_compressed_video_file(plan, tmp_path) -> None:
    ids, times, pos, fac = plan
    r = Render()
    path = tmp_path / "stage.mp4"
    truth = write_video(path, render_plan(times, pos, fac, duration=2.0, start=0.8, r=r), r.fps, r.size)
    cap = cv2.VideoCapture(str(path))

    def frames():
        k = 0
        while True:
            ok, img = cap.read()
            if not ok:
                return
            yield k / r.fps, img, truth[k]
            k += 1

    got, out = _track(frames(), ids, r)
    cap.release()
    assert len(got) == len(truth)
    s = score(got, ids, out)
    assert s["rms_m"] <= 0.05 and s["swaps"] == 0 and s["wrong_id"] == 0


def _unlabelled(points: np.ndarray) -> Detections:
    return Detections(np.full(len(points), -1), points, points * 0, np.ones(len(points)))


def test_unlabelled_crossing_coasting_birth_and_death() -> None:
    """Two markerless targets cross; one is unseen for 0.2 s at the crossing; a third appears and leaves."""
    rng = np.random.default_rng(4)
    tracker = Tracker(sigma=0.02)
    t = np.arange(90) / 30
    a = np.stack([-2 + 1.5 * t, 3 + 0 * t], -1)
    b = np.stack([2 - 1.5 * t, 3.2 + 0 * t], -1)
    truth, out = [], []
    for k, tk in enumerate(t):
        pts = [a[k], b[k]]
        if 40 <= k < 46:
            pts = [b[k]]  # a occluded near the crossing
        if 20 <= k < 50:
            pts.append(np.array([5.0, 6.0]))
        z = np.array(pts) + rng.normal(0, 0.01, (len(pts), 2))
        res = tracker.step(float(tk), _unlabelled(z))
        out.append([p for p in res if abs(p.x - 5) > 0.5])
        truth.append(np.array([a[k], b[k]]))
        if k == 55:
            assert any(abs(p.x - 5) < 0.1 and p.confidence < 0.9 for p in res)  # coasting, 0.2 s unseen
        if k == 70:
            assert not any(abs(p.x - 5) < 0.1 for p in res)  # ended 0.5 s after its last sighting
    s = score(np.array(truth), [o.id for o in out[10]], out)
    assert s["swaps"] == 0 and s["rms_m"] < 0.05
    assert not any(abs(p.x - 5) < 0.1 for p in tracker.step(10.0, _unlabelled(np.zeros((0, 2)))))
    assert tracker.tracks == []  # all ended after 0.5 s unseen


def test_marker_labels_never_cross_and_reacquire_far_away() -> None:
    tracker = Tracker(names=["d1", "d2"])
    for k in range(5):
        tracker.step(k / 30, Detections(np.array([0, 1]), np.array([[0.0, 0.0], [0.1, 0.0]]), np.zeros((2, 2)),
                                        np.ones(2)))
    # labels swapped positions: a pure-distance tracker would keep ids by place; markers win
    res = tracker.step(5 / 30, Detections(np.array([0, 1]), np.array([[0.1, 0.0], [0.0, 0.0]]), np.zeros((2, 2)),
                                          np.ones(2)))
    got = {p.id: p.x for p in res}
    assert got["d2"] < got["d1"]
    res = tracker.step(6 / 30, Detections(np.array([0]), np.array([[4.0, 4.0]]), np.zeros((1, 2)), np.ones(1)))
    d1 = [p for p in res if p.id == "d1"]
    assert len(d1) == 1 and d1[0].x == pytest.approx(4.0) and len(tracker.tracks) == 2


def test_score_counts_swaps_and_wrong_ids() -> None:
    truth = np.array([[[0.0, 0.0], [3.0, 0.0]]] * 4)
    ok = [TrackPoint(0, "d1", 0.0, 0.0, 1), TrackPoint(0, "d2", 3.0, 0.0, 1)]
    bad = [TrackPoint(0, "d2", 0.0, 0.0, 1), TrackPoint(0, "d1", 3.0, 0.0, 1)]
    s = score(truth, ["d1", "d2"], [ok, ok, bad, bad])
    assert s["swaps"] == 2 and s["wrong_id"] == 4 and s["rms_m"] == 0 and s["missed"] == 0
    assert score(truth, ["d1", "d2"], [ok, [], ok, ok[:1]])["missed"] == 3


def test_marker_tracking_survives_lighting_changes_and_noise(plan, out_dir) -> None:
    """The lights dim to 35 % and back every 2 s, with sensor noise (σ 6 grey levels)."""
    ids, times, pos, fac = plan
    r = Render(light=0.65, noise=6.0)
    frames = list(render_plan(times, pos, fac, duration=2.0, start=1.0, r=r))
    darkest = min(frames, key=lambda f: f[1].mean())
    brightest = max(frames, key=lambda f: f[1].mean())
    assert darkest[1].mean() < 0.5 * brightest[1].mean()  # the render really dims
    cv2.imwrite(str(out_dir / "dim.png"), darkest[1])
    truth, out = _track(frames, ids, r)
    s = score(truth, ids, out)
    assert s["rms_m"] <= 0.05 and s["swaps"] == 0 and s["wrong_id"] == 0
    assert s["missed"] <= 0.02 * truth.shape[0] * truth.shape[1]
