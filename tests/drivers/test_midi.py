"""MIDI Show Control, MIDI clock and MTC: spec examples, fuzzing, and MSC through JACK to jack_midi_dump.

Specs: MIDI Show Control 1.0 (MMA RP-002, 1991) §2.1 (F0 7F dev 02 fmt cmd data F7),
§3 (device ids, command formats), §4.1 (cue data: ASCII digits, 2E for '.', 00
separators), §4.4 SET (control number and value, LSB first), §4.7 FIRE
(macro number).  MIDI 1.0 Detailed Specification: timing clock (F8, 24 per
quarter note), start/continue/stop (FA/FB/FC), song position pointer (F2 lsb
msb in MIDI beats = 6 clocks); MIDI Time Code (F1 0nnndddd quarter frames,
F0 7F cc 01 01 hr mn sc fr F7 full frame, hr = 0rrhhhhh).
"""

from __future__ import annotations

import math
import os
import random
import subprocess
import threading
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers import DecodeError
from rehearse.drivers.midi import (
    ClockDecoder,
    MidiError,
    MscDecodeError,
    MscMessage,
    MscOut,
    MtcDecoder,
    decode_msc,
    encode_full_frame,
    encode_msc,
    encode_quarter_frames,
    timecode_to_seconds,
)
from tests.conftest import require_program
from tests.drivers.peers import Jackd, wait_for

SPEC_EXAMPLES = [
    # GO cue 1.5 in list 2, lighting, all-call (protocols.md, verified through JACK)
    (MscMessage("GO", cue="1.5", list="2"), "F0 7F 7F 02 01 01 31 2E 35 00 32 F7"),
    # §4.1: "25.5" is 32 35 2E 35; with list 3 and path 7; device 01; sound format 10
    (MscMessage("GO", device=1, format=0x10, cue="25.5", list="3", path="7"), "F0 7F 01 02 10 01 32 35 2E 35 00 33 00 37 F7"),
    (MscMessage("STOP", device=0x6F), "F0 7F 6F 02 01 02 F7"),
    (MscMessage("RESUME", cue="12"), "F0 7F 7F 02 01 03 31 32 F7"),
    # SET control 300 (0x12C -> 2C 02) to 1000 (0x3E8 -> 68 07)
    (MscMessage("SET", control=300, value=1000), "F0 7F 7F 02 01 06 2C 02 68 07 F7"),
    (MscMessage("FIRE", macro=5, format="lighting"), "F0 7F 7F 02 01 07 05 F7"),
    (MscMessage("ALL_OFF", format=0x7F), "F0 7F 7F 02 7F 08 F7"),
]


@pytest.mark.parametrize("msg,hexbytes", SPEC_EXAMPLES)
def test_msc_encode_byte_for_byte_and_decode_back(msg, hexbytes):
    raw = encode_msc(msg)
    assert raw == bytes.fromhex(hexbytes)
    back = decode_msc(raw)
    assert back.command == msg.command and back.device == msg.device and back.cue == msg.cue


@pytest.mark.parametrize(
    "msg",
    [
        MscMessage("GO", cue="1..5"),
        MscMessage("GO", cue="A"),
        MscMessage("GO", list="2"),  # a list needs a cue
        MscMessage("GO", device=0x80),
        MscMessage("JUMP"),
        MscMessage("SET", control=20000),
        MscMessage("FIRE", macro=128),
        MscMessage("GO", format="smell"),
    ],
)
def test_msc_refuses_bad_commands(msg):
    with pytest.raises(MidiError):
        encode_msc(msg)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=40))
def test_msc_decode_fuzz(raw):
    try:
        m = decode_msc(raw)
    except MscDecodeError as exc:
        assert "\n" not in str(exc)
    else:  # what decodes is a message we can send again as it was understood
        assert decode_msc(encode_msc(m)) == m


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(["GO", "STOP", "RESUME", "LOAD", "GO_OFF"]),
    st.integers(0, 0x7F),
    st.from_regex(r"\A[0-9]{1,4}(\.[0-9]{1,3})?\Z"),
    st.from_regex(r"\A([0-9]{1,3})?\Z"),
)
def test_msc_round_trip(cmd, dev, cue, lst):
    m = MscMessage(cmd, device=dev, cue=cue, list=lst)
    assert decode_msc(encode_msc(m)) == m


