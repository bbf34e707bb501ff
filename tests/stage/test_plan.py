"""Timeline evaluation from a show: property tests and one-line errors naming segment and measure."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from rehearse.music.timeline import TempoMap
from rehearse.show.document import Group, new_show
from rehearse.show.model import Formation, Shape, formations_from_json, segments_from_json, steps_from_json
from rehearse.stage.document import formation_from_json
from rehearse.stage.errors import StageError
from rehearse.stage.formations import layout
from rehearse.stage.matching import distance_matrix
from rehearse.stage.plan import evaluate, plan_json


def make_show(n=6, measures=12, bpm=240):
    show = new_show(TempoMap.constant(bpm, measures=measures), dancers=n)
    return show


@st.composite
def formations(draw, name):
    kind = draw(st.sampled_from(["circle", "line", "arc", "block", "v"]))
    cx = draw(st.floats(-3, 3))
    cy = draw(st.floats(2.5, 5.5))
    size = draw(st.floats(1.5, 2.5))
    if kind == "circle":
        shape = {"kind": "circle", "centre": [cx, cy], "radius": size}
    elif kind == "line":
        shape = {"kind": "line", "from": [cx - size, cy - 1], "to": [cx + size, cy + 1]}
    elif kind == "arc":
        shape = {"kind": "arc", "centre": [cx, cy], "radius": size, "start_deg": -80, "end_deg": 80}
    elif kind == "v":
        shape = {"kind": "v", "apex": [cx, cy - 1.5], "arm": size + 1, "opening_deg": 100}
    else:
        shape = {"kind": "block", "centre": [cx, cy], "width": size * 2, "depth": size * 1.5}
    f = {"name": name, "shape": shape, "pattern": "grid" if kind == "block" else "even",
         "facing": draw(st.sampled_from(["audience", "centre", "along"]))}
    if draw(st.booleans()):
        f["mirror"] = [[cx, 0], [cx, 8]]
    return f


MIDDLES = st.sampled_from(["attract", "wander", "cross_over", "spread", "sketch", "hold"])


@given(n=st.integers(3, 7), fa=formations("A"), fb=formations("B"), fc=formations("C"),
       modes=st.tuples(*[st.sampled_from(["min_total", "equal", "bottleneck"])] * 2), middle=MIDDLES,
       point=st.tuples(st.floats(-4, 4), st.floats(1, 7)), bpm=st.sampled_from([240, 233, 187]))
@settings(max_examples=25, deadline=None)
def test_plans_from_feasible_specifications_never_overlap_and_hit_every_mark(n, fa, fb, fc, modes, middle, point,
                                                                             bpm):
    marks = {}
    for f in (fa, fb, fc):
        try:
            m = layout(formation_from_json(f), n)
        except StageError:
            assume(False)
        inside = (np.abs(m.positions[:, 0]) <= 5.6) & (m.positions[:, 1] >= 0.4) & (m.positions[:, 1] <= 7.6)
        assume(inside.all())
        marks[f["name"]] = m.positions
    show = make_show(n, measures=9, bpm=bpm)  # 233 and 187 bpm: measure ends fall between frames
    show.formations = formations_from_json([fa, fb, fc])
    cx, cy = marks["B"].mean(axis=0)
    body = {
        "attract": {"type": "procedural", "rules": [{"kind": "attract", "point": list(point)}]},
        "wander": {"type": "procedural", "seed": 3, "rules": [{"kind": "wander"}, {"kind": "separation"}]},
        "cross_over": {"type": "procedural", "rules": [{"kind": "cross_over"}]},
        "spread": {"type": "procedural", "rules": [{"kind": "spread"}]},
        "sketch": {"type": "sketch", "path": [[cx, cy], [cx + 0.3, cy + 0.3], [cx - 0.3, cy]], "spline": True},
        "hold": {"type": "fixed", "formation": "B"},
    }[middle]
    show.segments = segments_from_json([
        {"id": "a", "type": "fixed", "group": "all", "measures": [1, 1], "formation": "A"},
        {"id": "ab", "type": "boundary", "group": "all", "measures": [2, 4], "to": "B", "matching": modes[0]},
        {"id": "mid", "group": "all", "measures": [5, 6], **body},
        {"id": "bc", "type": "boundary", "group": "all", "measures": [7, 9], "to": "C", "matching": modes[1]},
    ])
    plan = evaluate(show, fps=20)
    p = plan.positions
    d = np.hypot(*(p[:, :, None] - p[:, None, :]).transpose(3, 0, 1, 2))
    d[:, np.arange(n), np.arange(n)] = np.inf
    assert d.min() >= 0.7 - 1e-3
    for m, name in ((1, "A"), (4, "B"), (9, "C")):
        at, _ = plan.at_measure_end(m)
        assert distance_matrix(marks[name], at).min(axis=1).max() < 1e-6
    assert not [w for w in plan.warnings if w.kind == "collision"]


def demo_show():
    show = make_show(8, measures=24, bpm=120)
    show.groups[0].subgroups = [Group("left", ["d1", "d2", "d3", "d4"]), Group("right", ["d5", "d6", "d7", "d8"])]
    show.formations = formations_from_json([
        {"name": "line", "shape": {"kind": "line", "from": [-4.5, 2], "to": [4.5, 2]}},
        {"name": "ring", "shape": {"kind": "circle", "centre": [0, 4.5], "radius": 2.4}, "facing": "centre"},
        {"name": "pair", "shape": {"kind": "line", "from": [-1, 6], "to": [1, 6]}},
    ])
    return show


def test_entrances_come_through_wings_and_exits_leave_through_them():
    show = demo_show()
    show.segments = segments_from_json([
        {"id": "in", "type": "boundary", "group": "all", "measures": [1, 4], "to": "line"},
        {"id": "out", "type": "boundary", "group": "all", "measures": [5, 8], "to": "line", "exits": ["right"]},
    ])
    plan = evaluate(show)
    start, _ = plan.at_measure_end(0)
    wings = show.stage.wings
    in_wing = [any(w.contains(x, y) for w in wings) for x, y in start]
    assert all(in_wing)
    end, _ = plan.at_measure_end(8)
    right = [show.dancer_ids.index(d) for d in ("d5", "d6", "d7", "d8")]
    assert all(any(w.contains(*end[i]) for w in wings) for i in right)
    kinds = {w.kind for w in plan.warnings}
    assert "wing" not in kinds and "off_stage" not in kinds and "collision" not in kinds


def test_subgroup_segment_overrides_its_parent_for_its_members():
    show = demo_show()
    show.segments = segments_from_json([
        {"id": "all-line", "type": "fixed", "group": "all", "measures": [1, 8], "formation": "line"},
        {"id": "left-pair", "type": "boundary", "group": "d1", "measures": [3, 4], "to": "pair"},
    ])
    show.formations[2] = Formation("pair", Shape("points", points=((0, 6),)))
    plan = evaluate(show)
    end4, _ = plan.at_measure_end(4)
    assert np.allclose(end4[0], [0, 6])
    line = layout(show.formations[0], 8).positions
    assert distance_matrix(line, end4[1:]).min(axis=0).max() < 1e-9  # the others hold their marks


def test_a_dancer_in_two_segments_is_an_error_naming_both():
    show = demo_show()
    show.segments = segments_from_json([
        {"id": "left-line", "type": "fixed", "group": "left", "measures": [1, 4], "formation": "line"},
        {"id": "front-ring", "type": "fixed", "group": "front", "measures": [3, 6], "formation": "ring"},
    ])
    show.groups.append(Group("front", ["d2", "d5"]))  # a second hierarchy: neither contains the other
    with pytest.raises(StageError) as e:
        evaluate(show)
    msg = str(e.value)
    assert "'left-line'" in msg and "'front-ring'" in msg and "measure 3" in msg and "d2" in msg and "\n" not in msg


@pytest.mark.parametrize("segment, fragment", [
    ({"id": "s", "type": "fixed", "group": "nobody", "measures": [2, 3], "formation": "line"},
     "segment 's' (segments[0], measures 2-3): unknown group 'nobody'"),
    ({"id": "s", "type": "fixed", "group": "all", "measures": [2, 3], "formation": "nope"},
     "segment 's' (segments[0], measures 2-3): unknown formation 'nope'"),
    ({"id": "s", "type": "fixed", "group": "all", "measures": [2, 99], "formation": "line"},
     "segments[0].measures: segment 's' (measures 2-99): measure 99 is past the song's last measure 24"),
    ({"id": "s", "type": "boundary", "group": "all", "measures": [1, 2], "to": "line", "pins": {"d1": 12}},
     "segment 's' (segments[0], measures 1-2): d1 is pinned to mark 12; marks are 1..8"),
    ({"id": "s", "type": "boundary", "group": "all", "measures": [5, 6], "to": "tiny"},
     "segment 's' (segments[0], measures 5-6): formation 'tiny'"),
    ({"id": "s", "type": "fixed", "group": "all", "measures": [3, 4], "formation": "wide"},
     "segment 's' (segments[0], measures 3-4): formation 'wide' puts mark 1 of 8 off the stage at measure 3"),
    ({"id": "s", "type": "boundary", "group": "all", "measures": [3, 4], "to": "three"},
     "segment 's' (segments[0], measures 3-4): formation 'three': has 3 explicit points for 8 dancers"),
])
def test_bad_input_is_one_line_naming_segment_and_measure(segment, fragment):
    show = demo_show()
    show.formations.append(Formation.from_json({"name": "tiny", "shape": {"kind": "circle", "centre": [0, 4], "radius": 0.6}}))
    show.formations.append(Formation.from_json({"name": "three", "shape": {"kind": "points", "points": [[0, 2], [1, 2], [2, 2]]}}))
    show.formations.append(Formation.from_json({"name": "wide", "shape": {"kind": "line", "from": [-8, 2], "to": [8, 2]}}))
    show.segments = segments_from_json([segment])
    with pytest.raises(StageError) as e:
        evaluate(show)
    assert fragment in str(e.value) and "\n" not in str(e.value)


def test_a_sketched_path_off_the_stage_is_an_error_naming_the_measure():
    show = demo_show()
    show.segments = segments_from_json([
        {"id": "ring", "type": "fixed", "group": "all", "measures": [1, 2], "formation": "ring"},
        {"id": "walk", "type": "sketch", "group": "all", "measures": [3, 6], "path": [[0, 4.5], [4, 4.5]]},
    ])
    with pytest.raises(StageError, match=r"segment 'walk' .*measures 3-6.*off the stage at measure [3-6]"):
        evaluate(show)


def test_sketched_path_keeps_the_formation_and_ends_on_the_path():
    show = demo_show()
    show.segments = segments_from_json([
        {"id": "ring", "type": "fixed", "group": "all", "measures": [1, 2], "formation": "ring"},
        {"id": "walk", "type": "sketch", "group": "all", "measures": [3, 6], "path": [[0, 4.5], [1.5, 5.0]],
         "spline": True},
    ])
    plan = evaluate(show)
    a, _ = plan.at_measure_end(2)
    b, _ = plan.at_measure_end(6)
    assert np.allclose(b - b.mean(axis=0), a - a.mean(axis=0), atol=1e-9)
    assert np.allclose(b.mean(axis=0), [1.5, 5.0], atol=1e-9)


def test_speed_warning_names_dancer_measure_value_and_limit():
    show = demo_show()
    show.segments = segments_from_json([
        {"id": "line", "type": "fixed", "group": "all", "measures": [1, 1], "formation": "line"},
        {"id": "dash", "type": "boundary", "group": "all", "measures": [2, 2], "to": "ring", "speed_limit": 1.0},
    ])
    plan = evaluate(show)
    speed = [w for w in plan.warnings if w.kind == "speed"]
    assert speed and all(w.measure == 2 and w.limit == 1.0 and w.value > 1.0 for w in speed)
    assert speed[0].dancer in speed[0].message and "measure 2" in speed[0].message


def test_plan_json_has_the_contract_shape():
    show = demo_show()
    show.segments = segments_from_json([{"id": "ring", "type": "fixed", "group": "all", "measures": [1, 24], "formation": "ring"}])
    out = plan_json(evaluate(show, fps=10))
    assert set(out) == {"dancers", "measures", "warnings"}
    assert out["dancers"] == show.dancer_ids
    assert [m["index"] for m in out["measures"]] == list(range(25))
    assert out["measures"][1]["time_s"] == pytest.approx(2.0)
    assert all(len(v) == 3 for v in out["measures"][5]["positions"].values())


def test_sub_formations_restrict_subgroups_and_pins_hold():
    show = demo_show()
    show.formations += formations_from_json([
        {"name": "sl-col", "shape": {"kind": "line", "from": [3, 2], "to": [3, 6]}},
        {"name": "sr-col", "shape": {"kind": "line", "from": [-3, 2], "to": [-3, 6]}},
    ])
    show.segments = segments_from_json([
        {"id": "line", "type": "fixed", "group": "all", "measures": [1, 2], "formation": "line"},
        # The left subgroup stands stage right of centre in the line; send it across to stage left.
        {"id": "split", "type": "boundary", "group": "all", "measures": [3, 6], "matching": "bottleneck",
         "to": [{"group": "left", "formation": "sl-col"}, {"group": "right", "formation": "sr-col"}],
         "pins": {"d1": [3, 6]}},
    ])
    plan = evaluate(show)
    end, _ = plan.at_measure_end(6)
    ids = show.dancer_ids
    for d in ("d1", "d2", "d3", "d4"):
        assert end[ids.index(d), 0] == pytest.approx(3.0)
    for d in ("d5", "d6", "d7", "d8"):
        assert end[ids.index(d), 0] == pytest.approx(-3.0)
    assert np.allclose(end[ids.index("d1")], [3, 6])
    assert not [w for w in plan.warnings if w.kind == "collision"]


def test_procedural_segment_before_anyone_is_placed_is_an_error():
    show = demo_show()
    show.segments = segments_from_json([{"id": "drift", "type": "procedural", "group": "all", "measures": [1, 2],
                      "rules": [{"kind": "wander"}]}])
    with pytest.raises(StageError, match=r"segment 'drift' .*not on stage yet at measure 1"):
        evaluate(show)


def test_plans_are_deterministic():
    show = demo_show()
    show.segments = segments_from_json([
        {"id": "in", "type": "boundary", "group": "all", "measures": [1, 4], "to": "ring", "matching": "equal"},
        {"id": "w", "type": "procedural", "group": "all", "measures": [5, 8], "seed": 5,
         "rules": [{"kind": "wander"}, {"kind": "separation"}]},
    ])
    a, b = evaluate(show), evaluate(show)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.facing, b.facing)


def test_a_steps_max_speed_constraint_lowers_the_limit_for_its_measures():
    show = demo_show()
    show.segments = segments_from_json([
        {"id": "line", "type": "fixed", "group": "all", "measures": [1, 1], "formation": "line"},
        {"id": "ring", "type": "boundary", "group": "all", "measures": [2, 5], "to": "ring"},
    ])
    assert not [w for w in evaluate(show).warnings if w.kind == "speed"]
    show.steps = steps_from_json([{"group": "left", "step": "slow walk", "start_measure": 3, "measures": 2,
                   "constraints": {"max_speed": 0.2}}])
    speed = [w for w in evaluate(show).warnings if w.kind == "speed"]
    assert speed and {w.measure for w in speed} <= {3, 4} and all(w.limit == 0.2 for w in speed)
    assert {w.dancer for w in speed} <= {"d1", "d2", "d3", "d4"}


def test_stored_plan_reads_back_and_samples_between_frames():
    from rehearse.stage.plan import plan_from_json, sample

    show = demo_show()
    show.segments = segments_from_json([
        {"id": "line", "type": "fixed", "group": "all", "measures": [1, 1], "formation": "line"},
        {"id": "ring", "type": "boundary", "group": "all", "measures": [2, 5], "to": "ring"},
    ])
    plan = evaluate(show, fps=10)
    ids, times, pos, fac = plan_from_json(plan_json(plan, stored=True))
    assert ids == plan.dancers and np.allclose(times, plan.times[plan.grid_frame], atol=1e-6)
    assert np.allclose(pos, plan.positions[plan.grid_frame], atol=6e-4)
    p, f = plan.at([plan.times[7], (plan.times[7] + plan.times[8]) / 2])
    assert np.allclose(p[0], plan.positions[7])
    assert np.allclose(p[1], (plan.positions[7] + plan.positions[8]) / 2)
    _, g = sample(np.array([0.0, 1.0]), np.zeros((2, 1, 2)), np.array([[170.0], [-170.0]]), 0.5)
    assert abs(abs(g[0, 0]) - 180) < 1e-9  # facing turns the short way


FUZZ_FORMATIONS = [
    {"name": "line", "shape": {"kind": "line", "from": [-4, 2], "to": [4, 2]}},
    {"name": "ring", "shape": {"kind": "circle", "centre": [0, 4], "radius": 2.5}, "facing": "centre"},
    {"name": "blk", "shape": {"kind": "block", "centre": [0, 4], "width": 5, "depth": 4}, "pattern": "diagonal"},
    {"name": "pois", "shape": {"kind": "polygon", "points": [[-5, 1], [5, 1], [5, 7], [-5, 7]]}, "pattern": "poisson"},
    {"name": "tiny", "shape": {"kind": "circle", "centre": [0, 4], "radius": 0.3}},
]
FUZZ_SEGMENT = st.fixed_dictionaries({
    "type": st.sampled_from(["fixed", "boundary", "sketch", "procedural"]),
    "group": st.sampled_from(["all", "all", "left", "right", "d1", "nobody"]),
    "len": st.integers(1, 4), "overlap": st.booleans(),
    "f": st.sampled_from(["line", "ring", "blk", "pois", "tiny", "ghost"]),
    "mode": st.sampled_from(["min_total", "equal", "bottleneck"]),
    "rule": st.sampled_from(["attract", "repel", "spread", "wander", "cross_over", "seek", "flee", "cohesion"]),
    "exits": st.booleans(),
    "path": st.lists(st.tuples(st.floats(-7, 7), st.floats(-1, 9)), min_size=1, max_size=4),
})


@given(st.lists(FUZZ_SEGMENT, min_size=1, max_size=7), st.integers(2, 9), st.sampled_from([90, 177]))
@settings(max_examples=40, deadline=None)
def test_any_segment_sequence_plans_or_fails_with_one_line(segs, n, bpm):
    show = make_show(n, measures=14, bpm=bpm)
    ids = show.dancer_ids
    show.groups[0].subgroups = [Group("left", ids[: n // 2]), Group("right", ids[n // 2:])]
    show.formations = formations_from_json(FUZZ_FORMATIONS)
    out, m = [], 1
    for i, s in enumerate(segs):
        first = max(1, m - 1) if s["overlap"] else m
        d = {"id": f"s{i}", "type": s["type"], "group": s["group"], "measures": [first, first + s["len"] - 1]}
        m = first + s["len"]
        if s["type"] == "fixed":
            d["formation"] = s["f"]
        elif s["type"] == "boundary":
            d.update(to=s["f"], matching=s["mode"], exits=["right"] if s["exits"] else [])
        elif s["type"] == "sketch":
            d["path"] = [list(p) for p in s["path"]]
        else:
            d["rules"] = [{"kind": s["rule"]}]
        out.append(d)
    show.segments = segments_from_json(out)
    try:
        plan = evaluate(show, fps=10)
    except StageError as e:
        assert "\n" not in str(e) and ("segment" in str(e) or "formation" in str(e))
        return
    assert np.isfinite(plan.positions).all() and np.isfinite(plan.facing).all()
    for w in plan.warnings:
        assert w.dancer in ids and 1 <= w.measure <= 14 and w.dancer in w.message
