"""Decode a recording into mono samples: soundfile for WAV/FLAC/OGG, PyAV (FFmpeg's libraries) for MP3/AAC.

Everything downstream (beat tracking, alignment) works on one mono float32
array at one sample rate, so decoding mixes down and resamples here.  Every
failure is an :class:`AudioError` with one line naming the file and what is
wrong with it: no such file, a format we do not read, bytes that are not
audio, silence, or too little audio to say anything about.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from math import gcd
from pathlib import Path

import numpy as np
import soundfile as sf

from ..errors import RehearseError
from .formats import AUDIO_SUFFIXES, SOUNDFILE_SUFFIXES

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


def _read_compressed(p: Path, sr: int, max_s: float | None) -> np.ndarray:
    """MP3, AAC, Opus, WMA (or the sound of an MP4) through FFmpeg's libraries (PyAV), in this process:
    mixed down and resampled by libswresample, as the ffmpeg program would."""
    import av  # lazy: PyAV loads FFmpeg's libraries (0.13 s); only compressed recordings need them

    limit = int((MAX_SECONDS if max_s is None else min(max_s, MAX_SECONDS)) * sr)
    chunks: list[np.ndarray] = []
    have = 0
    try:
        with av.open(str(p), mode="r") as container:
            if not container.streams.audio:
                raise AudioError(f"{p}: holds no audio stream")
            resampler = av.AudioResampler(format="flt", layout="mono", rate=sr)
            for frame in container.decode(container.streams.audio[0]):
                for out in resampler.resample(frame):
                    chunks.append(out.to_ndarray().reshape(-1))
                    have += len(chunks[-1])
                if have >= limit:  # enough (max_s), or more than any show: stop before memory runs out
                    if max_s is None:
                        raise AudioError(f"{p}: longer than {MAX_SECONDS / 3600:g} hours; not a recording we can use")
                    break
            else:
                chunks.extend(out.to_ndarray().reshape(-1) for out in resampler.resample(None))
    except AudioError:
        raise
    except (av.error.FFmpegError, ValueError, OSError, MemoryError) as exc:
        reason = str(exc).split("\n")[0].strip() or type(exc).__name__
        raise AudioError(f"{p}: not a readable {p.suffix.lower().lstrip('.').upper()} file ({reason})") from None
    y = np.concatenate(chunks).astype(np.float32, copy=False) if chunks else np.zeros(0, np.float32)
    return y[:limit]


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
        y = _read_compressed(p, sr, max_seconds)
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
