"""The musician's loop: edits in measures (rehearse/music/edits.py)."""

from __future__ import annotations

import pytest

from rehearse.music.edits import EditError, apply_edit, apply_edits, change_list
from rehearse.music.midifile import conductor_bytes, read_tempo_map, song_from_bytes
from rehearse.music.tempofile import tempo_map_from_sections
from tests.conftest import BUNDLED


@pytest.fixture
def song():
    """Three sections with a tempo change inside the chorus and a hit marker."""
    return tempo_map_from_sections([
        {"name": "intro", "bpm": 100, "meter": "4/4", "measures": 4},
        {"name": "verse", "bpm": 120, "meter": "4/4", "measures": 8},
        {"name": "chorus", "bpm": 125, "meter": "4/4", "measures": 8},
        {"name": "outro", "bpm": 96, "meter": "3/4", "measures": 4},
    ], ticks_per_beat=480)


def measure_of(tm, text):
    k = next(k for k in tm.markers if k.text == text)
    return tm.ticks_to_measure_beat(k.tick)


def test_add_measures_to_a_section_shifts_everything_after_it(song):
    new, note = apply_edit(song, "add 2 measures to section 'chorus'")
    assert new.measure_count == song.measure_count + 2
    assert measure_of(new, "outro") == (23, 1.0)  # was 21
    assert [m.bpm for m in new.measures[19:22]] == pytest.approx([125, 125, 125])  # the new ones take the chorus tempo
    assert new.measures[22].numerator == 3
    assert "2 measures" in note and "chorus" in note and "measure 23" in note


def test_remove_measures_keeps_the_following_tempo(song):
    new, _ = apply_edit(song, "remove 3 measures from section 'verse'")
    assert measure_of(new, "chorus") == (10, 1.0)
    assert new.measures[9].bpm == pytest.approx(125)
    assert new.measures[8].bpm == pytest.approx(120)


def test_make_measures_another_meter(song):
    new, note = apply_edit(song, "make measures 17-20 3/4")
    assert [m.numerator for m in new.measures[14:20]] == [4, 4, 3, 3, 3, 3]
    assert new.measure_count == song.measure_count
    assert measure_of(new, "outro") == (21, 1.0)
    assert new.measure_start_s(21) < song.measure_start_s(21)  # four beats shorter
    assert "17-20 3/4" in note and "4/4" in note


def test_make_measures_with_a_grouping(song):
    new, _ = apply_edit(song, "make measure 2 7/8 grouping 3+2+2")
    assert new.measures[1].grouping == (3, 2, 2) and new.measures[2].numerator == 4


def test_move_and_add_markers(song):
    new, note = apply_edit(song, "add marker 'hit' at measure 10 beat 3")
    assert measure_of(new, "hit") == (10, 3.0)
    moved, note = apply_edit(new, "move marker 'hit' to measure 15 beat 2")
    assert measure_of(moved, "hit") == (15, 2.0)
    assert "from measure 10 beat 3 to measure 15 beat 2" in note


def test_set_tempo(song):
    new, _ = apply_edit(song, "set tempo 140 at measure 7")
    assert new.measures[6].bpm == pytest.approx(140, abs=0.01)
    assert new.measures[5].bpm == pytest.approx(120)


def test_edited_song_writes_a_conductor_track_that_reads_back_exactly(song):
    new, notes = apply_edits(song, ["add 2 measures to section 'chorus'", "make measures 17-20 3/4",
                                    "move marker 'outro' to measure 24 beat 2", "add cue 'lights' at measure 3"])
    back = song_from_bytes(conductor_bytes(new), "new.mid").tempo_map
    assert back == new
    text = change_list(song, new, notes, "song.mid")
    assert text.count("\n1. ") + text.count("\n2. ") + text.count("\n3. ") + text.count("\n4. ") == 4
    assert "Before: 24 measures" in text and "After: 26 measures" in text


def test_tempos_that_midi_cannot_hold_are_rounded_to_whole_microseconds_first():
    from rehearse.music.midifile import quantized_for_midi

    odd = tempo_map_from_sections([{"name": "a", "bpm": 126, "measures": 2}], ticks_per_beat=480)
    q = quantized_for_midi(odd)
    assert q.tempos[0].us_per_quarter == 476190 and q.tempos[0].us_per_quarter != odd.tempos[0].us_per_quarter
    assert song_from_bytes(conductor_bytes(q), "q.mid").tempo_map == q


def test_edits_on_a_real_midi_song():
    tm = read_tempo_map(BUNDLED / "midi" / "music21_test09_6-8_tempo_changes.mid")
    new, _ = apply_edits(tm, ["add 4 measures to section 'Allegro'", "make measures 1-2 9/8"])
    assert new.measure_count == tm.measure_count + 4
    assert new.measures[0].numerator == 9 and new.measures[0].grouping == (3, 3, 3)
    assert song_from_bytes(conductor_bytes(new), "x.mid").tempo_map == new


@pytest.mark.parametrize("edit, message", [
    ("add 2 measures to section 'chrous'", "did you mean 'chorus'"),
    ("make measures 5-3 3/4", "backwards"),
    ("make measures 3-4 3/5", "power of two"),
    ("make measure 99 3/4", "outside the song"),
    ("move marker 'hit' to measure 3", "no marker 'hit'"),
    ("add marker 'x' at measure 2 beat 9", "not a beat"),
    ("remove 8 measures from section 'verse'", "expected to remove 1..7"),
    ("dance more", "not an edit I know"),
])
def test_bad_edits_say_what_was_expected(song, edit, message):
    with pytest.raises(EditError, match=message) as err:
        apply_edit(song, edit)
    assert "\n" not in str(err.value) and edit in str(err.value)
