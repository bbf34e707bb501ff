"""drivers/osc (codec, mocap, presets, receiver): the lean OSC decoder, the rehearse frame scheme, and liblo's oscsend as a real sender."""

from __future__ import annotations

import math
import socket
import struct
import subprocess
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers.osc.codec import (
    IMMEDIATELY,
    OscDecodeError,
    decode_packet,
    encode_bundle,
    encode_message,
    timetag_to_unix,
    unix_to_timetag,
)
from rehearse.drivers.osc.mocap import FrameAssembler, encode_frame_bundle
from rehearse.drivers.osc.receiver import MocapReceiver
from rehearse.drivers.osc.transport import parse_osc_url
from tests.conftest import require_program

JOINTS = ["Hips", "Spine", "Head"]


def _frame(rng: np.random.Generator, n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    pos = rng.normal(size=(n, 3)).astype(np.float32)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return pos, q.astype(np.float32)


def test_message_round_trip_all_types() -> None:
    data = encode_message("/a/b", [7, 1.5, -2.25, 1 << 40, "héllo"], "ifdhs")
    [(tt, addr, tags, args)] = decode_packet(data)
    assert (tt, addr, tags) == (IMMEDIATELY, "/a/b", "ifdhs")
    assert args == [7, 1.5, -2.25, 1 << 40, "héllo"]


def test_timetag_round_trip() -> None:
    t = 1_800_000_000.123456
    assert abs(timetag_to_unix(unix_to_timetag(t)) - t) < 1e-6
    assert math.isnan(timetag_to_unix(IMMEDIATELY))


def test_frame_bundle_decodes_to_frame_with_source_time() -> None:
    rng = np.random.default_rng(1)
    pos, q = _frame(rng)
    t = time.time()
    asm = FrameAssembler(JOINTS)
    out: list = []
    asm.feed(encode_frame_bundle(42, JOINTS, pos, q, t), 123.0, out)
    [f] = out
    assert f.index == 42 and f.receive_time == 123.0 and abs(f.source_time - t) < 1e-6
    np.testing.assert_array_equal(f.positions, pos)
    np.testing.assert_array_equal(f.quats, q)
    assert f.complete


def test_gaps_late_incomplete_and_unknown_are_counted() -> None:
    rng = np.random.default_rng(2)
    asm = FrameAssembler(JOINTS)
    out: list = []
    for i in [0, 1, 4, 3, 5]:  # 2 and 3 dropped, then 3 arrives late
        asm.feed(encode_frame_bundle(i, JOINTS, *_frame(rng)), 0.0, out)
    pos, q = _frame(rng, 2)
    asm.feed(encode_frame_bundle(6, JOINTS[:2], pos, q), 0.0, out)  # Head missing
    asm.feed(encode_frame_bundle(7, ["Hips", "Nose", "Spine"], *_frame(rng)), 0.0, out)
    asm.feed(encode_message("/other", [1], "i"), 0.0, out)
    asm.feed(encode_message("/rehearse/j", [1], "i"), 0.0, out)
    asm.feed(b"\x00garbage!", 0.0, out)
    s = asm.stats
    assert [f.index for f in out] == [0, 1, 4, 5, 6, 7]
    assert (s.dropped, s.late, s.incomplete, s.unknown_joint, s.unknown_address, s.bad_arguments, s.junk) == (
        2, 1, 2, 1, 1, 1, 1)
    assert not out[4].present[2] and np.isnan(out[4].positions[2]).all()


def test_loose_messages_make_a_frame() -> None:
    rng = np.random.default_rng(3)
    pos, q = _frame(rng)
    asm = FrameAssembler(JOINTS)
    out: list = []
    asm.feed(encode_message("/rehearse/frame", [9], "i"), 5.0, out)
    for n, p, r in zip(JOINTS, pos, q):
        assert not out
        asm.feed(encode_message("/rehearse/j", [n, *p.tolist(), *r.tolist()], "sfffffff"), 5.5, out)
    [f] = out
    assert f.index == 9 and f.receive_time == 5.0 and math.isnan(f.source_time)
    np.testing.assert_array_equal(f.quats, q)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200))
def test_fuzz_random_bytes_raise_only_the_documented_error(data: bytes) -> None:
    try:
        msgs = decode_packet(data)
    except OscDecodeError as exc:
        assert "\n" not in str(exc)
    else:  # whatever decodes is well-formed: an address, type tags, one argument per tag
        for _tt, address, tags, args in msgs:
            assert address.startswith("/") and len(args) == len(tags)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 200), st.binary(min_size=1, max_size=8))
