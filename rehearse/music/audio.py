"""Decode a recording into mono samples: soundfile for WAV/FLAC/OGG, ffmpeg for MP3/AAC.

Everything downstream (beat tracking, alignment) works on one mono float32
array at one sample rate, so decoding mixes down and resamples here.  Every
failure is an :class:`AudioError` with one line naming the file and what is
wrong with it: no such file, a format we do not read, bytes that are not
audio, silence, or too little audio to say anything about.  The programs
(ffmpeg, fluidsynth) run in :mod:`rehearse.drivers.audio_tools`; their
failures reach here as one-line :class:`AudioError` too.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from math import gcd
from pathlib import Path

import numpy as np
import soundfile as sf

from rehearse.drivers import audio_tools
from rehearse.drivers.audio_tools import SOUNDFONTS as SOUNDFONTS  # where the soundfont is looked for
from rehearse.drivers.audio_tools import ToolError

from ..errors import RehearseError
from .formats import AUDIO_SUFFIXES, MIDI_SUFFIXES, SOUNDFILE_SUFFIXES, is_audio_path

ANALYSIS_SR = 22_050  # Hz: enough for onsets and chroma, half the work of 44.1 kHz
SILENCE_DBFS = -60.0  # a recording whose loudest 1-second stretch is quieter than this is silence
MAX_SECONDS = 4 * 3600.0  # longer than any show; a bigger claim is a damaged header


class AudioError(RehearseError):
    """A recording that cannot be decoded or holds nothing to analyse."""


@contextlib.contextmanager
def _tool_failures() -> Iterator[None]:
    """A program's ToolError as our AudioError (same one line), so commands report it like any bad recording."""
    try:
        yield
    except ToolError as exc:
        raise AudioError(str(exc)) from None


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
        with _tool_failures():
            y = audio_tools.decode_with_ffmpeg(p, sr, max_seconds)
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


def render_midi_to_wav(mid: str | os.PathLike, wav: str | os.PathLike, sr: int = ANALYSIS_SR,
                       seconds: float | None = None, soundfont: str | None = None) -> Path:
    """Render a MIDI file to a mono WAV with fluidsynth and a General MIDI soundfont.

    ``seconds`` keeps only the first stretch (the rest is cut after rendering).
    Debian: ``apt-get install fluidsynth timgm6mb-soundfont``.
    """
    out = Path(wav)
    tmp = out.with_name(out.name + ".render.wav")
    with _tool_failures():
        audio_tools.render_midi(mid, tmp, sr, soundfont)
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
    with _tool_failures():
        dst = audio_tools.mux(video, audio, out, offset_s, duration_s)
    return dst
