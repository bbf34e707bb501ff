"""The recording as the show clock from a song file (rehearse/cues/playback.py): recording_clock opens a WAV
or a MIDI song's fluidsynth rendering, refuses what is not a song, and the clocks it builds from decoded audio
answer with PlaybackError (a RehearseError: one line on the command line).  The device side is tested in
tests/drivers/test_audio_out.py."""

from __future__ import annotations

import tempfile

import numpy as np
import pytest
import soundfile as sf

from rehearse.cues.playback import PlaybackClock, PlaybackError, SilentPlaybackClock, output_available, recording_clock
from rehearse.errors import RehearseError
from rehearse.music.audio import Audio, AudioError
from rehearse.music.midifile import read_tempo_map
from tests.conftest import BUNDLED, require_program

GROOVE = BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"


def tone(seconds: float, sr: int = 22_050) -> Audio:
    t = np.arange(int(seconds * sr)) / sr
    return Audio((0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32), sr, "tone")


def test_recording_clock_opens_a_wav_and_refuses_what_is_not_a_song(tmp_path):
    wav = tmp_path / "song.wav"
    sf.write(str(wav), tone(1.0, 44_100).samples, 44_100)
    clock = recording_clock(wav, silent=True)
    assert isinstance(clock, SilentPlaybackClock) and len(clock.samples) / clock.sr == pytest.approx(1.0, abs=1e-3)
    with pytest.raises(AudioError, match="no such file"):
        recording_clock(tmp_path / "missing.wav", silent=True)
    (tmp_path / "notes.txt").write_text("la la")
    with pytest.raises(AudioError, match="not a recording or a MIDI file"):
        recording_clock(tmp_path / "notes.txt", silent=True)
    if not output_available():  # the audible clock says what to do instead
        with pytest.raises(PlaybackError, match="audio-silent"):
            recording_clock(wav)


def test_the_clocks_of_decoded_audio_refuse_in_rehearse_errors():
    """What the driver refuses reaches the commands as a PlaybackError, which they print in one line."""
    clock = SilentPlaybackClock(tone(0.5))
    try:
        with pytest.raises(PlaybackError, match="own speed") as exc:
            clock.set_rate(1.5)
        assert isinstance(exc.value, RehearseError)
    finally:
        clock.close()
    if output_available():
        PlaybackClock(tone(0.5, 44_100)).close()
    else:
        with pytest.raises(PlaybackError, match="no output device|PortAudio is missing"):
            PlaybackClock(tone(0.5, 44_100))


def test_recording_clock_of_a_midi_song_plays_its_fluidsynth_rendering(tmp_path):
    require_program("fluidsynth")
    clock = recording_clock(GROOVE, silent=True, work_dir=tmp_path)
    assert (tmp_path / (GROOVE.stem + ".wav")).is_file()
    # the rendering holds the whole song, from sample 0: song seconds are the MIDI's seconds
    y = np.abs(clock.samples)
    loud = np.flatnonzero(y > 0.05 * y.max()) / clock.sr
    end_s = float(read_tempo_map(GROOVE).measure_start_s(17))
    assert loud[0] < 0.05 and end_s - 1.0 < loud[-1] < end_s + 2.0


def test_recording_clock_of_a_midi_song_leaves_no_rendering_behind(tmp_path, monkeypatch):
    require_program("fluidsynth")
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where a default work folder would go
    clock = recording_clock(GROOVE, silent=True)
    assert len(clock.samples) / clock.sr > 10 and np.abs(clock.samples).max() > 0.05  # played from memory
    assert list(tmp_path.iterdir()) == []  # the temporary rendering is gone
