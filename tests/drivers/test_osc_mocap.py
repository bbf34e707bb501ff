"""drivers/osc_mocap.py: the lean OSC decoder, the rehearse frame scheme, and liblo's oscsend as a real sender."""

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

from drivers.osc_mocap import (
    IMMEDIATELY,
    FrameAssembler,
    MocapReceiver,
    OscMocapDecodeError,
    decode_packet,
    encode_bundle,
    encode_frame_bundle,
    encode_message,
    parse_osc_url,
    timetag_to_unix,
    unix_to_timetag,
)
from tests.conftest import require_program

JOINTS = ["Hips", "Spine", "Head"]


def _frame(rng: np.random.Generator, n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    pos = rng.normal(size=(n, 3)).astype(np.float32)
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return pos, q.astype(np.float32)


def test_message_round_trip_all_types() -> None:
    data = encode_message("/a/b", "ifdhs", 7, 1.5, -2.25, 1 << 40, "héllo")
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
    asm.feed(encode_message("/other", "i", 1), 0.0, out)
    asm.feed(encode_message("/rehearse/j", "i", 1), 0.0, out)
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
    asm.feed(encode_message("/rehearse/frame", "i", 9), 5.0, out)
    for n, p, r in zip(JOINTS, pos, q):
        assert not out
        asm.feed(encode_message("/rehearse/j", "sfffffff", n, *p.tolist(), *r.tolist()), 5.5, out)
    [f] = out
    assert f.index == 9 and f.receive_time == 5.0 and math.isnan(f.source_time)
    np.testing.assert_array_equal(f.quats, q)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200))
def test_fuzz_random_bytes_raise_only_the_documented_error(data: bytes) -> None:
    try:
        decode_packet(data)
    except OscMocapDecodeError:
        pass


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
        except OscMocapDecodeError:
            pass
    asm = FrameAssembler(JOINTS)  # and the assembler never raises on them either
    asm.feed(bytes(bad), 0.0, [])
    asm.feed(good[:cut], 0.0, [])


def test_nested_bundle_and_malformed_sizes() -> None:
    inner = encode_bundle(unix_to_timetag(5.0), [encode_message("/x", "i", 1)])
    [(tt, addr, _, args)] = decode_packet(encode_bundle(IMMEDIATELY, [inner]))
    assert addr == "/x" and args == [1] and timetag_to_unix(tt) == pytest.approx(5.0)
    with pytest.raises(OscMocapDecodeError):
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
