"""A recording played on an output device (rehearse/drivers/audio_out.py): where the listener is, from the DAC times the
callback reports; the silent (null-device) clock advancing by the sample position in real time, locating,
stopping and ending with the recording; the audible clock where there is a device, a one-line refusal where not."""

from __future__ import annotations

import time

import numpy as np
import pytest

from rehearse.drivers import DriverError
from rehearse.drivers.audio_out import (
    AudioOutError,
    OutputHealth,
    PlaybackClock,
    PlaybackPosition,
    SilentPlaybackClock,
    output_available,
)

SR = 22_050


def tone(seconds: float, sr: int = SR) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    return (0.3 * np.sin(2 * np.pi * 440 * t)).astype(np.float32)


def test_playback_position_follows_the_dac_time_not_the_callback_time():
    pos = PlaybackPosition(48_000)
    pos.playing = True
    # the callback runs at stream time 10.0 (monotonic 100.0) for samples 0.. heard 50 ms later
    pos.report(0, dac_time=10.05, stream_time=10.0, mono_now=100.0)
    assert pos.now(100.05) == pytest.approx(0.0)
    assert pos.now(100.25) == pytest.approx(0.2)
    assert pos.wall_at(1.0) == pytest.approx(101.05)
    # the next buffer (1024 samples later) arrives 1 ms late: the clock does not jump
    pos.report(1024, dac_time=10.05 + 1024 / 48_000, stream_time=10.0 + 1024 / 48_000 + 0.001,
               mono_now=100.0 + 1024 / 48_000 + 0.001)
    assert pos.now(100.25) == pytest.approx(0.2, abs=1e-9)
    pos.playing = False
    assert pos.now(200.0) == pytest.approx(1024 / 48_000) and pos.wall_at(5.0) is None


def test_silent_clock_follows_the_sample_position_in_real_time():
    clock = SilentPlaybackClock(tone(3.0), SR)
    try:
        assert clock.now(time.monotonic()) == 0.0 and not clock.running
        t0 = time.monotonic()
        clock.start()
        time.sleep(0.5)
        t = time.monotonic()
        assert clock.now(t) == pytest.approx(t - t0, abs=0.03)
        # the samples handed out so far are where the clock is, to one buffer
        assert abs(clock._next / SR - clock.now(t)) <= 2 * 512 / SR
        assert clock.wall_at(clock.now(t) + 0.2) == pytest.approx(t + 0.2, abs=1e-6)
        assert clock.health.sent >= int(0.45 * SR / 512) and clock.health.state == "ok"
        assert clock.health.line().startswith(f"clock:audio-silent ok {clock.health.sent} buffers")
    finally:
        clock.close()


def test_silent_clock_locates_stops_and_ends_with_the_recording():
    clock = SilentPlaybackClock(tone(1.0), SR)
    try:
        clock.locate(0.6)
        clock.start()
        time.sleep(0.1)
        assert clock.now(time.monotonic()) == pytest.approx(0.7, abs=0.03)
        clock.stop()
        held = clock.now(time.monotonic())
        time.sleep(0.1)
        assert clock.now(time.monotonic()) == pytest.approx(held, abs=1e-9) and not clock.running
        clock.start()  # carries on from where it stopped, to the end of the recording
        deadline = time.monotonic() + 2.0
        while clock.running and time.monotonic() < deadline:
            time.sleep(0.02)
        assert not clock.running and clock.finished and clock.health.state == "off"
        assert clock.now(time.monotonic()) == pytest.approx(1.0, abs=512 / SR)
        assert clock.wall_at(0.5) is None
        with pytest.raises(AudioOutError, match="own speed"):
            clock.set_rate(1.5)
    finally:
        clock.close()


def test_output_health_counts_buffers_and_underruns_and_says_down_like_every_device():
    health = OutputHealth("clock:audio")
    assert health.line() == "clock:audio off"
    health.set("ok", "playing")
    health.sent, health.errors = 120, 2
    assert health.line() == "clock:audio ok 120 buffers (2 underruns)"
    health.set("down", "cannot play audio: device unplugged")
    assert health.line().startswith("clock:audio DOWN ") and health.line().endswith(": cannot play audio: "
                                                                                   "device unplugged")


def test_playback_clock_plays_where_there_is_an_output_device():
    samples = tone(2.0, 48_000)
    if not output_available():
        with pytest.raises(AudioOutError, match="no output device|PortAudio is missing") as exc:
            PlaybackClock(samples, 48_000)
        assert isinstance(exc.value, DriverError) and "\n" not in str(exc.value)
        pytest.skip("no audio output device here (the clock refuses cleanly, checked above)")
    clock = PlaybackClock(samples, 48_000)
    try:
        clock.start()
        time.sleep(0.5)
        t = time.monotonic()
        assert 0.3 < clock.now(t) < 0.6
        assert clock.wall_at(clock.now(t) + 0.1) == pytest.approx(t + 0.1, abs=0.01)
    finally:
        clock.close()


def test_play_once_starts_at_the_wall_time_or_refuses_in_one_line():
    """play_once (the audio click of `rehearse record --click audio`): a one-line AudioOutError without a device;
    with one, it returns playing no earlier than the device's latency before the time asked for."""
    from rehearse.drivers.audio_out import play_once

    samples = tone(1.0)
    if not output_available():
        with pytest.raises(AudioOutError, match="no audio output device") as exc:
            play_once(samples, SR, time.time() + 0.05)
        assert isinstance(exc.value, DriverError) and "\n" not in str(exc.value)
        return
    import sounddevice as sd

    t0 = time.time() + 0.2
    shot = play_once(samples, SR, t0)
    stream = sd.get_stream()
    try:
        assert stream.active and stream.samplerate == SR
        assert time.time() >= t0 - stream.latency - 0.05
    finally:
        shot.stop()
    assert not stream.active
