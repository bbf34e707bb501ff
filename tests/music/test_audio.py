"""Decoding recordings (rehearse/music/audio.py): formats, and one-line errors for bad input."""

from __future__ import annotations

import subprocess

import numpy as np
import pytest
import soundfile as sf
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rehearse.music.audio import ANALYSIS_SR, AudioError, load_audio, loudest_second_dbfs
from rehearse.music.click import click_audio, click_track
from rehearse.music.timeline import TempoMap
from tests.conftest import require_program


def click_samples(bpm: float = 120.0, measures: int = 4, sr: int = 44_100) -> np.ndarray:
    return click_audio(click_track(TempoMap.constant(bpm, (4, 4), measures)), sr)


def first_onset_s(y: np.ndarray, sr: int) -> float:
    return float(np.flatnonzero(np.abs(y) > 0.05)[0] / sr)


@pytest.mark.parametrize("suffix,subtype", [(".wav", "PCM_16"), (".flac", "PCM_16"), (".ogg", "VORBIS")])
def test_soundfile_formats_decode_to_mono_at_the_analysis_rate(tmp_path, suffix, subtype):
    y = click_samples()
    stereo = np.stack([y, 0.5 * y], axis=1)
    path = tmp_path / f"click{suffix}"
    sf.write(str(path), stereo, 44_100, subtype=subtype)
    audio = load_audio(path)
    assert audio.sr == ANALYSIS_SR
    assert audio.duration_s == pytest.approx(len(y) / 44_100, abs=0.01)
    # the clicks are on the beats of 120 bpm: every 0.5 s, after resampling too
    env = np.abs(audio.samples)
    onsets = np.flatnonzero((env[1:] > 0.05) & (np.maximum.accumulate(env[:-1]) >= 0))[:1]
    assert onsets[0] / ANALYSIS_SR < 0.01
    half = int(0.5 * ANALYSIS_SR)
    assert env[half - 50: half + 200].max() > 0.2 and env[half - 400: half - 100].max() < 0.01


def test_mp3_decodes_through_ffmpeg(tmp_path):
    ffmpeg = require_program("ffmpeg")
    wav = tmp_path / "click.wav"
    sf.write(str(wav), click_samples(), 44_100)
    mp3 = tmp_path / "click.mp3"
    subprocess.run([ffmpeg, "-v", "error", "-y", "-i", str(wav), str(mp3)], check=True)
    a, b = load_audio(wav), load_audio(mp3)
    assert b.duration_s == pytest.approx(a.duration_s, abs=0.1)  # MP3 pads a frame or two
    assert loudest_second_dbfs(b) == pytest.approx(loudest_second_dbfs(a), abs=1.5)


def test_missing_unsupported_and_garbage_files_give_one_line_errors(tmp_path):
    with pytest.raises(AudioError, match="no such file"):
        load_audio(tmp_path / "nope.wav")
    txt = tmp_path / "song.txt"
    txt.write_text("la la la")
    with pytest.raises(AudioError, match="not an audio format"):
        load_audio(txt)
    bad = tmp_path / "song.wav"
    bad.write_bytes(b"RIFF\x00\x00\x00\x00WAVEjunkjunkjunk")
    with pytest.raises(AudioError, match="not a readable WAV file") as exc:
        load_audio(bad)
    assert "\n" not in str(exc.value)


def test_garbage_mp3_gives_the_ffmpeg_error_in_one_line(tmp_path):
    require_program("ffmpeg")
    bad = tmp_path / "song.mp3"
    bad.write_bytes(b"\x00" * 1000)
    with pytest.raises(AudioError, match="ffmpeg cannot decode it") as exc:
        load_audio(bad)
    assert "\n" not in str(exc.value)


def test_silence_and_too_short_are_refused(tmp_path):
    quiet = tmp_path / "quiet.wav"
    sf.write(str(quiet), np.full(44_100 * 5, 1e-5, dtype=np.float32), 44_100)
    with pytest.raises(AudioError, match="silent"):
        load_audio(quiet)
    short = tmp_path / "short.wav"
    sf.write(str(short), click_samples(measures=1)[: 44_100 * 2], 44_100)
    with pytest.raises(AudioError, match=r"only 2\.0 s of audio; at least 5 s"):
        load_audio(short, min_seconds=5)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=2000),
                      st.binary(max_size=200).map(lambda b: b"RIFF\x24\x00\x00\x00WAVEfmt " + b)))
def test_fuzz_random_bytes_named_wav_give_only_audio_error(tmp_path, data):
    path = tmp_path / "fuzz.wav"
    path.write_bytes(data)
    try:
        audio = load_audio(path)
    except AudioError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc)
    else:  # a few random headers are valid WAVs: then the samples must be usable
        assert audio.samples.dtype == np.float32 and np.all(np.isfinite(audio.samples))


# -- the recording as the show clock (rehearse/music/playback.py) --------------------------------


