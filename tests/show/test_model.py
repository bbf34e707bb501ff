"""The typed parts of a show (rehearse/show/model.py): built once from JSON, written back byte for byte."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest

from rehearse.music.timeline import TempoMap
from rehearse.show.document import Group, Show, ShowError, dumps_show, loads_show, new_show
from rehearse.show.model import (
    Formation,
    ModelError,
    Rule,
    Segment,
    Shape,
    StepEntry,
    formations_from_json,
    segments_from_json,
)

# Every shape kind, ints beside floats, keys in a person's order rather than the canonical one, optional
# fields given at their default values (which must stay written) and left out (which must stay out).
FORMATIONS = [
    {"name": "line", "shape": {"kind": "line", "from": [-4, 2], "to": [4.5, 2.0]}},
    {"shape": {"radius": 2.4, "kind": "circle", "centre": [0, 4.5]}, "name": "ring", "facing": "centre"},
    {"name": "arc", "shape": {"kind": "arc", "centre": [0, 7], "radius": 5, "start_deg": -60, "end_deg": 60.0},
     "pattern": "even", "spacing": 1},
    {"name": "wedge", "description": "the point downstage",
     "shape": {"kind": "v", "apex": [0, 1.5], "arm": 4, "opening_deg": 80, "pointing_deg": 0},
     "mirror": [[0, 0], [0, 8]], "facing": {"towards": [0, 4]}},
    {"name": "rows", "shape": {"kind": "block", "centre": [0, 3.5], "width": 9.5, "depth": 2.2, "rotation_deg": 5},
     "pattern": "grid", "density": 0.5},
    {"name": "scatter", "shape": {"kind": "polygon", "points": [[0, 1], [3, 4], [0, 7], [-3, 4]]},
     "pattern": "poisson", "spacing": 1.2, "seed": 2},
    {"name": "snake", "shape": {"kind": "polyline", "points": [[-4, 2], [0, 5], [4, 2]]}, "facing": 30},
    {"name": "marks", "shape": {"kind": "points", "points": [[0, 2], [1.5, 3]]}, "facings": [0, 90.5]},
]
SEGMENTS = [
    {"id": "in", "type": "fixed", "group": "all", "measures": [1, 2], "formation": "line", "matching": "equal"},
    {"type": "boundary", "group": "all", "measures": [3, 4], "to": "ring", "matching": "min_total"},
    {"id": "split", "type": "boundary", "group": "all", "measures": [5, 6], "speed_limit": 2,
     "to": [{"group": "left", "formation": "arc"}, {"group": "right", "formation": "wedge"}],
     "matching": "bottleneck", "pins": {"d1": [0, 2.5], "d2": 3}, "facing": 45, "exits": ["d8"], "wing": "SL1"},
    {"name": "walk", "type": "sketch", "group": "left", "measures": [7, 8], "path": [[0, 4], [3, 5.5]],
     "spline": True, "orient": "rotate", "facing": "path"},
    {"id": "swarm", "type": "procedural", "group": "all", "measures": [9, 10], "seed": 3, "max_speed": 1.2,
     "rules": [{"kind": "attract", "point": [0, 4], "strength": 1, "falloff": 2.5},
               {"kind": "cross_over", "axis": [[0, 0], [0, 8]], "bulge": 0.5}, {"kind": "spread"}]},
]
STEPS = [
    {"group": "left", "step": "salsa basic", "start_measure": 1, "measures": 4, "constraints": {"foot": "L"}},
    {"step": "turn", "group": "d1", "measures": 2, "start_measure": 5, "note": "kept as it is"},
]


def a_show() -> dict:
    show = new_show(TempoMap.constant(120, measures=12), 8, "Typed")
    show.groups[0].subgroups = [Group("left", ["d1", "d2", "d3", "d4"]), Group("right", ["d5", "d6", "d7", "d8"])]
    data = show.to_json()
    data.update(formations=FORMATIONS, segments=SEGMENTS, steps=STEPS)
    return data


def test_every_part_reads_into_its_type_with_the_units_of_the_file():
    show = Show.from_json(a_show(), "show.json")
    ring, wedge = show.formations[1], show.formations[3]
    assert isinstance(ring, Formation) and ring.shape == Shape("circle", centre=(0, 4.5), radius=2.4)
    assert ring.shape.closed and ring.facing == "centre" and ring.pattern == "even"
    assert wedge.mirror == ((0, 0), (0, 8)) and wedge.shape.points == ((0, 1.5),) and wedge.facing == {"towards": [0, 4]}
    fixed, boundary, split, sketch, swarm = show.segments
    assert isinstance(fixed, Segment) and fixed.measures == (1, 2) and fixed.formation == "line"
    assert fixed.extra == {"matching": "equal"}  # not a fixed segment's field: kept, not read
    assert boundary.id == "#2" and boundary.to == ((None, "ring"),) and boundary.facing == "path"
    assert split.to == (("left", "arc"), ("right", "wedge")) and split.pins == {"d1": (0, 2.5), "d2": 3}
    assert split.exits == ("d8",) and split.wing == "SL1" and split.speed_limit == 2 and split.label == \
        "segment 'split' (segments[2], measures 5-6)"
    assert sketch.id == "walk" and sketch.path == ((0, 4), (3, 5.5)) and sketch.spline and sketch.orient == "rotate"
    assert swarm.rules[0] == Rule("attract", point=(0, 4), strength=1, falloff=2.5)
    assert swarm.rules[1].axis == ((0, 0), (0, 8)) and swarm.rules[1].extra == {"bulge": 0.5}
    assert swarm.seed == 3 and swarm.max_speed == 1.2
    assert show.steps[0] == StepEntry("left", "salsa basic", 1, 4, {"foot": "L"})
    assert show.steps[1].last_measure == 6 and show.steps[1].extra == {"note": "kept as it is"}


def test_the_text_written_reads_back_to_the_same_text():
    text = json.dumps(a_show(), indent=2, ensure_ascii=False) + "\n"
    assert dumps_show(loads_show(text)) == text  # key order, ints and floats, defaults given or not
    again = dumps_show(loads_show(dumps_show(loads_show(text))))
    assert again == text


def test_the_demo_show_with_its_plan_and_cues_round_trips_byte_for_byte():
    from rehearse.cues.headless import default_demo_cues
    from rehearse.stage.choreography import demo_group_motion
    from rehearse.stage.plan import evaluate, stored_plan

    show = demo_group_motion(new_show(TempoMap.constant(138, measures=16), 8, "Demo"))
    show.plan = stored_plan(evaluate(show, fps=10.0))
    show.cues = default_demo_cues(show)
    text = dumps_show(show)
    assert dumps_show(loads_show(text)) == text
    assert loads_show(text).segments == show.segments and loads_show(text).formations == show.formations


def test_replace_makes_an_edited_copy_that_writes_only_what_changed():
    show = Show.from_json(a_show())
    moved = replace(show.segments[0], first=3, last=4, group="left")
    assert moved.to_json() == {"id": "in", "type": "fixed", "group": "left", "measures": [3, 4], "formation": "line",
                               "matching": "equal"}
    wider = replace(show.formations[0], spacing=1.5)
    assert list(wider.to_json()) == ["name", "shape", "spacing"]
    assert replace(show.steps[0], measures=8).to_json()["measures"] == 8
    assert show.segments[0].first == 1  # the original is untouched (frozen)


def test_objects_made_in_python_write_their_required_fields_and_every_non_default():
    f = Formation("two", Shape("points", points=((0.0, 2.0), (1.0, 2.0))), facings=(0.0, 90.0))
    assert f.to_json() == {"name": "two", "shape": {"kind": "points", "points": [[0.0, 2.0], [1.0, 2.0]]},
                           "facings": [0.0, 90.0]}
    assert Formation.from_json(f.to_json()) == f
    s = Segment("go", "boundary", "all", 1, 4, to=((None, "two"),), matching="equal")
    assert s.to_json() == {"id": "go", "type": "boundary", "group": "all", "measures": [1, 4], "to": "two",
                           "matching": "equal"}
    assert Segment.from_json(s.to_json()) == s
    assert StepEntry("d1", "walk", 2, 3).to_json() == {"group": "d1", "step": "walk", "start_measure": 2, "measures": 3}


@pytest.mark.parametrize("formation, segment, path, words", [
    # the schema's checks (message from the schema) and the model's (message as the stage has always given it)
    ({"name": "star", "shape": {"kind": "star"}}, None, "$.formations[8].shape.kind", '"star"'),
    ({"name": "r", "shape": {"kind": "circle", "centre": [0, 4], "radius": -1}}, None,
     "$.formations[8].shape.radius", "-1"),
    ({"name": "ring", "shape": {"kind": "circle", "centre": [0, 4]}}, None,
     "$.formations[8].name", "formation 'ring' is defined twice"),
    ({"name": "arc2", "shape": {"kind": "arc", "radius": 2}}, None, "$.formations[8].shape.centre",
     "a arc needs a centre [x, y]"),
    (None, {"id": "t", "type": "boundary", "group": "all", "measures": [2, 3]},
     "$.segments[0].to", "segments[0] segment 't' (measures 2-3): expected a formation name"),
    (None, {"id": "t", "type": "boundary", "group": "all", "measures": [2, 3], "to": "line", "matching": "fair"},
     "$.segments[0].matching", "fair"),
    (None, {"id": "t", "type": "fixed", "group": "all", "measures": [3, 2], "formation": "line"},
     "$.segments[0].measures", "segment 't': measures 3-2 are not a span"),
    (None, {"id": "t", "type": "fixed", "group": "all", "measures": [2, 3]},
     "$.segments[0].formation", "segments[0] segment 't' (measures 2-3): a fixed segment names a formation"),
    (None, {"id": "t", "type": "procedural", "group": "all", "measures": [1, 2], "rules": []},
     "$.segments[0].rules", "a procedural segment needs a list of rules"),
])
def test_a_bad_part_is_a_show_error_naming_the_file_and_json_path(formation, segment, path, words):
    data = a_show()
    if formation:
        data["formations"] = FORMATIONS + [formation]
    if segment:
        data["segments"] = [segment]
    with pytest.raises(ShowError) as e:
        loads_show(json.dumps(data), "show.json")
    msg = str(e.value)
    assert msg.startswith(f"show.json: {path}: ") and words in msg and "\n" not in msg


def test_the_section_readers_name_their_own_paths():
    with pytest.raises(ModelError, match=r"^\$\.formations\[1\]\.name: formation 'a' is defined twice"):
        formations_from_json([{"name": "a", "shape": {"kind": "points", "points": [[0, 1]]}}] * 2)
    assert [s.index for s in segments_from_json(SEGMENTS)] == [0, 1, 2, 3, 4]
