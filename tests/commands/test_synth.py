"""`rehearse synth`: BVH per dancer and synth-report.json from the demo show; Blender imports every BVH."""

from __future__ import annotations

import json
import subprocess
from dataclasses import replace

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.library import StepLibrary
from rehearse.motion.bvh import read_bvh
from rehearse.show.document import load_show, save_show
from rehearse.show.model import steps_from_json
from rehearse.show.plan import StoredPlan
from tests.conftest import require_program
from tests.synth.demo_show import build_demo

# Blender 3.4's BVH importer opens files with mode 'rU', which Python 3.11 refuses: map it to 'r' first.
BLENDER_IMPORT = r"""
import builtins, json, sys
_open = builtins.open
builtins.open = lambda file, mode="r", *a, **k: _open(file, mode.replace("U", ""), *a, **k)
import bpy
out = {}
for path in sys.argv[sys.argv.index("--") + 1:]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_anim.bvh(filepath=path, update_scene_fps=True, update_scene_duration=True)
    ob = bpy.context.selected_objects[0]
    fr = ob.animation_data.action.frame_range
    out[path] = {"bones": [b.name for b in ob.data.bones], "frames": [fr[0], fr[1]],
                 "fps": bpy.context.scene.render.fps / bpy.context.scene.render.fps_base}
print("RESULT " + json.dumps(out))
"""


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth-cli")
    show, lib = build_demo(root)
    return root, show, lib


@pytest.fixture(scope="module")
def synthesized(demo):
    root, show, lib = demo
    out = root / "out"
    code = main(["synth", str(show), "--library", str(lib), "--out", str(out), "--dancers", "d1,d5", "--seed", "3"])
    return code, out


def test_synth_writes_a_bvh_per_dancer_and_the_report(demo, synthesized):
    code, out = synthesized
    root, show_path, lib_dir = demo
    assert code == 3  # the demo plan asks a salsa basic to cross the stage in places: named, BVH written
    assert sorted(p.name for p in out.iterdir()) == ["d1.bvh", "d5.bvh", "synth-report.json"]
    show = load_show(show_path)
    tm = show.music.tempo_map
    report = json.loads((out / "synth-report.json").read_text())
    with StepLibrary.open(lib_dir) as lib:
        for d in ("d1", "d5"):
            m = read_bvh(out / f"{d}.bvh")
            assert m.fps == pytest.approx(lib.fps, rel=1e-9)
            assert not lib.skeleton.topology_differences(m.skeleton)
            span = (tm.measure_start_s(tm.measure_count + 1) - tm.measure_start_s(1)) * lib.fps
            assert m.frame_count == int(np.floor(span)) + 1
            rows = report["dancers"][d]["measures"]
            assert len(rows) == tm.measure_count
            assert {"clip", "transition_cost", "path_residual_m", "foot_skate_cm_s", "beat_alignment_frames",
                    "join_discontinuity_m"} <= set(rows[1])
    assert report["seed"] == 3 and set(report["dancers"]) == {"d1", "d5"} and report["feedback"] == []


def test_every_exported_bvh_imports_into_blender(demo, synthesized):
    blender = require_program("blender")
    _, out = synthesized
    files = sorted(str(p) for p in out.glob("*.bvh"))
    run = subprocess.run([blender, "-b", "--factory-startup", "--python-expr", BLENDER_IMPORT, "--", *files],
                         capture_output=True, text=True, timeout=300)
    line = next((x for x in run.stdout.splitlines() if x.startswith("RESULT ")), None)
    assert line is not None, run.stdout[-2000:] + run.stderr[-2000:]
    got = json.loads(line[len("RESULT "):])
    assert sorted(got) == files
    for path, info in got.items():
        m = read_bvh(path)
        assert set(m.skeleton.names) <= set(info["bones"])
        assert info["frames"] == [1.0, float(m.frame_count)]
        assert info["fps"] == pytest.approx(m.fps, rel=1e-4)


def test_feedback_goes_into_the_report_and_the_to_record_list(demo, tmp_path):
    root, show_path, lib_dir = demo
    show = load_show(show_path)
    show.steps = steps_from_json([{"group": "all", "step": "salsa basic", "start_measure": 1, "measures": 4,
                   "constraints": {"style": "follow", "foot": "L"}}])
    bad = tmp_path / "show.json"
    save_show(show, bad)
    out, md = tmp_path / "out", tmp_path / "record-list.md"
    assert main(["synth", str(bad), "--library", str(lib_dir), "--out", str(out), "--dancers", "d2",
                 "--feedback", str(md)]) == 1
    assert not (out / "d2.bvh").exists()
    report = json.loads((out / "synth-report.json").read_text())
    assert report["feedback"][0]["dancer"] == "d2" and "left foot" in report["feedback"][0]["summary"]
    assert md.read_text().startswith("<!-- d2, measures 1-4 -->\n# To record for d2 (measures 1-4)")


