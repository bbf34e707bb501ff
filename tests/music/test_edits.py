"""The musician's loop: edits in measures (rehearse/music/edits.py)."""

from __future__ import annotations

import pytest

from rehearse.music.edits import (
    EditError,
    EditMap,
    align_measures,
    apply_edit,
    apply_edit_mapped,
    apply_edits,
    apply_edits_mapped,
    change_list,
)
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


# -- the edit map: where each old measure (and beat) lands ------------------------------------------------


def test_adding_measures_maps_every_later_measure_two_on(song):
    new, _, emap = apply_edit_mapped(song, "add 2 measures to section 'chorus'")
    assert emap.how == "edits" and emap.old_count == 24 and emap.new_count == 26
    assert [emap.measure(m) for m in (1, 20)] == [1, 20]  # up to the chorus's end nothing moves
    assert [emap.measure(m) for m in (21, 24)] == [23, 26]
    assert emap.inserted() == [21, 22] and emap.cut() == []
    assert emap.position(21, 2.5) == (23, 2.5)


def test_removing_measures_cuts_them_and_pulls_the_rest_back(song):
    _, _, emap = apply_edit_mapped(song, "remove 3 measures from section 'chorus'")
    assert emap.cut() == [18, 19, 20]
    assert emap.position(19, 1.0) is None
    assert emap.measure(21) == 18 and emap.next_kept(18) == 18


def test_a_remetered_measure_scales_its_beats(song):
    _, _, emap = apply_edit_mapped(song, "make measures 17-20 3/4")
    assert emap.position(17, 3.0) == (17, 2.5)  # beat 3 of 4 is half way: beat 2.5 of 3
    assert emap.position(21, 2.0) == (21, 2.0)


def test_maps_compose_like_the_edits():
    a = EditMap((1, 2, 5, 6), (1.0,) * 4, 6)  # two measures added after measure 2
    b = EditMap((1, None, 2, 3, 4, 5), (1.0,) * 6, 5)  # then measure 2 cut
    assert a.then(b).target == (1, None, 4, 5)
    assert EditMap.identity(4).then(a) == a


EDIT_LISTS = [
    ["add 2 measures to section 'verse'"],
    ["remove 3 measures from section 'chorus'"],
    ["add 2 measures to section 'verse'", "remove 3 measures from section 'chorus'"],
    ["add 3 measures to section 'outro'", "remove 2 measures from section 'intro'", "make measures 5-6 3/4"],
    ["add cue 'hit' at measure 14 beat 3", "add 1 measure to section 'verse'", "make measures 15-16 6/8"],
]


@pytest.mark.parametrize("edits", EDIT_LISTS)
def test_the_composed_map_takes_every_marker_where_the_new_song_has_it(song, edits):
    marked, _ = apply_edit(song, "add cue 'hit' at measure 14 beat 3") if "hit" not in str(edits) else (song, "")
    new, _, emap = apply_edits_mapped(marked, edits)
    old_at = {k.text: marked.ticks_to_measure_beat(k.tick) for k in marked.markers}
    new_at = {k.text: new.ticks_to_measure_beat(k.tick) for k in new.markers}
    for text, (m, b) in old_at.items():
        assert emap.position(m, b) == pytest.approx(new_at[text]), text


@pytest.mark.parametrize("edits", EDIT_LISTS)
def test_aligning_the_two_songs_finds_the_edit_map(song, edits):
    new, _, emap = apply_edits_mapped(song, edits)
    aligned = align_measures(song, new)
    assert aligned.how == "aligned"
    assert aligned.target == emap.target and aligned.scale == pytest.approx(emap.scale)


def test_a_song_aligned_with_itself_is_unchanged(song):
    assert align_measures(song, song).target == EditMap.identity(song.measure_count).target
