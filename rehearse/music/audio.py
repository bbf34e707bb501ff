"""Decode a recording into mono samples: soundfile for WAV/FLAC/OGG, ffmpeg for MP3/AAC.

Everything downstream (beat tracking, alignment) works on one mono float32
array at one sample rate, so decoding mixes down and resamples here.  Every
failure is an :class:`AudioError` with one line naming the file and what is
wrong with it: no such file, a format we do not read, bytes that are not
audio, silence, or too little audio to say anything about.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from math import gcd
from pathlib import Path

import numpy as np
import soundfile as sf

from ..errors import RehearseError
from .formats import AUDIO_SUFFIXES, MIDI_SUFFIXES, SOUNDFILE_SUFFIXES, is_audio_path

ANALYSIS_SR = 22_050  # Hz: enough for onsets and chroma, half the work of 44.1 kHz
SILENCE_DBFS = -60.0  # a recording whose loudest 1-second stretch is quieter than this is silence
MAX_SECONDS = 4 * 3600.0  # longer than any show; a bigger claim is a damaged header


class AudioError(RehearseError):
    """A recording that cannot be decoded or holds nothing to analyse."""


@dataclass(frozen=True)
class Audio:
    """Mono samples in [-1, 1] (float32) at ``sr`` Hz, decoded from ``source``."""

    samples: np.ndarray
    sr: int
    source: str

    @property
    def duration_s(self) -> float:
        return len(self.samples) / self.sr


def _resample(y: np.ndarray, sr_in: int, sr_out: int) -> np.ndarray:
    if sr_in == sr_out:
        return y
    from scipy.signal import resample_poly  # lazy: scipy.signal costs seconds at import

    g = gcd(int(sr_in), int(sr_out))
    return resample_poly(y, sr_out // g, sr_in // g).astype(np.float32)


def _read_soundfile(p: Path, max_s: float | None) -> tuple[np.ndarray, int]:
    try:
        with sf.SoundFile(str(p)) as f:
            sr = int(f.samplerate)
            if sr <= 0 or f.frames < 0 or f.frames / max(sr, 1) > MAX_SECONDS:
                raise AudioError(f"{p}: the header claims {f.frames} frames at {sr} Hz; not a recording we can use")
            frames = f.frames if max_s is None else min(f.frames, int(max_s * sr))
            data = f.read(frames, dtype="float32", always_2d=True)
    except AudioError:
        raise
    except (RuntimeError, ValueError, TypeError, OverflowError, MemoryError, EOFError) as exc:
        # soundfile reports every libsndfile failure as a RuntimeError subclass (LibsndfileError)
        reason = str(exc).split("\n")[0].strip() or type(exc).__name__
        raise AudioError(f"{p}: not a readable {p.suffix.lower().lstrip('.').upper()} file ({reason})") from None
    return data.mean(axis=1), sr


def _read_ffmpeg(p: Path, sr: int, max_s: float | None) -> np.ndarray:
    exe = shutil.which("ffmpeg")
    if exe is None:
        raise AudioError(f"{p}: decoding {p.suffix.lower()} needs ffmpeg (Debian: apt-get install ffmpeg)")
    cmd = [exe, "-nostdin", "-v", "error", "-i", str(p), "-vn"]
    if max_s is not None:
        cmd += ["-t", f"{max_s:.3f}"]
    cmd += ["-f", "f32le", "-ac", "1", "-ar", str(sr), "-"]
    try:
        run = subprocess.run(cmd, capture_output=True, timeout=600, check=False)
    except subprocess.TimeoutExpired:
        raise AudioError(f"{p}: ffmpeg took more than 10 minutes to decode it") from None
    if run.returncode != 0 or not run.stdout:
        lines = run.stderr.decode("utf-8", "replace").strip().splitlines()
        reason = lines[-1] if lines else "no audio stream"
        raise AudioError(f"{p}: ffmpeg cannot decode it ({reason})")
    return np.frombuffer(run.stdout[: len(run.stdout) // 4 * 4], dtype="<f4").astype(np.float32)


def load_audio(path: str | os.PathLike, sr: int = ANALYSIS_SR, min_seconds: float = 0.0,
               max_seconds: float | None = None) -> Audio:
    """Decode ``path`` to mono float32 at ``sr`` Hz (first ``max_seconds`` only, when given).

    Raises :class:`AudioError` for a missing file, an unsupported suffix,
    undecodable bytes, non-finite samples, silence (loudest second below
    ``SILENCE_DBFS``), or less than ``min_seconds`` of audio.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in AUDIO_SUFFIXES:
        known = " ".join(sorted(s.lstrip(".") for s in AUDIO_SUFFIXES))
        raise AudioError(f"{p}: {suffix or 'no suffix'} is not an audio format rehearse reads ({known})")
    if not p.is_file():
        raise AudioError(f"{p}: no such file")
    if suffix in SOUNDFILE_SUFFIXES:
        y, native = _read_soundfile(p, max_seconds)
        y = _resample(y.astype(np.float32), native, sr)
    else:
        y = _read_ffmpeg(p, sr, max_seconds)
    if len(y) == 0:
        raise AudioError(f"{p}: holds no audio samples")
    if not np.all(np.isfinite(y)):
        raise AudioError(f"{p}: holds samples that are not numbers (NaN or infinite)")
    audio = Audio(np.ascontiguousarray(y, dtype=np.float32), int(sr), str(p))
    if audio.duration_s < min_seconds:
        raise AudioError(f"{p}: only {audio.duration_s:.1f} s of audio; at least {min_seconds:g} s are needed")
    if loudest_second_dbfs(audio) < SILENCE_DBFS:
        raise AudioError(f"{p}: silent (quieter than {SILENCE_DBFS:g} dBFS throughout); nothing to analyse")
    return audio


