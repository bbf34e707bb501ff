"""A drum machine's click as notes: beat times by regression through jitter, drops bridged, accents, fuzzing.

MIDI 1.0 Detailed Specification: note on 9n kk vv (a velocity of 0 is a note
off), note off 8n kk vv, FC stop; data bytes have the top bit clear.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers import DecodeError
from rehearse.drivers.midi import MidiError, NoteClickDecoder, note_off, note_on


def _play(dec: NoteClickDecoder, times, notes=None, vel=100, channel=9) -> None:
    for i, t in enumerate(times):
        n = 37 if notes is None else notes[i]
        dec.feed(note_on(channel, n, vel), float(t))
        dec.feed(note_off(channel, n), float(t) + 0.03)


@settings(max_examples=60, deadline=None)
@given(bpm=st.floats(60, 300), jitter_ms=st.floats(0.5, 8.0), seed=st.integers(0, 2**31 - 1))
def test_estimated_beat_times_beat_the_jitter(bpm: float, jitter_ms: float, seed: int) -> None:
    """Each click's beat time estimated from the clicks so far is closer to the truth than the click itself."""
    rng = np.random.default_rng(seed)
    period, sigma = 60 / bpm, jitter_ms / 1000
    n = 600  # consecutive estimates share 11 of 12 clicks: the RMS needs many to settle
    true = 100.0 + period * np.arange(n)
    heard = true + rng.normal(0, sigma, n)
    dec = NoteClickDecoder()
    est = []
    for k, t in enumerate(heard):
        dec.feed(note_on(9, 37, 100), float(t))
        if k >= dec.window:  # once the window is full
            est.append(dec.beat_time(k) - true[k])
            assert dec.beat == k
    rms = float(np.sqrt(np.mean(np.square(est))))
    assert rms < 0.8 * sigma, (rms, sigma)  # ~0.54 expected for the newest of 12 points; the clicks are at 1.0
    assert abs(dec.period_s() - period) < 0.45 * sigma  # the slope of 12 points: std 0.084 sigma
    t = float(true[-1] + 0.4 * period)
    assert dec.beats(t) == pytest.approx(n - 1 + 0.4, abs=4 * sigma / period)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), drops=st.sets(st.integers(3, 58), max_size=8))
def test_dropped_clicks_are_bridged(seed: int, drops: set[int]) -> None:
    """Single missing clicks (gaps of ~2 periods) count as the beats they were; positions stay on the beat."""
    drops = {d for d in drops if d - 1 not in drops}  # one at a time: two in a row is a stop
    rng = np.random.default_rng(seed)
    period, sigma = 0.5, 0.003
    keep = [k for k in range(60) if k not in drops]
    dec = NoteClickDecoder()
    for k in keep:
        dec.feed(note_on(9, 42, 90), 10.0 + k * period + float(rng.normal(0, sigma)))
        assert dec.beat == k
    assert dec.bridged == len(drops) and dec.starts == 1
    assert dec.beats(10.0 + 59.5 * period) == pytest.approx(59.5, abs=0.03)


def test_velocity_zero_other_channels_notes_and_messages_are_not_clicks() -> None:
    dec = NoteClickDecoder(note=36, channel=9)
    dec.feed(note_on(9, 36, 0), 1.0)  # velocity 0: a note off
    dec.feed(note_on(0, 36, 100), 1.0)  # another channel
    dec.feed(note_on(9, 38, 100), 1.0)  # another note
    dec.feed(bytes((0xB9, 7, 100)), 1.0)  # a controller
    dec.feed(b"\xf8", 1.0)
    dec.feed(bytes((0xF0, 0x7E, 0x7F, 0x06, 0x01, 0xF7)), 1.0)
    assert dec.clicks == 0 and not dec.running
    dec.feed(note_on(9, 36, 100), 2.0)
    dec.feed(note_on(9, 36, 100), 2.5)
    assert dec.clicks == 2 and dec.period_s() == pytest.approx(0.5)


def test_a_chord_is_one_click_and_accents_mark_measures() -> None:
    """Kick with hi-hat on the downbeat (a different note, louder) in 3/4: one click each, accents every 3."""
    dec = NoteClickDecoder()
    for k in range(12):
        t = 5.0 + 0.4 * k
        if k % 3 == 0:
            dec.feed(note_on(9, 42, 80), t)
            dec.feed(note_on(9, 36, 127), t + 0.002)
        else:
            dec.feed(note_on(9, 42, 80), t)
    assert dec.clicks == 12 and dec.beat == 11
    # one mark per click, the accent (kick 2 ms after the hat) folded into its click: record.accents reads them
    assert dec.marks == [(k, 36, 127) if k % 3 == 0 else (k, 42, 80) for k in range(12)]
    louder = NoteClickDecoder()
    for k in range(8):
        louder.feed(note_on(9, 37, 120 if k % 4 == 0 else 90), 1.0 + 0.25 * k)
    assert [v for _, _, v in louder.marks] == [120, 90, 90, 90, 120, 90, 90, 90]


def test_silence_stops_and_the_next_click_starts_again() -> None:
    dec = NoteClickDecoder()
    _play(dec, 1.0 + 0.5 * np.arange(6))
    assert dec.running_at(3.5 + 1.0)  # 2 periods: maybe a dropped click
    assert dec.beats(3.5 + 1.0) == pytest.approx(6.0)  # capped one beat past the last click
    assert not dec.running_at(3.5 + 1.3) and not dec.running and dec.beats(3.5 + 1.3) is None
    dec.feed(note_on(9, 37, 100), 10.0)
    assert dec.running and dec.beat == 0 and dec.starts == 2 and dec.period_s() is None
    dec.feed(b"\xfc", 10.1)  # a stop from the sender
    assert not dec.running


def test_quantum_takes_half_a_cycle_off_each_stamp() -> None:
    dec = NoteClickDecoder(quantum_s=0.004)
    _play(dec, [1.0, 1.5, 2.0])
    assert dec.beat_time(0) == pytest.approx(0.998)


@pytest.mark.parametrize("raw", [b"", b"\x25", b"\x99\x24", b"\x99\x24\x80", b"\x99\x24\x40\x01", b"\xc9",
                                 b"\xf4", b"\xf0\x01\x02", b"\xf8\x00", b"\xf2\x00"])
def test_malformed_messages_raise_decode_error(raw: bytes) -> None:
    with pytest.raises(DecodeError, match="note click"):
        NoteClickDecoder().feed(raw, 1.0)


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(MidiError, match="channel 16"):
        NoteClickDecoder(channel=16)
    with pytest.raises(MidiError, match="note 128"):
        NoteClickDecoder(note=128)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.binary(min_size=0, max_size=6), st.floats(0, 1e4)), max_size=40))
def test_fuzz_only_decode_errors(messages) -> None:
    dec = NoteClickDecoder()
    for raw, t in sorted(messages, key=lambda m: m[1]):
        try:
            dec.feed(raw, t)
        except DecodeError:
            pass
        b = dec.beats(t)
        assert b is None or (np.isfinite(b) and b <= dec.beat + 1)  # never past one beat after the last click
    assert all(0 <= b <= dec.beat for b, _, _ in dec.marks)
