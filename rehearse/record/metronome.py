"""The click the dancer records to, and the clock the recording follows.

Out (``--click``): ``midi:PORT`` sends the click as General MIDI drum notes
(channel 10: hi wood block on the downbeat, low wood block on the other
beats, as :mod:`rehearse.music.click` writes them) *and* MIDI clock (FA at
the start of the count-in, F8 24 times per quarter note, FC after the last
measure) so a drum machine or DAW can follow; ``audio`` plays the same click
through sounddevice; ``sim`` keeps the events in memory (the simulated
studio); ``none`` is silent.  Events are scheduled on Unix time from the
count-in start (``t_start``), the recorder's clock.

In (``--clock midi:PORT`` / ``mtc:PORT``): the recording follows an external
MIDI clock or time code (the decoders of :mod:`drivers.midi`, through the cue
player's clock sources).  The sender's position 0 is the start of the count-in;
:func:`wait_for_clock` returns the Unix time of that instant once the clock is
running and steady.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ..music.click import DRUM_CHANNEL, MIDI_VOICES, click_audio, click_track
from ..music.timeline import TempoMap
from .recorder import RecordError

NOTE_S = 0.05  # a click note's length (s): off well before the next even at 300 bpm in sixteenths


def _clicks(tempo_map: TempoMap, count_in: int, measures: int):
    track = click_track(tempo_map, count_in)
    full = track.tempo_map
    last = count_in + measures
    keep = track.grid.measure <= last
    origin = float(full.measure_start_s(1))
    return track, full, keep, origin, float(full.measure_start_s(last + 1))


def click_events(tempo_map: TempoMap, count_in: int, measures: int, t_start: float,
                 clock: bool = True) -> list[tuple[float, bytes]]:
    """``(unix time, MIDI bytes)`` of the click notes (and MIDI clock) for ``count_in`` + ``measures`` measures."""
    from drivers.midi import CLOCK, PPQN, START, STOP, note_off, note_on

    track, full, keep, origin, end_s = _clicks(tempo_map, count_in, measures)
    beats = track.grid.seconds[keep] - origin + t_start
    levels = track.grid.level[keep].astype(int)
    events: list[tuple[float, bytes]] = []
    for t, lvl in zip(beats.tolist(), levels.tolist()):
        note, vel = MIDI_VOICES[min(lvl, 2)]
        events.append((t, note_on(DRUM_CHANNEL, note, vel)))
        events.append((t + NOTE_S, note_off(DRUM_CHANNEL, note)))
    if clock:
        tpb = full.ticks_per_beat
        t0 = float(full.seconds_to_ticks(origin))
        n = int(np.floor((float(full.seconds_to_ticks(end_s)) - t0) / tpb * PPQN + 1e-9))
        ticks = np.asarray(full.ticks_to_seconds(t0 + np.arange(1, n + 1) * tpb / PPQN)) - origin + t_start
        events.append((t_start - 1e-4, bytes((START,))))  # FA marks position 0; the first F8 is clock 1
        events += [(float(t), bytes((CLOCK,))) for t in ticks]
        events.append((end_s - origin + t_start + 1e-4, bytes((STOP,))))
    return sorted(events, key=lambda e: e[0])


def beat_times(tempo_map: TempoMap, count_in: int, measures: int, t_start: float) -> np.ndarray:
    """Unix times of every click (count-in included)."""
    track, _full, keep, origin, _ = _clicks(tempo_map, count_in, measures)
    return track.grid.seconds[keep] - origin + t_start


class Click:
    """A running click: :meth:`start` at the count-in start, :meth:`close` when the take ends."""

    def __init__(self, spec: str, tempo_map: TempoMap, count_in: int, measures: int) -> None:
        kind, _, port = spec.partition(":")
        if kind not in ("midi", "audio", "sim", "none") or (kind == "midi") != bool(port):
            raise RecordError(f"--click {spec!r}: expected midi:PORT, audio, sim or none")
        self.kind, self.port_name = kind, port
        self.tempo_map, self.count_in, self.measures = tempo_map, count_in, measures
        self.out = None
        self._port = None
        self._stream = None
        self.sent: list[tuple[float, bytes]] = []

    def open(self) -> None:
        """Open the output (a MIDI port appears now, so it can be connected before the count-in)."""
        if self.kind == "sim":
            self._send: Callable[[bytes], None] = lambda _msg: None  # the simulated device only listens
        elif self.kind == "midi" and self._port is None:
            from drivers.midi import MidiError, open_bytes_output

            api, name = None, self.port_name
            if "/" in name and name.split("/", 1)[0] in ("jack", "alsa"):
                api, name = name.split("/", 1)
            try:
                self._port, self._send = open_bytes_output(name, api, virtual=True)
            except MidiError as exc:
                raise RecordError(f"--click {self.kind}:{self.port_name}: {exc}") from None
        elif self.kind == "audio":
            from ..music.playback import output_available

            if not output_available():
                raise RecordError("--click audio: no audio output device (PortAudio found none); "
                                  "use --click midi:PORT")

    def start(self, t_start: float) -> None:
        """Schedule the click so the count-in's first beat sounds at Unix time ``t_start``."""
        if self.kind == "none":
            return
        if self.kind == "audio":
            self._start_audio(t_start)
            return
        from drivers.midi import ScheduledOut

        self.open()
        events = click_events(self.tempo_map, self.count_in, self.measures, t_start)
        self.out = ScheduledOut(self._send, events, name=f"click {self.port_name or self.kind}").start()
        self.sent = self.out.sent

    def _start_audio(self, t_start: float) -> None:
        import sounddevice as sd

        self.open()

        track = click_track(self.tempo_map, self.count_in)
        samples = click_audio(track)
        sr = 48_000
        wait = t_start - time.time() - float(sd.query_devices(kind="output")["default_low_output_latency"])
        if wait > 0:
            time.sleep(wait)
        sd.play(samples, sr)
        self._stream = sd

    def close(self) -> None:
        if self.out is not None:
            self.out.close()
        if self._port is not None:
            self._port.close()
            self._port = None
        if self._stream is not None:
            self._stream.stop()
            self._stream = None