def loudest_second_dbfs(audio: Audio) -> float:
    """RMS level of the loudest whole second (or of everything, if shorter), in dBFS."""
    y = audio.samples.astype(np.float64)
    n = min(len(y), audio.sr)
    if n == 0:
        return -np.inf
    csum = np.concatenate([[0.0], np.cumsum(y * y)])
    power = (csum[n:] - csum[:-n]) / n
    peak = float(power.max()) if len(power) else 0.0
    return 10.0 * np.log10(peak) if peak > 0 else -np.inf


SOUNDFONTS = ("/usr/share/sounds/sf2/TimGM6mb.sf2", "/usr/share/sounds/sf2/FluidR3_GM.sf2",
              "/usr/share/sounds/sf2/default-GM.sf2")


def render_midi_to_wav(mid: str | os.PathLike, wav: str | os.PathLike, sr: int = ANALYSIS_SR,
                       seconds: float | None = None, soundfont: str | None = None) -> Path:
    """Render a MIDI file to a mono WAV with fluidsynth and a General MIDI soundfont.

    ``seconds`` keeps only the first stretch (the rest is cut after rendering).
    Debian: ``apt-get install fluidsynth timgm6mb-soundfont``.
    """
    exe = shutil.which("fluidsynth")
    if exe is None:
        raise AudioError("rendering MIDI needs fluidsynth (Debian: apt-get install fluidsynth timgm6mb-soundfont)")
    sf2 = soundfont or next((s for s in SOUNDFONTS if Path(s).is_file()), None)
    if sf2 is None:
        raise AudioError("no General MIDI soundfont found (Debian: apt-get install timgm6mb-soundfont)")
    if not Path(sf2).is_file():  # fluidsynth itself renders silence and exits 0 with a soundfont it cannot open
        raise AudioError(f"soundfont {sf2}: no such file (an .sf2 file; Debian: apt-get install timgm6mb-soundfont)")
    out = Path(wav)
    tmp = out.with_name(out.name + ".render.wav")
    run = subprocess.run([exe, "-ni", "-q", "-F", str(tmp), "-r", str(sr), sf2, str(mid)],
                         capture_output=True, timeout=600, check=False)
    if run.returncode != 0 or not tmp.is_file():
        tmp.unlink(missing_ok=True)
        said = "; ".join(line.strip() for line in run.stderr.decode("utf-8", "replace").splitlines() if line.strip())
        raise AudioError(f"{mid}: fluidsynth could not render it ({said[:200]})")  # one line: it says several
    y, got_sr = sf.read(str(tmp), dtype="float32", always_2d=True)
    tmp.unlink(missing_ok=True)
    y = y.mean(axis=1)
    if seconds is not None:
        y = y[: int(seconds * got_sr)]
    sf.write(str(out), y, got_sr, subtype="PCM_16")
    return out


def recording_for(song: str | os.PathLike, work_dir: str | os.PathLike | None = None) -> Path:
    """A recording of ``song``: the file itself if it is audio, a fluidsynth rendering (WAV in ``work_dir``) if MIDI."""
    p = Path(song)
    midi = p.suffix.lower() in MIDI_SUFFIXES
    if not (midi or is_audio_path(p)):
        known, midis = (" ".join(sorted(s.lstrip(".") for s in suffixes)) for suffixes in (AUDIO_SUFFIXES, MIDI_SUFFIXES))
        raise AudioError(f"{p}: not a recording or a MIDI file (audio: {known}; MIDI: {midis})")
    if not p.is_file():
        raise AudioError(f"{p}: no such file")
    if not midi:
        return p
    folder = Path(work_dir) if work_dir is not None else Path(tempfile.mkdtemp(prefix="rehearse-render-"))
    folder.mkdir(parents=True, exist_ok=True)
    return render_midi_to_wav(p, folder / (p.stem + ".wav"), sr=44_100)  # CD rate: it may be listened to


def mux_audio(video: str | os.PathLike, audio: str | os.PathLike, out: str | os.PathLike,
              offset_s: float = 0.0, duration_s: float | None = None) -> Path:
    """Write ``out``: the video's picture (copied, not re-encoded) with the recording as AAC sound.

    ``offset_s`` is where in the recording the video's first frame is (a preview
    that starts at measure 17 starts that far into the song).  The result is
    as long as the picture: a recording that ends first is padded with silence,
    one that runs on is cut at the last frame.  ``duration_s`` (the picture's
    length, frames / fps) makes the cut exact; without it ffmpeg's ``-shortest``
    may leave an AAC packet or two (~50 ms) of sound past the last frame.
    """
    exe = shutil.which("ffmpeg")
    if exe is None:
        raise AudioError("muxing audio into a video needs ffmpeg (Debian: apt-get install ffmpeg)")
    dst = Path(out)
    cmd = [exe, "-nostdin", "-v", "error", "-y", "-i", str(video)]
    if offset_s > 0:
        cmd += ["-ss", f"{offset_s:.6f}"]
    cmd += ["-i", str(audio), "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-af", "apad", "-c:a", "aac",
            "-b:a", "160k"]
    cmd += ["-t", f"{duration_s:.6f}"] if duration_s is not None else ["-shortest"]
    cmd += [str(dst)]
    run = subprocess.run(cmd, capture_output=True, timeout=600, check=False)
    if run.returncode != 0:
        lines = run.stderr.decode("utf-8", "replace").strip().splitlines()
        raise AudioError(f"{dst}: ffmpeg could not mux {audio} into {video} ({lines[-1] if lines else 'failed'})")
    return dst
