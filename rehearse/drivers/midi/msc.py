"""MIDI Show Control 1.0 (MMA RP-002): commands to and from bytes (pure).

``F0 7F <device> 02 <format> <command> <data> F7``; device 00–6F single, 70–7E groups, 7F
all-call; command formats 01 lighting, 10 sound, 20 machinery, 30 video, 40 projection,
50 process control, 60 pyro, 7F all types; commands 01 GO, 02 STOP, 03 RESUME, 04 TIMED_GO,
05 LOAD, 06 SET, 07 FIRE, 08 ALL_OFF, 09 RESTORE, 0A RESET, 0B GO_OFF; cue data
``Q_number 00 Q_list 00 Q_path`` in ASCII digits with 0x2E for the decimal point.
"""

from __future__ import annotations

from dataclasses import dataclass

from .. import DecodeError
from .messages import MidiError


class MscDecodeError(DecodeError, MidiError):
    """Bytes that are not a valid MIDI Show Control message."""


MSC_FORMATS = {
    "lighting": 0x01, "moving_lights": 0x02, "colour_changers": 0x03, "strobes": 0x04, "lasers": 0x05,
    "chasers": 0x06, "sound": 0x10, "music": 0x11, "cd_players": 0x12, "eprom_playback": 0x13,
    "audio_tape": 0x14, "intercoms": 0x15, "amplifiers": 0x16, "audio_effects": 0x17, "equalisers": 0x18,
    "machinery": 0x20, "rigging": 0x21, "flys": 0x22, "lifts": 0x23, "turntables": 0x24, "trusses": 0x25,
    "robots": 0x26, "animation": 0x27, "floats": 0x28, "breakaways": 0x29, "barges": 0x2A,
    "video": 0x30, "projection": 0x40, "process_control": 0x50, "pyro": 0x60, "all": 0x7F,
}  # fmt: skip
MSC_COMMANDS = {
    "GO": 0x01, "STOP": 0x02, "RESUME": 0x03, "TIMED_GO": 0x04, "LOAD": 0x05, "SET": 0x06, "FIRE": 0x07,
    "ALL_OFF": 0x08, "RESTORE": 0x09, "RESET": 0x0A, "GO_OFF": 0x0B,
}  # fmt: skip
_CMD_NAMES = {v: k for k, v in MSC_COMMANDS.items()}
_CUE_COMMANDS = {"GO", "STOP", "RESUME", "LOAD", "GO_OFF"}  # carry optional Q_number / Q_list / Q_path
ALL_CALL = 0x7F


@dataclass(frozen=True)
class MscMessage:
    """One MSC command as plain data.  Cue number, list and path are strings ('25.5'), '' when absent."""

    command: str
    device: int = ALL_CALL
    format: int | str = 0x01  # a byte, or a name of MSC_FORMATS ('lighting'): format_code reads both
    cue: str = ""
    list: str = ""
    path: str = ""
    control: int = 0  # SET: generic control number 0–16383
    value: int = 0  # SET: value 0–16383
    macro: int = 0  # FIRE: macro number 0–127
    timecode: tuple[int, int, int, int, int] | None = None  # TIMED_GO/SET: (hr with rate bits, mn, sc, fr, ff)


def _check_number(text: str, what: str) -> bytes:
    if text == "":
        return b""
    if not all(c.isdigit() or c == "." for c in text) or text.count(".") > 1 or text in (".",) or not text.isascii():
        raise MidiError(f"MSC {what} {text!r}: only ASCII digits and one decimal point are allowed")
    return text.encode("ascii")  # '.' is 0x2E already


def format_code(fmt: int | str) -> int:
    """A command format byte from a name ('lighting', 'sound', ...) or a number."""
    if isinstance(fmt, str):
        try:
            return MSC_FORMATS[fmt.lower()]
        except KeyError:
            raise MidiError(f"MSC format {fmt!r} is not one of {', '.join(MSC_FORMATS)}") from None
    if not 0x01 <= fmt <= 0x7F:
        raise MidiError(f"MSC format 0x{fmt:02X} is outside 01–7F")
    return fmt


