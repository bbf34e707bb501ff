"""MIDI for the stage: MIDI Show Control out, MIDI clock, time code and note clicks in, ports.

- :mod:`.messages`: the error family, status bytes, notes, message well-formedness (pure);
- :mod:`.msc`: MIDI Show Control 1.0 to and from bytes (pure);
- :mod:`.timecode`: MIDI time code, quarter and full frames (pure);
- :mod:`.clock`: MIDI clock and a note click followed by least-squares fits (pure);
- :mod:`.ports`: python-rtmidi ports (ALSA or JACK) of the MIDI client ``rehearse``, :class:`MscOut`,
  :class:`ScheduledOut`, :class:`TimedInput`.

Every name the single module ``drivers.midi`` had is importable from here too.
"""

from __future__ import annotations

from .clock import MIN_CLICK_GAP_S, PPQN, ClockDecoder, NoteClickDecoder, line_fit
from .messages import CLOCK, CONTINUE, NOTE_OFF, NOTE_ON, QUARTER_FRAME, SPP, START, STOP, MidiError, note_off, note_on
from .msc import ALL_CALL, MSC_COMMANDS, MSC_FORMATS, MscDecodeError, MscMessage, decode_msc, encode_msc, format_code
from .ports import (
    CLIENT_NAME,
    MscOut,
    RtMidiInput,
    RtMidiOutput,
    ScheduledOut,
    TimedInput,
    backend,
    jack_period_s,
    open_bytes_output,
    open_input,
    open_output,
    split_api,
)
from .timecode import MTC_RATES, MtcDecoder, encode_full_frame, encode_quarter_frames, timecode_to_seconds

__all__ = ["ALL_CALL", "CLIENT_NAME", "CLOCK", "CONTINUE", "MIN_CLICK_GAP_S", "MSC_COMMANDS", "MSC_FORMATS",
           "MTC_RATES", "NOTE_OFF", "NOTE_ON", "PPQN", "QUARTER_FRAME", "SPP", "START", "STOP", "ClockDecoder",
           "MidiError", "MscDecodeError", "MscMessage", "MscOut", "MtcDecoder", "NoteClickDecoder", "RtMidiInput",
           "RtMidiOutput", "ScheduledOut", "TimedInput", "backend", "decode_msc", "encode_full_frame", "encode_msc",
           "encode_quarter_frames", "format_code", "jack_period_s", "line_fit", "note_off", "note_on",
           "open_bytes_output", "open_input", "open_output", "split_api", "timecode_to_seconds"]
