"""rehearse.render.changesheets: "what changed for me", a page per dancer and one for the stage manager."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from rehearse.music.timeline import TempoMap  # noqa: E402
from rehearse.render.changesheets import (  # noqa: E402
    changes,
    dancer_page,
    render_change_sheets,
    show_marks,
    stage_manager_page,
)
from rehearse.show.document import Show, new_show  # noqa: E402
from rehearse.stage.choreography import demo_group_motion  # noqa: E402
from rehearse.stage.errors import StageError  # noqa: E402


def small_show() -> Show:
    """Four dancers in the demo's group motion on 16 measures, and d5 who is in no group (never moves)."""
    show = new_show(TempoMap.constant(138, measures=16), 5, "Small piece")
    data = show.to_json()
    data["groups"][0]["members"] = ["d1", "d2", "d3", "d4"]
    data["cues"] = [{"number": "1", "label": "Lights up", "trigger": {"type": "at", "measure": 1, "beat": 1},
                     "actions": []},
                    {"number": "2", "label": "Chorus", "trigger": {"type": "at", "measure": 9, "beat": 1},
                     "actions": []}]
    show = Show.from_json(data)
    demo_group_motion(show)
    return show


@pytest.fixture(scope="module")
def versions() -> tuple[Show, Show]:
    old = small_show()
    data = old.to_json()
    line = next(f for f in data["formations"] if f["name"] == "line")
    line["shape"]["from"][1] += 1.0
    line["shape"]["to"][1] += 1.0
    next(c for c in data["cues"] if c["number"] == "2")["trigger"]["measure"] = 10
    data["steps"] = [{"group": "d2", "step": "cumbia", "start_measure": 3, "measures": 2}]
    return old, Show.from_json(data)


def _texts(fig) -> str:
    return "\n".join(t.get_text() for ax in [fig, *fig.axes] for t in ax.texts)


def test_marks_are_evaluated_when_a_show_stores_no_plan(versions):
    old, _ = versions
    marks = show_marks(old)
    assert marks.source == "evaluated" and marks.ends.shape == (17, 5, 3) and marks.path.shape == (16, 8, 5, 2)


def test_a_dancers_page_shows_only_their_changed_measures_and_a_dancer_without_change_one_line(versions):
    old, new = versions
    diff = changes(old, new)
    assert diff.marks == {"old": "evaluated", "new": "evaluated"}
    assert not diff.dancers["d5"].changes
    fig = dancer_page(diff, old, new, "d5", ("a", "b"))
    try:
        assert "No change for you." in _texts(fig) and len(fig.axes) == 0  # one line, no stage
    finally:
        plt.close(fig)
    d2 = diff.dancers["d2"]
    measures = sorted({c.measure for c in d2.changes if c.kind == "mark"})
    assert measures and "step" in {c.kind for c in d2.changes}
    fig = dancer_page(diff, old, new, "d2", ("a", "b"))
    try:
        text = _texts(fig)
        assert "What changed for you — Dancer 2 (d2)" in text
        assert "m3–4" in text and "new step 'cumbia'" in text  # the new step on its measures
        assert f"m{measures[0]}" in text  # the first changed mark's measure starts a row
        assert "4 counts" in text  # the new counts
        stage = fig.axes[0]
        ghosts = [p for p in stage.patches if getattr(p, "get_linestyle", lambda: "")() not in ("solid", "-")]
        assert ghosts  # the old marks, as dashed rings
    finally:
        plt.close(fig)


def test_sheets_are_written_as_pdf_and_png_for_every_dancer_and_the_stage_manager(versions, tmp_path):
    old, new = versions
    diff = changes(old, new)
    files = render_change_sheets(diff, old, new, tmp_path / "sheets", dpi=40, titles=("old.json", "new.json"),
                                 dancers=["d2"])  # one dancer's page of five: the test stays quick
    names = sorted(p.name for p in files)
    expected = sorted(f"{n}.{x}" for n in ["stage-manager", "d2"] for x in ("pdf", "png"))
    assert names == sorted(expected)
    for p in files:
        assert p.stat().st_size > 1000
        if p.suffix == ".pdf":
            assert p.read_bytes()[:5] == b"%PDF-"
    png = mpimg.imread(tmp_path / "sheets" / "stage-manager.png")
    assert png.shape[0] > 200 and png.shape[1] > 300
    assert [(c.number, c.kind) for c in diff.cues] == [("2", "moved")]
    with pytest.raises(StageError, match="no dancer 'd9'"):
        render_change_sheets(diff, old, new, tmp_path / "sheets", dancers=["d9"])


def test_the_stage_managers_page_names_the_moved_formation_and_the_moved_cue(versions):
    old, new = versions
    diff = changes(old, new)
    text = _texts(stage_manager_page(diff, new, ("a", "b")))
    plt.close("all")
    assert "Formations and motion segments" in text and "'line'" in text and "upstage" in text, text
    assert "moved" in text and "Chorus" in text
    same = _texts(stage_manager_page(changes(old, old), old, ("a", "a")))
    plt.close("all")
    assert same.count("no change") == 3  # song, formations and segments, cues
