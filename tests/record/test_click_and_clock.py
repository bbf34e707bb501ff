"""The click and MIDI clock out while recording, and recording on an external MIDI clock: through JACK.

JACK's dummy backend gives real MIDI ports in a container (no ALSA sequencer);
jack_midi_dump is an independent monitor of what we send, and a mido JACK port
in the test is the drum machine whose clock the recorder follows.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np
import pytest

from rehearse.drivers.midi import line_fit
from rehearse.music.timeline import TempoMap
from rehearse.record.metronome import Click, click_events
from tests.conftest import BUNDLED, REPO, require_program

CLIP = BUNDLED / "bvh" / "cmu_12_01_walk.bvh"


def test_click_events_follow_the_tempo_map_with_count_in() -> None:
    tm = TempoMap.constant(120, (3, 4), 4)
    ev = click_events(tm, count_in=1, measures=2, t_start=100.0)
    ons = [(t, m) for t, m in ev if m[0] == 0x99]
    assert len(ons) == 9 and [m[1] for _, m in ons[:4]] == [76, 77, 77, 76]  # a downbeat every 3 beats
    np.testing.assert_allclose([t for t, _ in ons], 100.0 + 0.5 * np.arange(9))
    clocks = [t for t, m in ev if m == b"\xf8"]
    assert len(clocks) == 9 * 24 and abs(clocks[0] - (100 + 0.5 / 24)) < 1e-9 and abs(clocks[-1] - 104.5) < 1e-9
    assert ev[0][1] == b"\xfa" and ev[-1][1] == b"\xfc"
    offs = [m for _, m in ev if m[0] == 0x89]
    assert len(offs) == 9


def test_click_sim_sends_on_time_and_audio_needs_a_device() -> None:
    tm = TempoMap.constant(240, (4, 4), 1)
    c = Click("sim", tm, 1, 1)
    c.open()
    t0 = time.time() + 0.05
    c.start(t0)
    assert c.out.wait(5)
    c.close()
    ons = [t for t, m in c.sent if m[0] == 0x99]
    assert len(ons) == 8
    assert np.abs(np.array(ons) - (t0 + 0.25 * np.arange(8))).max() < 0.01
    from rehearse.drivers.audio_out import output_available
    from rehearse.record.recorder import RecordError

    if output_available():
        pytest.skip("an audio device exists here: the no-device error cannot be shown")
    with pytest.raises(RecordError, match="no audio output device"):
        Click("audio", tm, 1, 1).open()


def test_audio_click_plays_when_a_device_exists() -> None:
    from rehearse.drivers.audio_out import output_available

    if not output_available():
        pytest.skip("no audio output device here (PortAudio found none): --click audio cannot play")
    import sounddevice as sd

    from rehearse.music.click import SAMPLE_RATE

    tm = TempoMap.constant(240, (4, 4), 1)
    c = Click("audio", tm, 0, 1)
    c.open()
    t0 = time.time() + 0.05
    c.start(t0)
    stream = sd.get_stream()
    # playing, at the rate the click's samples were made at, started no earlier than the device's latency
    assert stream.active and stream.samplerate == SAMPLE_RATE
    assert time.time() >= t0 - stream.latency - 0.05
    time.sleep(1.2)
    c.close()
    assert not stream.active  # close() stops the click


def _jack_env(jack):
    return dict(os.environ, JACK_DEFAULT_SERVER=jack.name, PYTHONPATH=str(REPO))


def _port(jack, suffix: str, timeout: float = 30.0) -> str:  # generous: a busy machine starts clients slowly
    from tests.drivers.peers import wait_for

    return wait_for(lambda: [p for p in jack.lsp() if p.endswith(suffix)], timeout, f"JACK port {suffix}")[0]


@pytest.mark.peer
def test_click_and_midi_clock_out_reach_jack_midi_dump(tmp_path) -> None:
    require_program("jackd")
    require_program("jack_midi_dump")
    require_program("jack_connect")
    pytest.importorskip("rtmidi")
    from tests.drivers.peers import Jackd, stop

    # every byte is counted here, not timed: a long period (43 ms) gives the monitor slack, so a loaded
    # machine's late cycle (an xrun of the dummy backend, which drops that cycle's events) is rare
    with Jackd(tmp_path, period=2048, realtime=os.geteuid() == 0) as jack:
        env = _jack_env(jack)
        dump = subprocess.Popen(["jack_midi_dump"], env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True)
        run = subprocess.Popen([sys.executable, "-m", "rehearse", "record", "--bpm", "240", "--measures", "2",
                                "--count-in", "1", "--source", f"sim://{CLIP}", "--click", "midi:jack/rh click",
                                "--ready", "2.0", "--take", "clicked", "--library", str(tmp_path / "lib")],
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            subprocess.run(["jack_connect", _port(jack, "rh click"), "midi-monitor:input"], env=env, check=True,
                           timeout=5)
            out, err = run.communicate(timeout=30)
        finally:
            if run.poll() is None:
                stop(run)
            time.sleep(0.3)
            stop(dump)
        text = dump.stdout.read()
    assert run.returncode == 0, err
    assert "clicked.m001" in out and "clicked.m002" in out
    # jack_midi_dump prints "time: hex bytes  description": keep the bytes
    msgs = [" ".join(ln.split(":", 1)[1].split()[:3]).upper() for ln in text.splitlines() if ":" in ln]
    msgs = [m if m.startswith(("8", "9")) else m.split()[0] for m in msgs]
    notes = [m for m in msgs if m.startswith("99")]
    # 3 measures of 4/4 (one of count-in): 12 clicks, the downbeats on the hi wood block (4C 7F), the other
    # beats (each a pulse in 4/4) on the low wood block (4D 69), as `rehearse click` writes them
    assert notes == ["99 4C 7F", "99 4D 69", "99 4D 69", "99 4D 69"] * 3, notes
    assert msgs.count("F8") == 12 * 24 and msgs[0] == "FA" and msgs[-1] == "FC"
    assert sum(m.startswith("89") for m in msgs) == 12


def _record_on_jack_clock(tmp_path, sender_name: str, clock: str, take: str, send_ticks) -> tuple[str, dict]:
    """`rehearse record --clock CLOCK` in a process, fed by ``send_ticks(send, running)`` from a JACK port of ours.

    ``send_ticks`` returns the Unix time of the clock's position 0; we return (stdout, the take log's header)
    together with that time in the header under ``"_sent_zero"``.
    """
    require_program("jackd")
    require_program("jack_connect")
    pytest.importorskip("rtmidi")
    import mido

    from rehearse.drivers.midi import backend
    from rehearse.record.take_log import read_take_log
    from tests.drivers.peers import Jackd, stop

    with Jackd(tmp_path) as jack:
        env = _jack_env(jack)
        os.environ["JACK_DEFAULT_SERVER"] = jack.name
        try:
            out_port = backend("jack").open_output(sender_name, virtual=True)
        finally:
            del os.environ["JACK_DEFAULT_SERVER"]
        port_name = clock.split("/", 1)[1]
        run = subprocess.Popen([sys.executable, "-m", "rehearse", "record", "--bpm", "240", "--measures", "2",
                                "--count-in", "1", "--source", f"sim://{CLIP}", "--clock", clock, "--take", take,
                                "--library", str(tmp_path / "lib")],
                               env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            subprocess.run(["jack_connect", _port(jack, sender_name), _port(jack, port_name)], env=env,
                           check=True, timeout=5)
            time.sleep(0.3)
            zero = send_ticks(lambda raw: out_port.send(mido.Message.from_bytes(list(raw))),
                              lambda: run.poll() is None)
            out, err = run.communicate(timeout=10)
        finally:
            out_port.close()
            if run.poll() is None:
                stop(run)
    assert run.returncode == 0, err
    assert f"{take}.m001" in out and f"{take}.m002" in out
    header = read_take_log(tmp_path / "lib" / "recording" / f"{take}.take").header
    return err, dict(header, _sent_zero=zero)


@pytest.mark.peer
def test_recording_follows_an_external_midi_clock(tmp_path) -> None:
    """A drum machine's MIDI clock (FA, then F8 at 240 bpm) through JACK: the take sits on its beats."""

    def drum_machine(send, running) -> float:
        period = 0.25 / 24
        t_fa = time.time() + 0.05
        time.sleep(max(0.0, t_fa - time.time()))
        t_fa = time.time()
        send(b"\xfa")
        i = 0
        sent = []  # (clock, when it left): a sleeping Python loop on a busy machine, not a drum machine's crystal
        while running() and time.time() - t_fa < 20:  # like a drum machine: runs until we stop
            i += 1
            time.sleep(max(0.0, t_fa + i * period - time.time()))
            sent.append((i, time.time() - t_fa))
            send(b"\xf8")
        # position 0 of the clock these ticks kept: the least-squares line through the two beats of clocks the
        # recorder settles on (1-48), as the recorder draws it through their arrivals
        fit = line_fit(sent[:48])
        return t_fa + (fit[0] if fit is not None else 0.0)

    err, header = _record_on_jack_clock(tmp_path, "drum machine", "midi:jack/rh clock in", "onclock", drum_machine)
    assert "waiting for the clock" in err
    # the clock's position 0 (FA) is the count-in start: song time 0 (measure 1) is one measure (1 s) later
    assert abs(header["t_zero"] - (header["_sent_zero"] + 1.0)) < 0.010, header["t_zero"] - header["_sent_zero"]