def encode_msc(msg: MscMessage) -> bytes:
    """The SysEx bytes (F0 .. F7) of one MSC command."""
    if not 0 <= msg.device <= 0x7F:
        raise MidiError(f"MSC device id {msg.device} is outside 00–7F")
    cmd = msg.command.upper()
    if cmd not in MSC_COMMANDS:
        raise MidiError(f"MSC command {msg.command!r} is not one of {', '.join(MSC_COMMANDS)}")
    data = b""
    if cmd in _CUE_COMMANDS or cmd == "TIMED_GO":
        q, lst, pth = (_check_number(msg.cue, "cue"), _check_number(msg.list, "list"), _check_number(msg.path, "path"))
        if (pth and not lst) or (lst and not q):
            raise MidiError("MSC: a cue list needs a cue number, and a cue path needs a list")
        parts = [p for p in (q, lst, pth) if p]
        data = b"\x00".join(parts)
        if cmd == "TIMED_GO":
            data = _timecode_bytes(msg.timecode) + data
    elif cmd == "SET":
        for v, what in ((msg.control, "control"), (msg.value, "value")):
            if not 0 <= v <= 0x3FFF:
                raise MidiError(f"MSC SET {what} {v} is outside 0–16383")
        data = bytes((msg.control & 0x7F, msg.control >> 7, msg.value & 0x7F, msg.value >> 7))
        if msg.timecode is not None:
            data += _timecode_bytes(msg.timecode)
    elif cmd == "FIRE":
        if not 0 <= msg.macro <= 0x7F:
            raise MidiError(f"MSC FIRE macro {msg.macro} is outside 0–127")
        data = bytes((msg.macro,))
    return bytes((0xF0, 0x7F, msg.device, 0x02, format_code(msg.format), MSC_COMMANDS[cmd])) + data + b"\xf7"


def _timecode_bytes(tc) -> bytes:
    if tc is None:
        raise MidiError("MSC TIMED_GO needs a time code (hr, mn, sc, fr, ff)")
    if len(tc) != 5 or not all(isinstance(v, int) and 0 <= v <= 0x7F for v in tc):
        raise MidiError(f"MSC time code {tc!r} must be five 7-bit numbers")
    return bytes(tc)


def decode_msc(data: bytes) -> MscMessage:
    """Decode one MSC SysEx (with or without the F0/F7 framing); :class:`MscDecodeError` otherwise."""
    b = bytes(data)
    if b[:1] == b"\xf0":
        if b[-1:] != b"\xf7":
            raise MscDecodeError("MSC: SysEx does not end with F7")
        b = b[1:-1]
    if len(b) < 5 or b[0] != 0x7F or b[2] != 0x02:
        raise MscDecodeError("MSC: not a real-time universal SysEx with sub-ID 02 (7F dev 02 fmt cmd ...)")
    if any(x > 0x7F for x in b):
        raise MscDecodeError("MSC: a data byte has the top bit set")
    device, fmt, cmd_b, rest = b[1], b[3], b[4], b[5:]
    if fmt == 0:
        raise MscDecodeError("MSC: command format 00 is reserved")
    cmd = _CMD_NAMES.get(cmd_b)
    if cmd is None:
        raise MscDecodeError(f"MSC: command 0x{cmd_b:02X} is not supported")
    kw: dict = {}
    if cmd == "TIMED_GO":
        if len(rest) < 5:
            raise MscDecodeError("MSC: TIMED_GO needs 5 time code bytes")
        kw["timecode"] = tuple(rest[:5])
        rest = rest[5:]
    if cmd in _CUE_COMMANDS or cmd == "TIMED_GO":
        fields = rest.split(b"\x00") if rest else []
        if len(fields) > 3:
            raise MscDecodeError("MSC: more than cue, list and path in the cue data")
        texts = []
        for f in fields:
            t = f.decode("ascii")
            if not t or not all(c.isdigit() or c == "." for c in t) or t.count(".") > 1 or t == ".":
                raise MscDecodeError(f"MSC: cue field {t!r} is not ASCII digits with one optional '.'")
            texts.append(t)
        texts += [""] * (3 - len(texts))
        kw.update(cue=texts[0], list=texts[1], path=texts[2])
    elif cmd == "SET":
        if len(rest) not in (4, 9):
            raise MscDecodeError("MSC: SET needs control and value (4 bytes) and optionally a time code (5)")
        kw.update(control=rest[0] | rest[1] << 7, value=rest[2] | rest[3] << 7)
        if len(rest) == 9:
            kw["timecode"] = tuple(rest[4:9])
    elif cmd == "FIRE":
        if len(rest) != 1:
            raise MscDecodeError("MSC: FIRE needs exactly one macro number byte")
        kw["macro"] = rest[0]
    elif rest:
        raise MscDecodeError(f"MSC: {cmd} takes no data")
    return MscMessage(cmd, device=device, format=fmt, **kw)


__all__ = ["ALL_CALL", "MSC_COMMANDS", "MSC_FORMATS", "MscDecodeError", "MscMessage", "decode_msc", "encode_msc", "format_code"]
