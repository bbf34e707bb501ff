"""A recording played on an output device (sounddevice), and where the listener is in it.

:class:`PlaybackClock` plays mono float32 samples at ``sr`` Hz on an output device and
answers a show clock's questions (``start``, ``stop``, ``locate``, ``now(t)``,
``wall_at(song_s)``, ``running``, ``health``), so whoever follows it acts on what the
audience hears rather than on a separate timer.

Where the listener is: each audio callback tells us which sample it fills and
when that buffer reaches the DAC (``outputBufferDacTime``, on the stream's
clock).  :class:`PlaybackPosition` keeps the latest (sample, DAC time) pair and
the offset between the stream's clock and ``time.monotonic``; the song time at
monotonic ``t`` is that sample's time plus the time since it was heard.  That
makes the clock exact to the device's reported latency and free of callback
jitter.  Rate changes are not supported (the recording plays at its speed).

sounddevice needs PortAudio and an output device; :func:`output_available`
says whether there is one (CI machines and containers often have none).
:class:`SilentPlaybackClock` is the same clock on a null device: a thread consumes
the samples in real time without sound, for CI and for a desk that follows a
recording played elsewhere.  Failures are :class:`AudioOutError`, one line each.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from . import DriverError, Health


class AudioOutError(DriverError):
    """No output device, or the device failed."""


@dataclass
class OutputHealth(Health):
    """A playback clock's :class:`Health`: ``sent`` counts buffers served, ``errors`` the underruns."""

    def line(self) -> str:
        """``clock:audio ok 120 buffers (2 underruns)``, or the DOWN / off line of every device."""
        if self.state == "ok":
            return f"{self.name} ok {self.sent} buffers" + (f" ({self.errors} underruns)" if self.errors else "")
        return super().line()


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
        """Hold the position at ``sample`` (not heard yet: ``now`` answers that sample's time)."""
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
        """The monotonic instant ``song_s`` is heard, or None while paused or not yet heard."""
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


class OneShot:
    """Samples playing once on the default output device (:func:`play_once`); :meth:`stop` ends them early."""

    def __init__(self, sd) -> None:
        self._sd = sd

    def stop(self) -> None:
        self._sd.stop()


def play_once(samples: np.ndarray, sr: int, wall_s: float) -> OneShot:
    """Play mono ``samples`` at ``sr`` Hz on the default output so that the first is heard at Unix time ``wall_s``.

    Waits until the device's low output latency before ``wall_s`` (not at all when that is past), then starts
    and returns.  :class:`AudioOutError` without PortAudio or an output device.
    """
    try:
        import sounddevice as sd  # lazy: it raises OSError at import on a machine without PortAudio

        latency = float(sd.query_devices(kind="output")["default_low_output_latency"])
    except Exception as exc:  # noqa: BLE001 — OSError (no PortAudio) or PortAudioError (no device)
        raise AudioOutError(f"no audio output device ({exc})") from None
    wait = wall_s - time.time() - latency
    if wait > 0:
        time.sleep(wait)
    try:
        sd.play(samples, sr)  # at the rate the samples were made at, or they play off tempo
    except Exception as exc:  # noqa: BLE001 — PortAudioError: device busy or gone, rate not supported
        raise AudioOutError(f"cannot play on the output device ({exc})") from None
    return OneShot(sd)


