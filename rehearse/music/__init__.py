"""The song's musical time: TempoMap, MIDI and tempo files, edits in measures, clicks, beats from audio.

A :class:`TempoMap` converts between seconds, MIDI ticks, beats (quarter notes) and
(measure, beat); measures and beats are 1-based, times in seconds.  Read one with
:func:`load_song_map` (MIDI, tempo file or recording), :func:`read_tempo_map` (MIDI) or
:func:`read_tempo_file`; build one with :meth:`TempoMap.constant` or
:func:`tempo_map_from_sections`.  Every name here loads on first use (``rehearse --help``
never imports numpy, mido or librosa).
"""

from __future__ import annotations

from .._lazy import lazy_exports

_EXPORTS = {
    **dict.fromkeys((
        "TempoMap", "Tempo", "Meter", "Marker", "Measure", "BeatGrid", "TimelineError", "parse_meter", "parse_grouping",
    ), ".timeline"),
    **dict.fromkeys((
        "read_song", "read_tempo_map", "song_from_bytes", "conductor_bytes", "SongFile", "MidiFileError",
    ), ".midifile"),
    **dict.fromkeys(("load_song_map", "tempo_file_for"), ".song"),
    **dict.fromkeys(("read_tempo_file", "tempo_map_from_sections", "tempo_file_text", "TempoFileError"), ".tempofile"),
    **dict.fromkeys(("apply_edit", "apply_edits", "change_list", "EditError"), ".edits"),
    **dict.fromkeys((
        "ClickTrack", "click_track", "click_midi_bytes", "click_audio", "with_count_in", "wav_bytes",
    ), ".click"),
    **dict.fromkeys(("BeatAnalysis", "BeatError", "analyse_file", "tempo_map_from_audio", "fix_timeline"), ".beats"),
    **dict.fromkeys(("Alignment", "AlignmentError", "align"), ".alignment"),
    **dict.fromkeys(("Audio", "AudioError", "load_audio"), ".audio"),
}

TYPE_CHECKING = False  # type checkers read it as True; importing typing would cost ~6 ms
if TYPE_CHECKING:
    from .alignment import Alignment, AlignmentError, align
    from .audio import Audio, AudioError, load_audio
    from .beats import BeatAnalysis, BeatError, analyse_file, fix_timeline, tempo_map_from_audio
    from .click import ClickTrack, click_audio, click_midi_bytes, click_track, wav_bytes, with_count_in
    from .edits import EditError, apply_edit, apply_edits, change_list
    from .midifile import MidiFileError, SongFile, conductor_bytes, read_song, read_tempo_map, song_from_bytes
    from .song import load_song_map, tempo_file_for
    from .tempofile import TempoFileError, read_tempo_file, tempo_file_text, tempo_map_from_sections
    from .timeline import BeatGrid, Marker, Measure, Meter, Tempo, TempoMap, TimelineError, parse_grouping, parse_meter

__all__ = [
    "TempoMap", "Tempo", "Meter", "Marker", "Measure", "BeatGrid", "TimelineError", "parse_meter", "parse_grouping",
    "read_song", "read_tempo_map", "song_from_bytes", "conductor_bytes", "SongFile", "MidiFileError",
    "load_song_map", "tempo_file_for", "read_tempo_file", "tempo_map_from_sections", "tempo_file_text",
    "TempoFileError", "apply_edit", "apply_edits", "change_list", "EditError", "ClickTrack", "click_track",
    "click_midi_bytes", "click_audio", "with_count_in", "wav_bytes", "BeatAnalysis", "BeatError", "analyse_file",
    "tempo_map_from_audio", "fix_timeline", "Alignment", "AlignmentError", "align", "Audio", "AudioError",
    "load_audio",
]

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
