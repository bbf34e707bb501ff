"""The recording as the show clock: a song file played by :mod:`rehearse.drivers.audio_out`, errors as ours.

The device side (the output stream, the null-device thread, where the listener is)
lives in the driver and works on plain samples.  Here the same clocks are built from
a decoded :class:`~rehearse.music.audio.Audio`, their failures are
:class:`PlaybackError` (a :class:`~rehearse.errors.RehearseError`, so every command
reports them in one line), and :func:`recording_clock` opens either clock from a song
file (a MIDI song is rendered with fluidsynth first).
"""

from __future__ import annotations

import contextlib
import os
import tempfile

from rehearse.drivers import audio_out
from rehearse.drivers.audio_out import AudioOutError, PlaybackPosition, output_available

from ..errors import RehearseError
from ..music.audio import Audio, load_audio
from ..render.sound import LISTENING_SR, recording_for

PLAYBACK_SR = LISTENING_SR  # Hz: what every output device takes

__all__ = ["PLAYBACK_SR", "PlaybackClock", "PlaybackError", "PlaybackPosition", "SilentPlaybackClock",
           "output_available", "recording_clock"]


class PlaybackError(RehearseError):
    """No output device, or the device failed."""


class _RehearseErrors(audio_out.RecordingClock):
    """The driver's clock answering with :class:`PlaybackError` where it raises :class:`AudioOutError`."""

    def start(self, t: float | None = None) -> None:
        try:
            super().start(t)
        except AudioOutError as exc:
            raise PlaybackError(str(exc)) from None

    def set_rate(self, rate: float, t: float | None = None) -> None:
        try:
            super().set_rate(rate, t)
        except AudioOutError as exc:
            raise PlaybackError(str(exc)) from None


class PlaybackClock(_RehearseErrors, audio_out.PlaybackClock):
    """Play ``audio`` on an output device (``device``: a PortAudio index or name) and be the show clock."""

    def __init__(self, audio: Audio, device: int | str | None = None, blocksize: int = 512) -> None:
        try:
            super().__init__(audio.samples, audio.sr, device=device, blocksize=blocksize)
        except AudioOutError as exc:
            raise PlaybackError(str(exc)) from None


class SilentPlaybackClock(_RehearseErrors, audio_out.SilentPlaybackClock):
    """``audio`` as the show clock on a null device: no sound, the samples consumed in real time."""

    def __init__(self, audio: Audio, blocksize: int = 512) -> None:
        super().__init__(audio.samples, audio.sr, blocksize=blocksize)


def recording_clock(song: str | os.PathLike, silent: bool = False, device: int | str | None = None,
                    work_dir: str | os.PathLike | None = None) -> PlaybackClock | SilentPlaybackClock:
    """The show clock from a song file: played on ``device``, or silent (the null device) when ``silent``.

    A MIDI song is rendered to a WAV in ``work_dir`` first (by default a temporary folder, removed once the
    rendering is loaded: the clock plays from memory).  Raises AudioError for a file that is not a song,
    PlaybackError for no output device.
    """
    folder = tempfile.TemporaryDirectory(prefix="rehearse-render-") if work_dir is None else None
    with folder or contextlib.nullcontext():
        wav = recording_for(song, folder.name if folder else work_dir)
        audio = load_audio(wav) if silent else load_audio(wav, sr=PLAYBACK_SR)
    if silent:
        return SilentPlaybackClock(audio)
    return PlaybackClock(audio, device=device)
