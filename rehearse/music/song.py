"""Find a song's TempoMap from whatever the musician brought: MIDI, a tempo file, or audio.

A recording (``song.wav``) has its measures in a tempo file beside it
(``song.tempo.toml``), written by hand or by the beat tracker; every command
reads the same file, so a correction made once holds everywhere.
"""

from __future__ import annotations

import os
from pathlib import Path

from .audio import AudioError
from .beats import tempo_map_from_audio
from .formats import MIDI_SUFFIXES, TEMPO_SUFFIXES, is_audio_path
from .midifile import read_tempo_map
from .tempofile import read_tempo_file
from .timeline import TempoMap, TimelineError


def tempo_file_for(song: str | os.PathLike) -> Path:
    """Where the tempo file of a recording lives: ``NAME.tempo.toml`` beside it."""
    p = Path(song)
    return p.with_name(p.stem + ".tempo.toml")


def load_song_map(song: str | os.PathLike, meter: tuple[int, int] | None = None,
                  grouping: tuple[int, ...] = ()) -> TempoMap:
    """The TempoMap of a song file: MIDI, a tempo file (``.toml``), or a recording (its tempo file beside it,
    else its beats found from the audio).  ``meter`` (numerator, denominator) overrides a MIDI file's time
    signatures and hints the analysis of a recording; ``grouping`` as in :func:`read_tempo_map`."""
    p = Path(song)
    suffix = p.suffix.lower()
    if suffix in MIDI_SUFFIXES:
        return read_tempo_map(p, meter, grouping)
    if suffix in TEMPO_SUFFIXES:
        return read_tempo_file(p)
    beside = tempo_file_for(p)
    if beside.exists():
        return read_tempo_file(beside)
    if not p.exists():
        raise TimelineError(f"{p}: no such file")
    if is_audio_path(p):  # no tempo file yet: listen to the recording (rehearse/music/beats.py)
        try:
            return tempo_map_from_audio(p, meter=f"{meter[0]}/{meter[1]}" if meter else None)
        except AudioError as exc:
            raise type(exc)(f"{exc}; or write its measures by hand in {beside}") from None
    raise TimelineError(
        f"{p}: no timeline for this recording yet: write its measures in {beside} "
        "(sections with bpm, meter, measures; see `rehearse timeline --help`) or give the song as MIDI"
    )
