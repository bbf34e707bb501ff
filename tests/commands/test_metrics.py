"""`rehearse metrics`: a dancer's BVH measured against the song and the plan, the same figures as the report."""

from __future__ import annotations

import json

import pytest

from rehearse.cli import main
from rehearse.motion.bvh import read_bvh, write_bvh
from tests.synth.demo_show import build_demo


@pytest.fixture(scope="module")
def synthesized(tmp_path_factory):
    root = tmp_path_factory.mktemp("metrics-cli")
    show, lib = build_demo(root)
    out = root / "out"
    assert main(["synth", str(show), "--library", str(lib), "--out", str(out), "--dancers", "d2"]) == 3  # warnings
    return show, out, json.loads((out / "synth-report.json").read_text())["dancers"]["d2"]


def test_metrics_json_agrees_with_the_synthesis_report(synthesized, capsys):
    show, out, rep = synthesized
    capsys.readouterr()
    assert main(["metrics", str(out / "d2.bvh"), "--plan", str(show), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["dancer"] == "d2" and got["measures"] == len(rep["measures"])
    # the BVH holds 5 decimals: a planted foot's 1e-5 m rounding reads up to 0.17 cm/s between adjacent frames
    # at 120 fps, where the in-memory motion reads 0
    assert got["foot_skate_cm_s"] == pytest.approx(rep["foot_skate_cm_s"], rel=1e-3, abs=0.2)
    assert got["path_error_max_m"] == pytest.approx(rep["path_error_max_m"], rel=1e-3)  # the BVH holds 5 decimals
    assert got["max_root_speed_m_s"] == pytest.approx(rep["max_root_speed_m_s"], rel=1e-3)  # the BVH holds 5 decimals
    assert got["reference"] == "the source clips as danced"
    assert got["reference_change_p95_m"] == rep["source_change_p95_m"]
    assert got["source_change_p95_as_recorded_m"] == rep["source_change_p95_as_recorded_m"]
    assert got["source_speed_factor"] == rep["source_speed_factor"]
    assert got["clip_alignment_max_frames"] <= 1.0 and len(got["clip_alignment_frames"]) == len(rep["measures"])
    assert got["source_foot_skate_cm_s"] == rep["source_foot_skate_cm_s"]


def test_metrics_text_shows_both_source_p95s(synthesized, capsys):
    show, out, rep = synthesized
    capsys.readouterr()
    assert main(["metrics", str(out / "d2.bvh"), "--plan", str(show)]) == 0
    text = capsys.readouterr().out
    assert f"p95 of the source clips as danced: {rep['source_change_p95_m'] * 100:.1f} cm" in text
    assert f"as recorded {rep['source_change_p95_as_recorded_m'] * 100:.1f} cm" in text


def test_metrics_without_report_or_plan_uses_the_motions_own_change(synthesized, tmp_path, capsys):
    show, out, _ = synthesized
    lone = tmp_path / "d2.bvh"
    lone.write_bytes((out / "d2.bvh").read_bytes())
    capsys.readouterr()
    assert main(["metrics", str(lone), "--song", str(tmp_path / "missing.mid")]) == 2  # a song that is not there
    assert main(["metrics", str(lone), "--plan", str(show)]) == 0
    text = capsys.readouterr().out
    assert "foot skate" in text and "p95 of this motion away from the boundaries" in text


def test_a_bvh_shorter_than_the_song_is_named(synthesized, tmp_path, capsys):
    show, out, _ = synthesized
    m = read_bvh(out / "d2.bvh")
    short = tmp_path / "short.bvh"
    write_bvh(m.slice(0, 1000), short)
    assert main(["metrics", str(short), "--plan", str(show), "--dancer", "d2"]) == 2
    err = capsys.readouterr().err
    assert "1000 frames at 120.005 fps hold 4 of the song's 33 measures" in err


def test_an_unknown_dancer_is_named(synthesized, capsys):
    show, out, _ = synthesized
    assert main(["metrics", str(out / "d2.bvh"), "--plan", str(show), "--dancer", "d42"]) == 2
    assert "no dancer 'd42'" in capsys.readouterr().err


def test_metrics_reads_skate_the_standard_way_per_measure_with_the_sources_beside(synthesized, capsys):
    """Every measure has its grounded-foot median and p95 (never None) and they agree with the report; the
    sources' figures as danced stand beside them; the text names the worst measures."""
    show, out, rep = synthesized
    capsys.readouterr()
    assert main(["metrics", str(out / "d2.bvh"), "--plan", str(show), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    rows = got["foot_skate_per_measure"]
    assert len(rows) == len(rep["measures"]) and all(r["p95_cm_s"] is not None for r in rows)
    for mine, theirs in zip(rows, rep["measures"], strict=True):
        assert mine["p95_cm_s"] == pytest.approx(theirs["foot_skate"]["p95_cm_s"], rel=0.05, abs=0.5)
    assert got["source_foot_skate_p95_cm_s"] == rep["source_foot_skate_p95_cm_s"] > got["foot_skate_p95_cm_s"]
    assert got["root_speed_p999_m_s"] < 6.0 and "PhysDiff" in got["foot_skate_definition"]
    assert main(["metrics", str(out / "d2.bvh"), "--plan", str(show)]) == 0
    text = capsys.readouterr().out
    assert "worst measures" in text and "sources as danced" in text and "p99.9" in text


def test_metrics_reads_the_bvh_from_stdin(synthesized):
    """`rehearse metrics - --plan SHOW --dancer d2 < d2.bvh`: the same figures as from the file."""
    import subprocess
    import sys

    show, out, rep = synthesized
    got = subprocess.run([sys.executable, "-m", "rehearse", "metrics", "-", "--plan", str(show), "--dancer", "d2",
                          "--json"], input=(out / "d2.bvh").read_bytes(), capture_output=True, timeout=300)
    assert got.returncode == 0, got.stderr
    from_stdin = json.loads(got.stdout)
    assert from_stdin["path_error_max_m"] == pytest.approx(rep["path_error_max_m"], rel=1e-3)
    assert from_stdin["file"] == "-"
