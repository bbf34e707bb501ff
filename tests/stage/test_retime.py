"""A show moved onto an edited song (rehearse/show/retime.py)."""

from __future__ import annotations

import json

import pytest

from rehearse.cues.headless import default_demo_cues
from rehearse.music.edits import apply_edits_mapped
from rehearse.music.tempofile import tempo_map_from_sections
from rehearse.show.cues import FloorAction
from rehearse.show.document import dumps_show, loads_show, new_show
from rehearse.show.model import StepEntry
from rehearse.stage.choreography import demo_group_motion
from rehearse.stage.retime import retime, retime_to_song, retime_with_edits


@pytest.fixture
def show():
    """The demo's group motion on a 24-measure song of four sections, three steps and the demo cues."""
    tm = tempo_map_from_sections([
        {"name": "intro", "bpm": 100, "meter": "4/4", "measures": 4},
        {"name": "verse", "bpm": 120, "meter": "4/4", "measures": 8},
        {"name": "chorus", "bpm": 126, "meter": "4/4", "measures": 8},
        {"name": "outro", "bpm": 96, "meter": "3/4", "measures": 4},
    ], ticks_per_beat=480)
    s = new_show(tm, 8, "retime test")
    demo_group_motion(s)
    s.steps = [StepEntry("all", "walk", 1, 4), StepEntry("all", "salsa basic", 13, 4),
               StepEntry("all", "turn", 17, 4), StepEntry("all", "bow", 21, 4)]
    s.cues = default_demo_cues(s)
    return s


def _content(tm, m, beat=1.0):
    """What the music is at (measure, beat): meter, tempo, the section it is in, seconds into that section."""
    ms = tm.measures[m - 1]
    ticks = tm.measure_beat_to_ticks(m, beat)
    section = max((k for k in tm.markers if k.kind == "marker" and k.tick <= ticks), key=lambda k: k.tick)
    into = float(tm.ticks_to_seconds(ticks) - tm.ticks_to_seconds(section.tick))
    return ms.numerator, ms.denominator, round(ms.bpm, 3), section.text, round(into, 6)


def _at_cues(s):
    return {c.number: (c.trigger.measure, c.trigger.beat) for c in s.cues if c.trigger.type == "at"}


def _floors(s):
    return [a.measure for c in s.cues for a in c.actions if isinstance(a, FloorAction)]


def test_two_measures_added_to_a_section_move_every_later_item_onto_the_same_music(show):
    out, rep = retime_with_edits(show, ["add 2 measures to section 'verse'"], replan=False)
    emap, old_tm, new_tm = rep.map, show.music.tempo_map, out.music.tempo_map
    assert rep.how == "edits" and emap.inserted() == [13, 14]
    later_steps = [(a, b) for a, b in zip(show.steps, out.steps, strict=True) if a.start_measure > 12]
    assert len(later_steps) == 3
    for a, b in later_steps:
        assert (b.start_measure, b.measures) == (a.start_measure + 2, a.measures)
        assert emap.position(a.start_measure) == (b.start_measure, 1.0)
        assert _content(new_tm, b.start_measure) == _content(old_tm, a.start_measure)
    later_segments = [(a, b) for a, b in zip(show.segments, out.segments, strict=True) if a.first > 12]
    assert len(later_segments) >= 4
    for a, b in later_segments:
        assert (b.first, b.last) == (a.first + 2, a.last + 2) == (emap.measure(a.first), emap.measure(a.last))
        assert _content(new_tm, b.first) == _content(old_tm, a.first)
    old_cues, new_cues = _at_cues(show), _at_cues(out)
    later = [n for n, (m, _) in old_cues.items() if m > 12]
    assert later  # the demo has cues in the chorus
    for n in later:
        (m0, b0), (m1, b1) = old_cues[n], new_cues[n]
        assert (m1, b1) == (m0 + 2, b0) == emap.position(m0, b0)
        assert _content(new_tm, m1, b1) == _content(old_tm, m0, b0)
    assert _floors(out) == [m + 2 if m > 12 else m for m in _floors(show)] and _floors(show)
    # earlier items stay; a segment across the insertion is stretched and says so
    assert [(s.start_measure, s.measures) for s in out.steps[:1]] == [(1, 4)]
    stretched = [c for c in rep.problems if c.status == "stretched"]
    assert all("13-14 were added inside" in c.detail for c in stretched)
    loads_show(dumps_show(out), "retimed")  # a valid show document