# -- MIDI clock ---------------------------------------------------------------------


def test_clock_follows_start_ticks_and_spp():
    d = ClockDecoder()
    d.feed(b"\xfa", 10.0)
    period = 0.5 / 24  # 120 bpm
    for i in range(1, 49):
        d.feed(b"\xf8", 10.0 + i * period)
    assert abs(d.period_s() - period) < 1e-9
    assert abs(d.quarters(10.0 + 48 * period) - 2.0) < 1e-9
    d.feed(b"\xfc", 12.1)
    assert d.quarters(12.2) is None
    d.feed(bytes([0xF2, 0x10, 0x00]), 12.3)  # SPP 16 sixteenths = 4 quarters
    assert d.located_quarters == 4.0
    d.feed(b"\xfb", 13.0)
    d.feed(b"\xf8", 13.0 + period)
    assert d.clocks == 97


def test_clock_regression_averages_jitter():
    rnd = random.Random(1)
    d = ClockDecoder()
    d.feed(b"\xfa", 0.0)
    period = 60 / 100 / 24
    errs = []
    for i in range(1, 400):
        d.feed(b"\xf8", i * period + rnd.uniform(-0.002, 0.002))
        t = i * period + 0.004
        q = d.quarters(t)
        if i > 48 and q is not None:
            errs.append(abs(q - t / (60 / 100)) * 0.6)
    assert max(errs) < 0.0015  # seconds


def _jack_stamps(send_times, cycle_s, wake_s=0.0003):
    """What rtmidi's JACK input reports for events a JACK-output client sent at ``send_times``: each is
    written at frame 0 of the next cycle and stamped when that cycle's process callback runs."""
    import math

    return [(math.floor(s / cycle_s) + 1) * cycle_s + wake_s for s in send_times]


def test_clock_through_jack_cycles_is_not_half_a_period_late():
    # 120 bpm, ±2 ms jitter, 256 frames at 48 kHz: the stamps sit on cycle starts, up to a period after
    # each send (the bench's +3.3 ms).  With the cycle as quantum the fit lands on the sent beats.
    rnd = random.Random(5)
    period, cycle = 0.5 / 24, 256 / 48000
    sends = [0.1003] + [0.1003 + i * period + rnd.uniform(-0.002, 0.002) for i in range(1, 24 * 40)]
    stamps = _jack_stamps(sends, cycle)
    for quantum, worst in ((0.0, None), (cycle, 0.0025)):
        d = ClockDecoder(quantum_s=quantum)
        d.feed(b"\xfa", stamps[0])
        errs = []
        for i, t in enumerate(stamps[1:], start=1):
            d.feed(b"\xf8", t)
            if i >= 48 and i % 24 == 0:  # where the next beat will be, as the player asks
                a, slope = d._fit()
                errs.append(a + slope * (i + 24) - (0.1003 + (i + 24) * period))
        mean = sum(errs) / len(errs)
        if worst is None:
            assert mean > cycle / 2 - 0.0005  # without the quantum: late by half a cycle and the wake-up
        else:
            assert abs(mean) < 0.0006 and max(abs(e) for e in errs) < worst


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(min_size=0, max_size=4), max_size=60))
def test_clock_and_mtc_decoders_fuzz(msgs):
    c, m = ClockDecoder(), MtcDecoder()
    for i, msg in enumerate(msgs):
        for dec in (c, m):
            try:
                dec.feed(msg, i * 0.01)
            except DecodeError:
                pass
        q, sec = c.quarters(i * 0.01), m.seconds(i * 0.01)
        assert (q is None or math.isfinite(q)) and (sec is None or math.isfinite(sec))


# -- MTC ----------------------------------------------------------------------------


