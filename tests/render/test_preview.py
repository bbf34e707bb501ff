"""The 3D stick-figure preview: a real MP4 and PNGs on the measures, with the dancers where they dance."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.library import BUNDLED_DANCE_TAKES
from rehearse.motion.bvh import read_bvh
from rehearse.music.timeline import TempoMap
from rehearse.render.preview import PreviewError, house_camera, render_preview, stage_points
from rehearse.show.document import Stage

cv2 = pytest.importorskip("cv2")

LEAD_COLOUR = "#e6194b"  # BGR (75, 25, 230)
FOLLOW_COLOUR = "#4363d8"


@pytest.fixture(scope="module")
def salsa():
    return {"lead": read_bvh(BUNDLED_DANCE_TAKES[0]), "follow": read_bvh(BUNDLED_DANCE_TAKES[1])}


def colour_mask(img: np.ndarray, hex_colour: str) -> np.ndarray:
    r, g, b = (int(hex_colour[i:i + 2], 16) for i in (1, 3, 5))
    return np.all(np.abs(img.astype(int) - [b, g, r]) <= 12, axis=-1)


def test_renders_the_bundled_clips_on_the_measures(salsa, tmp_path):
    tm = TempoMap.constant(120, (4, 4), 4)  # 2 s measures; the takes are 10 s, the song 8 s
    out = tmp_path / "preview" / "salsa.mp4"
    paths = render_preview(salsa, out, tempo_map=tm, fps=25.0, size=(640, 360),
                           colours={"lead": LEAD_COLOUR, "follow": FOLLOW_COLOUR})
    assert paths[0] == out and out.stat().st_size > 10_000
    cap = cv2.VideoCapture(str(out))
    try:
        assert cap.isOpened()
        assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 200  # 8 s of song at 25 fps
        assert (int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))) == (640, 360)
        assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(25.0)
        ok, first = cap.read()
        assert ok and first.shape == (360, 640, 3)
    finally:
        cap.release()
    pngs = paths[1:]
    assert [p.name for p in pngs] == [f"salsa-m{m:03d}.png" for m in (1, 2, 3, 4)]
    images = [cv2.imread(str(p)) for p in pngs]
    for img in images:
        assert img.shape == (360, 640, 3)
        for colour in (LEAD_COLOUR, FOLLOW_COLOUR):  # both dancers are drawn, not a blank stage
            assert colour_mask(img, colour).sum() > 150
    # the lead dances: its pixels are elsewhere at measure 3 than at measure 1
    a, b = colour_mask(images[0], LEAD_COLOUR), colour_mask(images[2], LEAD_COLOUR)
    assert (a ^ b).sum() > 0.5 * a.sum()
    # the corner shows the measure: the PNG at measure 2 differs there from measure 1's
    assert np.abs(images[0][10:40, 10:160].astype(int) - images[1][10:40, 10:160]).sum() > 0


def test_projected_points_follow_the_dancer(salsa):
    lead = salsa["lead"]
    pts, bones, head = stage_points(lead, (1, 1.0), 1.0)
    assert pts.shape == (lead.frame_count, lead.skeleton.joint_count + len(lead.skeleton.end_sites), 3)
    # y-up BVH: stage x = BVH x, stage y = -BVH z, height = BVH y
    root = lead.values[:, :3]
    assert np.allclose(pts[:, 0, 0], root[:, 0], atol=1e-5) and np.allclose(pts[:, 0, 1], -root[:, 2], atol=1e-5)
    assert lead.skeleton.names[head] == "head" and bones
    cam = house_camera((-6.0, 6.0, 0.0, 8.0), (1280, 720))
    # stage left (+x) is on the right of the picture, up-stage (+y) higher up, and the stage fits
    (ul, vl), _ = cam.project(np.array([-6.0, 0.0, 0.0]))
    (ur, vr), _ = cam.project(np.array([6.0, 0.0, 0.0]))
    (_, vb), _ = cam.project(np.array([0.0, 8.0, 0.0]))
    assert 0 <= ul < ur <= 1280 and vb < vl and 0 <= vb and vl <= 720
    uv, _ = cam.project(pts[::120])
    moved = np.linalg.norm(uv[1:, 0] - uv[:-1, 0], axis=-1)
    assert moved.max() > 1.0  # the root's pixels move as the lead travels


def test_a_show_stage_and_no_tempo_map(salsa, tmp_path):
    out = tmp_path / "clock.mp4"
    few = {"lead": salsa["lead"].slice(0, 240)}  # 2 s
    paths = render_preview(few, out, fps=10.0, size=(320, 180), stage=Stage.default())
    assert [p.name for p in paths[1:]] == ["clock-t0000s.png"]  # no measures: a PNG every 2 s
    cap = cv2.VideoCapture(str(out))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 20
    cap.release()
    assert render_preview(few, tmp_path / "nopng.mp4", fps=10.0, size=(320, 180), png_every_measure=False) == [
        tmp_path / "nopng.mp4"]
    with pytest.raises(PreviewError, match="no dancers"):
        render_preview({}, tmp_path / "x.mp4")


def test_demo_preview_renders_a_shows_dancers(tmp_path):
    import shutil

    from rehearse.render.preview import demo_preview
    from rehearse.show.document import new_show, save_show

    show = new_show(TempoMap.constant(120, (4, 4), 2), 3, "preview test")
    save_show(show, tmp_path / "show.json")
    synth = tmp_path / "synth"
    synth.mkdir()
    for d, take in zip(("d1", "d2"), BUNDLED_DANCE_TAKES, strict=True):  # d3 has no BVH: left out
        shutil.copy(take, synth / f"{d}.bvh")
    line = demo_preview(tmp_path / "show.json", synth, tmp_path / "stage" / "preview.mp4")
    assert line.startswith("preview: 2 dancers, 2 measure PNGs") and "\n" not in line
    assert (tmp_path / "stage" / "preview.mp4").stat().st_size > 0
    assert (tmp_path / "stage" / "preview-m002.png").is_file()
    with pytest.raises(PreviewError, match="no dancer BVH"):
        demo_preview(tmp_path / "show.json", tmp_path, tmp_path / "x.mp4")