def test_fuzz_corrupted_valid_bundles(cut: int, noise: bytes) -> None:
    good = encode_frame_bundle(1, JOINTS, np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)), 1e9)
    bad = bytearray(good)
    for k, b in enumerate(noise):
        bad[(cut + 7 * k) % len(bad)] = b
    for data in (bytes(bad), good[:cut]):
        try:
            decode_packet(data)
        except OscDecodeError:
            pass
    asm = FrameAssembler(JOINTS)  # and the assembler never raises on them either
    out: list = []
    asm.feed(bytes(bad), 0.0, out)
    asm.feed(good[:cut], 0.0, out)
    asm.flush(out)
    assert asm.stats.datagrams == 2 and asm.stats.frames == len(out)  # both counted, every frame delivered once
    assert all(a.index < b.index for a, b in zip(out, out[1:]))  # and in order


def test_nested_bundle_and_malformed_sizes() -> None:
    inner = encode_bundle(unix_to_timetag(5.0), [encode_message("/x", [1], "i")])
    [(tt, addr, _, args)] = decode_packet(encode_bundle(IMMEDIATELY, [inner]))
    assert addr == "/x" and args == [1] and timetag_to_unix(tt) == pytest.approx(5.0)
    with pytest.raises(OscDecodeError):
        decode_packet(b"#bundle\0" + b"\0" * 8 + struct.pack(">i", 400) + b"/x\0\0,i\0\0\0\0\0\1")


def test_parse_osc_url() -> None:
    assert parse_osc_url("osc://0.0.0.0:9000") == ("0.0.0.0", 9000)
    assert parse_osc_url("osc://:9001?preset=x") == ("0.0.0.0", 9001)
    with pytest.raises(ValueError, match="osc://HOST:PORT"):
        parse_osc_url("osc://nowhere")


def test_receiver_over_udp_with_junk_flood() -> None:
    rng = np.random.default_rng(4)
    frames = [_frame(rng) for _ in range(200)]
    with MocapReceiver(JOINTS) as rx:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for i, (p, q) in enumerate(frames):
            tx.sendto(encode_frame_bundle(i, JOINTS, p, q, time.time()), ("127.0.0.1", rx.port))
            tx.sendto(rng.bytes(int(rng.integers(1, 100))), ("127.0.0.1", rx.port))  # junk between frames
        tx.close()
        got: list = []
        deadline = time.monotonic() + 2.0
        while len(got) < 200 and time.monotonic() < deadline:
            got += rx.poll(0.05)
    assert [f.index for f in got] == list(range(200))
    np.testing.assert_array_equal(np.stack([f.positions for f in got]), np.stack([p for p, _ in frames]))
    assert rx.stats.dropped == 0 and rx.stats.junk + rx.stats.unknown_address + rx.stats.bad_arguments >= 150


def test_oscsend_frames_are_decoded() -> None:
    oscsend = require_program("oscsend")
    values = {"Hips": (1.5, 2.0, -3.25, 1.0, 0.0, 0.0, 0.0), "Spine": (0.0, 10.0, 0.0, 0.5, 0.5, 0.5, 0.5),
              "Head": (0.0, 5.0, 1.0, 0.0, 1.0, 0.0, 0.0)}
    with MocapReceiver(JOINTS) as rx:
        url = f"osc.udp://127.0.0.1:{rx.port}"
        got: list = []
        for index in (7, 9):  # frame 8 never sent: one drop
            subprocess.run([oscsend, url, "/rehearse/frame", "i", str(index)], check=True, timeout=5)
            got += rx.poll(0.0)
            for name, v in values.items():
                subprocess.run([oscsend, url, "/rehearse/j", "sfffffff", name, *map(str, v)], check=True, timeout=5)
                got += rx.poll(0.0)
        deadline = time.monotonic() + 2.0
        while len(got) < 2 and time.monotonic() < deadline:
            got += rx.poll(0.05)
    assert [f.index for f in got] == [7, 9]
    for f in got:
        assert f.complete and math.isnan(f.source_time)
        np.testing.assert_allclose(np.hstack([f.positions, f.quats]), np.array(list(values.values())), rtol=1e-6)
    assert rx.stats.dropped == 1 and rx.stats.junk == 0


# -- presets of other senders ------------------------------------------------------------

