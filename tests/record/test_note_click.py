"""Recording on a drum machine's click played as notes (`rehearse record --clock notes:PORT`).

The end-to-end test is a mido JACK output playing a jittered click (hi wood block
on the downbeats, low wood block on the other beats, as General MIDI drum notes
on channel 10, one click missing) while the simulated studio streams a clip; the
recorder's measures must sit where the clicks put them.
"""

from __future__ import annotations

import random
import threading
import time

import numpy as np
import pytest

from rehearse.music.timeline import TempoMap
from rehearse.record.metronome import clock_source, note_click_warnings, wait_for_clock
from rehearse.record.recorder import RecordError


def test_the_spec_names_port_note_channel_and_accent() -> None:
    tm = TempoMap.constant(120, (3, 4), 4)
    src = clock_source("notes:jack/drums?note=37&channel=10&accent=36", tm, 2, 4)
    dec = src.decoder
    assert (src.port_name, src.api, dec.note, dec.channel, dec.accent_note) == ("drums", "jack", 37, 9, 36)
    assert len(src.grid_s) == 3 * 6 and src.settle == 5  # all but the last of the 6 count-in clicks
    for bad, what in (("notes:x?note=200", "note=200"), ("notes:x?channel=0", "channel=0"),
                      ("notes:x?velocity=3", "unknown option 'velocity'"), ("notes:", "expected receive")):
        with pytest.raises(RecordError, match=what):
            clock_source(bad, tm, 1, 4)


def _click_feeder(src, t_first: float, period: float, n: int, per_measure: int, jitter: float, drop=()):
    """A thread feeding ``src`` like a port would: returns (thread, stop event, list of sent (beat, t))."""
    from rehearse.drivers.midi import note_on

    stop, sent = threading.Event(), []
    rng = random.Random(7)

    def run() -> None:
        for k in range(n):
            t = t_first + k * period + rng.gauss(0, jitter)
            time.sleep(max(0.0, t - time.monotonic()))
            if stop.is_set():
                return
            if k in drop:
                continue
            # stamped when the drum machine played it, as a port's reader stamps an arrival: this thread waking
            # late on a busy machine (a sleep overshooting by ms) is not the drum machine's tempo
            src.feed(note_on(9, 76, 127) if k % per_measure == 0 else note_on(9, 77, 105), t)
            sent.append((k, t))

    th = threading.Thread(target=run)
    th.start()
    return th, stop, sent


def test_wait_for_clock_finds_the_first_click_and_warns_of_another_tempo() -> None:
    tm = TempoMap.constant(240, (4, 4), 2)
    from rehearse.record.metronome import note_click_source

    src = note_click_source("notes:fed", tm, 1, 2)
    src.port_name = ""  # fed directly, as the port's reader would
    t_first = time.monotonic() + 0.05
    th, stop, sent = _click_feeder(src, t_first, 0.25, 12, 4, 0.002, drop={6})
    try:
        wall = wait_for_clock(src, 0.0, timeout_s=3)
        assert len(sent) == 3  # all but the last count-in click: two beats to start recording before measure 1
    finally:
        th.join()
    k, t = np.array(sent).T
    slope, icept = np.polyfit(k, t, 1)
    assert abs(wall - (t_first + (time.time() - time.monotonic()))) < 0.010
    assert abs(src.now(icept + 4 * slope) - 1.0) < 0.005  # the first click after the count-in is measure 1
    assert note_click_warnings(src, tm, 1) == ["1 click(s) of the drum machine went missing (bridged by the fit)"]
    from rehearse.drivers.midi import note_on

    slow = note_click_source("notes:fed", TempoMap.constant(200, (3, 4), 2), 1, 2)
    for i in range(9):  # 240 bpm in 4/4 against a song at 200 in 3/4
        slow.feed(note_on(9, 76, 127) if i % 4 == 0 else note_on(9, 77, 105), 50.0 + 0.25 * i)
    got = note_click_warnings(slow, TempoMap.constant(200, (3, 4), 2), 1)
    assert any("clicks every 250.0 ms, the song every 300.0 ms" in w for w in got), got
    assert any("accents every 4 clicks, the song's measure has 3" in w for w in got), got


@pytest.mark.peer
def test_recording_follows_a_drum_machines_note_click_through_jack(tmp_path) -> None:
    """Jittered note clicks at 240 bpm (one dropped) from a mido JACK port: measure 1 is the 5th click."""
    from rehearse.drivers.midi import note_off, note_on
    from tests.record.test_click_and_clock import _record_on_jack_clock

    sent: list[tuple[int, float]] = []

    def drum_machine(send, running) -> float:
        rng = random.Random(11)
        period, t_first = 0.25, time.time() + 0.05
        k = 0
        while running() and k < 80:  # like a drum machine: plays until we stop
            t = t_first + k * period + max(-0.006, min(0.006, rng.gauss(0, 0.002)))
            time.sleep(max(0.0, t - time.time()))
            if k != 9:  # a click lost on the way (the second beat of measure 2)
                note = 76 if k % 4 == 0 else 77
                sent.append((k, time.time()))
                send(note_on(9, note, 127 if note == 76 else 105))
                send(note_off(9, note))
            k += 1
        return t_first

    err, header = _record_on_jack_clock(tmp_path, "drum machine", "notes:jack/rh notes in", "onnotes",
                                        drum_machine)
    assert "waiting for the clock" in err
    k, t = np.array(sent).T
    slope, icept = np.polyfit(k, t, 1)  # where the clicks put the beats
    measure1 = icept + 4 * slope  # the first click after the one-measure count-in
    assert abs(header["t_zero"] - measure1) < 0.010, header["t_zero"] - measure1  # the count-in's anchor (the log's)
    from rehearse.library import StepLibrary
    from rehearse.record.recorder import take_from_log
    from rehearse.record.take_log import read_take_log

    logged = take_from_log(read_take_log(tmp_path / "lib" / "recording" / "onnotes.take"))
    with StepLibrary.open(tmp_path / "lib") as lib:
        stored = lib.take("onnotes")["start_s"]
    # the library's take sits on the line through all the take's clicks: its measure 1 is where they put it
    zero = header["t_zero"] + (logged.take_start_s - stored)
    assert abs(zero - measure1) < 0.010, (zero - measure1, header["t_zero"] - measure1)
    assert "clicks of the drum machine: the take moves" in err
    assert "click(s) of the drum machine went missing" in err
    assert "accents every" not in err and "clicks every" not in err  # the right tempo and meter


@pytest.mark.parametrize("argv,message", [
    (["--clock", "notes:drums", "--count-in", "0"], "give --count-in 1"),
    (["--clock", "notes:drums?note=300"], "note=300: expected a whole number 0-127"),
    (["--clock", "notes:drums?tempo=120"], "unknown option 'tempo'"),
])
def test_bad_note_clock_is_one_line(tmp_path, capsys, argv, message) -> None:
    from rehearse.cli import main
    from tests.conftest import BUNDLED

    code = main(["record", "--bpm", "120", "--measures", "1", "--take", "t", "--library", str(tmp_path / "l"),
                 "--source", f"sim://{BUNDLED / 'bvh' / 'cmu_12_01_walk.bvh'}", *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
