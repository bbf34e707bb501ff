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
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import RehearseError
from .audio import Audio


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
        import sounddevice as sd

        sd.query_devices(kind="output")
        return True
    except Exception:  # noqa: BLE001 — OSError (no PortAudio) or PortAudioError (no device)
        return False


class PlaybackClock:
    """Play ``audio`` and be the show clock: song seconds are the recording's seconds."""

    name = "playback"

    def __init__(self, audio: Audio, device: int | str | None = None, blocksize: int = 512) -> None:
        try:
            import sounddevice as sd
        except OSError as exc:
            raise PlaybackError(f"cannot play audio: PortAudio is missing ({exc}); "
                                "Debian: apt-get install libportaudio2") from None
        if not output_available():
            raise PlaybackError("cannot play audio: no output device (use the internal clock instead)")
        self.audio = audio
        self.health = ClockHealth("clock:playback")
        self.position = PlaybackPosition(audio.sr)
        self._next = 0  # next sample to hand to the device
        self._lock = threading.Lock()
        self._sd = sd
        self._stream = sd.OutputStream(samplerate=audio.sr, channels=1, dtype="float32", device=device,
                                       blocksize=blocksize, latency="low", callback=self._callback,
                                       finished_callback=self._finished)
        self.rate = 1.0

    @property
    def running(self) -> bool:
        return self.position.playing

    def _callback(self, outdata: np.ndarray, frames: int, time_info, status) -> None:
        with self._lock:
            start = self._next
            chunk = self.audio.samples[start:start + frames]
            outdata[: len(chunk), 0] = chunk
            outdata[len(chunk):, 0] = 0.0
            self._next = start + frames
        self.position.report(start, time_info.outputBufferDacTime, self._stream.time, time.monotonic())
        self.health.sent += 1
        if status.output_underflow:
            self.health.errors += 1

    def _finished(self) -> None:
        self.position.playing = False
        self.health.set("off", "finished")

    def start(self, t: float | None = None) -> None:
        try:
            self.position.playing = True
            self._stream.start()
        except self._sd.PortAudioError as exc:
            self.position.playing = False
            self.health.set("down", str(exc))
            raise PlaybackError(f"cannot play audio: {exc}") from None
        self.health.set("ok", "playing")

    def stop(self, t: float | None = None) -> None:
        heard = self.position.now(time.monotonic() if t is None else t)
        self._stream.stop()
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

    def now(self, t: float) -> float | None:
        return self.position.now(t)

    def wall_at(self, song_s: float) -> float | None:
        return self.position.wall_at(song_s)

    def close(self) -> None:
        self._stream.close()
        self.health.set("off", "closed")