from rehearse.config import MOCAP_PRESETS  # noqa: E402
from rehearse.drivers.osc.framing import LengthPrefixDecoder, SlipDecoder, slip_encode  # noqa: E402
from rehearse.drivers.osc.presets import (  # noqa: E402
    PresetAssembler,
    PresetEncoder,
    PresetError,
    encode_preset_frame,
    load_preset,
    preset_from_toml,
)
from rehearse.drivers.osc.transport import parse_source_url  # noqa: E402

RIG = ["Spine", "Head", "LeftUpLeg", "LeftLeg"]


def _stream_names(preset, rig=RIG):
    inv = {v: k for k, v in preset.joints if v}
    return [inv[n] for n in rig]


@pytest.mark.parametrize("name", ["kinectv2", "osceleton", "natnet"])
def test_each_preset_round_trips_frames_with_drops(name) -> None:
    """The simulated sender's packets for each preset decode to the same values; a skipped frame is a drop.

    One encoder sends every frame, as the simulated studio does: each frame carries its own number and values."""
    p = load_preset(name, MOCAP_PRESETS)
    rng = np.random.default_rng(5)
    ft = 1 / 30
    names = _stream_names(p) if p.joint_ids == "names" else [str(p.id_base + j) for j in range(len(RIG))]
    asm = PresetAssembler(p, RIG, ft)
    enc = PresetEncoder(p, names)
    out: list = []
    sent = []
    for k in (0, 1, 2, 4, 5):  # frame 3 never sent
        pos, q = _frame(rng, len(RIG))
        sent.append((pos, q))
        for pkt in enc.frame(k, pos, q if p.space == "local" else None, k * ft):
            asm.feed(pkt, 100.0 + k * ft, out)
    asm.flush(out)
    assert [f.index for f in out] == [0, 1, 2, 4, 5]
    for f, (pos, q) in zip(out, sent):
        np.testing.assert_allclose(f.positions, pos, rtol=1e-6)
        if p.space == "local":
            np.testing.assert_allclose(f.quats, q, rtol=1e-6)
        else:
            assert np.isnan(f.quats).all()
        assert f.complete
    s = asm.stats
    assert (s.dropped, s.incomplete, s.unknown_address, s.unknown_joint, s.bad_arguments, s.junk) == (1, 0, 0, 0, 0, 0)


def test_second_body_and_unused_joints_are_counted_not_recorded() -> None:
    p = load_preset("kinectv2", MOCAP_PRESETS)
    asm = PresetAssembler(p, RIG, 1 / 30)
    out: list = []
    names = _stream_names(p)
    pos = np.arange(12, dtype=float).reshape(4, 3)
    for pkt in encode_preset_frame(p, 0, names, pos, body=7):
        asm.feed(pkt, 1.0, out)
    for pkt in encode_preset_frame(p, 0, names, pos + 100, body=8):  # a second dancer walks in
        asm.feed(pkt, 1.001, out)
    asm.feed(encode_message("/bodies/7/joints/ThumbLeft", [0.0, 0.0, 0.0, "Tracked"], "fffs"), 1.002, out)
    asm.feed(encode_message("/bodies/7/joints/Tail", [0.0, 0.0, 0.0, "Tracked"], "fffs"), 1.003, out)
    asm.feed(encode_message("/bodies/7/joints/Head", [1, 2, 3], "iii"), 1.004, out)
    assert len(out) == 1 and out[0].receive_time == 1.0
    np.testing.assert_array_equal(out[0].positions, pos)
    s = asm.stats
    assert (s.other_body, s.unknown_joint, s.bad_arguments, s.unknown_address) == (4, 1, 1, 0)


def test_sequence_frames_are_numbered_from_arrival_gaps() -> None:
    p = load_preset("kinectv2", MOCAP_PRESETS)
    asm = PresetAssembler(p, RIG, 1 / 30)
    out: list = []
    names = _stream_names(p)
    for t in (0.0, 1 / 30 + 0.004, 2 / 30 - 0.003, 5 / 30 + 0.002):  # frames 3 and 4 lost on the way
        for pkt in encode_preset_frame(p, 0, names, np.zeros((4, 3))):
            asm.feed(pkt, 50.0 + t, out)
    assert [f.index for f in out] == [0, 1, 2, 5] and asm.stats.dropped == 2


