"""rehearse.show.versions: the measure-aligned diff of two show versions and the three-way merge.

The demo show (the bundled groove with the demo's sections, its group motion, cues and a step per dancer)
against an edited demo: the wedge moved 1 m upstage, a new step for d3, cue 3 one measure later and two
measures added to the chorus (everything after them moved by two, as `show retime` does)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from rehearse.commands.demo import DEMO_EDITS
from rehearse.cues.headless import default_demo_cues
from rehearse.music.edits import apply_edit, apply_edits
from rehearse.music.midifile import read_tempo_map
from rehearse.music.timeline import TempoMap
from rehearse.show.document import Show, new_show
from rehearse.show.model import StepEntry
from rehearse.show.versions import (
    MARK_TOL_M,
    PATH_SAMPLES,
    Marks,
    align_measures,
    diff_shows,
    merge_shows,
)
from rehearse.stage.choreography import demo_group_motion
from rehearse.stage.plan import evaluate, stored_plan

SONG = Path(__file__).resolve().parents[2] / "rehearse" / "data" / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"
ADDED_AFTER = 27  # the chorus ends at measure 27 of the demo song


def _cue_json(cues) -> list[dict]:
    return [c.to_json() for c in cues]


def demo_show(plan: bool = True) -> Show:
    """The demo show as `rehearse demo` builds it (group motion, cues, steps), its plan stored."""
    tm, _ = apply_edits(read_tempo_map(SONG), DEMO_EDITS)
    show = new_show(tm, 8, "Demo: funk groove")
    demo_group_motion(show)
    n = tm.measure_count
    show.steps = [StepEntry(d, "salsa basic", 1, n, {"style": "lead" if i < 4 else "follow"})
                  for i, d in enumerate(show.dancer_ids)]
    data = show.to_json()
    data["cues"] = _cue_json(default_demo_cues(show))
    show = Show.from_json(data)
    if plan:
        show.plan = stored_plan(evaluate(show))
    return show


def edited(show: Show, *, wedge=False, step=False, cue=False, measures=False, plan=True) -> Show:
    """``show`` with the chosen edits, re-planned."""
    data = show.to_json()
    if measures:
        tm2, _ = apply_edit(show.music.tempo_map, "add 2 measures to section 'chorus'")
        data["music"]["tempo_map"] = tm2.to_json()
        shift = lambda m: m + 2 if m > ADDED_AFTER else m  # noqa: E731
        for s in data["segments"]:
            s["measures"] = [shift(m) for m in s["measures"]]
        for s in data["steps"]:
            s["measures"] += 2  # every step runs over the whole song
        for c in data["cues"]:
            if c.get("trigger", {}).get("type") == "at":
                c["trigger"]["measure"] = shift(c["trigger"]["measure"])
            for a in c["actions"]:
                if a["type"] == "floor":
                    a["measure"] = shift(a["measure"])
    if step:
        data["steps"].append({"group": "d3", "step": "cumbia", "start_measure": 12, "measures": 2,
                              "constraints": {"foot": "L"}})
    if cue:
        next(c for c in data["cues"] if c["number"] == "3")["trigger"]["measure"] += 1
    if wedge:
        next(f for f in data["formations"] if f["name"] == "wedge")["shape"]["apex"][1] += 1.0
    data["plan"] = None
    out = Show.from_json(data)
    if plan:
        out.plan = stored_plan(evaluate(out))
    return out


@pytest.fixture(scope="module")
def demo() -> Show:
    return demo_show()


@pytest.fixture(scope="module")
def all_edits(demo) -> Show:
    return edited(demo, wedge=True, step=True, cue=True, measures=True)


def test_a_show_against_itself_has_no_change(demo):
    d = diff_shows(demo, demo)
    assert d.empty and d.to_json()["same"] is True
    assert d.marks == {"old": "stored", "new": "stored"}
    assert all(not x.changes and x.status == "same" for x in d.dancers.values())
    assert d.measure_map.how == "identity"


def test_the_edited_demo_differs_by_exactly_its_four_edits_each_on_its_measure(demo, all_edits):
    d = diff_shows(demo, all_edits)
    # the song: two measures added to the chorus, one change; later measures matched to what they were
    assert [(c.kind, c.measures) for c in d.song] == [("measures_added", (28, 29))]
    assert d.measure_map.new(ADDED_AFTER) == ADDED_AFTER and d.measure_map.new(ADDED_AFTER + 1) == ADDED_AFTER + 3
    assert d.measure_map.old(28) is None and d.measure_map.old(29) is None
    # the moved formation, and no segment changed (they moved with the measures)
    assert [(c.name, c.kind) for c in d.formations] == [("wedge", "changed")] and "1.00 m upstage" in d.formations[0].text
    assert d.segments == ()
    # the moved cue, on its new measure; the cues after the added measures are not "moved"
    assert [(c.number, c.kind, c.measure) for c in d.cues] == [("3", "moved", 10)]
    # the new step: d3 only, measures 12-13
    steps = [(k, c.measure, c.data["measures"], c.data["change"]) for k, x in d.dancers.items() for c in x.changes
             if c.kind == "step"]
    assert steps == [("d3", 12, [12, 13], "changed")]
    assert d.dancers["d3"].changes[0].data["new_step"]["step"] == "cumbia"
    # marks: only from the transition into the wedge (m20-23) to the return to the line (ends m33)
    into_wedge = next(s for s in all_edits.segments if s.id == "into the wedge")
    back = next(s for s in all_edits.segments if s.id == "back to the line")
    marks = [(k, c) for k, x in d.dancers.items() for c in x.changes if c.kind in ("mark", "facing", "path")]
    assert marks and all(into_wedge.first <= c.measure < back.last for _, c in marks)
    assert not [c for _, c in marks if c.measure in (28, 29)]  # the added measures are the song's one change
    at_wedge = {k: c for k, c in marks if c.measure == into_wedge.last}
    assert sorted(at_wedge) == all_edits.dancer_ids  # everyone's wedge mark moved ...
    for c in at_wedge.values():  # ... by the metre the formation moved, upstage
        (x0, y0, _), (x1, y1, _) = c.data["old"], c.data["new"]
        assert abs(x1 - x0) < MARK_TOL_M and y1 - y0 == pytest.approx(1.0, abs=0.02)
        assert c.old_measure == c.measure
    assert not [c for x in d.dancers.values() for c in x.changes if c.kind == "group"]


def test_marks_after_the_added_measures_are_compared_with_the_measures_they_were(demo):
    """Only the song changed: no dancer has a change although every later measure has a new number."""
    d = diff_shows(demo, edited(demo, measures=True))
    assert [c.kind for c in d.song] == ["measures_added"]
    assert all(not x.changes for x in d.dancers.values()), [c.text for x in d.dancers.values() for c in x.changes]
    assert d.cues == () and d.segments == ()
    # ... and each dancer is told what they do in the new measures: the step goes on, they hold their mark
    for x in d.dancers.values():
        (c,) = x.in_added
        assert c.data["measures"] == [28, 29] and c.data["steps"][0].startswith("'salsa basic'")
        assert "hold your mark" in c.text and c.data["start"] == c.data["end"]


def test_facing_and_path_changes_are_told_apart_from_moved_marks():
    """Marks given directly (a plan's numbers): the same end with another facing, and another way there."""
    tm = TempoMap.constant(120, measures=2)
    show = new_show(tm, 2, "two")
    ends = np.zeros((3, 2, 3))
    ends[:, :, 1] = 4.0
    path = np.zeros((2, PATH_SAMPLES, 2, 2))
    path[..., 1] = 4.0
    old = Marks(("d1", "d2"), ends, path, "stored")
    turned, detour = ends.copy(), path.copy()
    turned[1, 0, 2] = 90.0  # d1 faces stage left at the end of measure 1
    detour[1, 3, 1, 0] = 0.6  # d2 swings 0.6 m to stage left half-way through measure 2, back by its end
    d = diff_shows(show, show, old, Marks(("d1", "d2"), turned, detour, "evaluated"))
    assert [(c.kind, c.measure) for c in d.dancers["d1"].changes] == [("facing", 1)]
    assert [(c.kind, c.measure, c.data["apart_m"]) for c in d.dancers["d2"].changes] == [("path", 2, 0.6)]
    assert d.marks == {"old": "stored", "new": "evaluated"}
    renamed = _json_edit(show, lambda x: x["dancers"][1].update(name="Bo", attributes={"radius_m": 0.35}))
    d2 = diff_shows(show, renamed, old, old)
    assert [(c.kind, c.measure, c.text) for c in d2.dancers["d2"].changes] == [
        ("dancer", None, "name 'Dancer 2' -> 'Bo'; radius_m None -> 0.35")]


def test_alignment_of_a_tempo_change_is_one_change_over_its_measures(demo):
    tm = demo.music.tempo_map
    tm2, _ = apply_edit(tm, "set tempo 120 at measure 20")
    mm = align_measures(tm, tm2)
    assert mm.pairs() == [(m, m) for m in range(1, tm.measure_count + 1)]
    show2 = replace(demo, music=replace(demo.music, tempo_map=tm2))
    d = diff_shows(demo, show2, measure_map=mm)
    assert [(c.kind, c.measures, c.new) for c in d.song] == [("tempo", (20, tm.measure_count), 120.0)]


def _json_edit(show: Show, fn) -> Show:
    data = show.to_json()
    fn(data)
    return Show.from_json(data)


def _move_cue(number: str, measure: int):
    def fn(d):
        next(c for c in d["cues"] if c["number"] == number)["trigger"]["measure"] = measure
    return fn


def _add_step(group: str, step: str, first: int, n: int):
    def fn(d):
        d["steps"].append({"group": group, "step": step, "start_measure": first, "measures": n})
    return fn


def _both(*fns):
    def fn(d):
        for f in fns:
            f(d)
    return fn


def test_disjoint_edits_merge_without_conflicts(demo):
    base = replace(demo, plan=None)
    mine = edited(base, step=True, cue=True, plan=False)
    theirs = _json_edit(edited(base, wedge=True, plan=False), lambda d: next(
        c for c in d["cues"] if c["number"] == "6").update(label="Big hit"))
    r = merge_shows(base, mine, theirs)
    assert r.conflicts == () and r.problems == ()
    got = r.show
    assert any(s.step == "cumbia" and s.group == "d3" for s in got.steps)
    assert next(f for f in got.formations if f.name == "wedge") == next(f for f in theirs.formations if f.name == "wedge")
    cues = {c["number"]: c for c in _cue_json(got.cues)}
    assert cues["3"]["trigger"]["measure"] == 10 and cues["6"]["label"] == "Big hit"
    assert len(r.taken) == 4
    # merging both ways round gives the same show
    assert merge_shows(base, theirs, mine).show.to_json()["steps"] == got.to_json()["steps"]


def test_two_people_regrouping_different_dancers_merge(demo):
    base = replace(demo, plan=None)

    def subgroup(gid, members):
        return lambda d: d["groups"][0]["subgroups"].append({"id": gid, "name": "", "members": members,
                                                               "subgroups": []})

    mine = _json_edit(base, subgroup("left", ["d1", "d2", "d3", "d4"]))
    theirs = _json_edit(base, subgroup("right", ["d5", "d6", "d7", "d8"]))
    r = merge_shows(base, mine, theirs)
    assert r.conflicts == ()
    (top,) = r.show.groups
    assert [(g.id, g.members) for g in top.subgroups] == [("left", ["d1", "d2", "d3", "d4"]),
                                                          ("right", ["d5", "d6", "d7", "d8"])]
    # both renaming one group differently is a conflict; the base's name stays
    r2 = merge_shows(base, _json_edit(base, lambda d: d["groups"][0].update(name="Tutti")),
                     _json_edit(base, lambda d: d["groups"][0].update(name="Company")))
    assert [(c.what, c.name) for c in r2.conflicts] == [("group", "all")] and r2.show.groups[0].name == "Everyone"
    # one side removes a group the other changed: a conflict, the group stays as it was
    r3 = merge_shows(mine, _json_edit(mine, lambda d: d["groups"][0].update(subgroups=[])),
                     _json_edit(mine, lambda d: d["groups"][0]["subgroups"][0]["members"].remove("d4")))
    assert [(c.what, c.name, c.mine, c.theirs) for c in r3.conflicts] == [("group", "left", "removed it", "changed it")]
    assert r3.show.groups[0].subgroups[0].members == ["d1", "d2", "d3", "d4"]


def test_overlapping_edits_are_conflicts_and_keep_the_base(demo):
    base = replace(demo, plan=None)
    mine = _json_edit(base, _both(_add_step("d3", "cumbia", 12, 2), _move_cue("3", 10)))
    theirs = _json_edit(base, _both(_add_step("all", "mambo", 13, 2), _move_cue("3", 11), _move_cue("6", 26)))
    r = merge_shows(base, mine, theirs)
    kinds = sorted((c.what, c.name if c.what == "cue" else c.dancers, c.measures) for c in r.conflicts)
    assert kinds == [("cue", "3", (10, 10)), ("step", ("d3",), (13, 13))]
    assert all(not c.resolved for c in r.conflicts) and len(r.unresolved) == 2
    cues = {c["number"]: c for c in _cue_json(r.show.cues)}
    assert cues["3"]["trigger"]["measure"] == 9  # the base's: never silently one side's
    assert cues["6"]["trigger"]["measure"] == 26  # the disjoint change is merged
    assert not any(s.step in ("cumbia", "mambo") for s in r.show.steps)
    # a side named for the conflicts takes it, and the conflict is still listed
    r2 = merge_shows(base, mine, theirs, prefer="theirs")
    assert [c.resolved for c in r2.conflicts] == ["theirs", "theirs"]
    assert {c["number"]: c for c in _cue_json(r2.show.cues)}["3"]["trigger"]["measure"] == 11
    assert any(s.step == "mambo" for s in r2.show.steps) and not any(s.step == "cumbia" for s in r2.show.steps)
    # a cue one side removed and the other changed is a conflict too: it stays
    drop3 = _json_edit(base, lambda d: d.update(cues=[c for c in d["cues"] if c["number"] != "3"]))
    r3 = merge_shows(base, drop3, _json_edit(base, _move_cue("3", 11)))
    assert [(c.what, c.name, c.mine) for c in r3.conflicts] == [("cue", "3", "removed it")]
    assert "3" in {c.number for c in r3.show.cues}


def test_a_song_moved_under_the_other_sides_edits_is_a_conflict(demo):
    base = replace(demo, plan=None)
    mine = edited(base, measures=True, plan=False)
    theirs = _json_edit(base, _move_cue("6", 26))
    r = merge_shows(base, mine, theirs)
    assert [c.what for c in r.conflicts] == ["song"] and "retime" in r.taken[0]
    assert r.show.to_json() == base.to_json()  # nothing merged onto measures that moved under it
    # a tempo change that moves no measure merges with the other side's edits
    tm2, _ = apply_edit(base.music.tempo_map, "set tempo 120 at measure 20")
    r2 = merge_shows(base, replace(base, music=replace(base.music, tempo_map=tm2)), theirs)
    assert r2.conflicts == () and r2.show.music.tempo_map.same_timeline(tm2)
    assert {c["number"]: c for c in _cue_json(r2.show.cues)}["6"]["trigger"]["measure"] == 26

