"""Enttec DMX USB Pro framing, byte for byte against the widget API, through real ptys and OLA.

Spec: ENTTEC "DMX USB Pro Widget API Specification 1.44", section "Application
Message Format" (7E label len_lsb len_msb data E7, 0–600 data bytes) and the
message tables for labels 3, 4, 6 and 10.
"""

from __future__ import annotations

import os
import struct
import time

import pytest
import serial
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers import DecodeError, enttec
from rehearse.drivers.netdmx import ArtNetSender
from rehearse.drivers.sim import SimEnttecWidget
from tests.conftest import require_program
from tests.drivers.peers import Olad, PtyPair, public_dir, wait_for


def independent_decode(stream: bytes) -> list[tuple[int, bytes]]:
    """A second decoder, written straight from the API's message table, sharing no code with drivers."""
    out, i = [], 0
    while i < len(stream):
        assert stream[i] == 0x7E, f"byte {i} is 0x{stream[i]:02X}, not the 0x7E start delimiter"
        label = stream[i + 1]
        (length,) = struct.unpack("<H", stream[i + 2 : i + 4])
        assert 0 <= length <= 600
        if i + 5 + length > len(stream):
            break  # partial message at the end of a read
        assert stream[i + 4 + length] == 0xE7, "missing 0xE7 end delimiter"
        out.append((label, stream[i + 4 : i + 4 + length]))
        i += 5 + length
    return out


# -- spec examples --------------------------------------------------------------


def test_label6_three_channels_padded_to_24_slots():
    # API 1.44 label 6: data = DMX start code + 24..512 data bytes
    frame = enttec.encode_dmx([255, 128, 1])
    assert frame == bytes([0x7E, 0x06, 25, 0x00, 0x00, 255, 128, 1] + [0] * 21 + [0xE7])


def test_label6_full_universe_header():
    values = bytes(i % 256 for i in range(512))
    frame = enttec.encode_dmx(values)
    assert frame[:5] == bytes([0x7E, 0x06, 0x01, 0x02, 0x00])  # 513 = 0x0201, LSB first
    assert frame[5:-1] == values and frame[-1] == 0xE7 and len(frame) == 518


def test_parameter_and_serial_requests():
    # label 3 request: user configuration size LSB, MSB
    assert enttec.encode_get_params() == bytes([0x7E, 0x03, 0x02, 0x00, 0x00, 0x00, 0xE7])
    # label 4: user size LSB/MSB, break (×10.67 µs, 9–127), MAB (1–127), rate (0–40 packets/s)
    assert enttec.encode_set_params(96, 10.67, 40) == bytes([0x7E, 0x04, 0x05, 0x00, 0, 0, 9, 1, 40, 0xE7])
    # label 10: no data
    assert enttec.encode_get_serial() == bytes([0x7E, 0x0A, 0x00, 0x00, 0xE7])
    reply = enttec.decode_frame(bytes([0x7E, 0x0A, 0x04, 0x00, 0x78, 0x56, 0x34, 0x12, 0xE7]))
    assert enttec.decode_serial(reply) == "12345678"  # BCD, least significant byte first
    p = enttec.decode_params(enttec.Frame(3, bytes([44, 1, 9, 1, 40])))
    assert p.firmware == (1, 44) and p.rate_hz == 40 and abs(p.break_us - 96.03) < 0.01


@pytest.mark.parametrize(
    "call",
    [
        lambda: enttec.encode_dmx(bytes(513)),
        lambda: enttec.encode_frame(6, bytes(601)),
        lambda: enttec.encode_set_params(break_us=50),
        lambda: enttec.encode_set_params(rate_hz=41),
    ],
)
def test_out_of_range_is_refused(call):
    with pytest.raises(enttec.EnttecError):
        call()


def test_decoder_accepts_short_frames_like_olas():
    # OLA sends 3 channels as a 4-byte label-6 message (observed); a decoder must not insist on 24 slots
    f = enttec.decode_frame(bytes([0x7E, 6, 4, 0, 0, 1, 2, 3, 0xE7]))
    assert enttec.decode_dmx(f) == (0, b"\x01\x02\x03")


# -- fuzz -----------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=2000))
def test_stream_decoder_never_raises_on_garbage(junk):
    dec = enttec.FrameDecoder()
    for f in dec.feed(junk):
        assert len(f.data) <= 600


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=40), st.binary(min_size=0, max_size=512)), max_size=6))
def test_stream_decoder_finds_frames_between_garbage(parts):
    dec = enttec.FrameDecoder()
    wanted, stream = [], b""
    for junk, values in parts:
        junk = junk.replace(b"\x7e", b"")  # garbage without a start byte cannot fake a frame
        stream += junk + enttec.encode_dmx(values)
        wanted.append(enttec.dmx_payload(values))
    got = []
    for i in range(0, len(stream), 7):  # arbitrary read boundaries
        got += [f.data for f in dec.feed(stream[i : i + 7])]
    assert got == wanted


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=700))
def test_strict_decoder_gives_decode_error_only(buf):
    try:
        enttec.decode_frame(buf)
    except DecodeError:
        pass


# -- through a real pty pair ------------------------------------------------------


def read_for(port: serial.Serial, seconds: float) -> bytes:
    end, buf = time.monotonic() + seconds, bytearray()
    while time.monotonic() < end:
        buf += port.read(4096)
    return bytes(buf)


