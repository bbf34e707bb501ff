"""Clock sources for cue playback: where the music is (song seconds) at a monotonic instant.

- :class:`InternalClock`: ``time.monotonic`` through a rate (1.0 = the song's tempo).
- :class:`MidiClockSource`: chases an incoming MIDI clock (24 ppqn, start/continue/stop,
  song position pointer) through the song's :class:`~rehearse.music.timeline.TempoMap`.
- :class:`MtcSource`: chases MIDI time code (free-wheel and jam), minus a start offset.
- ``audio[:SONG]`` / ``audio-silent[:SONG]``: the recording's playback position
  (:mod:`rehearse.cues.playback`), played on the output device or on a null device.

Every source is a :class:`rehearse.clock.Clock`: it answers ``now(t)`` (song
seconds, or None when stopped or not locked) and ``wall_at(song_s)`` (the
monotonic time at which the song will reach ``song_s`` at the current speed),
which the player uses to schedule ahead instead of polling.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

from rehearse.drivers import DecodeError, Health
from rehearse.drivers.midi import ClockDecoder, MidiError, MtcDecoder, TimedInput, split_api

from ..clock import Clock
from ..music.audio import AudioError
from ..music.timeline import TempoMap
from . import CueError
from .playback import PlaybackError, recording_clock


class TimedDecoder(Protocol):
    """What a MIDI input source asks of its decoder: messages stamped in monotonic seconds, and the stamps' step."""

    quantum_s: float  # JACK stamps each message at its cycle: the cycle's length (s), 0 when exact

    def feed(self, msg: bytes, t: float) -> None:
        """One MIDI message (raw bytes) received at monotonic ``t`` (s)."""
        ...


class InternalClock:
    """Song time from the monotonic clock: ``song = song0 + (t - t0) * rate`` while running."""

    name = "internal"

    def __init__(self, rate: float = 1.0) -> None:
        self.health = Health("clock:internal")
        self._lock = threading.Lock()
        self._t0 = 0.0
        self._song0 = 0.0
        self.rate = rate
        self.running = False

    def start(self, t: float | None = None) -> None:
        with self._lock:
            if not self.running:
                self._t0 = time.monotonic() if t is None else t
                self.running = True
        self.health.set("ok", f"running ×{self.rate:g}")

    def stop(self, t: float | None = None) -> None:
        with self._lock:
            if self.running:
                t = time.monotonic() if t is None else t
                self._song0 += (t - self._t0) * self.rate
                self.running = False
        self.health.set("ok", "stopped")

    def locate(self, song_s: float, t: float | None = None) -> None:
        with self._lock:
            self._song0 = song_s
            self._t0 = time.monotonic() if t is None else t

    def set_rate(self, rate: float, t: float | None = None) -> None:
        if not 0.01 <= rate <= 20:
            raise CueError(f"rate {rate:g} is outside 1 %–2000 %")
        with self._lock:
            t = time.monotonic() if t is None else t
            if self.running:
                self._song0 += (t - self._t0) * self.rate
                self._t0 = t
            self.rate = rate

    def now(self, t: float) -> float | None:
        with self._lock:
            return self._song0 + (t - self._t0) * self.rate if self.running else self._song0

    def wall_at(self, song_s: float) -> float | None:
        with self._lock:
            if not self.running:
                return None
            return self._t0 + (song_s - self._song0) / self.rate

    def close(self) -> None:
        pass


class MidiInputSource:
    """What the MIDI-clock and time-code sources share: a port (or direct feeding), a lock, health.

    A subclass sets ``name`` and ``decoder`` and says how the decoder gives the song position.
    """

    name = "midi-in"
    decoder: TimedDecoder

    def __init__(self, port: str = "", api: str | None = None) -> None:
        self.port_name, self.api = port, api
        self.health = Health(f"clock:{self.name} {port}".strip())
        self._port: TimedInput | None = None
        self._lock = threading.Lock()
        self.rate = 1.0

    def feed(self, msg: bytes, t: float) -> None:
        with self._lock:
            try:
                self.decoder.feed(msg, t)
            except DecodeError as exc:
                self.health.errors += 1
                self.health.detail = str(exc)
                return
        self.health.sent += 1

    def start(self, t: float | None = None) -> None:
        if self.port_name and self._port is None:
            try:
                self._port = TimedInput(self.port_name, self.feed, api=self.api, virtual=True)
                with self._lock:
                    self.decoder.quantum_s = self._port.quantum_s  # JACK: stamps are per cycle, half a period late
                cycle = f" (stamps per {self._port.quantum_s * 1000:.2f} ms cycle)" if self._port.quantum_s else ""
                self.health.set("ok", f"listening on {self.port_name}{cycle}")
            except MidiError as exc:
                self.health.set("down", str(exc))
        elif not self.port_name:
            self.health.set("ok", "fed directly")

    def stop(self, t: float | None = None) -> None:
        pass  # the sender owns the transport

    def locate(self, song_s: float, t: float | None = None) -> None:
        pass

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None