@pytest.mark.parametrize(("edit", "message"), [
    ({"step": "salsa basik"}, "no step 'salsa basik' in the library; nearest: 'salsa basic'"),
    ({"start_measure": 32, "measures": 8}, "runs out of the song at measure 34: the song has 33 measures"),
])
def test_bad_input_is_one_line_and_exit_2(demo, tmp_path, capsys, edit, message):
    root, show_path, lib_dir = demo
    show = load_show(show_path)
    show.steps[0] = replace(show.steps[0], **edit)
    bad = tmp_path / "show.json"
    save_show(show, bad)
    assert main(["synth", str(bad), "--library", str(lib_dir), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert message in err[-1] and "Traceback" not in "".join(err)


def test_an_empty_library_says_how_to_fill_it(demo, tmp_path, capsys):
    _, show_path, _ = demo
    StepLibrary.create(tmp_path / "empty").close()
    assert main(["synth", str(show_path), "--library", str(tmp_path / "empty"), "--out", str(tmp_path / "o")]) == 2
    assert "rehearse library import" in capsys.readouterr().err


def test_preview_renders_every_dancer_on_the_measures(demo, tmp_path):
    import cv2

    _, show_path, lib_dir = demo
    out = tmp_path / "out"
    assert main(["synth", str(show_path), "--library", str(lib_dir), "--out", str(out), "--dancers", "d4",
                 "--preview"]) == 3
    tm = load_show(show_path).music.tempo_map
    cap = cv2.VideoCapture(str(out / "preview.mp4"))
    frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    song_s = tm.measure_start_s(tm.measure_count + 1) - tm.measure_start_s(1)
    assert abs(frames - song_s * 30.0) <= 2
    assert len(list(out.glob("preview-m*.png"))) == tm.measure_count


def test_bvh_written_in_the_workers_is_byte_for_byte_the_in_memory_one(demo, synthesized, tmp_path):
    """--jobs 2 writes each BVH in the worker that synthesized the dancer and sends back only the report:
    same files as synthesizing in this process and writing the motions afterwards."""
    from rehearse.commands.synth import _with_plan, write_outputs
    from rehearse.synth.synthesis import synthesize

    root, show, lib_dir = demo
    _, serial = synthesized
    out = tmp_path / "jobs2"
    assert main(["synth", str(show), "--library", str(lib_dir), "--out", str(out), "--dancers", "d1,d5",
                 "--seed", "3", "--jobs", "2"]) == 3
    with StepLibrary.open(lib_dir) as lib:
        result = synthesize(_with_plan(load_show(show)), lib, dancers=["d1", "d5"], seed=3)
    assert set(result.motions) == {"d1", "d5"} and not result.sunk  # no sink: the motions come back
    memory = tmp_path / "memory"
    write_outputs(result, memory)
    for d in ("d1", "d5"):
        assert (out / f"{d}.bvh").read_bytes() == (memory / f"{d}.bvh").read_bytes() == (serial / f"{d}.bvh").read_bytes()
    assert json.loads((out / "synth-report.json").read_text()) == json.loads((memory / "synth-report.json").read_text())


def test_exit_status_and_console_name_every_measure_not_danced_as_planned(demo, synthesized, tmp_path, capsys):
    """Exit 3 with a warning line per stretch of measures (dancer, measures, what to record), the same
    warnings in the report and the record list; --strict makes them a failure; --json prints them."""
    code, out = synthesized
    report = json.loads((out / "synth-report.json").read_text())
    warnings = report["warnings"]
    assert code == 3 and warnings
    for w in warnings:
        rows = {r["measure"]: r for r in report["dancers"][w["dancer"]]["measures"]}
        assert all(not rows[m]["followed"] for m in range(w["measures"][0], w["measures"][1] + 1))
    root, show, lib = demo
    capsys.readouterr()
    record = tmp_path / "record.md"
    assert main(["synth", str(show), "--library", str(lib), "--out", str(tmp_path / "o"), "--dancers", "d1",
                 "--feedback", str(record), "--strict", "--json"]) == 1
    cap = capsys.readouterr()
    got = json.loads(cap.out)
    assert got["warnings"] and got["dancers"]["d1"]["followed_measures"] < 33
    first = got["warnings"][0]
    span = f"measure {first['measures'][0]}" if first["measures"][0] == first["measures"][1] else \
        f"measures {first['measures'][0]}-{first['measures'][1]}"
    assert f"warning: d1 {span}:" in cap.err and "to record: record 'salsa basic' travelling about" in cap.err
    assert "record 'salsa basic' travelling about" in record.read_text()


def test_a_plan_the_steps_can_dance_exits_0(demo, tmp_path, capsys):
    """Marks where the clips' own travel puts the dancer: every measure followed, no warning, exit 0."""
    from rehearse.synth.metrics import song_boundaries, stage_pose
    from rehearse.synth.synthesis import synthesize

    root, show_path, lib_dir = demo
    show = load_show(show_path)
    plan = show.plan.to_json()
    show.plan, show.segments = None, []
    with StepLibrary.open(lib_dir) as lib:
        free = synthesize(show, lib, dancers=["d5"], vary=False).motions["d5"]
        pose = stage_pose(free, song_boundaries(show.music.tempo_map, free.fps), metres_per_unit=lib.metres_per_unit,
                          up=lib.up)
    for k, row in enumerate(plan["measures"]):
        row["positions"]["d5"] = [float(v) for v in pose[k]]
    show = load_show(show_path)
    show.plan = StoredPlan.from_json(plan)
    path = tmp_path / "easy.json"
    save_show(show, path)
    capsys.readouterr()
    assert main(["synth", str(path), "--library", str(lib_dir), "--out", str(tmp_path / "o"), "--dancers", "d5",
                 "--no-variation"]) == 0
    cap = capsys.readouterr()
    assert "warning" not in cap.err and "33/33 measures followed" in cap.out


def test_a_full_disk_leaves_the_last_run_as_it_was(demo, tmp_path, capsys):
    from tests.conftest import fill_disk, small_disk

    _root, show, lib = demo
    with small_disk(tmp_path / "disk", size_kib=32768, fill=False) as disk:
        out = disk / "synth"
        argv = ["synth", str(show), "--library", str(lib), "--out", str(out), "--dancers", "d1,d5"]
        assert main([*argv, "--seed", "3"]) in (0, 3)
        before = {p.name: p.read_bytes() for p in out.iterdir()}
        assert {"d1.bvh", "d5.bvh", "synth-report.json"} <= set(before)
        fill_disk(disk, free_kib=256)  # room for part of one dancer's BVH
        capsys.readouterr()
        assert main([*argv, "--seed", "4"]) == 2
        err = [x for x in capsys.readouterr().err.splitlines() if "error" in x]
        assert len(err) == 1 and "disk full" in err[0] and str(out) in err[0], err
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # the old set, whole; no temporary left


def test_the_to_record_list_points_at_video_of_the_steps_it_asks_for(demo, tmp_path):
    """A video-only clip (a take filmed without the suit) of a step the show needs: the list names it, as the
    reference the dancers learn the step from before recording it in the suit."""
    import shutil

    from rehearse.footage import FootageWriter, read_footage
    from rehearse.library.footage import import_video_take

    root, show_path, lib_dir = demo
    lib = tmp_path / "lib"
    shutil.copytree(lib_dir, lib)
    show = load_show(show_path)
    show.steps = steps_from_json([{"group": "all", "step": "salsa basic", "start_measure": 1, "measures": 4,
                                   "constraints": {"style": "follow", "foot": "L"}}])
    bad = tmp_path / "show.json"
    save_show(show, bad)
    tm = show.music.tempo_map
    writer = FootageWriter(tmp_path / "filmed", 10.0, (32, 24), clock="song")
    for t in np.arange(0.0, float(tm.measure_start_s(3)), 0.1):
        writer.write(np.full((24, 32, 3), 80, np.uint8), float(t))
    writer.close()
    with StepLibrary.open(lib) as library, read_footage(tmp_path / "filmed") as footage:
        import_video_take(library, footage, tm, "filmed", [(1, 1), (2, 2)],
                          [{"step": "salsa basic", "foot": "L"}, {"step": "salsa turn"}])
    md = tmp_path / "record-list.md"
    assert main(["synth", str(bad), "--library", str(lib), "--out", str(tmp_path / "out"), "--dancers", "d2",
                 "--feedback", str(md)]) == 1
    text = md.read_text()
    assert "## Video in the library to learn these from" in text
    assert "- salsa basic: filmed.m001\n" in text and "salsa turn" not in text  # only the steps asked for
