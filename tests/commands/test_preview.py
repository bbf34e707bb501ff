"""`rehearse preview ... --audio SONG`: the MP4 carries the song as an AAC stream as long as the picture,
lined up with song time; a MIDI song is rendered with fluidsynth first; a bad --audio is one line."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
import soundfile as sf

from rehearse.cli import main
from rehearse.music.audio import load_audio
from rehearse.music.timeline import TempoMap
from rehearse.render.sound import render_midi_to_wav
from rehearse.show.document import new_show, save_show
from tests.conftest import BUNDLED, require_program

FPS = 10


@pytest.fixture
def show_path(tmp_path):
    show = new_show(TempoMap.constant(240, measures=4), dancers=2, title="preview with sound")  # 4 s of plan
    path = tmp_path / "show.json"
    save_show(show, path)
    return path


def streams(path) -> dict[str, dict]:
    probe = subprocess.run([require_program("ffprobe"), "-v", "error", "-show_streams", "-of", "json", str(path)],
                           capture_output=True, check=True)
    return {s["codec_type"]: s for s in json.loads(probe.stdout)["streams"]}


def test_preview_with_a_recording_has_an_audio_stream_as_long_as_the_picture(show_path, tmp_path, capsys):
    require_program("ffmpeg")
    sr = 44_100
    y = np.zeros(int(2.5 * sr), dtype=np.float32)  # shorter than the 4 s plan: padded with silence
    for t in (0.5, 1.0, 2.0):
        i = int(t * sr)
        y[i:i + 400] = 0.8 * np.hanning(400)
    sf.write(str(tmp_path / "song.wav"), y, sr)
    out = tmp_path / "plan.mp4"
    assert main(["preview", str(show_path), "-o", str(out), "--fps", str(FPS), "--scale", "20",
                 "--audio", str(tmp_path / "song.wav")]) == 0  # fmt: skip
    assert "with the sound of" in capsys.readouterr().out
    s = streams(out)
    assert set(s) == {"video", "audio"} and s["audio"]["codec_name"] == "aac"
    video_s = int(s["video"]["nb_frames"]) / FPS
    assert video_s == pytest.approx(4.0, abs=0.15)
    assert float(s["audio"]["duration"]) == pytest.approx(video_s, abs=0.03)  # an AAC frame is 23 ms
    heard = load_audio(out, sr=sr).samples
    env = np.abs(heard)
    for t in (0.5, 1.0, 2.0):  # each click plays at its song time (AAC priming is trimmed by the edit list)
        win = env[int((t - 0.1) * sr):int((t + 0.1) * sr)]
        assert abs((int(np.argmax(win)) / sr + t - 0.1) - (t + 200 / sr)) < 0.02
    assert env[int(2.6 * sr):].max() < 0.01  # the padding is silence
    assert not list(tmp_path.glob("rehearse-preview-*"))  # the silent picture was a temporary


def test_preview_with_a_midi_song_renders_it_first(show_path, tmp_path):
    require_program("ffmpeg")
    require_program("fluidsynth")
    out = tmp_path / "plan.mp4"
    mid = BUNDLED / "midi" / "gmd_drummer1_funk-groove1_138_beat_4-4.mid"
    assert main(["preview", str(show_path), "-o", str(out), "--fps", str(FPS), "--scale", "20",
                 "--audio", str(mid)]) == 0  # fmt: skip
    s = streams(out)
    assert float(s["audio"]["duration"]) == pytest.approx(int(s["video"]["nb_frames"]) / FPS, abs=0.03)
    heard = load_audio(out).samples
    rendered = load_audio(render_midi_to_wav(mid, tmp_path / "drums.wav")).samples[: len(heard)]
    # the sound is the fluidsynth rendering of the song from its start (AAC-coded), not silence or noise
    assert np.abs(heard).max() > 0.05
    def envelope(y):  # RMS per 20 ms: the drum hits, robust to AAC and fluidsynth's chorus phases
        n = len(y) // 441
        return np.sqrt((y[: n * 441].reshape(n, 441) ** 2).mean(axis=1))

    a, b = envelope(heard), envelope(rendered)
    assert np.corrcoef(a[: len(b)], b[: len(a)])[0, 1] > 0.9


def test_preview_with_an_unreadable_audio_is_one_line_and_writes_nothing(show_path, tmp_path, capsys):
    out = tmp_path / "plan.mp4"
    (tmp_path / "notes.txt").write_text("not a song")
    for bad, says in ((tmp_path / "gone.wav", "no such file"), (tmp_path / "notes.txt", "not a recording")):
        assert main(["preview", str(show_path), "-o", str(out), "--audio", str(bad)]) == 2
        err = capsys.readouterr().err
        assert says in err and err.count("\n") == 1
        assert not out.exists()


def test_preview_json_and_the_video_on_stdout(show_path, tmp_path, capsys):
    out = tmp_path / "plan.mp4"
    assert main(["preview", str(show_path), "-o", str(out), "--fps", str(FPS), "--scale", "20", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d == {"show": str(show_path), "output": str(out), "frames": d["frames"], "fps": float(FPS),
                 "duration_s": pytest.approx(d["frames"] / FPS), "audio": None}
    assert d["frames"] == pytest.approx(4 * FPS, abs=2) and out.stat().st_size > 1000
    import os
    import sys

    from tests.conftest import REPO

    p = subprocess.run([sys.executable, "-m", "rehearse", "preview", str(show_path), "-o", "-", "--fps", str(FPS),
                        "--scale", "20"], capture_output=True, env=dict(os.environ, PYTHONPATH=str(REPO)), timeout=120,
                       cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout[4:8] == b"ftyp" and len(p.stdout) == pytest.approx(out.stat().st_size, rel=0.05)
    assert b"-> <stdout>" in p.stderr and not (tmp_path / "-").exists()