def test_mtc_through_jack_cycles_is_not_half_a_period_late():
    # 30 fps quarter frames (tape = wall time) stamped on the cycle after they were sent, 256 frames at 48 kHz
    cycle, fps = 256 / 48000, 30
    rnd = random.Random(9)  # the sender's jitter spreads the phases (a piece 7 comes every 12.5 cycles)
    sends, msgs = [], []
    for j in range(60):
        tape = 10.0 + j * 2 / fps
        for k, m in enumerate(encode_quarter_frames(tape, 3)):
            sends.append(tape + k / (4 * fps) + rnd.uniform(-0.002, 0.002))
            msgs.append(m)
    stamps = _jack_stamps(sends, cycle)
    for quantum in (0.0, cycle):
        d = MtcDecoder(quantum_s=quantum)
        errs = []
        for m, t in zip(msgs, stamps):
            d.feed(m, t)
            if m[1] >> 4 == 7:
                errs.append(d.seconds(t + 0.004) - (t + 0.004))
        mean = sum(errs[4:]) / len(errs[4:])
        assert (mean < -cycle / 2 + 0.0005) if quantum == 0 else abs(mean) < 0.0006


def test_drop_frame_arithmetic():
    # 29.97 drop frame: 00:01:00;02 is frame 1800 (frames 0 and 1 of minute 1 do not exist)
    assert abs(timecode_to_seconds(0, 1, 0, 2, 2) - 1800 / (30000 / 1001)) < 1e-9
    # minute 10 keeps its frames: 00:10:00;00 is frame 17982
    assert abs(timecode_to_seconds(0, 10, 0, 0, 2) - 17982 / (30000 / 1001)) < 1e-9
    with pytest.raises(DecodeError):
        timecode_to_seconds(0, 0, 0, 30, 3)


def test_mtc_quarter_frames_lock_with_the_two_frame_offset_and_freewheel():
    d = MtcDecoder(freewheel_s=0.25)
    fps, qf = 30.0, 1 / 120
    t = 100.0
    tape0 = 3723.0  # 01:02:03:00
    for k in range(4):  # two full sequences (4 frames)
        for i, msg in enumerate(encode_quarter_frames(tape0 + 2 * k / fps, 3)):
            d.feed(msg, t + (8 * k + i) * qf)
    last_t = t + 31 * qf
    # the tape at the last piece is the encoded time + 1.75 frames
    assert abs(d.seconds(last_t) - (tape0 + 6 / fps + 1.75 / fps)) < 1e-6
    assert abs(d.seconds(last_t + 0.1) - (tape0 + 7.75 / fps + 0.1)) < 1e-6  # free-wheels
    assert d.seconds(last_t + 0.3) is None  # ... for freewheel_s only
    d.feed(encode_full_frame(60.0), last_t + 1)  # a full frame locates (jam) and parks
    assert d.seconds(last_t + 2) == 60.0


# -- through JACK -------------------------------------------------------------------


