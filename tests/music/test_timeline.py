"""TempoMap: conversions, measures, meters and defaults (rehearse/music/timeline.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from rehearse.music.timeline import (
    Marker,
    TempoMap,
    TimelineError,
    default_grouping,
    parse_grouping,
    parse_meter,
)


def test_constant_map_measures_in_seven_eight_with_offset():
    tm = TempoMap.constant(120, (7, 8), measures=4, offset_s=0.5)
    # an eighth at 120 quarter-bpm lasts 0.25 s, so a 7/8 measure lasts 1.75 s
    assert tm.measure_count == 4
    assert [m.start_s for m in tm.measures] == pytest.approx([0.5, 2.25, 4.0, 5.75])
    assert all(m.duration_s == pytest.approx(1.75) for m in tm.measures)
    assert tm.meters[0].grouping == (2, 2, 3)
    m, b = tm.seconds_to_measure_beat(2.25 + 3 * 0.25)
    assert (m, b) == (2, pytest.approx(4.0))


def test_count_in_measures_extrapolate_before_the_song():
    tm = TempoMap.constant(100, (3, 4), measures=8)
    assert tm.measure_start_s(0) == pytest.approx(-1.8)  # one 3/4 measure at 100 bpm = 1.8 s
    m, b = tm.seconds_to_measure_beat(-0.6)
    assert (m, b) == (0, pytest.approx(3.0))
    assert tm.measure_start_s(12) == pytest.approx(11 * 1.8)  # past the end: the last meter goes on


def test_meter_change_inside_a_measure_closes_it_short_and_warns_with_the_tick():
    tpb = 480
    tm = TempoMap.from_events(tpb, [(0, 500000)], [(0, 4, 4), (tpb * 6, 3, 4)], end_tick=tpb * 12)
    ms = tm.measures
    assert [m.length_ticks for m in ms[:3]] == [4 * tpb, 2 * tpb, 3 * tpb]
    assert ms[1].short and not ms[0].short and not ms[2].short
    assert any(f"tick {tpb * 6}" in w and "measure 2" in w for w in tm.warnings)


def test_defaults_before_the_first_event_are_120_bpm_and_four_four():
    tm = TempoMap.from_events(480, [(1920, 1_000_000)], [], end_tick=3840)
    assert tm.tempos[0].bpm == pytest.approx(120.0)
    assert tm.ticks_to_seconds(1920) == pytest.approx(2.0)
    assert tm.ticks_to_seconds(3840) == pytest.approx(6.0)
    assert (tm.meters[0].numerator, tm.meters[0].denominator) == (4, 4)


def test_two_different_tempos_at_one_tick_the_last_wins_with_a_warning():
    tm = TempoMap.from_events(480, [(0, 1_000_000), (0, 416_667)], end_tick=480)
    assert tm.tempos[0].us_per_quarter == 416_667
    assert len(tm.warnings) == 1 and "tick 0" in tm.warnings[0]
    same = TempoMap.from_events(480, [(0, 500_000), (0, 500_000)], end_tick=480)
    assert same.warnings == ()


def test_repeated_identical_meter_on_a_bar_line_changes_nothing():
    tm = TempoMap.from_events(480, [], [(0, 4, 4), (1920, 4, 4), (3840, 4, 4)], end_tick=7680)
    assert len(tm.meters) == 1 and tm.measure_count == 4


def test_groupings():
    assert default_grouping(6, 8) == (3, 3)
    assert default_grouping(9, 8) == (3, 3, 3)
    assert default_grouping(4, 4) == (1, 1, 1, 1)
    assert default_grouping(7, 8) == (2, 2, 3)
    assert parse_grouping("3+2+2", 7) == (3, 2, 2)
    with pytest.raises(TimelineError, match="adds up to 6"):
        parse_grouping("3+3", 7)
    with pytest.raises(TimelineError, match="power of two"):
        parse_meter("7/9")
    with pytest.raises(TimelineError, match="NUMERATOR/DENOMINATOR"):
        parse_meter("seven")


def test_six_eight_has_six_beats_in_two_pulses():
    tm = TempoMap.constant(90, (6, 8), measures=2)
    g = tm.grid(1, 1)
    assert len(g.ticks) == 6
    assert list(g.level) == [0, 2, 2, 1, 2, 2]
    g2 = tm.grid(1, 1, subdivide=2)
    assert len(g2.ticks) == 12 and list(g2.level[:4]) == [0, 3, 2, 3]


def test_grouping_decides_pulse_accents_in_seven_eight():
    tm = TempoMap.constant(120, (7, 8), measures=1, grouping=(3, 2, 2))
    assert list(tm.grid().level) == [0, 2, 2, 1, 2, 1, 2]


def test_scalars_in_scalars_out_arrays_in_arrays_out():
    tm = TempoMap.constant(120)
    assert isinstance(tm.ticks_to_seconds(960), float)
    arr = tm.ticks_to_seconds(np.arange(5) * 960.0)
    assert isinstance(arr, np.ndarray) and arr.shape == (5,)
    m, b = tm.seconds_to_measure_beat(np.array([0.0, 2.5]))
    assert m.dtype.kind == "i" and list(m) == [1, 2] and list(b) == [1.0, 2.0]


def test_json_round_trip_is_exact():
    tm = TempoMap.from_events(
        384, [(0, 557_000), (3000, 600_123.5)], [(0, 7, 8, (3, 2, 2)), (2688 * 2, 5, 8)],
        [Marker("marker", "verse ♪", 768), Marker("cue", "hit", 1536)], end_tick=9000, offset_s=0.25,
    )
    back = TempoMap.from_json(tm.to_json())
    assert back == tm
    assert back.meters[0].grouping == (3, 2, 2)


def test_bad_maps_are_refused_with_a_reason():
    with pytest.raises(TimelineError, match="positive"):
        TempoMap.constant(-5)
    with pytest.raises(TimelineError, match="ticks per beat"):
        TempoMap.from_events(0)
    with pytest.raises(TimelineError, match="not a tempo map"):
        TempoMap.from_json({"tempos": []})


@st.composite
def tempo_maps(draw):
    tpb = draw(st.sampled_from([96, 192, 384, 480, 960, 1024]))
    n = draw(st.integers(1, 30))
    ticks = sorted(draw(st.lists(st.integers(1, 200_000), min_size=n - 1, max_size=n - 1, unique=True)))
    tempos = [(0, draw(st.floats(200_000, 2_000_000)))] + [(t, draw(st.floats(150_000, 3_000_000))) for t in ticks]
    meters = [(0, draw(st.integers(1, 12)), draw(st.sampled_from([2, 4, 8, 16])))]
    for t in sorted(draw(st.lists(st.integers(1, 200_000), max_size=5, unique=True))):
        meters.append((t, draw(st.integers(1, 12)), draw(st.sampled_from([2, 4, 8]))))
    return TempoMap.from_events(tpb, tempos, meters, end_tick=210_000, offset_s=draw(st.floats(-5, 5)))


@settings(max_examples=60, deadline=None)
@given(tempo_maps(), st.lists(st.floats(-20, 600), min_size=1, max_size=200))
def test_conversions_are_exact_inverses_within_a_microsecond(tm, seconds):
    s = np.array(seconds)
    back = tm.ticks_to_seconds(tm.seconds_to_ticks(s))
    assert np.max(np.abs(back - s)) < 1e-6
    m, b = tm.seconds_to_measure_beat(s)
    assert np.max(np.abs(tm.measure_beat_to_seconds(m, b) - s)) < 1e-6
    assert np.max(np.abs(tm.beats_to_seconds(tm.seconds_to_beats(s)) - s)) < 1e-6
    assert np.all(b >= 1.0 - 1e-9)


@settings(max_examples=40, deadline=None)
@given(tempo_maps())
def test_measures_tile_the_song_without_gaps(tm):
    ms = tm.measures
    for a, b in zip(ms, ms[1:]):
        assert b.start_s == pytest.approx(a.start_s + a.duration_s, abs=1e-9)
    assert ms[-1].start_tick < tm.end_tick or tm.measure_count == 1 or ms[-1].start_tick == 0
    starts = tm.measure_start_s(np.arange(1, tm.measure_count + 1))
    assert np.allclose(starts, [m.start_s for m in ms])


def test_a_damaged_length_that_would_make_millions_of_measures_is_refused_fast():
    import time

    t0 = time.perf_counter()
    with pytest.raises(TimelineError, match="measures"):
        TempoMap.from_events(480, [(0, 500_000)], [(0, 4, 4)], end_tick=2**40)
    assert time.perf_counter() - t0 < 0.5


@settings(max_examples=200, deadline=None)
@example(knots=[0.0, 4.56330312700569e-306, -1.0], queries=[1.0])  # last bucket edge just short of the last knot
@example(knots=[*map(float, range(12)), 1e6, 1.5, 0.5, 0.25, 1.3675835201765447e-102, -999999.9999999999],
         queries=[0.0])  # a bucket edge computed just above 0, with a tiny knot between: the table said one too far
@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=300, unique=True),
       st.lists(st.floats(-2e6, 2e6) | st.just(float("nan")), min_size=1, max_size=300))
def test_segment_index_agrees_with_searchsorted(knots, queries):
    from rehearse.music.timeline import SegmentIndex

    k = np.sort(np.array(knots))
    q = np.array(queries)
    got = SegmentIndex(k)(q)
    want = np.clip(np.searchsorted(k, q, side="right") - 1, 0, len(k) - 1)
    finite = ~np.isnan(q)
    assert np.array_equal(got[finite], want[finite])
    assert np.all((got >= 0) & (got < len(k)))


@pytest.mark.parametrize("offset", [1e308, -1e11, float("inf"), float("nan")])
def test_an_offset_that_would_overflow_the_song_is_refused_in_one_line(offset):
    data = TempoMap.constant(120, (4, 4), measures=2).to_json()
    data["offset_s"] = offset
    with pytest.raises(TimelineError, match=r"offset must be a finite number of seconds within"):
        TempoMap.from_json(data)


def test_a_unix_time_offset_keeps_its_milliseconds():
    tm = TempoMap.constant(120, (4, 4), measures=2, offset_s=1_766_000_000.0)
    assert float(tm.measure_start_s(2)) - 1_766_000_000.0 == pytest.approx(2.0, abs=1e-5)
