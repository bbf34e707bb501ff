"""Tempo from MIDI: the 24 ppqn MIDI clock and a drum machine's click played as notes, fitted by least squares (pure).

:class:`ClockDecoder` follows start / continue / stop, song position pointers and the
clock's period; :class:`NoteClickDecoder` numbers the clicks of a note click, bridging
dropped ones; both fit ``t = a + period * n`` through the recent arrivals (:func:`line_fit`).
"""

from __future__ import annotations

from collections import deque

from .. import DecodeError
from .messages import CLOCK, CONTINUE, NOTE_ON, SPP, START, STOP, MidiError, _check_message

PPQN = 24
MIN_CLICK_GAP_S = 0.04  # notes closer than this are one click (a flam, a chord), even before a period is known

def line_fit(points) -> tuple[float, float] | None:
    """Least-squares ``t = a + slope * n`` through ``(n, t)`` points: ``(a, slope)``, or None with fewer than
    two distinct ``n`` or a slope that is not positive (time running backwards is no tempo)."""
    if len(points) < 2:
        return None
    n = len(points)
    mx = sum(c for c, _ in points) / n
    my = sum(t for _, t in points) / n
    sxx = sum((c - mx) ** 2 for c, _ in points)
    if sxx == 0:
        return None
    slope = sum((c - mx) * (t - my) for c, t in points) / sxx
    if slope <= 0:
        return None
    return my - slope * mx, slope


class ClockDecoder:
    """Follows a MIDI clock: position in clocks (24 per quarter note) and the tick period.

    Feed raw messages with their arrival time (monotonic seconds).  The period
    and phase come from a least-squares line through the last ``window`` clock
    arrivals, which averages out the sender's and the transport's jitter.
    ``quarters(t)`` is the song position in quarter notes at time ``t``.

    ``quantum_s``: the transport's timestamp quantum.  rtmidi's JACK input
    stamps every event with the time of the process cycle that delivered it,
    and a sender handing events to JACK "now" (rtmidi's own JACK output, which
    writes them at frame 0 of the next cycle) gets them delivered up to one
    period after it sent them, uniformly: the stamps are late by half a period
    on average (2.67 ms at 256 frames / 48 kHz), a constant that no fit of the
    stamps, nor of rtmidi's delta times (taken at the same cycle), can see.
    The decoder takes each clock as having happened ``quantum_s / 2`` before
    its stamp.  0 (the default) for transports that stamp events one by one.
    """

    def __init__(self, window: int = 48, max_gap_s: float = 0.5, quantum_s: float = 0.0) -> None:
        self.window = window
        self.quantum_s = quantum_s
        self.max_gap_s = max_gap_s
        self.running = False
        self.clocks = 0  # clocks since song start at the last received F8
        self._hist: deque[tuple[int, float]] = deque(maxlen=window)
        self.last_t = 0.0
        self.errors = 0

    def feed(self, msg: bytes, t: float) -> None:
        """One MIDI message (status byte first).  Malformed input raises :class:`~drivers.DecodeError`."""
        if not msg:
            raise DecodeError("midi clock: empty message")
        st = msg[0]
        if st == CLOCK:
            if not self.running:
                return
            self.clocks += 1
            self._hist.append((self.clocks, t - self.quantum_s / 2))
            self.last_t = t
        elif st == START:
            self.running, self.clocks = True, 0
            self._hist.clear()
            self._hist.append((0, t - self.quantum_s / 2))  # the first F8 after FA is clock 1: FA marks position 0
            self.last_t = t
        elif st == CONTINUE:
            self.running = True
            self._hist.clear()
            self._hist.append((self.clocks, t - self.quantum_s / 2))
            self.last_t = t
        elif st == STOP:
            self.running = False
        elif st == SPP:
            if len(msg) != 3 or msg[1] > 0x7F or msg[2] > 0x7F:
                raise DecodeError("midi clock: song position pointer is F2 lsb msb (7-bit each)")
            # 14 bits of MIDI beats (16th notes), 6 clocks each
            self.clocks = (msg[1] | msg[2] << 7) * 6
            self._hist.clear()
        elif st >= 0xF8 or st in (0xF6,):
            return  # other real-time bytes (active sensing, ...) carry no position
        elif st < 0x80:
            raise DecodeError(f"midi clock: 0x{st:02X} is not a status byte")

    @property
    def located_quarters(self) -> float:
        """Where the last clock or song position pointer put the song (quarter notes), running or not."""
        return self.clocks / PPQN

    def period_s(self) -> float | None:
        """Seconds per clock from the recent arrivals (None until two have come)."""
        fit = self._fit()
        return None if fit is None else fit[1]

    def _fit(self) -> tuple[float, float] | None:
        return line_fit(self._hist)  # t = a + slope * clocks

    def quarters(self, t: float) -> float | None:
        """Song position in quarter notes at monotonic time ``t``; None when stopped or not yet locked."""
        if not self.running:
            return None
        if t - self.last_t > self.max_gap_s:
            return None  # the clock died: do not run on blindly
        fit = self._fit()
        if fit is None:
            return None
        a, slope = fit
        pos = (t - a) / slope
        # never run more than one clock ahead of what has arrived (a stalling sender must not be overtaken)
        return min(pos, self.clocks + 1) / PPQN


