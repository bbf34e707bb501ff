"""Click tracks that follow a song's tempo map and meter changes, as MIDI and as audio.

Dancers record to the click, so its beats must be exactly the song's beats:
MIDI clicks sit on the grid's ticks (General MIDI drums, channel 10) and audio
clicks start on the sample nearest each beat's time.  Accents: the downbeat
is loudest and highest, the start of each pulse (per the meter's grouping,
2+2+3 in 7/8) next, then the other beats, then subdivisions.
"""

from __future__ import annotations

import io
import wave
from dataclasses import dataclass

import mido
import numpy as np

from .edits import MeasureRow, build_from_rows, measure_rows
from .midifile import conductor_bytes
from .timeline import BeatGrid, TempoMap, TimelineError

SAMPLE_RATE = 48_000
DRUM_CHANNEL = 9  # channel 10 counted from 1

# level -> (GM drum note, velocity): hi wood block for the downbeat, low wood block for pulses and beats,
# closed hi-hat for subdivisions.
MIDI_VOICES = {0: (76, 127), 1: (77, 105), 2: (77, 75), 3: (42, 55)}
# level -> (frequency Hz, peak amplitude 0..1)
AUDIO_VOICES = {0: (2000.0, 0.95), 1: (1500.0, 0.75), 2: (1000.0, 0.55), 3: (3000.0, 0.3)}
CLICK_S = 0.030
DECAY_S = 0.006


@dataclass(frozen=True)
class ClickTrack:
    """The click's tempo map (count-in included, song from measure ``count_in + 1``) and its beats."""

    tempo_map: TempoMap
    grid: BeatGrid
    count_in: int


def with_count_in(tm: TempoMap, count_in: int) -> TempoMap:
    """The song preceded by ``count_in`` measures of its first meter and tempo."""
    if count_in < 0 or count_in > 64:
        raise TimelineError(f"count-in must be 0..64 measures, got {count_in}")
    if count_in == 0:
        return tm
    rows, initial = measure_rows(tm)
    first = rows[0]
    pre = [MeasureRow(first.numerator, first.denominator, first.grouping, first.full, first.full) for _ in range(count_in)]
    return build_from_rows(pre + rows, initial, tm)


def click_track(tm: TempoMap, count_in: int = 0, subdivide: int = 1) -> ClickTrack:
    """Every click of the song (after ``count_in`` measures of count-in), ``subdivide`` per beat."""
    full = with_count_in(tm, count_in)
    return ClickTrack(full, full.grid(1, full.measure_count, subdivide), count_in)


def click_midi_bytes(track: ClickTrack) -> bytes:
    """A type-1 MIDI file: the conductor track plus a drum track of clicks on channel 10."""
    mid = mido.MidiFile(file=io.BytesIO(conductor_bytes(track.tempo_map, "Click conductor (rehearse)")))
    tpb = track.tempo_map.ticks_per_beat
    ticks = np.rint(track.grid.ticks).astype(np.int64)
    length = max(1, tpb // 16)
    events: list[tuple[int, int, mido.Message]] = []
    for tk, lvl in zip(ticks, track.grid.level):
        note, vel = MIDI_VOICES[int(lvl)]
        events.append((int(tk), 1, mido.Message("note_on", channel=DRUM_CHANNEL, note=note, velocity=vel)))
        events.append((int(tk) + length, 0, mido.Message("note_off", channel=DRUM_CHANNEL, note=note, velocity=0)))
    events.sort(key=lambda e: (e[0], e[1]))
    drums = mido.MidiTrack()
    drums.append(mido.MetaMessage("track_name", name="Click"))
    now = 0
    for tk, _, msg in events:
        drums.append(msg.copy(time=tk - now))
        now = tk
    end = max(now, track.tempo_map.end_tick)
    drums.append(mido.MetaMessage("end_of_track", time=end - now))
    mid.tracks.append(drums)
    buf = io.BytesIO()
    mid.save(file=buf)
    return buf.getvalue()


def click_onsets(track: ClickTrack, sample_rate: int = SAMPLE_RATE) -> np.ndarray:
    """Sample index of each click: the sample nearest the beat's time (time 0 = first click)."""
    t = track.grid.seconds - track.tempo_map.offset_s
    return np.rint(t * sample_rate).astype(np.int64)


def click_audio(track: ClickTrack, sample_rate: int = SAMPLE_RATE, tail_s: float = 0.5) -> np.ndarray:
    """The click as mono float32 samples in [-1, 1].

    Each click is a decaying tone that starts at its peak on its onset sample
    (a cosine, so the onset sample itself is loud) and is cut short before the
    next click, so every onset follows silence and is unambiguous.
    """
    onsets = click_onsets(track, sample_rate)
    if len(onsets) == 0:
        return np.zeros(int(tail_s * sample_rate), dtype=np.float32)
    gaps = np.diff(onsets)
    shortest = int(gaps.min()) if len(gaps) else int(CLICK_S * sample_rate) * 2
    n = max(8, min(int(CLICK_S * sample_rate), int(shortest * 0.8)))
    tt = np.arange(n) / sample_rate
    env = np.exp(-tt / DECAY_S)
    templates = np.stack([amp * env * np.cos(2 * np.pi * f * tt) for f, amp in (AUDIO_VOICES[k] for k in range(4))])
    total = int(onsets[-1]) + n + int(tail_s * sample_rate)
    out = np.zeros(total, dtype=np.float64)
    levels = track.grid.level.astype(np.int64)
    idx = onsets[:, None] + np.arange(n)[None, :]
    np.add.at(out, idx, templates[levels])
    return np.clip(out, -1.0, 1.0).astype(np.float32)


def wav_bytes(samples: np.ndarray, sample_rate: int = SAMPLE_RATE) -> bytes:
    """16-bit PCM mono WAV of float samples in [-1, 1]."""
    pcm = np.rint(np.clip(samples, -1.0, 1.0) * 32767).astype("<i2")
    buf = io.BytesIO()
    with wave.open(buf, "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(sample_rate)
        w.writeframes(pcm.tobytes())
    return buf.getvalue()