class RecordingClock:
    """What both playback clocks share: the samples, the position, start/stop/locate and the clock's answers.

    ``samples`` are mono float32 at ``sr`` Hz.  A subclass says how buffers reach the
    listener: ``_begin()`` and ``_end()`` start and stop them, ``close()`` lets the
    output go; each buffer it hands out goes through :meth:`_serve`, which advances
    the sample position.
    """

    name = "playback"

    def __init__(self, samples: np.ndarray, sr: int, health_name: str) -> None:
        self.samples = np.ascontiguousarray(samples, dtype=np.float32)
        self.sr = int(sr)
        self.health = OutputHealth(health_name)
        self.position = PlaybackPosition(self.sr)
        self._next = 0  # next sample to hand to the device
        self._lock = threading.Lock()
        self.rate = 1.0

    @property
    def running(self) -> bool:
        """True while the recording plays."""
        return self.position.playing

    @property
    def finished(self) -> bool:
        """True once every sample of the recording has been handed out."""
        return self._next >= len(self.samples)

    def _serve(self, frames: int) -> tuple[int, np.ndarray]:
        """The next ``frames`` samples (zero-padded past the end) and the index of the first."""
        with self._lock:
            start = self._next
            chunk = self.samples[start:start + frames]
            self._next = start + frames
        if len(chunk) < frames:
            chunk = np.concatenate([chunk, np.zeros(frames - len(chunk), dtype=np.float32)])
        return start, chunk

    def _begin(self) -> None:
        raise NotImplementedError

    def _end(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Let the output go."""
        raise NotImplementedError

    def start(self, t: float | None = None) -> None:
        """Play from the current position (``t`` is ignored: the device decides when the first buffer is heard)."""
        self.position.playing = True
        try:
            self._begin()
        except AudioOutError as exc:
            self.position.playing = False
            self.health.set("down", str(exc))
            raise
        self.health.set("ok", "playing")

    def stop(self, t: float | None = None) -> None:
        """Stop the sound and hold the position at what was heard at monotonic ``t`` (default now)."""
        heard = self.position.now(time.monotonic() if t is None else t)
        self._end()
        self.position.playing = False
        self.locate(heard)
        self.health.set("ok", "stopped")

    def locate(self, song_s: float, t: float | None = None) -> None:
        """Move to ``song_s`` seconds into the recording (clipped to its length)."""
        sample = int(np.clip(round(song_s * self.sr), 0, len(self.samples)))
        with self._lock:
            self._next = sample
        self.position.seek(sample)

    def set_rate(self, rate: float, t: float | None = None) -> None:
        """Only 1.0: the recording plays at its own speed."""
        if rate != 1.0:
            raise AudioOutError("the recording plays at its own speed: rate changes need the internal clock")

    def now(self, t: float) -> float:
        """Song seconds heard at monotonic ``t``: a recording's clock always has a position."""
        return self.position.now(t)

    def wall_at(self, song_s: float) -> float | None:
        """The monotonic instant ``song_s`` is heard, or None while not playing."""
        return self.position.wall_at(song_s)


class PlaybackClock(RecordingClock):
    """Play ``samples`` (mono float32 at ``sr`` Hz) on an output device and be the show clock."""

    name = "audio"

    def __init__(self, samples: np.ndarray, sr: int, device: int | str | None = None, blocksize: int = 512) -> None:
        try:
            import sounddevice as sd  # lazy: it raises OSError at import on a machine without PortAudio
        except OSError as exc:
            raise AudioOutError(f"cannot play audio: PortAudio is missing ({exc}); "
                                "Debian: apt-get install libportaudio2") from None
        if not output_available():
            raise AudioOutError("cannot play audio: no output device (--clock audio-silent:SONG runs the same "
                                "clock without sound, or use the internal clock)")
        super().__init__(samples, sr, "clock:audio")
        self._sd = sd
        self._stream = sd.OutputStream(samplerate=self.sr, channels=1, dtype="float32", device=device,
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
            raise AudioOutError(f"cannot play audio: {exc}") from None

    def _end(self) -> None:
        self._stream.stop()

    def close(self) -> None:
        """Close the output stream."""
        self._stream.close()
        self.health.set("off", "closed")


class SilentPlaybackClock(RecordingClock):
    """The recording as the show clock with no sound: a null output device that consumes samples in real time.

    A thread takes one buffer of ``blocksize`` samples every ``blocksize / sr``
    seconds of ``time.monotonic`` and reports it as heard at that instant, so
    song time advances by the recording's sample position exactly as it does
    with :class:`PlaybackClock` (minus the device latency).  For machines with
    no output device: CI, containers, a lighting desk following a recording
    that plays elsewhere.  Stops by itself at the end of the recording.
    """

    name = "audio-silent"

    def __init__(self, samples: np.ndarray, sr: int, blocksize: int = 512) -> None:
        super().__init__(samples, sr, "clock:audio-silent")
        self.blocksize = int(blocksize)
        self._thread: threading.Thread | None = None
        self._halt = threading.Event()

    def _run(self) -> None:
        period = self.blocksize / self.sr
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
        """Stop the thread."""
        self._end()
        self.position.playing = False
        self.health.set("off", "closed")