@pytest.mark.parametrize("text, message", [
    ("name = 'x'\nspace = 'sideways'", "space"),
    ("name = 'x'\nframes = 'markers'\n[[message]]\naddress = '/a'\ntags = 'f'\njoint = 0\nposition = [0, 1, 2]",
     "message[0].tags"),
    ("name = 'x'\nframes = 'sequence'\n[[message]]\naddress = 'a'\ntags = 'fff'", "message[0].address"),
    ("name = 'x'\nbogus = 1", "unknown key 'bogus'"),
    ("name = 'x'\nframes = 'sequence'\naxes = ['x', 'x', 'z']\n[[message]]\naddress = '/j/{joint}'\ntags = 'fff'\n"
     "position = [0, 1, 2]\n[joints]\na = 'b'", "axes"),
    ("name = [", "preset.toml"),
])
def test_bad_presets_name_file_and_key(text, message) -> None:
    with pytest.raises(PresetError, match=message.replace("[", r"\[").replace("]", r"\]")) as info:
        preset_from_toml(text, "preset.toml")
    assert str(info.value).startswith("preset.toml") and "\n" not in str(info.value)


def test_unknown_preset_lists_the_known_ones() -> None:
    with pytest.raises(PresetError, match="kinectv2.*natnet.*osceleton.*rehearse"):
        load_preset("vicon", MOCAP_PRESETS)


def test_parse_source_url() -> None:
    assert parse_source_url("osc://0.0.0.0:9000?preset=natnet") == ("udp", "0.0.0.0", 9000, {"preset": "natnet"})
    assert parse_source_url("osc.tcp://127.0.0.1:9001") == ("tcp", "127.0.0.1", 9001, {})
    assert parse_source_url("osc.udp://:7110?preset=osceleton&scale=2") == (
        "udp", "0.0.0.0", 7110, {"preset": "osceleton", "scale": "2"})
    for bad in ("osc.sctp://h:1", "osc://h:1?preset", "tcp://h:1"):
        with pytest.raises(ValueError, match="OSC source"):
            parse_source_url(bad)


@pytest.mark.peer
@pytest.mark.parametrize("name", ["osceleton", "kinectv2", "natnet"])
def test_oscsend_frames_in_each_preset_are_decoded(name) -> None:
    """liblo's oscsend, speaking each preset's messages, gives the frames our receiver decodes."""
    oscsend = require_program("oscsend")
    p = load_preset(name, MOCAP_PRESETS)
    ft = 1 / 30
    vals = np.array([[1.5, 2.0, -3.25], [0.0, 10.0, 0.5], [0.0, 5.0, 1.0], [4.0, -2.0, 0.25]])
    quat = np.tile([0.5, 0.5, 0.5, 0.5], (4, 1))
    names = _stream_names(p) if p.joint_ids == "names" else [str(p.id_base + j) for j in range(4)]
    with MocapReceiver(RIG, preset=p, frame_time=ft) as rx:
        url = f"osc.udp://127.0.0.1:{rx.port}"
        got: list = []
        for k in (0, 2):
            for pkt in encode_preset_frame(p, k, names, vals + k, quat if p.space == "local" else None, k * ft):
                [(_, address, tags, args)] = decode_packet(pkt)
                subprocess.run([oscsend, url, address, tags, *(f"{a:.9g}" if isinstance(a, float) else str(a)
                                                               for a in args)], check=True, timeout=5)
                got += rx.poll(0.0)
        if name == "kinectv2":  # a sequence ends when a joint comes round again: send frame 3's first joint
            subprocess.run([oscsend, url, f"/bodies/1/joints/{names[0]}", "fff", "0", "0", "0"], check=True, timeout=5)
        deadline = time.monotonic() + 2.0
        while len(got) < 2 and time.monotonic() < deadline:
            got += rx.poll(0.05)
    assert len(got) == 2 and all(f.complete for f in got)
    np.testing.assert_allclose(got[1].positions, vals + 2, rtol=1e-6)
    if name != "kinectv2":  # numbered by the sender; the Kinect's by arrival (oscsend is slow: not by frame time)
        assert [f.index for f in got] == [0, 2] and rx.stats.dropped == 1
    assert rx.stats.junk == rx.stats.unknown_address == rx.stats.bad_arguments == 0


# -- SLIP (RFC 1055) and OSC over TCP ------------------------------------------------------