def clock_source(spec: str, tempo_map: TempoMap, count_in: int):
    """The cue player's clock source for ``midi:PORT`` / ``mtc:PORT``, on the song with its count-in."""
    from ..cues.clocks import parse_clock
    from ..errors import RehearseError
    from ..music.click import with_count_in

    if spec.split(":", 1)[0] not in ("midi", "mtc") or ":" not in spec:
        raise RecordError(f"--clock {spec!r}: expected receive, source, midi:PORT or mtc:PORT")
    try:
        return parse_clock(spec, with_count_in(tempo_map, count_in))
    except RehearseError as exc:
        raise RecordError(str(exc)) from None


def wait_for_clock(src, origin_s: float = 0.0, timeout_s: float = 30.0, settle_clocks: int = 48, on_wait=None) -> float:
    """Unix time of the external clock's position 0 (the count-in start), once it runs steadily.

    Waits for ``settle_clocks`` MIDI clocks (default 48, two beats: the
    decoder's whole fitting window, so one late tick moves the phase little) or
    a locked time code; RecordError after ``timeout_s`` without one.  The
    count-in's first beats pass meanwhile (their frames are not part of any clip).
    ``origin_s`` is the count-in start on the clock source's song
    (``with_count_in(tempo_map).measure_start_s(1)``, 0 for a plain ``--bpm`` song).
    """
    src.start()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        dec = src.decoder
        ready = dec.clocks >= settle_clocks if hasattr(dec, "clocks") else bool(getattr(dec, "locked", False))
        if ready and getattr(src, "running", True):
            mono = src.wall_at(origin_s)
            if mono is not None:
                return float(mono) + (time.time() - time.monotonic())
        if on_wait is not None:
            on_wait()
        time.sleep(0.005)
    raise RecordError(f"no clock arrived on {src.port_name!r} within {timeout_s:g} s (is the sender playing?)")
