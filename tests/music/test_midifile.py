"""Reading songs from MIDI files (rehearse/music/midifile.py), on every real file we have."""

from __future__ import annotations

import io
import time
import tracemalloc
import warnings
from pathlib import Path

import mido
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.music.midifile import MidiFileError, conductor_bytes, read_song, song_from_bytes
from rehearse.music.timeline import Marker, TempoMap
from tests.conftest import BUNDLED, shared_data_dir

BUNDLED_MIDI = BUNDLED / "midi"
SHARED = shared_data_dir()
SHARED_MIDI = sorted((SHARED / "midi").rglob("*.mid*")) if SHARED else []
TRUNCATED = "midly_PiDamaged_truncated.mid"


def shared_file(shared_data: Path, name: str) -> Path:
    hits = list((shared_data / "midi").rglob(name))
    assert hits, f"{name} is missing from the shared data"
    return hits[0]


def test_the_shared_midi_set_is_all_here(shared_data):
    # 10 feature files, 6 edge cases, 1 non-commercial (LICENSES.md); a smaller set would silently skip checks.
    assert len(list((shared_data / "midi").rglob("*.mid*"))) == 17


@pytest.mark.parametrize("path", SHARED_MIDI, ids=lambda p: p.name)
def test_every_shared_file_reads_or_fails_with_the_byte_offset(path):
    if path.name == TRUNCATED:
        with pytest.raises(MidiFileError, match=r"truncated at byte \d+") as err:
            read_song(path)
        assert str(path) in str(err.value) and "\n" not in str(err.value)
        return
    song = read_song(path)
    tm = song.tempo_map
    assert tm.measure_count >= 1 and tm.duration_s >= 0
    # measures run to the last event of the song
    assert tm.end_of_measures_tick >= tm.end_tick
    assert tm.measures[-1].start_tick < tm.end_tick or tm.measure_count == 1


