"""A show re-fitted to another venue (rehearse/stage/refit.py)."""

from __future__ import annotations

import numpy as np
import pytest

from rehearse.music.tempofile import tempo_map_from_sections
from rehearse.show.document import dumps_show, loads_show, new_show
from rehearse.stage.choreography import demo_group_motion
from rehearse.stage.plan import evaluate
from rehearse.stage.refit import SEPARATION_SLACK, refit
from rehearse.stage.venue import venue_from_size, venue_from_text

FPS = 5.0  # the plans of these tests: coarse, so each test stays well under a second or two


@pytest.fixture(scope="module")
def show():
    """The demo's group motion (entrance, line, ring, sketch, cross-over, wedge, attractor, bow) on 24 measures
    of a 12 x 8 m stage."""
    tm = tempo_map_from_sections([{"name": "all", "bpm": 120, "meter": "4/4", "measures": 24}], ticks_per_beat=480)
    s = new_show(tm, 8, "refit test")
    return demo_group_motion(s)


@pytest.fixture(scope="module")
def original(show):
    return evaluate(show, fps=FPS)


def _separations(plan):
    out = []
    for m in range(1, len(plan.measure_frame)):
        f = plan.measure_frame[m]
        p = plan.positions[f, plan.onstage[f]]
        d = np.hypot(*(p[:, None] - p[None]).transpose(2, 0, 1))
        d[np.diag_indices(len(p))] = np.inf
        out.append(float(d.min()) if len(p) > 1 else np.inf)
    return out


def test_a_stage_80_percent_the_size_keeps_the_spacing_and_adds_no_speed_warning(show, original):
    out, rep = refit(show, venue_from_size("9.6x6.4", 3), fps=FPS)
    own_min = min(_separations(original))
    assert rep.min_separation == pytest.approx(own_min)
    new = evaluate(out, fps=FPS)
    listed = {m for m, *_ in rep.too_close}
    for m, d in enumerate(_separations(new), 1):  # at every measure end: kept, or listed
        assert d >= own_min - SEPARATION_SLACK or m in listed, m
    assert not listed  # on the demo, kept everywhere
    old_speed = {(w.dancer, w.measure) for w in original.warnings if w.kind == "speed"}
    new_speed = [w for w in new.warnings if w.kind == "speed" and (w.dancer, w.measure) not in old_speed]
    assert all(w in rep.new_warnings for w in new_speed)  # a new speed warning is never silent
    assert not new_speed  # and on the demo there is none
    assert (out.stage.width, out.stage.depth) == (9.6, 6.4)
    for f in rep.formations:  # proportions kept: one scale, the stage's, as the spacing allows it
        assert f.fits and f.scale == pytest.approx(0.8) and f.spacing >= own_min
    loads_show(dumps_show(out), "refit")  # a valid show document


def test_every_dancer_keeps_their_place_in_each_formation(show, original):
    out, rep = refit(show, venue_from_size("9.6x6.4", 3), fps=FPS)
    assert [d.dancer for d in rep.dancers] == show.dancer_ids
    for d in rep.dancers:  # at each measure end within 0.3 m of their old mark mapped onto the new stage
        assert d.off_map < 0.3, d.line()
        assert d.entrances[0] == d.entrances[1]  # through the same wing as before
        assert d.top_speed[1] <= d.top_speed[0] * 1.05


def test_a_formation_that_cannot_fit_at_the_spacing_is_reported(show):
    out, rep = refit(show, venue_from_size("4x3", 1), fps=FPS)
    line = next(f for f in rep.formations if f.name == "line")
    assert not line.fits and "needs 5.6 m x 0.7 m at 0.70 m spacing" in line.note
    assert not rep.kept and out.plan is None
    lines = rep.lines()
    assert any(x.startswith("  NOT KEPT: formation 'line'") for x in lines)
    assert "more marks than space allows" in lines[-1] and lines[-1].startswith("NOT KEPT: the re-fitted show cannot")
    new_line = next(f for f in out.formations if f.name == "line")
    assert all(abs(x) <= 2.0 - 0.35 + 1e-6 for x, _ in new_line.shape.points)  # on the stage, a body from the edge


def test_formations_step_around_a_set_piece_and_off_the_pit_edge(show):
    venue = venue_from_text("""
[stage]
width = 9.6
depth = 6.4
wings_per_side = 3
[[obstacle]]
name = "pit edge"
x = 0.0
y = 0.8
width = 9.6
depth = 1.6
[[obstacle]]
name = "stairs"
kind = "circle"
x = 0.0
y = 5.5
radius = 0.5
""", "hall.toml")
    out, rep = refit(show, venue, fps=FPS)
    plan = evaluate(out, fps=FPS)
    fixed = [s for s in out.segments if s.type == "fixed"]
    for s in fixed:  # where the group stands still: clear of both by a body
        p = plan.positions[plan.measure_frame[s.last]]
        assert not venue.blocked(p, 0.35).any(), s.id
    moved = {f.name: f.moved for f in rep.formations}
    assert moved["line"] >= 0.35 and moved["ring"] > 0  # upstage of the pit, off the stairs
    assert all(f.fits for f in rep.formations)
    assert all("comes within half a body" in b for b in rep.blocked)  # what the paths still cross is named


def test_a_named_entrance_goes_to_the_nearest_new_wing(show):
    import dataclasses

    segs = [dataclasses.replace(s, wing="SL3") if s.id == "entrance" else s for s in show.segments]
    named = dataclasses.replace(show, segments=segs)
    out, rep = refit(named, venue_from_size("9.6x6.4", 2), fps=FPS)
    assert rep.wings == [("entrance", "SL3", "SL2")]
    assert next(s for s in out.segments if s.id == "entrance").wing == "SL2"
