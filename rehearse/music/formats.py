"""Which song files we read, by suffix: MIDI, tempo files, and recordings (soundfile, or PyAV for compressed ones).

Kept apart from the readers so that choosing a reader (``song.py``) and decoding a recording
(``audio.py``) can both ask "what kind of file is this?" without importing each other, and a
command can ask it without loading numpy.
"""

from __future__ import annotations

import os
from pathlib import Path

MIDI_SUFFIXES = frozenset({".mid", ".midi", ".smf", ".kar"})
TEMPO_SUFFIXES = frozenset({".toml"})
SOUNDFILE_SUFFIXES = frozenset({".wav", ".wave", ".flac", ".ogg", ".oga", ".aif", ".aiff"})
COMPRESSED_SUFFIXES = frozenset({".mp3", ".m4a", ".aac", ".mp4", ".opus", ".wma"})
AUDIO_SUFFIXES = SOUNDFILE_SUFFIXES | COMPRESSED_SUFFIXES  # compressed: decoded by PyAV


def is_audio_path(path: str | os.PathLike) -> bool:
    """True when the file's suffix is one we decode as a recording."""
    return Path(path).suffix.lower() in AUDIO_SUFFIXES

