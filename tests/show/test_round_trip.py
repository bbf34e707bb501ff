"""Every show document this repository holds or builds reads into the typed model and is written back
byte for byte: ``Show.from_json(d).to_json() == d`` (the files under rehearse/, tests/ and bench/,
../shared/data when present, and the shows the tests build with cues and a stored plan)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rehearse.cues.headless import default_demo_cues
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import cues_from_json
from rehearse.show.document import SHOW_VERSION, Show, ShowError, dumps_show, loads_show, migrate, new_show
from rehearse.show.plan import StoredPlan
from rehearse.stage.choreography import demo_group_motion
from rehearse.stage.plan import evaluate, stored_plan
from tests.conftest import REPO

SHARED = REPO.parent / "shared" / "data"


def show_files() -> list[Path]:
    """JSON files that are show documents (an object with a version and dancers)."""
    found = []
    for root in (REPO / "rehearse", REPO / "tests", REPO / "bench", SHARED):
        for p in sorted(root.rglob("*.json")) if root.is_dir() else ():
            try:
                data = json.loads(p.read_text(encoding="utf-8"))
            except (ValueError, UnicodeDecodeError, OSError):
                continue  # not JSON (a fuzz crash may be): not for this test
            if isinstance(data, dict) and "version" in data and "dancers" in data:
                found.append(p)
    return found


FILES = show_files()


@pytest.mark.parametrize("path", FILES, ids=[str(p.relative_to(REPO.parent)) for p in FILES])
def test_every_show_file_of_the_repo_round_trips_or_is_refused_with_a_show_error(path):
    text = path.read_text(encoding="utf-8")
    try:
        show = loads_show(text, path.name)
    except ShowError as exc:  # the fuzz crashes: hostile documents, refused with the documented error
        assert "crashes" in path.parts and str(exc).startswith(path.name), exc
        return
    data = json.loads(text)
    expected = migrate(data) if data.get("version") != SHOW_VERSION else data
    assert show.to_json() == expected
    assert json.dumps(show.to_json()) == json.dumps(expected)  # key order too


def built_shows() -> dict[str, dict]:
    """The shows the tests build: the demo's group motion with its plan and cue list, the cue tests' show
    (a plan of marks only) and a show whose cues were written by hand."""
    demo = demo_group_motion(new_show(TempoMap.constant(138, measures=16), 8, "Demo"))
    demo.plan = stored_plan(evaluate(demo, fps=10.0))
    demo.cues = default_demo_cues(demo)
    cue_test = new_show(TempoMap.constant(240, measures=8), 4, "cue test")
    cue_test.cues = default_demo_cues(cue_test)
    cue_test.plan = StoredPlan.from_json({"dancers": cue_test.dancer_ids, "warnings": [], "measures": [
        {"index": m, "time_s": float(m), "positions": {d: [0.5 * k - 1, 1, 0] for k, d in enumerate(cue_test.dancer_ids)}}
        for m in range(1, 9)]})  # fmt: skip
    by_hand = new_show(TempoMap.constant(120, measures=4), 2, "by hand")
    by_hand.cues = cues_from_json([{"label": "x", "number": "2", "actions": [{"type": "look", "time_s": 2,
                                                                              "fixtures": {"w": {"colour": "#ABCDEF"}}}]},
                                   {"number": "1", "trigger": {"type": "at", "measure": 2, "beat": 1}}])
    return {name: json.loads(dumps_show(s)) for name, s in
            (("demo", demo), ("cue test", cue_test), ("by hand", by_hand))}


@pytest.mark.parametrize("name,data", list(built_shows().items()))
def test_the_shows_the_tests_build_round_trip_byte_for_byte(name, data):
    text = json.dumps(data, indent=2, ensure_ascii=False) + "\n"
    assert Show.from_json(json.loads(text)).to_json() == data
    assert dumps_show(loads_show(text)) == text
