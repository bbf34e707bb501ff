"""The stored plan (rehearse/show/plan.py): typed when the show is read, written back byte for byte, samples."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from rehearse.music.timeline import TempoMap
from rehearse.show.document import Show, ShowError, dumps_show, loads_show, new_show
from rehearse.show.plan import MeasureEnd, PlanError, StoredPlan
from rehearse.stage.plan import evaluate, plan_from_json, plan_json, stored_plan

# As a person or an older writer may leave it: ints beside floats, keys in their own order, no t0_s.
AS_WRITTEN = {
    "measures": [{"time_s": 0, "index": 0, "positions": {"d1": [0, 2, 0], "d2": [1.5, 2.0, 90]}},
                 {"index": 1, "time_s": 2.0, "positions": {"d1": [1, 2, 45.5], "d2": [1.5, 3, 90]}}],
    "dancers": ["d1", "d2"],
    "warnings": [{"kind": "speed", "dancer": "d1", "measure": 1, "value": 2, "limit": 1.5, "message": "fast"}],
    "fps": 2,
    "frames": {"d1": [[0, 2, 0], [0.5, 2, 20], [1, 2, 45.5]], "d2": [[1.5, 2, 90], [1.5, 2.5, 90], [1.5, 3, 90]]},
}  # fmt: skip


def a_show(plan: dict | None) -> dict:
    data = new_show(TempoMap.constant(120, measures=2), 2).to_json()
    data["plan"] = plan
    return data


def test_a_plan_as_written_reads_typed_and_writes_back_byte_for_byte():
    data = json.loads(json.dumps(a_show(AS_WRITTEN)))
    show = Show.from_json(data, "show.json")
    plan = show.plan
    assert isinstance(plan, StoredPlan) and plan.dancers == ("d1", "d2") and plan.fps == 2 and plan.t0_s == 0.0
    assert plan.rows()[1] == MeasureEnd(1, 2.0, {"d1": (1, 2, 45.5), "d2": (1.5, 3, 90)})
    ids, times, pos, fac = plan.samples()
    assert ids == ["d1", "d2"] and times.tolist() == [0.0, 0.5, 1.0] and pos.shape == (3, 2, 2)
    assert pos[1, 0].tolist() == [0.5, 2.0] and fac[:, 0].tolist() == [0.0, 20.0, 45.5]
    text = json.dumps(data, indent=2) + "\n"
    assert dumps_show(loads_show(text)) == text
    with pytest.raises(ValueError):
        plan.frames[0, 0, 0] = 9.0  # read-only: an unchanged plan cannot drift from its text


def test_a_replaced_part_is_written_new_and_the_rest_as_read():
    plan = StoredPlan.from_json(json.loads(json.dumps(AS_WRITTEN)))
    quiet = replace(plan, warnings=())
    out = quiet.to_json()
    assert list(out) == list(AS_WRITTEN) and out["warnings"] == [] and out["frames"] == AS_WRITTEN["frames"]
    moved = replace(plan, frames=plan.frames + 0.5, t0_s=1.0)
    assert list(moved.to_json()) == [*AS_WRITTEN, "t0_s"] and moved.to_json()["frames"]["d1"][0] == [0.5, 2.5, 0.5]
    assert moved.samples()[1].tolist() == [1.0, 1.5, 2.0]


def test_stored_plan_is_what_plan_json_writes_and_samples_agree():
    show = new_show(TempoMap.constant(120, measures=4), 3)
    plan = evaluate(show, fps=5.0)
    stored = stored_plan(plan)
    assert stored.to_json() == plan_json(plan, stored=True)
    for a, b in zip(stored.samples(), plan_from_json(plan_json(plan, stored=True)), strict=True):
        assert np.array_equal(a, b)
    marks = stored_plan(plan, samples=False)
    assert not marks.has_samples and marks.to_json() == plan_json(plan)
    with pytest.raises(PlanError, match="no fixed-rate samples stored; run `rehearse plan SHOW.json --write`"):
        marks.samples()


@pytest.mark.parametrize("change,path", [
    (lambda p: p["frames"].pop("d2"), r"\$\.plan\.frames\.d2: is missing"),
    (lambda p: p["frames"]["d2"].pop(), r"\$\.plan\.frames\.d2: expected 3 finite samples"),
    (lambda p: p.pop("fps"), r"\$\.plan\.fps: is missing"),
    (lambda p: p["dancers"].append("d1"), r"\$\.plan\.dancers: a dancer is listed twice"),
    # the schema leaves the samples to the reader (fast on arrays): text and true are not numbers there either
    (lambda p: p["frames"]["d1"][1].__setitem__(0, "0.5"), r"\$\.plan\.frames\.d1: expected a list of \[x m"),
    (lambda p: p["frames"]["d2"][0].__setitem__(2, True), r"\$\.plan\.frames\.d2: expected a list of \[x m"),
    (lambda p: p["frames"]["d2"].__setitem__(1, [1.5, 2.5]), r"\$\.plan\.frames\.d2: expected"),
    (lambda p: p["frames"]["d1"][0].__setitem__(1, float("nan")), r"\$\.plan\.frames\.d1: expected finite samples"),
])  # fmt: skip
def test_a_bad_plan_is_a_show_error_naming_the_file_and_json_path(change, path):
    """What the schema lets through and the plan reader refuses: the show does not load."""
    plan = json.loads(json.dumps(AS_WRITTEN))
    change(plan)
    with pytest.raises(ShowError, match=r"^show\.json: " + path):
        Show.from_json(a_show(plan), "show.json")