def test_slip_bytes_match_rfc_1055() -> None:
    # END 0xC0 -> ESC ESC_END (DB DC); ESC 0xDB -> ESC ESC_ESC (DB DD); END on both sides (OSC 1.1)
    assert slip_encode(b"\x01\xc0\x02\xdb\x03") == bytes.fromhex("c0 01 db dc 02 db dd 03 c0")
    assert slip_encode(b"\xdb\xdc") == bytes.fromhex("c0 db dd dc c0")  # ESC_END alone is plain data
    assert slip_encode(b"") == b"\xc0\xc0"
    dec = SlipDecoder()
    assert dec.feed(bytes.fromhex("c0 01 db dc 02 db dd 03 c0")) == [b"\x01\xc0\x02\xdb\x03"]
    # split anywhere, even between ESC and ESC_END; empty packets (END END) are skipped
    wire = slip_encode(b"\xc0\xc0") + slip_encode(b"ab")
    got = []
    for i in range(len(wire)):
        got += dec.feed(wire[i:i + 1])
    assert got == [b"\xc0\xc0", b"ab"] and dec.errors == 0
    assert dec.feed(bytes.fromhex("c0 01 db 41 c0")) == [] and dec.errors == 1  # ESC then a plain byte


def test_slip_agrees_with_python_osc() -> None:
    from pythonosc import slip

    rng = np.random.default_rng(8)
    for _ in range(200):
        pkt = rng.choice(np.array([0xC0, 0xDB, 0xDC, 0xDD, 0, 1, 0x7F], np.uint8), int(rng.integers(1, 40))).tobytes()
        assert slip_encode(pkt) == slip.encode(pkt)
        assert SlipDecoder().feed(slip.encode(pkt)) == [pkt]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=60), max_size=5), st.binary(max_size=80), st.integers(1, 16))
def test_fuzz_slip_stream_round_trips_and_survives_junk(packets, junk, chunk) -> None:
    wire = b"".join(slip_encode(p) for p in packets)
    dec = SlipDecoder(max_packet=64)
    got = []
    for i in range(0, len(wire), chunk):
        got += dec.feed(wire[i:i + chunk])
    assert got == [p for p in packets if p]
    junk_dec = SlipDecoder(max_packet=64)
    for i in range(0, len(junk), chunk):
        for p in junk_dec.feed(junk[i:i + chunk]):
            assert 0 < len(p) <= 64
    assert len(junk_dec._buf) <= 64 * 2 + 16


@settings(max_examples=200, deadline=None)
@given(st.lists(st.binary(min_size=1, max_size=256), max_size=5), st.binary(max_size=1200), st.integers(1, 64))
def test_fuzz_length_prefix_round_trips_and_never_buffers_past_its_limit(packets, data, chunk) -> None:
    wire = b"".join(struct.pack(">i", len(p)) + p for p in packets)  # OSC 1.0: int32 big-endian size, packet
    dec = LengthPrefixDecoder(max_packet=256)
    got = []
    for i in range(0, len(wire), chunk):
        got += dec.feed(wire[i:i + chunk])
    assert got == packets and dec.errors == 0 and not dec.broken
    junk = LengthPrefixDecoder(max_packet=256)
    for i in range(0, len(data), chunk):
        for p in junk.feed(data[i:i + chunk]):
            assert len(p) <= 256
        # at most a size and an unfinished packet are held: a bogus size is refused, never waited for
        assert len(junk._buf) < 4 + 256


def _tcp_receive(rx, n: int, seconds: float = 3.0) -> list:
    got: list = []
    deadline = time.monotonic() + seconds
    while len(got) < n and time.monotonic() < deadline:
        got += rx.poll(0.05)
    return got


def test_tcp_slip_frames_from_python_osc_and_ours() -> None:
    """OSC 1.1 over TCP: python-osc's SLIP client (an independent encoder) and ours, junk between."""
    from pythonosc.tcp_client import SimpleTCPClient

    rng = np.random.default_rng(6)
    frames = [_frame(rng) for _ in range(50)]
    with MocapReceiver(JOINTS, transport="tcp") as rx:
        client = SimpleTCPClient("127.0.0.1", rx.port, mode="1.1")
        for i, (p, q) in enumerate(frames[:25]):
            client.send_message("/rehearse/frame", i)
            for n, pp, qq in zip(JOINTS, p.tolist(), q.tolist()):
                client.send_message("/rehearse/j", [n, *pp, *qq])
        got = _tcp_receive(rx, 24)
        s = socket.create_connection(("127.0.0.1", rx.port))
        for i, (p, q) in enumerate(frames[25:], start=25):
            s.sendall(slip_encode(encode_frame_bundle(i, JOINTS, p, q, time.time())) + slip_encode(b"\x13junk"))
        got += _tcp_receive(rx, 49 - len(got))
        client.close()
        s.close()
        got += _tcp_receive(rx, 1, 0.3)
        rx.assembler.flush(got)
    assert [f.index for f in got] == list(range(50))
    np.testing.assert_array_equal(np.stack([f.positions for f in got]), np.stack([p for p, _ in frames]))
    assert rx.connections == 2 and rx.stats.junk == 25 and rx.stats.dropped == 0


