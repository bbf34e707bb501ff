"""The click the dancer records to, and the clock the recording follows.

Out (``--click``): ``midi:PORT`` sends the click as General MIDI drum notes
(channel 10: hi wood block on the downbeat, low wood block on the other
beats, as :mod:`rehearse.music.click` writes them) *and* MIDI clock (FA at
the start of the count-in, F8 24 times per quarter note, FC after the last
measure) so a drum machine or DAW can follow; ``audio`` plays the same click
through the output device (:func:`rehearse.drivers.audio_out.play_once`); ``sim`` keeps the events in memory (the simulated
studio); ``none`` is silent.  Events are scheduled on Unix time from the
count-in start (``t_start``), the recorder's clock.

In (``--clock midi:PORT`` / ``mtc:PORT``): the recording follows an external
MIDI clock or time code (the decoders of :mod:`rehearse.drivers.midi`, through the cue
player's clock sources).  The sender's position 0 is the start of the count-in;
:func:`wait_for_clock` returns the Unix time of that instant once the clock is
running and steady.

``--clock notes:PORT[?note=N&channel=C&accent=N]`` follows a drum machine's
click played as notes (:class:`~drivers.midi.NoteClickDecoder`): its first
click is the count-in's first beat, so the first click after the count-in is
measure 1; each click is one click of the song's grid (as ``--click`` plays it).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from urllib.parse import parse_qsl

import numpy as np

from rehearse.drivers.audio_out import AudioOutError, OneShot, output_available, play_once
from rehearse.drivers.midi import (
    CLOCK,
    PPQN,
    START,
    STOP,
    MidiError,
    NoteClickDecoder,
    ScheduledOut,
    note_off,
    note_on,
    open_bytes_output,
    split_api,
)

from ..cues.clocks import MidiInputSource, parse_clock
from ..errors import RehearseError
from ..music.click import DRUM_CHANNEL, MIDI_VOICES, SAMPLE_RATE, click_audio, click_track, with_count_in
from ..music.timeline import TempoMap
from . import accents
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
        self.out: ScheduledOut | None = None
        self._port = None
        self._stream: OneShot | None = None
        self.sent: list[tuple[float, bytes]] = []

    def open(self) -> None:
        """Open the output (a MIDI port appears now, so it can be connected before the count-in)."""
        if self.kind == "sim":
            self._send: Callable[[bytes], None] = lambda _msg: None  # the simulated device only listens
        elif self.kind == "midi" and self._port is None:
            api, name = split_api(self.port_name)
            try:
                self._port, self._send = open_bytes_output(name, api, virtual=True)
            except MidiError as exc:
                raise RecordError(f"--click {self.kind}:{self.port_name}: {exc}") from None
        elif self.kind == "audio":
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
        self.open()
        events = click_events(self.tempo_map, self.count_in, self.measures, t_start)
        out = ScheduledOut(self._send, events, name=f"click {self.port_name or self.kind}").start()
        self.out, self.sent = out, out.sent

    def _start_audio(self, t_start: float) -> None:
        self.open()
        samples = click_audio(click_track(self.tempo_map, self.count_in), SAMPLE_RATE)
        try:
            self._stream = play_once(samples, SAMPLE_RATE, t_start)
        except AudioOutError as exc:
            raise RecordError(f"--click audio: {exc}; use --click midi:PORT") from None

    def close(self) -> None:
        if self.out is not None:
            self.out.close()
        if self._port is not None:
            self._port.close()
            self._port = None
        if self._stream is not None:
            self._stream.stop()
            self._stream = None


def clock_source(spec: str, tempo_map: TempoMap, count_in: int, measures: int | None = None):
    """The clock source for ``midi:PORT`` / ``mtc:PORT`` (the cue player's) or ``notes:PORT[?...]``, on the song
    with its count-in (``measures``: how many the take records, for the note click's grid)."""
    if spec.split(":", 1)[0] == "notes" and spec[len("notes:"):]:
        return note_click_source(spec, tempo_map, count_in, measures or tempo_map.measure_count)
    if spec.split(":", 1)[0] not in ("midi", "mtc") or ":" not in spec:
        raise RecordError(f"--clock {spec!r}: expected receive, source, midi:PORT, mtc:PORT or notes:PORT")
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
        if hasattr(src, "ready"):  # a note click: ready after its own count of clicks
            ready = src.ready()
        else:
            ready = dec.clocks >= settle_clocks if hasattr(dec, "clocks") else bool(getattr(dec, "locked", False))
        if ready and getattr(src, "running", True):
            mono = src.wall_at(origin_s)
            if mono is not None:
                return float(mono) + (time.time() - time.monotonic())
        if on_wait is not None:
            on_wait()
        time.sleep(0.005)
    raise RecordError(f"no clock arrived on {src.port_name!r} within {timeout_s:g} s (is the sender playing?)")


def _extrapolate(x: float, xs: np.ndarray, ys: np.ndarray) -> float:
    """Piecewise-linear ``ys(x)`` through the points, continued along the last (or first) segment outside them."""
    if x > xs[-1]:
        return float(ys[-1] + (x - xs[-1]) * (ys[-1] - ys[-2]) / (xs[-1] - xs[-2]))
    if x < xs[0]:
        return float(ys[0] + (x - xs[0]) * (ys[1] - ys[0]) / (xs[1] - xs[0]))
    return float(np.interp(x, xs, ys))


class NoteClickSource(MidiInputSource):
    """Song time from a drum machine's click played as notes: click ``k`` is the song's click ``k``.

    ``grid_s``: the song time (count-in included, as ``with_count_in`` lays it out) of each click the
    take expects; ``settle``: how many clicks to hear before trusting the fit.
    """

    name = "notes"
    decoder: NoteClickDecoder

    def __init__(self, decoder: NoteClickDecoder, grid_s: np.ndarray, settle: int, port: str = "", api: str | None = None):
        self.decoder, self.grid_s, self.settle = decoder, np.asarray(grid_s, float), settle
        self._k = np.arange(len(self.grid_s), dtype=float)
        super().__init__(port, api)

    @property
    def running(self) -> bool:
        return self.decoder.running

    def ready(self) -> bool:
        """The click runs, has been heard ``settle`` times since it started, and gives a tempo."""
        with self._lock:
            dec = self.decoder
            return dec.running and dec.clicks >= self.settle and dec.period_s() is not None

    def set_rate(self, rate: float, t: float | None = None) -> None:
        raise RecordError("the tempo follows the drum machine's click; change it at the drum machine")

    def zero_from_all_clicks(self) -> tuple[float, int] | None:
        """(monotonic time of click 0, clicks used) from a line through every click of the take heard since
        the start; None after a restart (the clicks no longer count from the count-in) or with fewer than 2.

        The count-in alone fixes click 0 to about the jitter's std; the whole take, to a fraction of it.
        """
        with self._lock:
            dec = self.decoder
            pts = [(b, t) for b, t in dec.history if b < len(self.grid_s)] if dec.starts == 1 else []
        if len(pts) < 2:
            return None
        b, t = np.array(pts, dtype=float).T
        slope, icept = np.polyfit(b, t, 1)
        return float(icept), len(pts)

    def now(self, t: float) -> float | None:
        with self._lock:
            b = self.decoder.beats(t)
        return None if b is None else _extrapolate(b, self._k, self.grid_s)

    def wall_at(self, song_s: float) -> float | None:
        with self._lock:
            return self.decoder.beat_time(_extrapolate(song_s, self.grid_s, self._k))


def _parse_note_spec(spec: str) -> tuple[str, str | None, dict]:
    """``notes:[jack/|alsa/]PORT[?note=N&channel=C&accent=N]`` -> (port, api, NoteClickDecoder keywords)."""
    port, _, query = spec[len("notes:"):].partition("?")
    api, port = split_api(port)
    if not port:
        raise RecordError(f"--clock {spec!r}: expected notes:PORT[?note=N&channel=C&accent=N]")
    kw: dict = {}
    names = {"note": ("note", 0, 127), "accent": ("accent_note", 0, 127), "channel": ("channel", 1, 16)}
    for key, value in parse_qsl(query, keep_blank_values=True):
        if key not in names:
            raise RecordError(f"--clock {spec}: unknown option {key!r} (known: accent, channel, note)")
        field, lo, hi = names[key]
        if not value.isdigit() or not lo <= int(value) <= hi:
            raise RecordError(f"--clock {spec}: {key}={value}: expected a whole number {lo}-{hi}")
        kw[field] = int(value) - (1 if key == "channel" else 0)  # channels 1-16 as drum machines number them
    return port, api, kw


def note_click_source(spec: str, tempo_map: TempoMap, count_in: int, measures: int):
    """The clock source following a drum machine's note click (``notes:PORT?...``) for a take of ``measures``.

    It is ready once it has heard all but the last click of the count-in (at least 2): the
    fit then spans the count-in, and one click is left before measure 1 to start recording.
    """
    port, api, kw = _parse_note_spec(spec)
    try:
        decoder = NoteClickDecoder(**kw)
    except MidiError as exc:
        raise RecordError(f"--clock {spec}: {exc}") from None
    track, _full, keep, origin, _end = _clicks(tempo_map, count_in, measures)
    grid = track.grid.seconds[keep]
    counted = int(np.sum(track.grid.measure[keep] <= count_in))
    settle = max(2, counted - 1)
    return NoteClickSource(decoder, grid, settle, port=port, api=api)


def note_click_warnings(src: NoteClickSource, tempo_map: TempoMap, count_in: int) -> list[str]:
    """What the drum machine's click did that the take should know: another tempo or meter, drops, a restart."""
    dec = src.decoder
    out: list[str] = []
    with src._lock:
        period, marks = dec.period_s(), dec.marks
        bridged, starts = dec.bridged, dec.starts
    downbeats = accents.downbeats(marks, dec.accent_note)
    per_measure = accents.beats_per_measure(downbeats)
    song_period = float(src.grid_s[1] - src.grid_s[0])
    if period is not None and abs(period / song_period - 1) > 0.01:
        out.append(f"the drum machine clicks every {period * 1000:.1f} ms, the song every {song_period * 1000:.1f} "
                   "ms: the take is on the song's tempo from the first click")
    full = with_count_in(tempo_map, count_in)
    expected = int(np.sum((src.grid_s >= float(full.measure_start_s(1)) - 1e-9)
                          & (src.grid_s < float(full.measure_start_s(2)) - 1e-9)))
    if per_measure is not None and per_measure != expected:
        out.append(f"the drum machine accents every {per_measure} clicks, the song's measure has {expected}")
    elif downbeats and downbeats[0] % expected:
        out.append(f"the drum machine's first accent is on its click {downbeats[0] + 1}, not on a measure start")
    if bridged:
        out.append(f"{bridged} click(s) of the drum machine went missing (bridged by the fit)")
    if starts > 1:
        out.append("the drum machine's click stopped and started again during the take")
    return out
