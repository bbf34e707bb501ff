"""MIDI time code (MIDI 1.0 Detailed Specification, MTC): quarter and full frames to and from time (pure).

Quarter frame ``F1 0nnndddd``, full frame ``F0 7F <ch> 01 01 hr mn sc fr F7``, ``hr = 0rrhhhhh``
with rr 0 = 24, 1 = 25, 2 = 29.97 drop frame, 3 = 30 fps.
"""

from __future__ import annotations

from .. import DecodeError
from .messages import QUARTER_FRAME, MidiError

MTC_RATES = {0: 24.0, 1: 25.0, 2: 30000 / 1001, 3: 30.0}


def timecode_to_seconds(hours: int, minutes: int, seconds: int, frames: int, rate_code: int) -> float:
    """Seconds for an SMPTE time; 29.97 drop frame skips frame numbers 0 and 1 each minute except every tenth."""
    if rate_code not in MTC_RATES:
        raise DecodeError(f"mtc: rate code {rate_code} is not 0–3")
    nominal = (24, 25, 30, 30)[rate_code]
    if not (0 <= hours <= 23 and 0 <= minutes <= 59 and 0 <= seconds <= 59 and 0 <= frames < nominal):
        raise DecodeError(f"mtc: {hours:02}:{minutes:02}:{seconds:02}:{frames:02} is not a valid time code")
    count = ((hours * 60 + minutes) * 60 + seconds) * nominal + frames
    if rate_code == 2:
        total_minutes = hours * 60 + minutes
        count -= 2 * (total_minutes - total_minutes // 10)
    return count / MTC_RATES[rate_code]


class MtcDecoder:
    """Follows MIDI time code: assembles quarter frames, jams on full frames, free-wheels through dropouts.

    A full time arrives only every 8 quarter frames (2 frames); the time it
    carries is that of the first piece, so at piece 7 the tape is 1.75 frames
    later.  Between quarter frames the position runs on the local clock;
    after ``freewheel_s`` without any, the decoder reports stopped.
    A decoded time more than ``jam_frames`` away from the free-running
    position is a jump (the tape was located): jam to it.
    """

    def __init__(self, freewheel_s: float = 0.25, jam_frames: float = 1.0, quantum_s: float = 0.0) -> None:
        self.freewheel_s = freewheel_s
        self.quantum_s = quantum_s  # the transport's stamp quantum: a time is anchored quantum/2 before its stamp (see ClockDecoder)
        self.jam_frames = jam_frames
        self._pieces: list[int | None] = [None] * 8
        self._expect = 0
        self.rate_code: int | None = None
        self._anchor: tuple[float, float] | None = None  # (tape seconds, monotonic t)
        self._last_qf = 0.0
        self.locked = False
        self.jams = 0

    @property
    def fps(self) -> float:
        return MTC_RATES.get(self.rate_code or 0, 30.0)

    def feed(self, msg: bytes, t: float) -> None:
        """One message: ``F1 data`` quarter frame or a full-frame SysEx; :class:`~drivers.DecodeError` if malformed."""
        if not msg:
            raise DecodeError("mtc: empty message")
        if msg[0] == QUARTER_FRAME:
            if len(msg) != 2 or msg[1] > 0x7F:
                raise DecodeError("mtc: quarter frame is F1 0nnndddd")
            self._quarter(msg[1] >> 4, msg[1] & 0x0F, t)
        elif msg[0] == 0xF0:
            b = bytes(msg)
            if len(b) != 10 or b[1] != 0x7F or b[3:5] != b"\x01\x01" or b[9] != 0xF7 or any(x > 0x7F for x in b[1:9]):
                raise DecodeError("mtc: full frame is F0 7F <ch> 01 01 hr mn sc fr F7")
            rate = (b[5] >> 5) & 0x03
            secs = timecode_to_seconds(b[5] & 0x1F, b[6], b[7], b[8], rate)
            self.rate_code = rate
            self._anchor = (secs, t)  # a full frame locates; motion starts with quarter frames
            self.locked = False
            self.jams += 1
        else:
            raise DecodeError(f"mtc: 0x{msg[0]:02X} is neither a quarter frame nor a full frame")

    def _quarter(self, piece: int, nibble: int, t: float) -> None:
        if piece != self._expect:
            self._pieces = [None] * 8  # out of order (or reverse): start a new sequence
            if piece != 0:
                self._expect = 0
                self._advance(t)
                return
        self._pieces[piece] = nibble
        self._expect = (piece + 1) % 8
        self._advance(t)
        p = [x for x in self._pieces if x is not None]
        if piece == 7 and len(p) == 8:  # all eight pieces of this frame heard
            fr, sc, mn = p[0] | p[1] << 4, p[2] | p[3] << 4, p[4] | p[5] << 4
            hr, rate = p[6] | (p[7] & 0x1) << 4, (p[7] >> 1) & 0x3
            try:
                secs = timecode_to_seconds(hr, mn, sc, fr, rate)
            except DecodeError:
                self._pieces = [None] * 8
                raise
            self.rate_code = rate
            now_tape = secs + 1.75 / MTC_RATES[rate]
            current = self.seconds(t)
            if current is None or not self.locked or abs(current - now_tape) > self.jam_frames / MTC_RATES[rate]:
                self.jams += 1
            self._anchor = (now_tape, t - self.quantum_s / 2)  # re-anchor on every complete time: no drift accumulates
            self.locked = True
            self._pieces = [None] * 8

    def _advance(self, t: float) -> None:
        self._last_qf = t

    def seconds(self, t: float) -> float | None:
        """Tape position (s) at monotonic ``t``; None before the first complete time or after free-wheel ends."""
        if self._anchor is None:
            return None
        tape, t0 = self._anchor
        if not self.locked:
            return tape  # parked at a full-frame locate
        if t - self._last_qf > self.freewheel_s:
            return None
        return tape + (t - t0)


def encode_quarter_frames(seconds: float, rate_code: int = 3) -> list[bytes]:
    """The 8 quarter frames for the time code at ``seconds`` (non-drop rates; for tests and the simulator)."""
    if rate_code == 2:
        raise MidiError("encode_quarter_frames: drop frame is not supported")
    fps = int(MTC_RATES[rate_code])
    total = int(round(seconds * fps))
    fr, s = total % fps, total // fps
    sc, mn, hr = s % 60, (s // 60) % 60, (s // 3600) % 24
    vals = [fr & 0xF, fr >> 4, sc & 0xF, sc >> 4, mn & 0xF, mn >> 4, hr & 0xF, (hr >> 4) | (rate_code << 1)]
    return [bytes((QUARTER_FRAME, (i << 4) | v)) for i, v in enumerate(vals)]


def encode_full_frame(seconds: float, rate_code: int = 3, channel: int = 0x7F) -> bytes:
    """An MTC full-frame SysEx (non-drop rates)."""
    fps = int(MTC_RATES[rate_code])
    total = int(round(seconds * fps))
    fr, s = total % fps, total // fps
    return bytes((0xF0, 0x7F, channel, 0x01, 0x01, (rate_code << 5) | (s // 3600) % 24, (s // 60) % 60, s % 60, fr, 0xF7))


__all__ = ["MTC_RATES", "MtcDecoder", "encode_full_frame", "encode_quarter_frames", "timecode_to_seconds"]
