"""rehearse/library/importing.py: the clock of a take danced to a click, or to the beat found in its motion."""

from __future__ import annotations

import pytest

from rehearse.library.importing import ClickTiming, take_clock
from tests.motion.test_kinematic_beats import synthetic


def test_a_click_take_gets_a_steady_tempo_map_long_enough_for_the_whole_take():
    motion = synthetic(0.5, 0.1, seconds=7.0)
    tm, start, clock = take_clock(motion, ClickTiming(meter=(3, 4), bpm=120.0, offset_s=-0.8))
    assert start == -0.8
    assert clock == {"bpm": 120.0, "meter": "3/4", "offset_s": -0.8}
    assert tm.measure_start_s(2) - tm.measure_start_s(1) == pytest.approx(1.5)  # 3 quarters at 120 bpm
    assert tm.measure_start_s(tm.measure_count) >= motion.duration_s + 0.8  # no frame falls past the map


def test_a_detected_beat_counts_the_meters_pulse_and_places_the_take_by_its_phase():
    motion = synthetic(0.625, 0.3)  # 96 pulses a minute, the first low 0.3 s in
    tm, start, clock = take_clock(motion, ClickTiming(meter=(6, 8), detect_beat=True))
    assert clock["detected"] and clock["confidence"] > 0.8
    assert clock["bpm"] == pytest.approx(48.0, rel=0.02)  # eighths at 96: 48 quarter notes a minute
    assert (-start - 0.3 + 0.3125) % 0.625 - 0.3125 == pytest.approx(0.0, abs=0.03)
    assert tm.measure_start_s(2) - tm.measure_start_s(1) == pytest.approx(6 * 0.625, rel=0.02)


def test_a_click_needs_its_tempo_and_offset_unless_the_beat_is_found():
    with pytest.raises(ValueError, match="bpm and offset_s"):
        take_clock(synthetic(0.5, 0.1, seconds=2.0), ClickTiming(bpm=120.0))
