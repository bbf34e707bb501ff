"""`rehearse track calibrate`: floor markers, image points, a ChArUco lens fit and the PETS Tsai import."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.cli import main
from rehearse.track.calibration import CalibrationError, FloorCalibration, Lens, TsaiCamera, apply_homography
from rehearse.track.survey import Board, calibrate_lens, parse_markers

# stage metres -> pixels of a camera in the audience looking up at the stage: strong perspective
STAGE_TO_PX = np.array([[80.0, 12.0, 640.0], [0.0, -38.0, 640.0], [0.0, 0.045, 1.0]])
FLOOR = {40: (-5.0, 1.0), 41: (5.0, 1.0), 42: (4.0, 7.0), 43: (-4.0, 7.0), 44: (0.0, 4.0), 45: (-2.5, 2.5)}


def _paste(frame: np.ndarray, patch: np.ndarray, corners_px: np.ndarray) -> None:
    """Warp the square grey ``patch`` onto ``frame`` with its corners (TL, TR, BR, BL) at ``corners_px``."""
    import cv2

    s = patch.shape[0]
    M = cv2.getPerspectiveTransform(np.float32([[0, 0], [s, 0], [s, s], [0, s]]), np.float32(corners_px))
    size = (frame.shape[1], frame.shape[0])
    warped = cv2.warpPerspective(cv2.cvtColor(patch, cv2.COLOR_GRAY2BGR), M, size, flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.full((s, s), 255, np.uint8), M, size) > 127
    frame[mask] = warped[mask]


def floor_view(markers: dict[int, tuple[float, float]], side_m: float = 0.6) -> np.ndarray:
    """The stage seen through STAGE_TO_PX with ArUco markers (white border) lying at ``markers`` (m)."""
    import cv2

    img = np.full((720, 1280, 3), 70, np.uint8)
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    for i, (x, y) in markers.items():
        m = cv2.copyMakeBorder(cv2.aruco.generateImageMarker(d, i, 120), 30, 30, 30, 30, cv2.BORDER_CONSTANT,
                               value=255)
        h = side_m * 180 / 120 / 2  # the white border is part of the pasted square
        sq = np.array([[x - h, y + h], [x + h, y + h], [x + h, y - h], [x - h, y - h]])  # image-top = upstage
        _paste(img, m, apply_homography(STAGE_TO_PX, sq))
    return img


def _calibrate(args, capsys) -> tuple[int, str, str]:
    code = main(["track", "calibrate", *map(str, args)])
    out = capsys.readouterr()
    return code, out.out, "\n".join(x for x in out.err.splitlines() if x.startswith("rehearse track calibrate:"))


def test_markers_give_the_floor_homography(tmp_path, capsys) -> None:
    import cv2

    cv2.imwrite(str(tmp_path / "view.png"), floor_view(FLOOR))
    rows = "\n".join(f"{i} = [{x}, {y}]" for i, (x, y) in FLOOR.items())
    (tmp_path / "floor.toml").write_text(f'dictionary = "DICT_4X4_50"\n[markers]\n{rows}\n99 = [0.0, 0.0]\n')
    code, out, err = _calibrate([tmp_path / "view.png", "--markers", tmp_path / "floor.toml",
                                 "-o", tmp_path / "calib.toml"], capsys)
    assert code == 0, err
    assert "6 points" in out and "reprojection RMS" in out
    cal = FloorCalibration.load(tmp_path / "calib.toml")
    probe = np.array([[-5.5, 0.5], [0.0, 0.0], [5.5, 7.5], [1.0, 3.0]])
    np.testing.assert_allclose(cal.image_to_stage(apply_homography(STAGE_TO_PX, probe)), probe, atol=0.02)
    assert cal.report()["rms_m"] < 0.01


def test_too_few_markers_and_bad_points_are_one_line(tmp_path, capsys) -> None:
    import cv2

    cv2.imwrite(str(tmp_path / "view.png"), floor_view({40: FLOOR[40], 41: FLOOR[41], 42: FLOOR[42]}))
    rows = "\n".join(f"{i} = [{x}, {y}]" for i, (x, y) in FLOOR.items())
    (tmp_path / "floor.toml").write_text(f"[markers]\n{rows}\n")
    code, _, err = _calibrate([tmp_path / "view.png", "--markers", tmp_path / "floor.toml", "-o",
                               tmp_path / "c.toml"], capsys)
    assert code == 2 and "3 known points found, need at least 4" in err and "marker 43" in err
    assert len(err.splitlines()) == 1
    pts = ["--points", "0,0,0,0", "--points", "10,10,1,1", "--points", "20,20,2,2", "--points", "30,30,3,3"]
    code, _, err = _calibrate([tmp_path / "view.png", *pts, "-o", tmp_path / "c.toml"], capsys)
    assert code == 2 and "degenerate homography" in err and len(err.splitlines()) == 1
    code, _, err = _calibrate([tmp_path / "view.png", "--points", "1,2,3", "-o", tmp_path / "c.toml"], capsys)
    assert code == 2 and "U,V,X,Y" in err
    code, _, err = _calibrate([tmp_path / "nothing.png", "--points", "1,2,3,4", "-o", tmp_path / "c.toml"], capsys)
    assert code == 2 and "cannot read" in err
    code, _, err = _calibrate(["-o", tmp_path / "c.toml"], capsys)
    assert code == 2 and "IMAGE|VIDEO" in err
    assert not (tmp_path / "c.toml").exists()


def test_four_image_points_on_the_command_line(tmp_path, capsys) -> None:
    import cv2

    cv2.imwrite(str(tmp_path / "view.png"), floor_view({}))
    stage = np.array([[-6, 0], [6, 0], [6, 8], [-6, 8]], float)
    px = apply_homography(STAGE_TO_PX, stage)
    pts = [a for (u, v), (x, y) in zip(px, stage, strict=True) for a in ("--points", f"{u},{v},{x},{y}")]
    code, out, err = _calibrate([tmp_path / "view.png", *pts, "-o", tmp_path / "c.toml"], capsys)
    assert code == 0, err
    assert "4 points" in out
    cal = FloorCalibration.load(tmp_path / "c.toml")
    np.testing.assert_allclose(cal.H / cal.H[2, 2], (H := np.linalg.inv(STAGE_TO_PX)) / H[2, 2], rtol=1e-6, atol=1e-9)
    # the view from stdin, calib.toml to stdout: the same calibration, the summary on stderr
    import io
    import sys

    sys_stdin = sys.stdin
    sys.stdin = io.TextIOWrapper(io.BytesIO((tmp_path / "view.png").read_bytes()))
    try:
        assert main(["track", "calibrate", "-", *pts, "-o", "-"]) == 0
    finally:
        sys.stdin = sys_stdin
    piped = capsys.readouterr()
    assert piped.out == (tmp_path / "c.toml").read_text() and "<stdout>: 4 points" in piped.err


K_TRUE = np.array([[900.0, 0, 652.0], [0, 900.0, 352.0], [0, 0, 1.0]])
DIST_TRUE = np.array([-0.28, 0.09, 0.0, 0.0, 0.0])
BOARD = Board((9, 6), 0.06, 0.045, "DICT_5X5_100")


def board_views(n: int, rng: np.random.Generator) -> list[np.ndarray]:
    """``n`` views (1280×720) of BOARD at random poses through the lens (K_TRUE, DIST_TRUE)."""
    import cv2

    w, h = 1280, 720
    px_per_m = 2000
    bw, bh = BOARD.squares[0] * BOARD.square_m, BOARD.squares[1] * BOARD.square_m
    art = BOARD.cv().generateImage((int(bw * px_per_m), int(bh * px_per_m)))
    # the ideal (undistorted) pixel of every observed pixel, to sample the pinhole rendering
    grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)), -1)
    ideal = cv2.undistortPoints(grid.reshape(-1, 1, 2), K_TRUE, DIST_TRUE, P=K_TRUE).reshape(h, w, 2)
    views = []
    while len(views) < n:  # held at random angles, its centre on a 3×3 grid over the frame, as one is told to
        rvec = rng.uniform([-0.5, -0.5, -0.3], [0.5, 0.5, 0.3])
        k = len(views) % 9
        ray = np.linalg.inv(K_TRUE) @ np.array([160 + 480 * (k % 3), 100 + 260 * (k // 3), 1.0])
        R, _ = cv2.Rodrigues(rvec)
        t = ray * rng.uniform(0.6, 0.9) - R @ np.array([bw / 2, bh / 2, 0])
        G = K_TRUE @ np.c_[R[:, 0], R[:, 1], t] @ np.diag([1 / px_per_m, 1 / px_per_m, 1.0])  # art px -> ideal px
        pinhole = cv2.warpPerspective(art, G, (w, h), flags=cv2.INTER_LINEAR, borderValue=128)
        views.append(cv2.remap(pinhole, ideal[..., 0], ideal[..., 1], cv2.INTER_LINEAR, borderValue=128))
    return views


def test_charuco_lens_fit_recovers_the_lens() -> None:
    lens, rms, used = calibrate_lens(board_views(15, np.random.default_rng(4)), BOARD)
    assert used >= 14 and rms < 0.5
    np.testing.assert_allclose(lens.K[[0, 1, 0, 1], [0, 1, 2, 2]], K_TRUE[[0, 1, 0, 1], [0, 1, 2, 2]], rtol=0.02)
    true = Lens("opencv", K_TRUE, DIST_TRUE)
    edge = np.array([[40.0, 40.0], [1240.0, 680.0], [640.0, 700.0], [20.0, 360.0]])
    np.testing.assert_allclose(lens.undistort(edge), true.undistort(edge), atol=2.0)  # px, at the frame's edge
    np.testing.assert_allclose(lens.distort(lens.undistort(edge)), edge, atol=1e-3)
    with pytest.raises(CalibrationError, match="found in 0 of 2 views"):
        calibrate_lens([np.zeros((720, 1280), np.uint8)] * 2, BOARD)


def test_lens_is_kept_in_calib_toml(tmp_path) -> None:
    from rehearse.track.calibration import fit_homography

    lens = Lens("opencv", K_TRUE, DIST_TRUE)
    stage = np.array([[-6, 0], [6, 0], [6, 8], [-6, 8], [0, 4]], float)
    seen = lens.distort(apply_homography(STAGE_TO_PX, stage))
    cal = fit_homography(seen, stage, (1280, 720), lens=lens)
    assert cal.report()["rms_m"] < 1e-6  # distorted points fit exactly once undistorted
    cal.save(tmp_path / "c.toml")
    back = FloorCalibration.load(tmp_path / "c.toml")
    np.testing.assert_allclose(back.image_to_stage(seen), stage, atol=1e-6)
    np.testing.assert_allclose(back.stage_to_image(stage), seen, atol=1e-4)
    (tmp_path / "bad.toml").write_text((tmp_path / "c.toml").read_text().replace('"opencv"', '"fisheye"'))
    with pytest.raises(CalibrationError, match="bad.toml: lens model"):
        FloorCalibration.load(tmp_path / "bad.toml")


@pytest.mark.shared_data
def test_tsai_import_of_pets_view_001(shared_data, tmp_path, capsys) -> None:
    """calib.toml from the PETS Tsai file for the 480×360 video maps pixels exactly as the Tsai model does."""
    video = shared_data / "video" / "vtest_pets2009_s2l1_view001_480x360.mp4"
    xml = shared_data / "video" / "gt" / "View_001_calibration_tsai.xml"
    code, out, err = _calibrate([video, "--tsai", xml, "--frames", "1", "-o", tmp_path / "pets.toml"], capsys)
    assert code == 0, err
    assert "Tsai camera" in out
    cal = FloorCalibration.load(tmp_path / "pets.toml")
    assert cal.image_size == (480, 360) and cal.lens is not None and cal.lens.model == "tsai"
    px = np.random.default_rng(0).uniform([0, 100], [480, 360], size=(50, 2))
    np.testing.assert_allclose(cal.image_to_stage(px), TsaiCamera.from_xml(xml).ground_mapper((480, 360))
                               .image_to_stage(px), atol=1e-6)
    assert cal.report()["max_px"] < 1e-3 and cal.report()["points"] >= 20


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=300))
def test_markers_file_fuzz_is_parsed_or_one_line_error(text) -> None:
    try:
        m = parse_markers(text, "floor.toml")
    except CalibrationError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("floor.toml:")
        return
    assert all(np.isfinite(v).all() for v in m.positions.values())


@settings(max_examples=100, deadline=None)
@given(st.dictionaries(st.integers(0, 1000), st.tuples(st.floats(-50, 50), st.floats(-50, 50)), max_size=5),
       st.booleans())
def test_markers_file_fuzz_valid_documents(pos, board) -> None:
    rows = "\n".join(f"{i} = [{x!r}, {y!r}]" for i, (x, y) in pos.items())
    extra = '\n[board]\nsquares = [7, 5]\nsquare_m = 0.1\nmarker_m = 0.07\norigin = [1.0, 2.0]\n' if board else ""
    m = parse_markers(f"[markers]\n{rows}\n{extra}")
    assert m.positions == {i: (float(x), float(y)) for i, (x, y) in pos.items()}
    if board:
        corner0 = m.board.stage_points([0])[0]
        np.testing.assert_allclose(corner0, [1.1, 2.1])  # the first inner corner is one square in


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200).map(lambda t: "[homography]\nimage_to_stage = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n"
                                 "image_size = [10, 10]\n" + t) | st.text(max_size=300))
def test_calib_toml_fuzz_is_read_or_one_line_error(text) -> None:
    try:
        cal = FloorCalibration.from_toml(text, "calib.toml")
    except CalibrationError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("calib.toml")
        return
    assert np.all(np.isfinite(cal.image_to_stage(np.array([[1.0, 2.0]])))) or cal.lens is not None


def test_calib_toml_lens_section_errors() -> None:
    base = "[homography]\nimage_to_stage = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\nimage_size = [10, 10]\n"
    for lens, msg in (('[lens]\nmodel = "opencv"\n', "needs model, camera_matrix"),
                      ('[lens]\nmodel = "tsai"\ncamera_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n'
                       'distortion = [1, 2]\n', "tsai distortion needs 1"),
                      ('[lens]\nmodel = "opencv"\ncamera_matrix = [[1, 0], [0, 1]]\ndistortion = [0, 0, 0, 0]\n',
                       "camera_matrix must be 3×3")):
        with pytest.raises(CalibrationError, match=msg) as e:
            FloorCalibration.from_toml(base + lens, "calib.toml")
        assert str(e.value).startswith("calib.toml: ")


_TSAI = ('<Camera><Geometry width="768" height="576" ncx="{ncx}" nfx="{nfx}" dx="{dx}" dy="0.00465"/>'
         '<Intrinsic focal="{focal}" kappa1="0.005" cx="324" cy="282" sx="{sx}"/>'
         '<Extrinsic tx="828" ty="-3175" tz="35469" rx="2.04" ry="-0.89" rz="-0.43"/></Camera>')
_num = st.sampled_from(["0", "-1", "nan", "inf", "1e400", "x", "", "795", "752", "0.00485", "5.55", "1.09"])


@settings(max_examples=200, deadline=None)
@given(_num, _num, _num, _num, _num)
def test_tsai_xml_fuzz_is_read_or_one_line_error(tmp_path_factory, ncx, nfx, dx, focal, sx) -> None:
    p = tmp_path_factory.mktemp("tsai") / "cam.xml"
    p.write_text(_TSAI.format(ncx=ncx, nfx=nfx, dx=dx, focal=focal, sx=sx))
    try:
        cam = TsaiCamera.from_xml(p)
    except CalibrationError as exc:
        assert "\n" not in str(exc) and str(p) in str(exc)
        return
    assert cam.focal > 0 and cam.sx > 0 and cam.dpx > 0
