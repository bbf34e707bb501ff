"""The recording as the show clock without an output device: the silent (null-device) clock advances by
the recording's sample position in real time, locates, stops, and ends with the recording."""

from __future__ import annotations

import time

import numpy as np
import pytest
import soundfile as sf

from rehearse.music.audio import Audio, AudioError
from rehearse.music.playback import PlaybackError, SilentPlaybackClock, output_available, recording_clock


def tone(seconds: float, sr: int = 22_050) -> Audio:
    t = np.arange(int(seconds * sr)) / sr
    return Audio((0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32), sr, "tone")


def test_silent_clock_follows_the_sample_position_in_real_time():
    clock = SilentPlaybackClock(tone(3.0))
    try:
        assert clock.now(time.monotonic()) == 0.0 and not clock.running
        t0 = time.monotonic()
        clock.start()
        time.sleep(0.5)
        t = time.monotonic()
        assert clock.now(t) == pytest.approx(t - t0, abs=0.03)
        # the samples handed out so far are where the clock is, to one buffer
        assert abs(clock._next / 22_050 - clock.now(t)) <= 2 * 512 / 22_050
        assert clock.wall_at(clock.now(t) + 0.2) == pytest.approx(t + 0.2, abs=1e-6)
        assert clock.health.sent >= int(0.45 * 22_050 / 512) and clock.health.state == "ok"
    finally:
        clock.close()


def test_silent_clock_locates_stops_and_ends_with_the_recording():
    clock = SilentPlaybackClock(tone(1.0))
    try:
        clock.locate(0.6)
        clock.start()
        time.sleep(0.1)
        assert clock.now(time.monotonic()) == pytest.approx(0.7, abs=0.03)
        clock.stop()
        held = clock.now(time.monotonic())
        time.sleep(0.1)
        assert clock.now(time.monotonic()) == pytest.approx(held, abs=1e-9) and not clock.running
        clock.start()  # carries on from where it stopped, to the end of the recording
        deadline = time.monotonic() + 2.0
        while clock.running and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not clock.running and clock.finished and clock.health.state == "off"
        assert clock.now(time.monotonic()) == pytest.approx(1.0, abs=512 / 22_050)
        assert clock.wall_at(0.5) is None
        with pytest.raises(PlaybackError, match="own speed"):
            clock.set_rate(1.5)
    finally:
        clock.close()


def test_recording_clock_opens_a_wav_and_refuses_what_is_not_a_song(tmp_path):
    wav = tmp_path / "song.wav"
    sf.write(str(wav), tone(1.0, 44_100).samples, 44_100)
    clock = recording_clock(wav, silent=True)
    assert isinstance(clock, SilentPlaybackClock) and clock.audio.duration_s == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(AudioError, match="no such file"):
        recording_clock(tmp_path / "missing.wav", silent=True)
    (tmp_path / "notes.txt").write_text("la la")
    with pytest.raises(AudioError, match="not a recording or a MIDI file"):
        recording_clock(tmp_path / "notes.txt", silent=True)
    if not output_available():  # the audible clock says what to do instead
        with pytest.raises(PlaybackError, match="audio-silent"):
            recording_clock(wav)


def test_recording_clock_of_a_midi_song_plays_its_fluidsynth_rendering(tmp_path):
    from rehearse.music.midifile import read_tempo_map
    from tests.conftest import BUNDLED, require_program

    require_program("fluidsynth")
    mid = BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"
    clock = recording_clock(mid, silent=True, work_dir=tmp_path)
    assert (tmp_path / (mid.stem + ".wav")).is_file()
    # the rendering holds the whole song, from sample 0: song seconds are the MIDI's seconds
    y = np.abs(clock.audio.samples)
    loud = np.flatnonzero(y > 0.05 * y.max()) / clock.audio.sr
    end_s = float(read_tempo_map(mid).measure_start_s(17))
    assert loud[0] < 0.05 and end_s - 1.0 < loud[-1] < end_s + 2.0


def test_recording_clock_of_a_midi_song_leaves_no_rendering_behind(tmp_path, monkeypatch):
    import tempfile

    from tests.conftest import BUNDLED, require_program

    require_program("fluidsynth")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where a default work folder would go
    clock = recording_clock(BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid", silent=True)
    assert clock.audio.duration_s > 10 and np.abs(clock.audio.samples).max() > 0.05  # played from memory
    assert list(tmp_path.iterdir()) == []  # the temporary rendering is gone
