"""rehearse/record/accents.py: the measure starts and the meter read off a drum machine's click, as the MIDI
driver marks it (real NoteClickDecoder, real note bytes)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers.midi import NoteClickDecoder, note_off, note_on
from rehearse.record.accents import beats_per_measure, downbeats


def _play(dec: NoteClickDecoder, times, notes, vels) -> None:
    for t, n, v in zip(times, notes, vels):
        dec.feed(note_on(9, n, v), float(t))
        dec.feed(note_off(9, n), float(t) + 0.03)


def test_a_louder_note_played_with_the_click_marks_the_measure_start() -> None:
    dec = NoteClickDecoder()
    for k in range(12):  # 3/4: a kick under the hi-hat on every first beat
        t = 5.0 + 0.4 * k
        dec.feed(note_on(9, 42, 80), t)
        if k % 3 == 0:
            dec.feed(note_on(9, 36, 127), t + 0.002)
    d = downbeats(dec.marks)
    assert d == [0, 3, 6, 9] and beats_per_measure(d) == 3


def test_accents_by_velocity_by_note_or_none() -> None:
    louder = NoteClickDecoder()
    _play(louder, 1.0 + 0.25 * np.arange(8), [37] * 8, [120 if k % 4 == 0 else 90 for k in range(8)])
    assert downbeats(louder.marks) == [0, 4] and beats_per_measure(downbeats(louder.marks)) == 4
    flat = NoteClickDecoder()
    _play(flat, 1.0 + 0.25 * np.arange(8), [37] * 8, [100] * 8)
    assert downbeats(flat.marks) == [] and beats_per_measure([]) is None
    named = NoteClickDecoder(note=37, accent_note=76)
    _play(named, 1.0 + 0.5 * np.arange(6), [76, 37, 76, 37, 76, 37], [100] * 6)
    assert downbeats(named.marks, accent_note=76) == [0, 2, 4]
    assert downbeats(named.marks[:1], accent_note=76) == []  # one click is no meter


@settings(max_examples=80, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 200), st.integers(0, 127), st.integers(1, 127)), max_size=30),
       st.one_of(st.none(), st.integers(0, 127)))
def test_accents_are_clicks_that_were_marked_and_the_meter_is_a_positive_spacing(marks, accent) -> None:
    marks = sorted(marks)
    d = downbeats(marks, accent)
    assert set(d) <= {b for b, _, _ in marks}
    per = beats_per_measure(d)
    assert per is None or (per >= 1 and any(b - a == per for a, b in zip(d, d[1:])))
