"""`rehearse timeline fix SONG.wav --tap`: the space bar on the downbeats sets the grid and the meter.

Run through a real pseudo-terminal (os.openpty) as the command's stdin and stderr, the
keys sent from a thread at the song's downbeat times after the prompt says go
(--no-play: no audio output in CI).
"""

from __future__ import annotations

import os
import select
import sys
import threading
import time
from unittest import mock

import numpy as np
import pytest

from rehearse.cli import main
from rehearse.music.click import click_audio, click_track, wav_bytes
from rehearse.music.song import load_song_map
from rehearse.music.taps import TapError, measure_from_taps
from rehearse.music.timeline import TempoMap

SR = 22_050


def _wait_for(fd: int, text: bytes, timeout_s: float = 60.0) -> bytes:
    """Read ``fd`` until ``text`` appears (an event wait: no fixed sleep)."""
    seen = b""
    end = time.monotonic() + timeout_s
    while text not in seen:
        ready, _, _ = select.select([fd], [], [], max(0.0, end - time.monotonic()))
        if not ready:
            raise AssertionError(f"no {text!r} within {timeout_s:g} s; got {seen[-400:]!r}")
        seen += os.read(fd, 4096)
    return seen


def test_taps_on_the_downbeats_of_a_waltz_give_its_meter_tempo_and_grid(tmp_path):
    tm = TempoMap.constant(120, (3, 4), 12)  # a measure every 1.5 s, downbeats at 0, 1.5, 3 ...
    song = tmp_path / "waltz.wav"
    song.write_bytes(wav_bytes(click_audio(click_track(tm), SR), SR))
    master, slave = os.openpty()
    term_in = os.fdopen(slave, "r", closefd=False)
    term_out = os.fdopen(os.dup(slave), "w")
    errors: list[BaseException] = []

    def person() -> None:
        try:
            _wait_for(master, b"go")
            t0 = time.monotonic()
            for i in range(1, 4):  # the downbeats of measures 2-4, as a person hears them (3: the fewest)
                time.sleep(max(0.0, t0 + 1.5 * i - time.monotonic()))
                os.write(master, b" ")
            _wait_for(master, b"tap 3")
            os.write(master, b"\r")
        except BaseException as exc:  # noqa: BLE001 - reported by the test below
            errors.append(exc)

    keys = threading.Thread(target=person, daemon=True)
    keys.start()
    try:
        with mock.patch.object(sys, "stdin", term_in), mock.patch.object(sys, "stderr", term_out):
            code = main(["timeline", "fix", str(song), "--tap", "--no-play"])
        keys.join(timeout=60)
    finally:
        term_out.close()
        os.close(slave)
        os.close(master)
    assert not errors and code == 0
    fixed = load_song_map(song)
    assert fixed.meters[0].text == "3/4"  # 1.5 s of six tracked eighths: 3/4, the analysis' reading of six
    assert np.median([m.bpm for m in fixed.measures]) == pytest.approx(120, rel=0.03)
    # the grid lands on the song's downbeats (a person's taps, here the pty's latency, within 70 ms)
    starts = np.asarray(fixed.measure_start_s(np.arange(1, 9)))
    assert np.abs(starts - np.asarray(tm.measure_start_s(np.arange(1, 9)))).max() < 0.07


def test_a_skipped_measure_counts_twice_and_stray_taps_are_refused():
    first, measure = measure_from_taps([1.0, 2.5, 5.5, 7.0])  # the tap at 4.0 was missed
    assert first == pytest.approx(1.0) and measure == pytest.approx(1.5)
    with pytest.raises(TapError, match="at least 3"):
        measure_from_taps([1.0, 2.5])
    with pytest.raises(TapError, match="not a steady measure"):
        measure_from_taps([1.0, 2.5, 3.2, 4.0, 5.5])
