"""Measure starts from a drum machine's click: which clicks are accented, and how many beats a measure has.

The MIDI driver (:class:`rehearse.drivers.midi.NoteClickDecoder`) numbers the clicks and keeps
each one's mark, ``(beat, note, velocity)`` (:attr:`~rehearse.drivers.midi.NoteClickDecoder.marks`);
reading a meter into them is the recording's business, so it lives here.
"""

from __future__ import annotations

from collections.abc import Iterable

ACCENT_VELOCITY = 10  # a click this much louder than the usual (median) click is an accent


def downbeats(marks: Iterable[tuple[int, int, int]], accent_note: int | None = None) -> list[int]:
    """Beat numbers of the accented clicks (measure starts) among ``marks`` ``(beat, note, velocity)``.

    With ``accent_note`` the accents are the clicks on that note; without, the clicks on another
    note than most clicks, or louder than the median click of that note by :data:`ACCENT_VELOCITY`
    or more.  ``[]`` with fewer than two clicks, or when no click stands out.
    """
    marks = list(marks)
    if len(marks) < 2:
        return []
    if accent_note is not None:
        return [b for b, n, _ in marks if n == accent_note]
    notes = [n for _, n, _ in marks]
    common = max(set(notes), key=notes.count)
    vels = sorted(v for _, n, v in marks if n == common)
    median = vels[len(vels) // 2]
    return [b for b, n, v in marks if n != common or v >= median + ACCENT_VELOCITY]


def beats_per_measure(accents: list[int]) -> int | None:
    """The most common spacing of the accents (beat numbers, increasing), in beats; None with fewer than two."""
    steps = [b - a for a, b in zip(accents, accents[1:]) if b > a]
    return max(set(steps), key=steps.count) if steps else None


__all__ = ["ACCENT_VELOCITY", "beats_per_measure", "downbeats"]
