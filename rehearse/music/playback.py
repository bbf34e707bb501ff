"""The recording as the show clock: play it with sounddevice and report where the listener is.

:class:`PlaybackClock` plays a decoded recording on an output device and answers
the cue player's clock protocol (``start``, ``stop``, ``locate``, ``now(t)``,
``wall_at(song_s)``, ``running``, ``health``), so cues fire on what the audience
hears rather than on a separate timer.

Where the listener is: each audio callback tells us which sample it fills and
when that buffer reaches the DAC (``outputBufferDacTime``, on the stream's
clock).  :class:`PlaybackPosition` keeps the latest (sample, DAC time) pair and
the offset between the stream's clock and ``time.monotonic``; the song time at
monotonic ``t`` is that sample's time plus the time since it was heard.  That
makes the clock exact to the device's reported latency and free of callback
jitter.  Rate changes are not supported (the recording plays at its speed).

sounddevice needs PortAudio and an output device; :func:`output_available`
says whether there is one (CI machines and containers often have none).
:class:`SilentPlaybackClock` is the same clock on a null device: it consumes
the samples in real time without sound, for CI and for a desk that follows a
recording played elsewhere.  :func:`recording_clock` opens either from a song
file (a MIDI song is rendered with fluidsynth first).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import RehearseError
from .audio import Audio, load_audio, recording_for

PLAYBACK_SR = 44_100  # Hz: what every output device takes


class PlaybackError(RehearseError):
    """No output device, or the device failed."""


@dataclass
class ClockHealth:
    """The clock's state for the operator's screen (same shape as the drivers' Health)."""

    name: str
    state: str = "off"
    detail: str = ""
    sent: int = 0  # callbacks served
    errors: int = 0  # underruns reported by the device
    reconnects: int = 0
    since: float = field(default_factory=time.monotonic)

    def set(self, state: str, detail: str = "") -> None:
        if state != self.state:
            self.since = time.monotonic()
        self.state, self.detail = state, detail

    def line(self) -> str:
        if self.state == "ok":
            return f"{self.name} ok {self.sent} buffers" + (f" ({self.errors} underruns)" if self.errors else "")
        if self.state == "down":
            return f"{self.name} DOWN {time.monotonic() - self.since:.1f} s: {self.detail}"
        return f"{self.name} off"


class PlaybackPosition:
    """Song seconds at a monotonic instant, from (sample index, DAC time) reports of the audio callback."""

    def __init__(self, sr: int) -> None:
        self.sr = sr
        self._lock = threading.Lock()
        self._sample = 0  # first sample of the latest buffer
        self._dac_mono: float | None = None  # when that sample is heard, on time.monotonic
        self.playing = False

    def report(self, sample: int, dac_time: float, stream_time: float, mono_now: float) -> None:
        """One callback: buffer starting at ``sample`` is heard at ``dac_time`` (stream clock, s)."""
        with self._lock:
            self._sample = sample
            self._dac_mono = mono_now + (dac_time - stream_time)

    def seek(self, sample: int) -> None:
        with self._lock:
            self._sample = sample
            self._dac_mono = None

    def now(self, t: float) -> float:
        """Song seconds heard at monotonic ``t`` (the last reported sample while paused or not yet heard)."""
        with self._lock:
            base = self._sample / self.sr
            if not self.playing or self._dac_mono is None:
                return base
            return base + (t - self._dac_mono)

    def wall_at(self, song_s: float) -> float | None:
        with self._lock:
            if not self.playing or self._dac_mono is None:
                return None
            return self._dac_mono + (song_s - self._sample / self.sr)


def output_available() -> bool:
    """True when PortAudio loads and there is a default output device."""
    try:
        import sounddevice as sd  # lazy: it raises OSError at import on a machine without PortAudio

        sd.query_devices(kind="output")
        return True
    except Exception:  # noqa: BLE001 — OSError (no PortAudio) or PortAudioError (no device)
        return False


class _RecordingClock:
    """What both playback clocks share: the recording, the position, start/stop/locate and the clock protocol.

    A subclass says how buffers reach the listener: ``_begin()`` and ``_end()``
    start and stop them, ``close()`` lets the output go; each buffer it hands out
    goes through :meth:`_serve`, which advances the sample position.
    """

    name = "playback"

    def __init__(self, audio: Audio, health_name: str) -> None:
        self.audio = audio
        self.health = ClockHealth(health_name)
        self.position = PlaybackPosition(audio.sr)
        self._next = 0  # next sample to hand to the device
        self._lock = threading.Lock()
        self.rate = 1.0

    @property
    def running(self) -> bool:
        return self.position.playing

    @property
    def finished(self) -> bool:
        """True once every sample of the recording has been handed out."""
        return self._next >= len(self.audio.samples)

    def _serve(self, frames: int) -> tuple[int, np.ndarray]:
        """The next ``frames`` samples (zero-padded past the end) and the index of the first."""
        with self._lock:
            start = self._next
            chunk = self.audio.samples[start:start + frames]
            self._next = start + frames
        if len(chunk) < frames:
            chunk = np.concatenate([chunk, np.zeros(frames - len(chunk), dtype=np.float32)])
        return start, chunk

    def _begin(self) -> None:
        raise NotImplementedError

    def _end(self) -> None:
        raise NotImplementedError

    def start(self, t: float | None = None) -> None:
        self.position.playing = True
        try:
            self._begin()
        except PlaybackError as exc:
            self.position.playing = False
            self.health.set("down", str(exc))
            raise
        self.health.set("ok", "playing")

    def stop(self, t: float | None = None) -> None:
        heard = self.position.now(time.monotonic() if t is None else t)
        self._end()
        self.position.playing = False
        self.locate(heard)
        self.health.set("ok", "stopped")

    def locate(self, song_s: float, t: float | None = None) -> None:
        sample = int(np.clip(round(song_s * self.audio.sr), 0, len(self.audio.samples)))
        with self._lock:
            self._next = sample
        self.position.seek(sample)

    def set_rate(self, rate: float, t: float | None = None) -> None:
        if rate != 1.0:
            raise PlaybackError("the recording plays at its own speed: rate changes need the internal clock")

    def now(self, t: float) -> float:
        """Song seconds heard at monotonic ``t``: a recording's clock always has a position."""
        return self.position.now(t)

    def wall_at(self, song_s: float) -> float | None:
        return self.position.wall_at(song_s)


class PlaybackClock(_RecordingClock):
    """Play ``audio`` on an output device (sounddevice) and be the show clock: song seconds are the recording's."""

    name = "audio"

    def __init__(self, audio: Audio, device: int | str | None = None, blocksize: int = 512) -> None:
        try:
            import sounddevice as sd
        except OSError as exc:
            raise PlaybackError(f"cannot play audio: PortAudio is missing ({exc}); "
                                "Debian: apt-get install libportaudio2") from None
        if not output_available():
            raise PlaybackError("cannot play audio: no output device (--clock audio-silent:SONG runs the same "
                                "clock without sound, or use the internal clock)")
        super().__init__(audio, "clock:audio")
        self._sd = sd
        self._stream = sd.OutputStream(samplerate=audio.sr, channels=1, dtype="float32", device=device,
                                       blocksize=blocksize, latency="low", callback=self._callback,
                                       finished_callback=self._finished)

    def _callback(self, outdata: np.ndarray, frames: int, time_info, status) -> None:
        start, chunk = self._serve(frames)
        outdata[:, 0] = chunk
        self.position.report(start, time_info.outputBufferDacTime, self._stream.time, time.monotonic())
        self.health.sent += 1
        if status.output_underflow:
            self.health.errors += 1

    def _finished(self) -> None:
        self.position.playing = False
        self.health.set("off", "finished")

    def _begin(self) -> None:
        try:
            self._stream.start()
        except self._sd.PortAudioError as exc:
            raise PlaybackError(f"cannot play audio: {exc}") from None

    def _end(self) -> None:
        self._stream.stop()

    def close(self) -> None:
        self._stream.close()
        self.health.set("off", "closed")


class SilentPlaybackClock(_RecordingClock):
    """The recording as the show clock with no sound: a null output device that consumes samples in real time.

    A thread takes one buffer of ``blocksize`` samples every ``blocksize / sr``
    seconds of ``time.monotonic`` and reports it as heard at that instant, so
    song time advances by the recording's sample position exactly as it does
    with :class:`PlaybackClock` (minus the device latency).  For machines with
    no output device: CI, containers, a lighting desk following a recording
    that plays elsewhere.  Stops by itself at the end of the recording.
    """

    name = "audio-silent"

    def __init__(self, audio: Audio, blocksize: int = 512) -> None:
        super().__init__(audio, "clock:audio-silent")
        self.blocksize = int(blocksize)
        self._thread: threading.Thread | None = None
        self._halt = threading.Event()

    def _run(self) -> None:
        period = self.blocksize / self.audio.sr
        due = time.monotonic()
        while not self._halt.is_set():
            if self.finished:
                self.position.playing = False
                self.health.set("off", "finished")
                return
            start, _ = self._serve(self.blocksize)
            self.position.report(start, due, due, due)  # this buffer is "heard" at its due time
            self.health.sent += 1
            due += period
            late = time.monotonic() - due
            if late > 0.25:  # the machine stalled: carry on from now rather than rushing to catch up
                self.health.errors += 1
                due = time.monotonic()
            self._halt.wait(max(due - time.monotonic(), 0.0))

    def _begin(self) -> None:
        self._halt.clear()
        self._thread = threading.Thread(target=self._run, name="audio-silent clock", daemon=True)
        self._thread.start()

    def _end(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None

    def close(self) -> None:
        self._end()
        self.position.playing = False
        self.health.set("off", "closed")


def recording_clock(song: str | os.PathLike, silent: bool = False, device: int | str | None = None,
                    work_dir: str | os.PathLike | None = None) -> PlaybackClock | SilentPlaybackClock:
    """The show clock from a song file: played on ``device``, or silent (the null device) when ``silent``.

    A MIDI song is rendered to a WAV in ``work_dir`` first (by default a temporary folder, removed once the
    rendering is loaded: the clock plays from memory).
    """
    folder = tempfile.TemporaryDirectory(prefix="rehearse-render-") if work_dir is None else None
    with folder or contextlib.nullcontext():
        wav = recording_for(song, folder.name if folder else work_dir)
        audio = load_audio(wav) if silent else load_audio(wav, sr=PLAYBACK_SR)
    if silent:
        return SilentPlaybackClock(audio)
    return PlaybackClock(audio, device=device)
