"""The demo's group motion through the CLI: plan JSON contract, stored plan, storyboard, spike sheets."""

import json

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.music.timeline import TempoMap
from rehearse.render.storyboard import direction_text, facing_text, marks_of, side_text
from rehearse.show.document import load_show, new_show, save_show
from rehearse.show.model import segments_from_json
from rehearse.stage.choreography import demo_group_motion
from rehearse.stage.plan import evaluate


@pytest.fixture(scope="module")
def demo_path(tmp_path_factory):
    # The real demo's tempo: measure ends fall between frames, which once hid a speed spike.
    show = new_show(TempoMap.constant(138, measures=33), dancers=8, title="Demo")
    demo_group_motion(show)
    path = tmp_path_factory.mktemp("stage") / "show.json"
    save_show(show, path)
    return path


def test_demo_has_three_formations_every_matching_mode_a_sketch_an_attractor_and_a_cross_over(demo_path):
    show = load_show(demo_path)
    assert len(show.formations) == 3
    kinds = [s.type for s in show.segments]
    modes = {s.matching for s in show.segments if s.type == "boundary"}
    rules = {r.kind for s in show.segments for r in s.rules}
    assert {"min_total", "equal", "bottleneck"} <= modes and "sketch" in kinds
    assert {"attract", "cross_over"} <= rules
    plan = evaluate(show)
    assert not [w for w in plan.warnings if w.kind in ("collision", "off_stage", "wing", "speed")]


def test_plan_command_prints_the_contract_and_stores_the_plan(demo_path, capsys):
    assert main(["plan", str(demo_path), "--json", "--fps", "10", "--write"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"dancers", "measures", "warnings"}
    assert out["dancers"] == [f"d{i}" for i in range(1, 9)]
    assert [m["index"] for m in out["measures"]] == list(range(34))
    for w in out["warnings"]:
        assert set(w) == {"kind", "dancer", "measure", "value", "limit", "message"}
    stored = load_show(demo_path).plan.to_json()
    duration = 33 * 4 * 60 / 138
    assert stored["fps"] == 10 and len(stored["frames"]["d1"]) == int(duration * 10) + 1
    assert stored["measures"] == out["measures"]


def test_plan_command_errors_are_one_line_exit_2(tmp_path, capsys):
    show = new_show(TempoMap.constant(120, measures=8), dancers=4)
    show.segments = segments_from_json([{"id": "x", "type": "fixed", "group": "ghosts", "measures": [3, 4], "formation": "f"}])
    path = tmp_path / "bad.json"
    save_show(show, path)
    assert main(["plan", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "segment 'x'" in err and "measures 3-4" in err and "'ghosts'" in err


def test_storyboard_writes_pdf_and_png_pages(demo_path, out_dir):
    out = out_dir / "board.pdf"
    assert main(["storyboard", str(demo_path), "-o", str(out), "--png", "--dpi", "60"]) == 0
    assert out.read_bytes()[:5] == b"%PDF-"
    pngs = sorted(out_dir.glob("board-*.png"))
    assert len(pngs) == 1 + 9 + 8  # the running order, a page per section, a spike sheet per dancer
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_spike_marks_are_where_the_plan_puts_the_dancer(demo_path):
    show = load_show(demo_path)
    plan = evaluate(show)
    marks = marks_of(show, plan, 0)
    assert not marks[0].onstage and marks[0].wing  # starts in a wing
    for mk in marks[1:]:
        f = plan.measure_frame[mk.measure - 1]
        assert np.allclose(plan.positions[f, 0], [mk.x, mk.y])
    assert "end of the piece" == marks[-1].label


def test_stage_words():
    assert side_text(2.4) == "2.40 SL" and side_text(-1.1) == "1.10 SR" and side_text(0.0) == "CL"
    assert facing_text(0) == "front" and facing_text(90) == "SL" and facing_text(-90) == "SR"
    assert direction_text(0, 2) == "US" and direction_text(-1, -1) == "to DSR"


def test_preview_writes_a_readable_mp4_with_one_frame_per_sample(demo_path, out_dir):
    import cv2

    out = out_dir / "plan.mp4"
    assert main(["preview", str(demo_path), "-o", str(out), "--fps", "5", "--scale", "30"]) == 0
    cap = cv2.VideoCapture(str(out))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == int(33 * 4 * 60 / 138 * 5) + 1
    ok, frame = cap.read()
    assert ok and frame.shape[2] == 3 and frame.std() > 5  # a drawn stage, not a blank frame


def test_write_group_motion_outputs_fills_a_demo_folder(demo_path, tmp_path):
    from rehearse.render.group_motion import write_group_motion_outputs

    show = load_show(demo_path)
    show.plan = None
    files = write_group_motion_outputs(show, tmp_path / "demo-out", fps=5, dpi=40)
    names = {f.name for f in files}
    assert {"storyboard.pdf", "plan.mp4", "storyboard-01.png", "storyboard-18.png"} <= names
    assert all(f.stat().st_size > 0 for f in files)
    assert show.plan.fps == 5 and list(show.plan.dancers) == show.dancer_ids
