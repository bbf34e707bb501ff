"""Click tracks (rehearse/music/click.py): MIDI on channel 10 and WAV onsets on the right sample."""

from __future__ import annotations

import io
import wave

import mido
import numpy as np
import pytest

from rehearse.music.click import SAMPLE_RATE, click_audio, click_midi_bytes, click_onsets, click_track, wav_bytes
from rehearse.music.midifile import read_tempo_map, song_from_bytes
from rehearse.music.timeline import TempoMap
from tests.conftest import BUNDLED


def detected_onsets(samples: np.ndarray) -> np.ndarray:
    """Independent onset finder: the first non-zero sample after at least 16 silent (zero) samples."""
    nz = np.flatnonzero(samples != 0)
    if len(nz) == 0:
        return nz
    gaps = np.diff(nz) > 16
    return np.concatenate([nz[:1], nz[1:][gaps]])


def test_midi_click_has_accented_downbeats_on_channel_10_and_follows_meter_changes():
    tm = TempoMap.from_events(480, [(0, 500_000), (1920 * 2, 400_000)], [(0, 4, 4), (1920 * 2, 3, 4)],
                              end_tick=1920 * 2 + 1440 * 2)
    data = click_midi_bytes(click_track(tm))
    mid = mido.MidiFile(file=io.BytesIO(data))
    notes = []
    for tr in mid.tracks:
        t = 0
        for msg in tr:
            t += msg.time
            if msg.type == "note_on" and msg.velocity > 0:
                notes.append((t, msg.channel, msg.note, msg.velocity))
    assert {n[1] for n in notes} == {9}
    assert [n[0] for n in notes] == [0, 480, 960, 1440, 1920, 2400, 2880, 3360, 3840, 4320, 4800, 5280, 5760, 6240]
    downbeats = [n for n in notes if n[0] in (0, 1920, 3840, 5280)]
    others = [n for n in notes if n not in downbeats]
    assert all(d[3] > o[3] for d in downbeats for o in others)
    assert song_from_bytes(data, "click.mid").tempo_map == tm  # the click carries the song's conductor track


def test_count_in_puts_measure_one_after_it():
    tm = TempoMap.constant(120, (4, 4), measures=2)
    track = click_track(tm, count_in=2)
    assert track.tempo_map.measure_count == 4
    assert len(track.grid.ticks) == 16
    assert track.grid.seconds[8] == pytest.approx(4.0)


def test_wav_is_48k_and_every_click_starts_on_the_nearest_sample():
    tm = read_tempo_map(BUNDLED / "midi" / "music21_test09_6-8_tempo_changes.mid")
    track = click_track(tm, count_in=1, subdivide=1)
    audio = click_audio(track)
    with wave.open(io.BytesIO(wav_bytes(audio)), "rb") as w:
        assert (w.getframerate(), w.getnchannels(), w.getsampwidth()) == (48_000, 1, 2)
        pcm = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(np.float64) / 32767
    expected = np.rint((track.grid.seconds - track.tempo_map.offset_s) * SAMPLE_RATE).astype(np.int64)
    assert np.array_equal(click_onsets(track), expected)
    assert np.array_equal(detected_onsets(pcm), expected)
    # the expressive tempo changes are followed: the beat spacing is not constant
    assert len(set(np.diff(expected))) > 1


def test_audio_accents_follow_the_grouping():
    tm = TempoMap.constant(120, (7, 8), measures=1, grouping=(2, 2, 3))
    track = click_track(tm)
    audio = click_audio(track)
    peaks = np.array([np.max(np.abs(audio[o:o + 200])) for o in click_onsets(track)])
    # downbeat loudest; pulse starts (beats 3 and 5) louder than the other beats
    assert peaks[0] > peaks[2] > peaks[1]
    assert peaks[4] > peaks[3] and peaks[4] > peaks[6]


def test_subdivisions_are_quieter_and_in_between():
    tm = TempoMap.constant(100, (4, 4), measures=1)
    track = click_track(tm, subdivide=2)
    assert len(track.grid.ticks) == 8
    assert list(track.grid.level) == [0, 3, 1, 3, 1, 3, 1, 3]  # in 4/4 every beat starts a pulse
    onsets = detected_onsets(click_audio(track))
    assert len(onsets) == 8
