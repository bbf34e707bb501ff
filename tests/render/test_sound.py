"""A song's sound as files (rehearse/render/sound.py): a MIDI song rendered to the recording rehearse plays,
a recording put under a preview video; the programs' failures come out as one AudioError line naming the file."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import soundfile as sf

from rehearse.music.audio import AudioError, load_audio
from rehearse.music.click import click_audio, click_midi_bytes, click_track
from rehearse.music.timeline import TempoMap
from rehearse.render.sound import LISTENING_SR, mux_audio, recording_for, render_midi_to_wav
from tests.conftest import require_program


def click_samples(measures: int = 4, sr: int = 44_100) -> np.ndarray:
    return click_audio(click_track(TempoMap.constant(120.0, (4, 4), measures)), sr)


def test_mux_puts_the_recording_under_a_preview(tmp_path):
    ffmpeg = require_program("ffmpeg")
    wav = tmp_path / "click.wav"
    sf.write(str(wav), click_samples(measures=3), 44_100)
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


def test_recording_for_is_the_file_itself_or_a_rendering_at_the_listening_rate(tmp_path):
    require_program("fluidsynth")
    wav = tmp_path / "song.wav"
    sf.write(str(wav), click_samples(measures=1), 44_100)
    assert recording_for(wav) == wav
    mid = tmp_path / "song.mid"
    mid.write_bytes(click_midi_bytes(click_track(TempoMap.constant(120.0, (4, 4), 1))))
    rendered = recording_for(mid, tmp_path / "renders")
    assert rendered.parent == tmp_path / "renders" and sf.info(str(rendered)).samplerate == LISTENING_SR
    with pytest.raises(AudioError, match="not a recording or a MIDI file"):
        recording_for(tmp_path / "notes.txt")
    with pytest.raises(AudioError, match="gone.mid: no such file"):
        recording_for(tmp_path / "gone.mid")


def test_a_missing_program_is_an_audio_error_saying_how_to_install_it(tmp_path, monkeypatch):
    mid = tmp_path / "song.mid"
    mid.write_bytes(click_midi_bytes(click_track(TempoMap.constant(120.0, (4, 4), 1))))
    monkeypatch.setenv("PATH", str(tmp_path))  # a PATH with no programs on it
    with pytest.raises(AudioError, match=r"rendering MIDI needs fluidsynth \(Debian: apt-get install fluidsynth"):
        render_midi_to_wav(mid, tmp_path / "song.wav")
    with pytest.raises(AudioError, match="muxing audio into a video needs ffmpeg"):
        mux_audio(tmp_path / "v.mp4", tmp_path / "a.wav", tmp_path / "out.mp4")
