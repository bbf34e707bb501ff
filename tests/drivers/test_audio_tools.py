"""The audio programs (rehearse/drivers/audio_tools.py) on tiny real inputs: fluidsynth renders a MIDI file to mono,
ffmpeg muxes a recording under a picture; a missing program, a soundfont that is not there or a file the program
refuses is one ToolError line naming the file."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import soundfile as sf

from rehearse.drivers import DriverError
from rehearse.drivers.audio_tools import ToolError, mux, render_midi
from rehearse.music.click import click_midi_bytes, click_track
from rehearse.music.timeline import TempoMap
from tests.conftest import require_program


def tone_wav(path, seconds: float = 1.0, sr: int = 44_100, hz: float = 440.0):
    t = np.arange(int(seconds * sr)) / sr
    sf.write(str(path), 0.3 * np.sin(2 * np.pi * hz * t), sr)
    return path


def test_a_missing_program_says_which_and_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))  # a PATH with no programs on it
    with pytest.raises(ToolError, match="rendering MIDI needs fluidsynth"):
        render_midi(tmp_path / "song.mid", tmp_path / "song.wav", 22_050)
    with pytest.raises(ToolError, match="muxing audio into a video needs ffmpeg"):
        mux(tmp_path / "v.mp4", tmp_path / "a.wav", tmp_path / "out.mp4")


def test_fluidsynth_renders_a_midi_file_and_leaves_nothing_when_it_cannot(tmp_path):
    require_program("fluidsynth")
    mid = tmp_path / "click.mid"
    mid.write_bytes(click_midi_bytes(click_track(TempoMap.constant(120.0, (4, 4), 1))))  # 4 clicks in 2 s
    wav = render_midi(mid, tmp_path / "click.wav", 22_050)
    y, sr = sf.read(str(wav), always_2d=True)
    assert sr == 22_050 and y.shape[1] == 1 and 1.5 < len(y) / sr < 6.0 and np.abs(y).max() > 0.05
    cut, _ = sf.read(str(render_midi(mid, tmp_path / "cut.wav", 22_050, seconds=1.5)))
    assert len(cut) == int(1.5 * 22_050)
    loud = np.flatnonzero(np.abs(y).max(axis=1) > 0.5 * np.abs(y).max()) / sr
    assert loud[0] < 0.05  # the first click is at 0 s: the rendering starts with the song
    with pytest.raises(ToolError, match="missing.mid: fluidsynth could not render it") as exc:
        render_midi(tmp_path / "missing.mid", tmp_path / "none.wav", 22_050)
    assert "\n" not in str(exc.value) and not (tmp_path / "none.wav").exists()
    assert isinstance(exc.value, DriverError)
    # fluidsynth alone renders silence and exits 0 with a soundfont it cannot open: refused before it runs
    with pytest.raises(ToolError, match=r"soundfont .*nope\.sf2: no such file"):
        render_midi(mid, tmp_path / "silent.wav", 22_050, soundfont=str(tmp_path / "nope.sf2"))
    assert not (tmp_path / "silent.wav").exists()


def test_mux_puts_the_recording_under_the_picture_cut_to_its_length(tmp_path):
    ffmpeg = require_program("ffmpeg")
    video = tmp_path / "picture.mp4"
    subprocess.run([ffmpeg, "-v", "error", "-y", "-f", "lavfi", "-i", "testsrc2=size=64x48:rate=25:duration=1",
                    "-c:v", "libx264", "-pix_fmt", "yuv420p", str(video)], check=True)
    out = mux(video, tone_wav(tmp_path / "tone.wav", seconds=2.0), tmp_path / "with_sound.mp4",
              offset_s=0.5, duration_s=1.0)
    probe = subprocess.run(["ffprobe", "-v", "error", "-show_streams", "-of", "json", str(out)],
                           capture_output=True, check=True)
    kinds = {s["codec_type"]: s for s in json.loads(probe.stdout)["streams"]}
    assert set(kinds) == {"video", "audio"} and kinds["audio"]["codec_name"] == "aac"
    assert float(kinds["audio"]["duration"]) == pytest.approx(1.0, abs=0.05)
    with pytest.raises(ToolError, match="ffmpeg could not mux") as exc:
        mux(tmp_path / "no-such.mp4", tmp_path / "tone.wav", tmp_path / "x.mp4")
    assert str(exc.value).startswith(str(tmp_path / "x.mp4")) and "\n" not in str(exc.value)