def test_playback_position_follows_the_dac_time_not_the_callback_time():
    from rehearse.music.playback import PlaybackPosition

    pos = PlaybackPosition(48_000)
    pos.playing = True
    # the callback runs at stream time 10.0 (monotonic 100.0) for samples 0.. heard 50 ms later
    pos.report(0, dac_time=10.05, stream_time=10.0, mono_now=100.0)
    assert pos.now(100.05) == pytest.approx(0.0)
    assert pos.now(100.25) == pytest.approx(0.2)
    assert pos.wall_at(1.0) == pytest.approx(101.05)
    # the next buffer (1024 samples later) arrives 1 ms late: the clock does not jump
    pos.report(1024, dac_time=10.05 + 1024 / 48_000, stream_time=10.0 + 1024 / 48_000 + 0.001,
               mono_now=100.0 + 1024 / 48_000 + 0.001)
    assert pos.now(100.25) == pytest.approx(0.2, abs=1e-9)
    pos.playing = False
    assert pos.now(200.0) == pytest.approx(1024 / 48_000) and pos.wall_at(5.0) is None


def test_playback_clock_plays_where_there_is_an_output_device():
    from rehearse.music.playback import PlaybackClock, PlaybackError, output_available

    audio = load_audio_from(click_samples(measures=2, sr=48_000), 48_000)
    if not output_available():
        with pytest.raises(PlaybackError, match="no output device|PortAudio is missing"):
            PlaybackClock(audio)
        pytest.skip("no audio output device here (the clock refuses cleanly, checked above)")
    import time

    clock = PlaybackClock(audio)
    try:
        clock.start()
        time.sleep(0.5)
        t = time.monotonic()
        assert 0.3 < clock.now(t) < 0.6
        assert clock.wall_at(clock.now(t) + 0.1) == pytest.approx(t + 0.1, abs=0.01)
    finally:
        clock.close()


def load_audio_from(samples: np.ndarray, sr: int):
    from rehearse.music.audio import Audio

    return Audio(samples.astype(np.float32), sr, "click")


def test_aac_decodes_and_mux_puts_the_recording_under_a_preview(tmp_path):
    ffmpeg = require_program("ffmpeg")
    import json

    from rehearse.music.audio import mux_audio

    wav = tmp_path / "click.wav"
    y = click_samples(measures=3)
    sf.write(str(wav), y, 44_100)
    m4a = tmp_path / "click.m4a"
    subprocess.run([ffmpeg, "-v", "error", "-y", "-i", str(wav), "-c:a", "aac", str(m4a)], check=True)
    assert load_audio(m4a).duration_s == pytest.approx(len(y) / 44_100, abs=0.1)
    video = tmp_path / "preview.mp4"
    subprocess.run([ffmpeg, "-v", "error", "-y", "-f", "lavfi", "-i", "testsrc2=size=160x120:rate=25:duration=4",
                    "-c:v", "libx264", "-pix_fmt", "yuv420p", str(video)], check=True)
    out = mux_audio(video, wav, tmp_path / "with_sound.mp4", offset_s=1.0)
    probe = subprocess.run(["ffprobe", "-v", "error", "-show_streams", "-of", "json", str(out)],
                           capture_output=True, check=True)
    kinds = {s["codec_type"]: s for s in json.loads(probe.stdout)["streams"]}
    assert set(kinds) == {"video", "audio"} and kinds["audio"]["codec_name"] == "aac"
    # the sound starts 1 s into the clicks: 6 s of clicks minus 1 s, under 4 s of picture -> 4 s
    assert float(kinds["audio"]["duration"]) == pytest.approx(4.0, abs=0.15)
    heard = load_audio(out)
    assert heard.duration_s == pytest.approx(4.0, abs=0.15)


def test_midi_renders_to_mono_and_a_bad_soundfont_or_midi_is_one_line(tmp_path):
    """fluidsynth renders a song; a soundfont it cannot open gives silence and exit status 0 on its own, so it is
    refused before fluidsynth runs (a MIDI song never becomes a silent recording reported as fine); what fluidsynth
    says when it fails spans lines, and comes out as one."""
    require_program("fluidsynth")
    from rehearse.music.audio import render_midi_to_wav
    from rehearse.music.click import click_midi_bytes

    mid = tmp_path / "click.mid"
    mid.write_bytes(click_midi_bytes(click_track(TempoMap.constant(120.0, (4, 4), 1))))  # 4 clicks in 2 s
    y, sr = sf.read(str(render_midi_to_wav(mid, tmp_path / "click.wav", 22_050, seconds=1.5)), always_2d=True)
    assert sr == 22_050 and y.shape[1] == 1 and len(y) == int(1.5 * sr) and np.abs(y).max() > 0.05
    with pytest.raises(AudioError, match=r"soundfont .*nope\.sf2: no such file"):
        render_midi_to_wav(mid, tmp_path / "silent.wav", 22_050, soundfont=str(tmp_path / "nope.sf2"))
    assert not (tmp_path / "silent.wav").exists()
    with pytest.raises(AudioError, match="missing.mid: fluidsynth could not render it") as exc:
        render_midi_to_wav(tmp_path / "missing.mid", tmp_path / "none.wav", 22_050)
    assert "\n" not in str(exc.value) and not (tmp_path / "none.wav").exists()
