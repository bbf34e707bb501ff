"""Floor homography fit, mapping, TOML round trip, bad input; Tsai import checked against PETS ground truth."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest

from rehearse.track.calibration import CalibrationError, FloorCalibration, TsaiCamera, apply_homography, fit_homography

H_TRUE = np.array([[0.012, 0.001, -7.5], [-0.0005, -0.013, 8.6], [0.00002, 0.00004, 1.0]])


def _pairs(n: int, rng: np.random.Generator, noise_px: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    img = rng.uniform([50, 50], [1230, 670], size=(n, 2))
    stg = apply_homography(H_TRUE, img)
    return img + rng.normal(0, noise_px, img.shape) if noise_px else img, stg


def test_fit_recovers_known_homography_and_maps_both_ways() -> None:
    rng = np.random.default_rng(1)
    img, stg = _pairs(6, rng)
    cal = fit_homography(img, stg, (1280, 720))
    probe = rng.uniform(0, 700, size=(3, 5, 2))  # any leading shape
    np.testing.assert_allclose(cal.image_to_stage(probe), apply_homography(H_TRUE, probe), atol=1e-6)
    np.testing.assert_allclose(cal.stage_to_image(cal.image_to_stage(probe)), probe, atol=1e-6)
    rep = cal.report()
    assert rep["points"] == 6 and rep["rms_m"] < 1e-6 and rep["max_px"] < 1e-4


def test_reprojection_error_reflects_noise() -> None:
    rng = np.random.default_rng(2)
    img, stg = _pairs(40, rng, noise_px=2.0)
    rep = fit_homography(img, stg, (1280, 720)).report()
    assert 0.5 < rep["rms_px"] < 4.0  # ≈ the 2 px noise per axis (2.8 px radial), fit absorbs a little


def test_toml_round_trip(tmp_path) -> None:
    img, stg = _pairs(5, np.random.default_rng(3), noise_px=1.0)
    cal = fit_homography(img, stg, (1280, 720))
    path = tmp_path / "calib.toml"
    cal.save(path)
    back = FloorCalibration.load(path)
    np.testing.assert_array_equal(back.H, cal.H)
    np.testing.assert_array_equal(back.image_points, cal.image_points)
    assert back.image_size == (1280, 720)
    assert back.report() == pytest.approx(cal.report())
    assert "[error]" in path.read_text()


@pytest.mark.parametrize("img, stg, msg", [
    ([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 0], [0, 1]], "at least 4"),
    ([[0, 0], [10, 10], [20, 20], [30, 30]], [[0, 0], [1, 0], [0, 1], [1, 1]], "collinear"),
    ([[0, 0], [10, 0], [0, 10], [10, 10]], [[0, 0], [1, 1], [2, 2], [3, 3]], "collinear"),
    ([[0, 0], [10, 0], [0, 10]], [[0, 0], [1, 0], [0, 1], [1, 1]], "3 image points but 4"),
])
def test_bad_points_are_one_line_errors(img, stg, msg) -> None:
    with pytest.raises(CalibrationError, match=msg) as e:
        fit_homography(img, stg, (100, 100))
    assert "\n" not in str(e.value)


def test_singular_matrix_and_bad_toml_rejected(tmp_path) -> None:
    with pytest.raises(CalibrationError, match="condition number"):
        FloorCalibration(np.array([[1.0, 2, 3], [2, 4, 6], [0, 0, 1]]), (10, 10))
    p = tmp_path / "calib.toml"
    p.write_text("[homography]\nimage_to_stage = [[1, 0], [0, 1]]\nimage_size = [10, 10]\n")
    with pytest.raises(CalibrationError, match="calib.toml: image_to_stage must be 3×3"):
        FloorCalibration.load(p)
    p.write_text("not = toml = at all")
    with pytest.raises(CalibrationError, match="not TOML"):
        FloorCalibration.load(p)
    with pytest.raises(CalibrationError, match="cannot read"):
        FloorCalibration.load(tmp_path / "missing.toml")


def _pets(shared_data):
    gt = shared_data / "video" / "gt"
    cam = TsaiCamera.from_xml(gt / "View_001_calibration_tsai.xml")
    feet: dict[int, np.ndarray] = {}
    for fr in ET.parse(gt / "PETS2009-S2L1.xml").getroot().iter("frame"):
        b = [(float(x.get("xc")), float(x.get("yc")) + float(x.get("h")) / 2) for x in fr.iter("box")]
        feet[int(fr.get("number"))] = np.array(b).reshape(-1, 2)
    traj = np.loadtxt(gt / "trajnet_PETS09-S2L1_groundplane.txt")
    return cam, feet, traj


@pytest.mark.shared_data
def test_tsai_maps_pets_box_feet_onto_groundplane_trajectories(shared_data) -> None:
    """Each ground-plane sample (m) against the nearest box foot point of its frame mapped through Tsai."""
    cam, feet, traj = _pets(shared_data)
    d = np.array([np.linalg.norm(cam.image_to_ground(feet[int(f)]) - (x, y), axis=1).min()
                  for f, _, x, y in traj if len(feet.get(int(f), ())) > 0])
    assert len(d) > 2000
    # measured: median 0.14 m, 90th percentile 0.29 m, RMS 0.23 m (box foot points are hand-drawn)
    assert np.median(d) < 0.25 and np.percentile(d, 90) < 0.45
    # the lens model round-trips: world → image → ground
    w = np.c_[traj[:50, 2:] * 1000.0, np.zeros(50)]
    np.testing.assert_allclose(cam.image_to_ground(cam.world_to_image(w)), traj[:50, 2:], atol=1e-6)


def test_tsai_rejects_bad_xml(tmp_path) -> None:
    p = tmp_path / "cam.xml"
    p.write_text("<Camera><Geometry width='1'/></Camera>")
    with pytest.raises(CalibrationError, match="Intrinsic"):
        TsaiCamera.from_xml(p)
    p.write_text("<Camera")
    with pytest.raises(CalibrationError, match="not XML"):
        TsaiCamera.from_xml(p)
