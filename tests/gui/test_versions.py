"""The File menu's show versions: compare with an earlier version (and write the dancers' sheets), refit to
another stage (saved as a new show and opened), on the demo show offscreen."""

from __future__ import annotations

import json


def test_compare_with_an_earlier_version_names_the_change_and_writes_the_sheets(window, show_copy, tmp_path,
                                                                                out_dir):
    doc = json.loads(show_copy.read_text(encoding="utf-8"))
    doc["dancers"][2]["name"] = "Before the recast"
    earlier = tmp_path / "earlier.json"
    earlier.write_text(json.dumps(doc), encoding="utf-8")
    dialog = window.compare_with(earlier)
    assert dialog is not None and dialog.isVisible()
    text = dialog.text.toPlainText()
    d3 = doc["dancers"][2]["id"]
    assert "Before the recast" in text and d3 in text, text
    assert "changes for 1 of 8 dancers" in dialog.heading.text()
    files = dialog.write_sheets(tmp_path / "sheets", dancers=[d3])  # every dancer's: as `show diff --sheets`
    assert sorted(p.name for p in files) == sorted(["stage-manager.pdf", "stage-manager.png", f"{d3}.pdf",
                                                    f"{d3}.png"])
    assert all(p.stat().st_size > 1000 for p in files) and str(tmp_path / "sheets") in dialog.heading.text()
    dialog.grab().save(str(out_dir / "compare.png"))


def test_compare_with_a_file_that_is_not_a_show_says_so(window, tmp_path):
    bad = tmp_path / "notes.json"
    bad.write_text("{ not json", encoding="utf-8")
    warned: list[str] = []
    window.warn = warned.append
    assert window.compare_with(bad) is None
    assert len(warned) == 1 and "notes.json" in warned[0]


def test_refit_to_a_smaller_stage_saves_and_opens_the_new_show(window, show_copy, tmp_path, out_dir):
    out = tmp_path / "small.json"
    before = show_copy.read_bytes()
    dialog = window.refit_to("10x6", out)
    assert dialog is not None and out.is_file()
    assert show_copy.read_bytes() == before  # the original is not touched
    assert window.editor.path == out
    assert (window.editor.show.stage.width, window.editor.show.stage.depth) == (10.0, 6.0)
    assert "refit from 12 m x 8 m" in dialog.text.toPlainText()
    dialog.grab().save(str(out_dir / "refit.png"))


def test_refit_to_a_stage_that_is_not_a_size_says_so(window, tmp_path):
    warned: list[str] = []
    window.warn = warned.append
    assert window.refit_to("ten by six", tmp_path / "x.json") is None
    assert len(warned) == 1 and "WIDTHxDEPTH" in warned[0] and not (tmp_path / "x.json").exists()