@pytest.mark.peer
def test_frames_through_socat_pty_match_the_spec(tmp_path):
    require_program("socat")
    with PtyPair(tmp_path) as pty, serial.Serial(pty.b, timeout=0.05) as widget:
        dmx = enttec.EnttecPro(pty.a, rate_hz=40).start()
        try:
            look = bytes((7 * i) % 256 for i in range(512))
            dmx.set_channels(look)
            time.sleep(0.1)
            widget.reset_input_buffer()
            stream = read_for(widget, 1.0)
        finally:
            dmx.close()
    start = stream.find(bytes([0x7E, 0x06, 0x01, 0x02]))
    frames = independent_decode(stream[start:])
    assert len(frames) >= 35, f"{len(frames)} frames in 1 s; want ~40 (refresh ≤ 44 Hz)"
    assert len(frames) <= 45
    for label, data in frames:
        assert label == 6 and data == b"\x00" + look


@pytest.mark.peer
def test_hold_last_look_and_reconnect(tmp_path):
    """The port vanishes and returns: frames resume within 1 s of its return, carrying the last look."""
    require_program("socat")
    pty = PtyPair(tmp_path).start()
    events = []
    dmx = enttec.EnttecPro(pty.a, rate_hz=40, on_event=lambda k, d: events.append(k)).start()
    try:
        dmx.set_channels([10, 20, 30], first=100)
        with serial.Serial(pty.b, timeout=0.05) as w:
            first = independent_decode(read_for(w, 0.3))
        assert first and first[-1][1][100:103] == bytes([10, 20, 30])  # data[0] is the start code
        pty.drop()
        wait_for(lambda: dmx.health.state == "down", 2, "the loss to be noticed")
        dmx.set_channels([99], first=1)  # the cue engine goes on while the port is away
        time.sleep(0.3)
        pty.restore()
        t_back = time.monotonic()
        with serial.Serial(pty.b, timeout=0.02) as w:
            buf = bytearray()
            while time.monotonic() - t_back < 1.0 and len(buf) < 518:
                buf += w.read(4096)
            t_frame = time.monotonic()
        frames = independent_decode(bytes(buf))
        assert frames, "no frame within 1 s of the port's return"
        assert t_frame - t_back < 1.0
        data = frames[0][1]
        assert data[1] == 99 and data[100:103] == bytes([10, 20, 30])
        assert dmx.health.reconnects == 1 and events == ["lost", "reconnected"]
    finally:
        dmx.close()
        pty.drop()


# -- OLA as the reference host ------------------------------------------------------


@pytest.mark.peer
def test_ola_accepts_our_widget_twin_and_its_frames_decode():
    """olad opens our pty as a USB Pro; with Art-Net in -> universe 1 -> USB Pro out it streams
    reference label-6 frames, which must equal our encoder's output for the same look."""
    require_program("socat")
    require_program("olad")
    with public_dir() as tmp:
        run_ola_widget_check(tmp)


def run_ola_widget_check(tmp_path):
    devdir = tmp_path / "dev"
    devdir.mkdir()
    os.chmod(devdir, 0o777)
    with PtyPair(devdir, a="ttyUSB0", b="widget", mode=0o666) as pty, SimEnttecWidget(pty.b) as widget:
        plugins = {
            "artnet": {"ip": "127.0.0.1", "use_loopback": "true"},
            "usbserial": {"device_dir": str(devdir), "device_prefix": "ttyUSB"},
        }
        with Olad(tmp_path, plugins) as ola:
            ports = wait_for(
                lambda: [p for p in ola.ports() if "Usb Pro" in p["device"] and p["is_output"]], 10, "OLA to find the widget"
            )
            art_in = [p for p in ola.ports() if p["device"].startswith("ArtNet") and not p["is_output"]][0]
            ola.patch(1, [art_in["id"], ports[0]["id"]])
            look = bytes((3 * i + 1) % 256 for i in range(512))
            with ArtNetSender("127.0.0.1", universe=1) as art:
                art.set_channels(look)
                wait_for(lambda: any(sl == look for _, _, sl in widget.frames), 5, "OLA to forward the look")
        assert "Usb Pro" in ports[0]["device"]
        sc, slots = next((sc, sl) for _, sc, sl in widget.frames if sl == look)
        assert sc == 0
        # OLA's reference frame, rebuilt from what arrived, is exactly our encoder's frame
        assert bytes([0x7E, 6, 0x01, 0x02, sc]) + slots + b"\xe7" == enttec.encode_dmx(look)
        assert (10, b"") in widget.other  # OLA asked for our serial number (label 10)


@pytest.mark.peer
def test_widget_queries_through_a_pty(tmp_path):
    """Label 10 (serial) and label 3 (parameters) answered by the widget twin, then label 4 set."""
    require_program("socat")
    with PtyPair(tmp_path) as pty, SimEnttecWidget(pty.b, serial_number="87654321") as widget:
        dmx = enttec.EnttecPro(pty.a)
        try:
            assert enttec.decode_serial(dmx.query(enttec.encode_get_serial(), enttec.LABEL_GET_SERIAL)) == "87654321"
            params = enttec.decode_params(dmx.query(enttec.encode_get_params(), enttec.LABEL_GET_PARAMS))
            assert params.firmware == (1, 44) and params.rate_hz == 40
            dmx._serial.write(enttec.encode_set_params(rate_hz=0))  # type: ignore[union-attr]
            wait_for(lambda: any(label == 4 for label, _ in widget.other), 2, "the widget to get label 4")
        finally:
            dmx.close()
    assert (4, bytes([0, 0, 9, 1, 0])) in widget.other