def test_a_step_cut_by_a_shortened_section_is_reported_with_its_measures(show):
    out, rep = retime_with_edits(show, ["remove 3 measures from section 'chorus'"], replan=False)
    assert rep.map.cut() == [18, 19, 20]
    turn = next(c for c in rep.changes if "turn" in c.name)
    assert turn.status == "shortened" and turn.old == (17, 20) and turn.new == (17, 17)
    assert "old measures 18-20" in turn.detail and "1 of 4" in turn.detail
    assert [s.step for s in out.steps] == ["walk", "salsa basic", "turn", "bow"]
    assert next(s for s in out.steps if s.step == "bow").start_measure == 18
    assert any(line.startswith("  SHORTENED: step 'turn'") for line in rep.lines())


def test_a_cue_on_a_cut_measure_fires_on_the_next_kept_one_and_is_named(show):
    hit = next(c for c in show.cues if c.label == "Hit").trigger.measure
    edits = ["remove 3 measures from section 'chorus'"]
    assert 18 <= hit <= 20  # the demo's hit falls in the cut
    out, rep = retime_with_edits(show, edits, replan=False)
    moved = next(c for c in rep.changes if c.kind == "cue" and "Hit" in c.name)
    assert moved.status == "moved off a cut" and moved.new == (18, 1.0)
    assert _at_cues(out)[next(c.number for c in show.cues if c.label == "Hit")] == (18, 1)


def test_every_segment_cut_is_dropped_and_named(show):
    out, rep = retime_with_edits(show, ["remove 3 measures from section 'intro'"], replan=False)
    dropped = [c for c in rep.changes if c.status == "dropped"]
    assert [(c.name, c.old, c.new) for c in dropped] == [("segment 'hold the line' (fixed, all)", (4, 4), None)]
    assert "every measure of it was cut" in dropped[0].detail
    assert "hold the line" not in [s.id for s in out.segments]
    assert len(out.segments) == len(show.segments) - 1
    assert [s.index for s in out.segments] == list(range(len(out.segments)))


def test_a_new_song_without_an_edit_list_is_aligned_to_the_same_map(show):
    edits = ["add 2 measures to section 'verse'", "remove 3 measures from section 'chorus'"]
    new, _, emap = apply_edits_mapped(show.music.tempo_map, edits)
    by_edits, _ = retime(show, new, emap, replan=False)
    aligned, rep = retime_to_song(show, new, "song-v2.mid", replan=False)
    assert rep.how == "aligned" and rep.map.target == emap.target
    assert "aligning the two songs" in rep.lines()[0]
    assert aligned.steps == by_edits.steps and aligned.segments == by_edits.segments and aligned.cues == by_edits.cues
    assert aligned.music.path == "song-v2.mid"


def test_the_plan_is_re_derived_and_new_warnings_are_listed(show):
    out, rep = retime_with_edits(show, ["remove 2 measures from section 'verse'"], fps=5)
    assert rep.planned and out.plan is not None
    assert len(out.plan.measures) == out.music.tempo_map.measure_count + 1 and out.plan.has_samples
    for w in rep.new_warnings:  # each one is a warning of the new plan ...
        assert w.to_json() in out.plan.warnings
    old_keys = {(w["kind"], w["dancer"], rep.map.measure(w["measure"])) for w in
                json.loads(json.dumps(_old_plan_warnings(show)))}
    assert all((w.kind, w.dancer, w.measure) not in old_keys for w in rep.new_warnings)  # ... the old did not have


def _old_plan_warnings(show):
    from rehearse.stage.plan import evaluate

    return [w.to_json() for w in evaluate(show, fps=5).warnings]


def test_a_map_for_another_song_is_refused(show):
    other = tempo_map_from_sections([{"name": "a", "bpm": 120, "measures": 10}], ticks_per_beat=480)
    _, _, emap = apply_edits_mapped(other, ["add 1 measure to section 'a'"])
    with pytest.raises(ValueError, match="edit map is for a song of 10 measures"):
        retime(show, other, emap, replan=False)