@pytest.mark.peer
def test_oscsend_over_tcp_is_decoded() -> None:
    """liblo's oscsend osc.tcp:// frames packets with a size prefix (OSC 1.0): also taken."""
    oscsend = require_program("oscsend")
    with MocapReceiver(JOINTS, transport="tcp") as rx:
        url = f"osc.tcp://127.0.0.1:{rx.port}"
        got: list = []
        for index in (3, 4):
            for args in (["/rehearse/frame", "i", str(index)],
                         *(["/rehearse/j", "sfffffff", n, "1.5", "0", "0", "1", "0", "0", "0"] for n in JOINTS)):
                proc = subprocess.Popen([oscsend, url, *args])
                while proc.poll() is None:  # oscsend waits for its TCP peer: keep accepting
                    got += rx.poll(0.01)
                assert proc.returncode == 0
        got += _tcp_receive(rx, 2)
    assert [f.index for f in got] == [3, 4] and all(f.complete for f in got)
    assert float(got[0].positions[0, 0]) == 1.5 and rx.stats.junk == 0


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["kinectv2", "osceleton", "natnet"]), st.integers(0, 400), st.binary(min_size=1, max_size=6),
       st.lists(st.sampled_from(["i", "f", "s", "d", "h"]), max_size=9))
def test_fuzz_preset_assembler_counts_and_never_raises(name, cut, noise, tags) -> None:
    """Corrupted preset packets, and messages on a preset's addresses with any type tags: counted, never raised."""
    p = load_preset(name, MOCAP_PRESETS)
    asm = PresetAssembler(p, RIG, 1 / 30)
    names = _stream_names(p) if p.joint_ids == "names" else [str(p.id_base + j) for j in range(len(RIG))]
    pkts = encode_preset_frame(p, 1, names, np.ones((4, 3)), np.tile([1.0, 0, 0, 0], (4, 1)), 0.5)
    out: list = []
    for k, pkt in enumerate(pkts):
        bad = bytearray(pkt)
        for i, b in enumerate(noise):
            bad[(cut + 5 * i + k) % len(bad)] = b
        asm.feed(bytes(bad), 1.0 + k * 1e-4, out)
    t = "".join(tags)
    args = [{"i": 1, "f": 1.0, "s": "x", "d": 2.0, "h": 3}[c] for c in t]
    for address in ("/bodies/1/joints/Head", "/joint", "/skeleton/bone", "/frame/start", "/frame/end"):
        asm.feed(encode_message(address, [*args], t), 2.0, out)
    asm.flush(out)
    for f in out:
        assert f.positions.shape == (4, 3) and f.quats.shape == (4, 4)
    s = asm.stats  # every packet counted, every frame delivered once and in order
    assert s.datagrams == len(pkts) + 5 and s.messages >= 5 and s.frames == len(out)
    assert all(a.index < b.index for a, b in zip(out, out[1:]))


def test_a_timestamp_that_is_not_a_time_is_counted() -> None:
    p = load_preset("osceleton", MOCAP_PRESETS)
    asm = PresetAssembler(p, RIG, 1 / 30)
    out: list = []
    for ts in (math.nan, math.inf, 1e300):
        asm.feed(encode_message("/joint", ["head", 0, 1, 0.0, 0.0, 0.0, 1.0, ts], "siiffffd"), 1.0, out)
    assert not out and asm.stats.bad_arguments == 3


def test_read_stream_drains_what_is_there_and_sees_the_peer_close() -> None:
    from rehearse.drivers.osc.transport import read_stream

    a, b = socket.socketpair()
    a.setblocking(False)
    try:
        assert read_stream(a) == ([], False)  # nothing yet, still open
        b.sendall(b"\xc0abc\xc0")
        time.sleep(0.05)
        chunks, closed = read_stream(a)
        assert b"".join(d for d, _ in chunks) == b"\xc0abc\xc0" and not closed
        assert all(abs(t - time.time()) < 5 for _, t in chunks)  # Unix receive times
        b.sendall(b"tail")
        b.close()
        time.sleep(0.05)
        chunks, closed = read_stream(a)
        assert b"".join(d for d, _ in chunks) == b"tail" and closed  # what came before the close is kept
    finally:
        a.close()