class MidiClockSource(MidiInputSource):
    """Chases a MIDI clock; the decoder's least-squares fit gives both position and speed."""

    name = "midi"
    decoder: ClockDecoder

    def __init__(self, tempo_map: TempoMap, decoder: ClockDecoder | None = None, port: str = "", api: str | None = None):
        self.tempo_map = tempo_map
        self.decoder = decoder or ClockDecoder()
        super().__init__(port, api)

    @property
    def running(self) -> bool:
        return self.decoder.running

    def set_rate(self, rate: float, t: float | None = None) -> None:
        raise CueError("the rate follows the incoming MIDI clock; change the tempo at the sender")

    def now(self, t: float) -> float | None:
        with self._lock:
            q = self.decoder.quarters(t)
        if q is None:
            return None
        return float(self.tempo_map.ticks_to_seconds(q * self.tempo_map.ticks_per_beat))

    def wall_at(self, song_s: float) -> float | None:
        with self._lock:
            fit = self.decoder._fit() if self.decoder.running else None
        if fit is None:
            return None
        a, slope = fit
        clocks = float(self.tempo_map.seconds_to_ticks(song_s)) / self.tempo_map.ticks_per_beat * 24
        return a + slope * clocks


class MtcSource(MidiInputSource):
    """Chases MIDI time code; ``offset_s`` is the time code at which the song starts (e.g. 3600 for 01:00:00:00)."""

    name = "mtc"
    decoder: MtcDecoder

    def __init__(self, decoder: MtcDecoder | None = None, offset_s: float = 0.0, port: str = "", api: str | None = None):
        self.decoder = decoder or MtcDecoder()
        self.offset_s = offset_s
        super().__init__(port, api)

    @property
    def running(self) -> bool:
        return self.decoder.locked

    def set_rate(self, rate: float, t: float | None = None) -> None:
        raise CueError("the rate follows the incoming time code")

    def now(self, t: float) -> float | None:
        with self._lock:
            s = self.decoder.seconds(t)
        return None if s is None else s - self.offset_s

    def wall_at(self, song_s: float) -> float | None:
        with self._lock:
            anchor = self.decoder._anchor if self.decoder.locked else None
        if anchor is None:
            return None
        tape, t0 = anchor
        return t0 + (song_s + self.offset_s - tape)


def parse_clock(spec: str, tempo_map: TempoMap, mtc_offset_s: float = 0.0, song_path: str | None = None) -> Clock:
    """``internal`` | ``midi:PORT`` | ``mtc:PORT`` (PORT may be ``jack/NAME`` or ``alsa/NAME``)
    | ``audio[:SONG]`` | ``audio-silent[:SONG]``.

    ``audio`` plays the recording (SONG, or the show's ``song_path``; a MIDI song is
    rendered first) on the output device and takes the song time from the playback
    position; ``audio-silent`` is the same clock on a null device (no sound), for
    CI and machines without an output.
    """
    kind, _, port = spec.partition(":")
    if kind in ("audio", "audio-silent"):
        song = port or song_path
        if not song:
            raise CueError(f"--clock {spec}: the show names no song; give it as --clock {kind}:SONG.wav")
        try:
            clock = recording_clock(song, silent=kind == "audio-silent")
        except (AudioError, PlaybackError) as exc:
            raise CueError(f"--clock {spec}: {exc}") from None
        return clock
    api, port = split_api(port)
    if kind == "internal" and not port:
        return InternalClock()
    if kind == "midi" and port:
        return MidiClockSource(tempo_map, port=port, api=api)
    if kind == "mtc" and port:
        return MtcSource(offset_s=mtc_offset_s, port=port, api=api)
    raise CueError(f"--clock {spec!r}: expected internal, midi:PORT, mtc:PORT, audio[:SONG] or audio-silent[:SONG]")
