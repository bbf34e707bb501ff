"""Align a recording with its MIDI file, so that the MIDI's measures and markers land on the recording.

Both sides become chromagrams at the same hop: the recording through librosa,
the MIDI straight from its notes (each sounding note adds its velocity to its
pitch class; drums on channel 10 are left out because they have no pitch).
Dynamic time warping (librosa.sequence.dtw, cosine distance) pairs the frames;
the path, made strictly increasing and interpolated, maps every MIDI second to
a recording second.  Every beat of the MIDI's tempo map is moved through that
map, which gives a TempoMap of the recording with the MIDI's meters, measures
and markers and the recording's own tempo curve.

Accuracy is bounded by the chroma hop (46 ms) and by how well the notes'
harmony identifies a moment; a drum-only song has no chroma to align on.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import mido
import numpy as np

from . import numba_cache
from .audio import ANALYSIS_SR, AudioError, load_audio
from .beats import BarSpan, sections_from_bars, spans_from_map, tempo_map_from_bars
from .midifile import read_tempo_map
from .tempofile import tempo_file_text
from .timeline import Marker, TempoMap, TimelineError

CHROMA_HOP = 1024  # samples at 22.05 kHz: 46 ms per chroma frame
FRAME_S = CHROMA_HOP / ANALYSIS_SR
DRUM_CHANNEL = 9
ONSET_WEIGHT = 4.0  # of the chroma-onset half of the features, against the chroma half


class AlignmentError(AudioError):
    """A recording and a MIDI file that cannot be aligned."""


@dataclass
class Alignment:
    """The recording's timeline from the MIDI, and the warp (MIDI seconds -> recording seconds)."""

    tempo_map: TempoMap
    midi_s: np.ndarray
    audio_s: np.ndarray
    cost: float  # mean cosine distance along the path (0 = identical harmony, 1 = unrelated)

    def to_recording(self, midi_seconds: np.ndarray | float) -> np.ndarray | float:
        """Recording seconds at MIDI seconds (linear between path points, clamped at the ends)."""
        return np.interp(midi_seconds, self.midi_s, self.audio_s)


def midi_chroma(path: str | os.PathLike, frames: int | None = None) -> np.ndarray:
    """12 x frames chroma of a MIDI file's pitched notes, at ``FRAME_S`` per frame."""
    try:
        mid = mido.MidiFile(str(path))
        events = []
        t = 0.0
        for msg in mid:  # mido yields messages in order with delta times in seconds (tempo applied)
            t += msg.time
            if msg.type in ("note_on", "note_off") and msg.channel != DRUM_CHANNEL:
                on = msg.type == "note_on" and msg.velocity > 0
                events.append((t, msg.channel, msg.note, msg.velocity if on else 0))
    except (OSError, EOFError, ValueError, KeyError, IndexError) as exc:
        raise AlignmentError(f"{path}: cannot read the MIDI notes ({exc})") from None
    if not events:
        raise AlignmentError(f"{path}: no pitched notes (drums alone have no harmony to align on)")
    n = frames if frames is not None else int(np.ceil(max(e[0] for e in events) / FRAME_S)) + 1
    chroma = np.zeros((12, n))
    start: dict[tuple[int, int], tuple[float, int]] = {}
    for t, ch, note, vel in events:
        key = (ch, note)
        if key in start:  # a note ends (or is re-struck): it sounded from its start to now
            t0, v0 = start.pop(key)
            a, b = int(t0 / FRAME_S), max(int(t0 / FRAME_S) + 1, int(np.ceil(t / FRAME_S)))
            chroma[note % 12, a:min(b, n)] += v0
        if vel > 0:
            start[key] = (t, vel)
    for (_, note), (t0, v0) in start.items():
        chroma[note % 12, int(t0 / FRAME_S):] += v0
    return chroma


def audio_chroma(samples: np.ndarray) -> np.ndarray:
    """12 x frames chroma of the recording at ``FRAME_S`` per frame."""
    librosa = numba_cache.librosa()  # lazy: librosa brings scipy and numba, seconds at first use

    return librosa.feature.chroma_stft(y=samples, sr=ANALYSIS_SR, n_fft=4096, hop_length=CHROMA_HOP)


