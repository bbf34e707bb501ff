"""A song's sound as files: MIDI rendered to a recording (fluidsynth), a recording put under a video (ffmpeg).

The programs run in :mod:`rehearse.drivers.audio_tools`; here a song file becomes the
recording rehearse plays or muxes, and a program's failure becomes an
:class:`~rehearse.music.audio.AudioError` (one line, like every rehearse error).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from rehearse.drivers import audio_tools
from rehearse.drivers.audio_tools import ToolError

from ..music.audio import ANALYSIS_SR, AudioError
from ..music.formats import AUDIO_SUFFIXES, MIDI_SUFFIXES, is_audio_path

LISTENING_SR = 44_100  # Hz: CD rate, for a rendering that may be listened to

__all__ = ["LISTENING_SR", "mux_audio", "recording_for", "render_midi_to_wav"]

@contextmanager
def _as_audio_error() -> Iterator[None]:
    """A program's ToolError as the one-line AudioError every song command reports."""
    try:
        yield
    except ToolError as exc:
        raise AudioError(str(exc)) from None


def render_midi_to_wav(mid: str | os.PathLike, wav: str | os.PathLike, sr: int = ANALYSIS_SR,
                       seconds: float | None = None, soundfont: str | None = None) -> Path:
    """Render a MIDI file to a mono WAV at ``sr`` Hz with fluidsynth and a General MIDI soundfont.

    ``seconds`` keeps only the first stretch (the rest is cut after rendering).
    Debian: ``apt-get install fluidsynth timgm6mb-soundfont``.
    """
    with _as_audio_error():
        return audio_tools.render_midi(mid, wav, sr, seconds, soundfont)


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
    return render_midi_to_wav(p, folder / (p.stem + ".wav"), sr=LISTENING_SR)


def mux_audio(video: str | os.PathLike, audio: str | os.PathLike, out: str | os.PathLike,
              offset_s: float = 0.0, duration_s: float | None = None) -> Path:
    """Write ``out``: the video's picture (copied) with the recording as AAC sound, as long as the picture.

    ``offset_s`` is where in the recording the video's first frame is (a preview that starts
    at measure 17 starts that far into the song); ``duration_s`` (frames / fps) cuts the
    sound exactly at the last frame.
    """
    with _as_audio_error():
        return audio_tools.mux(video, audio, out, offset_s, duration_s)
