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


def encoded(tmp_path, y: np.ndarray, suffix: str, *codec: str):
    """``y`` (44.1 kHz) written as WAV and encoded to ``suffix`` by the ffmpeg program (an outside encoder)."""
    ffmpeg = require_program("ffmpeg")
    wav = tmp_path / "click.wav"
    sf.write(str(wav), y, 44_100)
    out = tmp_path / f"click{suffix}"
    subprocess.run([ffmpeg, "-v", "error", "-y", "-i", str(wav), *codec, str(out)], check=True)
    return wav, out


@pytest.mark.parametrize("suffix,codec", [(".mp3", ()), (".m4a", ("-c:a", "aac")), (".opus", ("-c:a", "libopus"))])
def test_compressed_recordings_decode_in_process_with_no_ffmpeg_program(tmp_path, monkeypatch, suffix, codec):
    """MP3, AAC and Opus decode through PyAV (FFmpeg's libraries in this process): the same clicks at the same
    times as the WAV they were encoded from, at the analysis rate, with no ffmpeg on PATH."""
    wav, comp = encoded(tmp_path, click_samples(), suffix, *codec)
    monkeypatch.setenv("PATH", str(tmp_path))  # no programs: decoding must not run one
    a, b = load_audio(wav), load_audio(comp)
    assert b.sr == ANALYSIS_SR and b.samples.dtype == np.float32
    assert b.duration_s == pytest.approx(a.duration_s, abs=0.1)  # encoders pad a frame or two
    assert loudest_second_dbfs(b) == pytest.approx(loudest_second_dbfs(a), abs=1.5)
    # every click where the WAV has it (a codec's delay is at most a few ms once the decoder drops its padding)
    lag = np.argmax(np.correlate(np.abs(b.samples[:ANALYSIS_SR]), np.abs(a.samples[:ANALYSIS_SR // 2]), "valid"))
    assert lag / ANALYSIS_SR < 0.03
    assert load_audio(comp, max_seconds=1.0).duration_s == pytest.approx(1.0, abs=0.01)


def test_a_video_without_sound_says_so(tmp_path):
    ffmpeg = require_program("ffmpeg")
    video = tmp_path / "silent.mp4"
    subprocess.run([ffmpeg, "-v", "error", "-y", "-f", "lavfi", "-i", "testsrc2=size=64x48:rate=25:duration=1",
                    "-c:v", "libx264", "-pix_fmt", "yuv420p", str(video)], check=True)
    with pytest.raises(AudioError, match="silent.mp4: holds no audio stream"):
        load_audio(video)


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


def test_garbage_mp3_gives_one_line_naming_the_file(tmp_path):
    bad = tmp_path / "song.mp3"
    bad.write_bytes(b"\x00" * 1000)
    with pytest.raises(AudioError, match="not a readable MP3 file") as exc:
        load_audio(bad)
    assert str(exc.value).startswith(str(bad)) and "\n" not in str(exc.value)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.one_of(st.binary(max_size=2000), st.binary(max_size=400).map(lambda b: b"ID3\x03\x00\x00\x00\x00\x00\x00"
                                                                           + b"\xff\xfb\x90\x00" + b)))
def test_fuzz_random_bytes_named_mp3_give_only_audio_error(tmp_path, data):
    decodes_or_says_why_in_one_line(tmp_path / "fuzz.mp3", data)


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
    decodes_or_says_why_in_one_line(tmp_path / "fuzz.wav", data)


def decodes_or_says_why_in_one_line(path, data: bytes) -> None:
    """Hostile bytes at ``path``: an AudioError naming the file in one line, or (a few random headers are valid
    files) samples that are usable."""
    path.write_bytes(data)
    try:
        audio = load_audio(path)
    except AudioError as exc:
        assert str(exc).startswith(str(path)) and "\n" not in str(exc)
    else:
        assert audio.samples.dtype == np.float32 and np.all(np.isfinite(audio.samples))
