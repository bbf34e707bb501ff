"""MIDI messages as bytes: the error family, status bytes, notes, and the well-formedness check (pure)."""

from __future__ import annotations

from .. import DecodeError, DriverError


class MidiError(DriverError):
    """A bad MIDI message, parameter or port."""


CLOCK, START, CONTINUE, STOP, SPP, QUARTER_FRAME = 0xF8, 0xFA, 0xFB, 0xFC, 0xF2, 0xF1
NOTE_ON, NOTE_OFF = 0x90, 0x80


def note_on(channel: int, note: int, velocity: int) -> bytes:
    """A note-on message (channel 0-15, note and velocity 0-127)."""
    if not (0 <= channel <= 15 and 0 <= note <= 127 and 0 <= velocity <= 127):
        raise MidiError(f"note on: channel {channel}, note {note}, velocity {velocity} out of range")
    return bytes((NOTE_ON | channel, note, velocity))


def note_off(channel: int, note: int) -> bytes:
    """A note-off message (velocity 0)."""
    if not (0 <= channel <= 15 and 0 <= note <= 127):
        raise MidiError(f"note off: channel {channel}, note {note} out of range")
    return bytes((NOTE_OFF | channel, note, 0))


_DATA_LENGTHS = {0x80: 3, 0x90: 3, 0xA0: 3, 0xB0: 3, 0xC0: 2, 0xD0: 2, 0xE0: 3}  # channel messages, status included
_SYSTEM_LENGTHS = {0xF1: 2, 0xF2: 3, 0xF3: 2, 0xF6: 1}  # system common with a fixed length


def _check_message(msg: bytes, what: str) -> None:
    """Raise DecodeError unless ``msg`` is one well-formed MIDI message (status first, 7-bit data, right length)."""
    if not msg:
        raise DecodeError(f"{what}: empty message")
    st = msg[0]
    if st < 0x80:
        raise DecodeError(f"{what}: 0x{st:02X} is not a status byte")
    if st == 0xF0:
        if msg[-1] != 0xF7 or any(x > 0x7F for x in msg[1:-1]):
            raise DecodeError(f"{what}: SysEx is F0, 7-bit data, F7")
        return
    if st >= 0xF8:
        if len(msg) != 1:
            raise DecodeError(f"{what}: real-time message 0x{st:02X} is one byte")
        return
    want = _DATA_LENGTHS.get(st & 0xF0) if st < 0xF0 else _SYSTEM_LENGTHS.get(st)
    if want is None:
        raise DecodeError(f"{what}: 0x{st:02X} is an undefined status")
    if len(msg) != want or any(x > 0x7F for x in msg[1:]):
        raise DecodeError(f"{what}: 0x{st:02X} takes {want - 1} data byte(s) of 7 bits, got {bytes(msg[1:]).hex(' ')}")



__all__ = ["CLOCK", "CONTINUE", "NOTE_OFF", "NOTE_ON", "QUARTER_FRAME", "SPP", "START", "STOP", "MidiError", "note_off", "note_on"]