def _normalised_for_pretty_midi(path: Path):
    """The same file with tempo and meter events moved to track 0, the only place pretty_midi reads tempo."""
    import pretty_midi

    mid = mido.MidiFile(path, clip=True)
    conductor = []
    tracks = []
    for ti, tr in enumerate(mid.tracks):
        t, keep = 0, []
        for msg in tr:
            t += msg.time
            (conductor if ti and msg.type in ("set_tempo", "time_signature") else keep).append((t, msg))
        tracks.append(keep)
    tracks[0] = sorted(tracks[0] + conductor, key=lambda e: e[0])
    for ti, events in enumerate(tracks):
        tr, now = mido.MidiTrack(), 0
        for t, m in events:
            tr.append(m.copy(time=t - now))
            now = t
        mid.tracks[ti] = tr
    buf = io.BytesIO()
    mid.save(file=buf)
    buf.seek(0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pretty_midi.PrettyMIDI(buf)


@pytest.mark.parametrize("path", [p for p in SHARED_MIDI if p.name != TRUNCATED], ids=lambda p: p.name)
def test_beats_and_downbeats_match_pretty_midi(path):
    tm = read_song(path).tempo_map
    pm = _normalised_for_pretty_midi(path)
    end = min(pm.get_end_time(), tm.duration_s) - 1e-6
    grid = tm.grid()
    # pretty_midi's beats are our pulses in compound meters (every dotted note) and our beats otherwise
    compound = np.array([tm.meter_at_measure(int(m)).numerator % 3 == 0 and tm.meter_at_measure(int(m)).numerator > 3
                         for m in grid.measure], dtype=bool)
    ours_beats = grid.seconds[(grid.level <= 1) | (~compound & (grid.level <= 2))]
    ours_down = grid.seconds[grid.level == 0]
    # pretty_midi repeats a beat when two meters share a tick; compare the distinct times
    theirs_beats = np.unique(pm.get_beats())
    theirs_down = np.unique(pm.get_downbeats())
    for ours, theirs in ((ours_beats, theirs_beats), (ours_down, theirs_down)):
        a, b = ours[ours < end], theirs[theirs < end]
        assert len(a) == len(b) and (len(a) > 0 or end <= 0)  # the SysEx test file lasts 0 s
        assert len(a) == 0 or np.max(np.abs(a - b)) < 1e-6


def test_tempo_and_meter_events_merge_from_all_tracks(shared_data):
    tm = read_song(shared_file(shared_data, "seq66_timesigs_in_many_tracks.midi")).tempo_map
    assert len(tm.meters) >= 4
    assert {(m.numerator, m.denominator) for m in tm.meters} >= {(3, 4), (6, 4), (8, 8)}
    # different meters on one tick in different tracks: the last one wins and says so
    assert any("two meters at tick 0" in w for w in tm.warnings)


def test_bach_tempo_map_and_markers(shared_data):
    tm = read_song(shared_file(shared_data, "pianomidi_bach_bwv847_markers_tempomap.mid")).tempo_map
    assert len(tm.tempos) > 400
    assert [k.text for k in tm.markers] == ["Prelude", "Presto", "Adagio", "Allegro", "Fuga", "Fine"]
    assert tm.duration_s == pytest.approx(189.8, abs=0.1)


def test_track_names_are_utf8_with_nuls_stripped(shared_data):
    song = read_song(shared_file(shared_data, "musescore_bartok_concerto_for_orchestra_1_meter_changes.mid"))
    assert any(name.startswith("B♭ Clarinet") for name in song.track_names)
    assert not any("\x00" in n or "â" in n for n in song.track_names)
    assert len(song.tempo_map.meters) >= 30


def test_cue_points_are_kept_as_cues(shared_data):
    tm = read_song(shared_file(shared_data, "madmom_piano_sample_cue_markers.mid")).tempo_map
    assert tm.markers and all(k.kind == "cue" for k in tm.markers)
    assert any("Rosegarden" in k.text for k in tm.markers)


def test_seven_eight_click_without_a_time_signature_reads_as_four_four_with_a_warning(shared_data):
    path = shared_file(shared_data, "seq66_click_7_8_no_timesig_event.midi")
    tm = read_song(path).tempo_map
    assert (tm.meters[0].numerator, tm.meters[0].denominator) == (4, 4)
    assert any("FF 58" in w and "--meter" in w for w in tm.warnings)
    fixed = read_song(path, meter=(7, 8)).tempo_map
    assert [(m.numerator, m.denominator) for m in fixed.measures] == [(7, 8)] * fixed.measure_count
    assert fixed.measures[0].duration_s == pytest.approx(1.75)
    assert not any("FF 58" in w for w in fixed.warnings)


def test_two_tempos_at_tick_zero_the_last_wins(shared_data):
    tm = read_song(shared_file(shared_data, "music21_test03_two_tempos_at_tick0.mid")).tempo_map
    assert tm.tempos[0].tick == 0 and tm.tempos[0].bpm == pytest.approx(144.0, abs=0.01)
    assert any("tick 0" in w for w in tm.warnings)


def test_bundled_first_tempo_at_tick_1920_keeps_120_bpm_before_it():
    path = BUNDLED_MIDI / "music21_test13_first_tempo_at_tick1920.mid"
    tm = read_song(path).tempo_map
    assert tm.ticks_to_seconds(1920) == pytest.approx(2.0)  # 4 quarters at the default 120 bpm
    assert tm.duration_s == pytest.approx(5762 / 480 * 0.5)
    # The file's own tempo there is also 120 bpm; make it 60 bpm to see the default really holds before it.
    mid = mido.MidiFile(path)
    for msg in mid.tracks[0]:
        if msg.type == "set_tempo":
            msg.tempo = 1_000_000
    buf = io.BytesIO()
    mid.save(file=buf)
    slow = song_from_bytes(buf.getvalue(), "slow.mid").tempo_map
    assert [(t.tick, round(t.bpm)) for t in slow.tempos] == [(0, 120), (1920, 60)]
    assert slow.ticks_to_seconds(1920) == pytest.approx(2.0)
    assert slow.ticks_to_seconds(3840) == pytest.approx(6.0)


def test_bundled_type0_tempo_steps():
    tm = read_song(BUNDLED_MIDI / "music21_test10_tempo_steps_type0.mid").tempo_map
    assert [round(t.bpm) for t in tm.tempos] == [120, 110, 90, 60]
    assert [t.tick for t in tm.tempos] == [0, 1920, 3840, 5760]  # every 4 beats at 480 ticks per beat


def test_bundled_truncated_file_names_the_file_and_offset():
    with pytest.raises(MidiFileError) as err:
        read_song(BUNDLED_MIDI / TRUNCATED)
    msg = str(err.value)
    assert TRUNCATED in msg and "byte 65536" in msg and "at byte 67" in msg


def test_type_2_is_refused_clearly():
    mid = mido.MidiFile(type=2)
    mid.tracks.append(mido.MidiTrack([mido.MetaMessage("end_of_track")]))
    buf = io.BytesIO()
    mid.save(file=buf)
    with pytest.raises(MidiFileError, match="type 2"):
        song_from_bytes(buf.getvalue(), "t2.mid")


def test_not_a_midi_file():
    with pytest.raises(MidiFileError, match="not a Standard MIDI File"):
        song_from_bytes(b"RIFF....WAVEfmt ", "song.wav")


def test_huge_length_field_does_not_allocate():
    data = bytearray((BUNDLED_MIDI / "music21_test10_tempo_steps_type0.mid").read_bytes())
    data[18:22] = (2**31).to_bytes(4, "big")  # the MTrk length
    tracemalloc.start()
    with pytest.raises(MidiFileError, match="declares 2147483648 bytes"):
        song_from_bytes(bytes(data), "huge.mid")
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 10 * 1024 * 1024


@pytest.mark.parametrize("path", [p for p in SHARED_MIDI if p.name != TRUNCATED] or
                         [p for p in BUNDLED_MIDI.glob("*.mid") if p.name != TRUNCATED], ids=lambda p: p.name)
def test_conductor_track_reads_back_to_the_same_timeline(path):
    tm = read_song(path).tempo_map
    back = song_from_bytes(conductor_bytes(tm), "conductor.mid").tempo_map
    assert back == tm


def test_conductor_track_keeps_grouping_and_unicode_markers():
    tm = TempoMap.from_events(480, [(0, 600_000)], [(0, 7, 8, (3, 2, 2))],
                              [Marker("marker", "Refrain ♪ é", 0), Marker("suggestion", "section B?", 960),
                               Marker("cue", "lights", 1920)], end_tick=480 * 14)
    back = song_from_bytes(conductor_bytes(tm), "c.mid").tempo_map
    assert back == tm and back.meters[0].grouping == (3, 2, 2) and back.markers[0].text == "Refrain ♪ é"
    assert [k.kind for k in back.markers] == ["marker", "suggestion", "cue"]


def _seeds() -> list[bytes]:
    return [p.read_bytes() for p in sorted(BUNDLED_MIDI.glob("*.mid")) if p.name != TRUNCATED]


@settings(max_examples=300, deadline=2000, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.data())
def test_fuzz_mutated_real_midi_gives_only_the_documented_error(data):
    seed = bytearray(data.draw(st.sampled_from(_seeds())))
    for _ in range(data.draw(st.integers(1, 8))):
        kind = data.draw(st.sampled_from(["flip", "cut", "insert", "length"]))
        pos = data.draw(st.integers(0, max(0, len(seed) - 1)))
        if kind == "flip" and seed:
            seed[pos] = data.draw(st.integers(0, 255))
        elif kind == "cut":
            seed = seed[:pos]
        elif kind == "insert":
            seed[pos:pos] = data.draw(st.binary(min_size=1, max_size=16))
        elif len(seed) >= pos + 4:
            seed[pos:pos + 4] = data.draw(st.sampled_from([2**31, 2**32 - 1, 0, 1_000_000])).to_bytes(4, "big")
    t0 = time.perf_counter()
    try:
        song = song_from_bytes(bytes(seed), "fuzz.mid")
        assert song.tempo_map.measure_count >= 1
    except MidiFileError as exc:
        assert str(exc).startswith("fuzz.mid: ") and "\n" not in str(exc)
    assert time.perf_counter() - t0 < 2.0