def align(song: str | os.PathLike, mid: str | os.PathLike) -> Alignment:
    """Align recording ``song`` with MIDI ``mid``; the result carries the MIDI's measures on the recording."""
    librosa = numba_cache.librosa()  # lazy: as in audio_chroma

    audio = load_audio(song, min_seconds=2.0)
    midi_map = read_tempo_map(mid)
    y = audio_chroma(audio.samples)
    x = midi_chroma(mid)
    if x.shape[1] > 4 * y.shape[1] or y.shape[1] > 4 * x.shape[1]:
        raise AlignmentError(f"{song} ({audio.duration_s:.0f} s) and {mid} ({x.shape[1] * FRAME_S:.0f} s): "
                             "lengths differ more than four times; not the same piece")
    xn, yn = _with_onsets(x), _with_onsets(y)
    D, wp = librosa.sequence.dtw(X=xn, Y=yn, metric="cosine")
    wp = wp[::-1]
    cost = float(D[-1, -1] / len(wp))
    # a strictly increasing map: for each MIDI frame the mean recording frame it was paired with
    mf, af = wp[:, 0], wp[:, 1]
    uniq, inv = np.unique(mf, return_inverse=True)
    mean_af = np.bincount(inv, weights=af) / np.bincount(inv)
    mean_af = np.maximum.accumulate(mean_af + 1e-6 * np.arange(len(mean_af)))
    midi_s = (uniq + 0.5) * FRAME_S
    audio_s = mean_af * FRAME_S  # librosa centres frame j on sample j * hop
    tm = warp_tempo_map(midi_map, midi_s, audio_s, str(song))
    return Alignment(tm, midi_s, audio_s, cost)


def _with_onsets(chroma: np.ndarray) -> np.ndarray:
    """Chroma (each frame scaled to its maximum) stacked on its rise per pitch class (the note onsets).

    Chroma alone is flat through a held chord, so the path wanders there; the
    onsets pin it to the attacks.  A small floor keeps silent frames defined
    for the cosine distance.
    """
    c = chroma / np.maximum(chroma.max(axis=0, keepdims=True), 1e-9)
    rise = np.maximum(0.0, np.diff(c, axis=1, prepend=c[:, :1]))
    return np.vstack([c, ONSET_WEIGHT * rise]) + 1e-3


def warp_tempo_map(midi_map: TempoMap, midi_s: np.ndarray, audio_s: np.ndarray, source: str) -> TempoMap:
    """The MIDI's measures with every beat moved through the warp; markers kept at their measure and beat."""
    n = midi_map.measure_count
    spans = spans_from_map(midi_map, n)
    moved = [BarSpan(sp.numerator, sp.denominator, sp.grouping, _warp_beats(sp.beats_s, midi_s, audio_s))
             for sp in spans]
    bare = tempo_map_from_bars(moved, source=source)
    markers = []
    for mk in midi_map.markers:
        m, b = midi_map.ticks_to_measure_beat(mk.tick)
        markers.append(Marker(mk.kind, mk.text, int(round(float(bare.measure_beat_to_ticks(int(m), float(b)))))))
    try:
        return TempoMap.from_events(bare.ticks_per_beat, [(t.tick, t.us_per_quarter) for t in bare.tempos],
                                    [(m.tick, m.numerator, m.denominator, m.grouping) for m in bare.meters],
                                    markers, bare.end_tick, bare.offset_s, source)
    except TimelineError as exc:
        raise AlignmentError(f"{source}: the aligned timeline is not valid ({exc})") from None


def _warp_beats(beats: np.ndarray, midi_s: np.ndarray, audio_s: np.ndarray) -> np.ndarray:
    """Beat times moved through the warp; past its ends they keep the MIDI's own spacing, and no
    beat comes closer to the next than a quarter of its MIDI length (the path goes flat on a held chord)."""
    t = np.interp(beats, midi_s, audio_s)
    t = np.where(beats < midi_s[0], audio_s[0] + (beats - midi_s[0]), t)
    t = np.where(beats > midi_s[-1], audio_s[-1] + (beats - midi_s[-1]), t)
    if len(t) < 2:
        return t
    # t'[i] >= t'[i-1] + gap[i], pushing only as far as needed so later beats rejoin the warp
    c = np.concatenate([[0.0], np.cumsum(0.25 * np.diff(beats))])
    return np.maximum.accumulate(t - c) + c


def aligned_tempo_file(alignment: Alignment, song: str | os.PathLike, mid: str | os.PathLike) -> str:
    """Tempo-file text of the alignment: one section per meter run, named at the MIDI's measure-start markers."""
    tm = alignment.tempo_map
    spans = spans_from_map(tm, tm.measure_count)
    names: dict[int, str] = {}
    for mk in tm.markers:
        m, b = tm.ticks_to_measure_beat(mk.tick)
        if abs(b - 1.0) < 1e-6 and int(m) not in names:
            names[int(m)] = mk.text
    return tempo_file_text(sections_from_bars(spans, names), offset_s=float(spans[0].beats_s[0]),
                           comment=f"measures of {Path(song).name}, aligned with {Path(mid).name} "
                                   f"(`rehearse align`, mean chroma distance {alignment.cost:.3f})")