class NoteClickDecoder:
    """Follows a drum machine's click played as notes: beat times by regression over the recent clicks.

    A click is a note-on with velocity > 0 (velocity 0 is a note-off), on
    ``channel`` (0-15; any when None) and of ``note`` (any when None; with
    ``accent_note`` that note is a click too).  Notes within ``merge`` of a
    period of the previous click are the same click (a kick and a hi-hat
    played together).  Each click gets a beat number: the first is beat 0,
    later ones the previous one plus the whole number of periods since it,
    so a dropped click is bridged (a gap of ~2 periods is 2 beats).  The beat
    times are the least-squares line ``t = a + period * beat`` through the
    last ``window`` clicks, which averages the sender's and transport's jitter
    (the newest beat's error is about 0.55 of the jitter's std with 12 clicks).
    Silence longer than ``stop_periods`` periods (or FC) stops it: ``running``
    turns False at the next message or query (:meth:`running_at`, :meth:`beats`)
    that sees it, and the next click starts again at beat 0.  2.5, not 2: one
    dropped click leaves a gap of 2 periods give or take the jitter.  ``quantum_s`` as for :class:`ClockDecoder`.

    Accents (measure starts): clicks on ``accent_note``, or, without one, on
    another note than most clicks or louder than most by 10 or more.
    """

    def __init__(self, note: int | None = None, channel: int | None = None, accent_note: int | None = None,
                 window: int = 12, stop_periods: float = 2.5, merge: float = 0.3, quantum_s: float = 0.0,
                 max_period_s: float = 3.0) -> None:
        for v, what, top in ((note, "note", 127), (accent_note, "accent note", 127), (channel, "channel", 15)):
            if v is not None and not 0 <= v <= top:
                raise MidiError(f"note click: {what} {v} is outside 0-{top}")
        if window < 2:
            raise MidiError(f"note click: window {window} needs at least 2 clicks")
        self.note, self.channel, self.accent_note = note, channel, accent_note
        self.window, self.stop_periods, self.merge = window, stop_periods, merge
        self.quantum_s, self.max_period_s = quantum_s, max_period_s
        self.running = False
        self.beat = -1  # beat number of the last click
        self.last_t = 0.0
        self.clicks = 0  # clicks since the last (re)start
        self.bridged = 0  # dropped clicks the fit stepped over
        self.starts = 0
        self._hist: deque[tuple[int, float]] = deque(maxlen=window)
        self._marks: deque[tuple[int, int, int]] = deque(maxlen=4096)  # (beat, note, velocity) since the start
        self.history: deque[tuple[int, float]] = deque(maxlen=4096)  # (beat, time) of every click since the start

    def _is_click(self, msg: bytes) -> bool:
        st = msg[0]
        if st & 0xF0 != NOTE_ON or msg[2] == 0:
            return False
        if self.channel is not None and st & 0x0F != self.channel:
            return False
        return self.note is None or msg[1] in (self.note, self.accent_note)

    def feed(self, msg: bytes, t: float) -> None:
        """One MIDI message (status byte first) that arrived at monotonic ``t``; DecodeError if malformed."""
        _check_message(msg, "note click")
        if msg[0] == STOP:
            self.running = False
            return
        if not self._is_click(msg):
            return
        t_click = t - self.quantum_s / 2
        period = self.period_s()
        if self.running and period is None and t_click - self.last_t > self.max_period_s:
            self.running = False  # one click then nothing: that was no tempo
        if self.running and period is not None and t_click - self.last_t > self.stop_periods * period:
            self.running = False
        if not self.running:
            self.running, self.beat, self.clicks = True, 0, 1
            self.starts += 1
            self._hist.clear()
            self._marks.clear()
            self.history.clear()
        else:
            gap = t_click - self.last_t
            ref = period if period is not None else gap
            if gap < max(self.merge * ref, MIN_CLICK_GAP_S):
                self._merge(msg)
                return
            steps = max(1, round(gap / ref)) if period is not None else 1
            self.bridged += steps - 1
            self.beat += steps
            self.clicks += 1
        self._hist.append((self.beat, t_click))
        self.history.append((self.beat, t_click))
        self._marks.append((self.beat, msg[1], msg[2]))
        self.last_t = t_click

    def _merge(self, msg: bytes) -> None:
        """A note played with the previous click: keep the louder (or the accent) as the click's mark."""
        b, note, vel = self._marks[-1]
        if msg[1] == self.accent_note or (self.accent_note is None and msg[2] > vel):
            self._marks[-1] = (b, msg[1], msg[2])

    def _fit(self) -> tuple[float, float] | None:
        return line_fit(self._hist)  # t = a + period * beat

    def period_s(self) -> float | None:
        """Seconds per beat from the recent clicks (None until two have come)."""
        fit = self._fit()
        return None if fit is None else fit[1]

    def beat_time(self, beat: float) -> float | None:
        """The monotonic time of beat number ``beat`` on the current fit (None before two clicks)."""
        fit = self._fit()
        return None if fit is None else fit[0] + fit[1] * beat

    def running_at(self, t: float) -> bool:
        """Whether the click still runs at ``t``: started and not silent for longer than ``stop_periods`` periods."""
        period = self.period_s()
        if not self.running or period is None:
            return False
        if t - self.last_t > self.stop_periods * period:
            self.running = False  # the click stopped: the next one starts again at beat 0
        return self.running

    def beats(self, t: float) -> float | None:
        """Position in beats (0 = the first click) at monotonic ``t``; None when stopped or before two clicks."""
        if not self.running_at(t):
            return None
        a, slope = self._fit()  # type: ignore[misc]  # running_at saw a fit
        # never more than one beat past the last click: a stalling sender must not be overtaken
        return min((t - a) / slope, self.beat + 1.0)

    @property
    def marks(self) -> list[tuple[int, int, int]]:
        """``(beat, note, velocity)`` of every click since the (re)start, the louder (or accent) note of a chord."""
        return list(self._marks)


__all__ = ["MIN_CLICK_GAP_S", "PPQN", "ClockDecoder", "NoteClickDecoder", "line_fit"]