@pytest.mark.peer
def test_msc_through_jack_to_jack_midi_dump(tmp_path, monkeypatch):
    require_program("jackd")
    require_program("jack_midi_dump")
    require_program("jack_connect")
    pytest.importorskip("rtmidi")
    with Jackd(tmp_path, period=2048, realtime=os.geteuid() == 0) as jack:  # bytes counted: see Jackd.realtime
        monkeypatch.setenv("JACK_DEFAULT_SERVER", jack.name)  # rtmidi in this process joins our private server
        dump = subprocess.Popen(["jack_midi_dump"], env=jack.env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        try:
            wait_for(lambda: any(p.startswith("midi-monitor:") for p in jack.lsp()), 30, "jack_midi_dump's port")
            out = MscOut("rehearse msc", api="jack", virtual=True).start()
            assert out.health.state == "ok"
            src = wait_for(lambda: [p for p in jack.lsp() if p.endswith("rehearse msc")], 30, "our JACK port")[0]
            subprocess.run(["jack_connect", src, "midi-monitor:input"], env=jack.env, check=True, timeout=5)
            time.sleep(0.2)
            sent = [out.send(m) for m, _ in SPEC_EXAMPLES]
            time.sleep(0.5)
            out.close()
        finally:
            dump.terminate()
            text = dump.communicate(timeout=5)[0].decode()
    lines = [ln.split(":", 1)[1].strip().upper() for ln in text.splitlines() if ":" in ln and "F0" in ln.upper()]
    assert lines == [h for _, h in SPEC_EXAMPLES]
    assert [bytes.fromhex(h) for h in lines] == sent


def test_split_api_takes_jack_or_alsa_off_a_port_name() -> None:
    from rehearse.drivers.midi import split_api

    assert split_api("jack/rh click") == ("jack", "rh click")
    assert split_api("alsa/Drums/Out 1") == ("alsa", "Drums/Out 1")  # only the first segment is the API
    assert split_api("Drums/Out 1") == (None, "Drums/Out 1") and split_api("click") == (None, "click")


@pytest.mark.peer
def test_every_port_is_in_client_rehearse_and_named_for_its_output(tmp_path, monkeypatch):
    """A patchbay (jack_lsp here) shows rehearse's ports as rehearse:<name>, not 'RtMidiOut Client:...'."""
    import re

    from rehearse.drivers.midi import TimedInput, open_input

    require_program("jackd")
    require_program("jack_midi_dump")
    require_program("jack_lsp")
    pytest.importorskip("rtmidi")
    ours = re.compile(r"^rehearse(-\d+)?:(.*)$")  # JACK numbers a second client of the same name rehearse-01
    with Jackd(tmp_path, period=2048, realtime=os.geteuid() == 0) as jack:
        monkeypatch.setenv("JACK_DEFAULT_SERVER", jack.name)
        dump = subprocess.Popen(["jack_midi_dump"], env=jack.env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        dumped: list[str] = []
        reader = threading.Thread(target=lambda: dumped.extend(ln.decode() for ln in dump.stdout), daemon=True)
        reader.start()
        opened = []
        try:
            wait_for(lambda: "midi-monitor:input" in jack.lsp(), 30, "jack_midi_dump's port")
            virtual = MscOut("show out", api="jack", virtual=True, name="msc").start()
            wired = MscOut("midi-monitor:input", api="jack", virtual=False, name="eco-msc").start()
            opened += [virtual, wired]
            assert virtual.health.state == "ok" and wired.health.state == "ok", (virtual.health, wired.health)
            opened.append(TimedInput("clock in", lambda b, t: None, api="jack", virtual=True))
            opened.append(open_input("cue in", lambda b, t: None, api="jack", virtual=True))
            want = {"show out", "eco-msc", "clock in", "cue in"}
            names = wait_for(lambda: (n := {m.group(2) for p in jack.lsp() if (m := ours.match(p))}) >= want and n,
                             30, "our four ports")  # fmt: skip
            assert names == want
            assert not [p for p in jack.lsp() if p.startswith("RtMidi")]
            lsp = subprocess.run(["jack_lsp", "-c"], env=jack.env, capture_output=True, text=True, timeout=5).stdout
            blocks = re.findall(r"^(\S.*)\n((?:\s+.*\n)*)", lsp, flags=re.M)
            wired_block = [conns for name, conns in blocks if ours.match(name) and name.endswith(":eco-msc")]
            assert wired_block and "midi-monitor:input" in wired_block[0]  # the named port is the connected one
            sent = wired.send(SPEC_EXAMPLES[0][0])
            wait_for(lambda: any("F0" in ln.upper() for ln in dumped), 30, "jack_midi_dump to print the MSC")
        finally:
            for p in opened:
                p.close()
            dump.terminate()
            dump.wait(5)
            reader.join(5)
    lines = [ln.split(":", 1)[1].strip().upper() for ln in dumped if ":" in ln and "F0" in ln.upper()]
    assert lines == [SPEC_EXAMPLES[0][1]] and bytes.fromhex(lines[0]) == sent