def test_wait_for_clock_on_time_code_and_timeout() -> None:
    """MTC (quarter frames, 30 fps) fed as a port would: the count-in start is where the tape reads 0."""
    import threading

    from rehearse.cues.clocks import MtcSource
    from rehearse.drivers.midi import encode_quarter_frames
    from rehearse.record.metronome import wait_for_clock
    from rehearse.record.recorder import RecordError

    src = MtcSource()
    tape0 = 2.0  # the tape is at 2 s when the sender starts, so position 0 was 2 s before
    t_start = time.monotonic() + 0.05
    stop = threading.Event()

    def send() -> None:
        k = 0
        while not stop.is_set() and k < 8 * 40:
            msg = encode_quarter_frames(tape0 + (k // 8) * 2 / 30, 3)[k % 8]
            time.sleep(max(0.0, t_start + k / 120 - time.monotonic()))
            src.feed(msg, time.monotonic())
            k += 1

    th = threading.Thread(target=send)
    th.start()
    try:
        wall = wait_for_clock(src, 0.0, timeout_s=3)
    finally:
        stop.set()
        th.join()
    want = t_start - tape0 + (time.time() - time.monotonic())
    assert abs(wall - want) < 0.02, wall - want
    with pytest.raises(RecordError, match="no clock arrived"):
        wait_for_clock(MtcSource(), 0.0, timeout_s=0.1)


@pytest.mark.peer
def test_recording_follows_midi_time_code_through_jack(tmp_path) -> None:
    """MTC quarter frames (30 fps, from 00:00:00:00) through JACK: tape 0 is the count-in start."""
    from rehearse.drivers.midi import encode_quarter_frames

    def tape_machine(send, running) -> float:
        t_tape0 = time.time() + 0.05
        k = 0
        while running() and k < 120 * 20:  # a quarter frame every 1/120 s until the take is done
            msg = encode_quarter_frames((k // 8) * 2 / 30, 3)[k % 8]
            time.sleep(max(0.0, t_tape0 + k / 120 - time.time()))
            send(msg)
            k += 1
        return t_tape0

    _err, header = _record_on_jack_clock(tmp_path, "tape machine", "mtc:jack/rh mtc in", "ontape", tape_machine)
    assert abs(header["t_zero"] - (header["_sent_zero"] + 1.0)) < 0.010, header["t_zero"] - header["_sent_zero"]
