"""rehearse/drivers/bvh_broadcast.py: Axis Neuron BVH broadcast text frames, the stream parser, and a take through it."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers.bvh_broadcast import (
    BvhBroadcastError,
    BvhBroadcastReceiver,
    BvhFrameParser,
    encode_frame,
    parse_frame,
)
from rehearse.drivers.osc.mocap import number_in_hindsight
from rehearse.drivers.sim_studio import SimBvhServer, SimSettings
from tests.conftest import BUNDLED


def test_frame_text_round_trip() -> None:
    v = np.array([1.5, -2.25, 0.0, 180.0])
    assert encode_frame(0, "Avatar00", v) == b"0 Avatar00 1.500000 -2.250000 0.000000 180.000000 ||\n"
    avatar, name, got = parse_frame("0 Avatar00 1.5 -2.25 0 180", 4)
    assert (avatar, name) == (0, "Avatar00") and got.tolist() == v.tolist()


@pytest.mark.parametrize("text, message", [
    ("", "expected '<index> <name>"),
    ("x Avatar 1 2", "field 1 (avatar index)"),
    ("0 Avatar 1 2 3", "3 values, the reference BVH has 2 channels"),
    ("0 Avatar 1 nope", "value 2 is 'nope'"),
    ("0 Avatar 1 nan", "value 2 is 'nan', not a finite number"),
    ("0 Avatar 1 1e999", "value 2 is '1e999', out of range"),
])
def test_bad_frames_say_which_field(text, message) -> None:
    with pytest.raises(BvhBroadcastError, match=re.escape(message)) as info:
        parse_frame(text, 2)
    assert "\n" not in str(info.value)


def test_stream_parser_splits_anywhere_and_counts_drops_and_junk() -> None:
    p = BvhFrameParser(3, 1 / 60)
    wire = b"".join(encode_frame(0, "A", [k, k, k]) for k in range(4))
    wire += b"0 A 1 2 ||"  # short: junk
    wire += encode_frame(1, "B", [9, 9, 9])  # another avatar
    out = []
    for i in range(len(wire)):
        out += p.feed(wire[i:i + 1], 10.0 + len(out) / 60)
    assert [f.values[0] for f in out] == [0, 1, 2, 3]
    assert p.stats.junk == 1 and p.stats.other_body == 1 and "2 values" in p.stats.last_error
    q = BvhFrameParser(1, 0.01, by_arrival=True)
    got = q.feed(encode_frame(0, "A", [1]), 0.0) + q.feed(encode_frame(0, "A", [2]), 0.031)
    assert [f.index for f in got] == [0, 3] and q.stats.dropped == 2


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=300), st.integers(1, 64))
def test_fuzz_parser_never_raises_nor_grows(data, chunk) -> None:
    p = BvhFrameParser(4, 1 / 60, max_frame_bytes=128)
    for i in range(0, len(data), chunk):
        for f in p.feed(data[i:i + chunk], 0.0):
            assert f.values.shape == (4,) and np.isfinite(f.values).all()
        assert len(p._buf) <= 128 + chunk


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=80), st.integers(0, 6))
def test_fuzz_parse_frame_raises_only_its_error(text, channels) -> None:
    try:
        avatar, name, values = parse_frame(text, channels)
    except BvhBroadcastError as exc:
        assert "\n" not in str(exc)
    else:
        assert len(values) == channels and np.isfinite(values).all()


def test_receiver_reconnects_to_a_restarted_server() -> None:
    from rehearse.motion import read_bvh

    clip = read_bvh(BUNDLED / "bvh" / "cmu_12_01_walk.bvh")
    server = SimBvhServer(clip.values, clip.frame_time, settings=SimSettings(latency=0.01))
    with BvhBroadcastReceiver(clip.skeleton.channel_count, port=server.port, frame_time=clip.frame_time,
                              retry_s=0.05) as rx:
        server.start()
        got: list = []
        deadline = time.monotonic() + 3
        while len(got) < 30 and time.monotonic() < deadline:
            got += rx.poll(0.05)
        server.drop_clients()  # Axis Neuron restarted: the connection goes, the receiver comes back
        n = len(got)
        deadline = time.monotonic() + 3
        while len(got) < n + 30 and time.monotonic() < deadline:
            got += rx.poll(0.05)
        assert rx.connected  # to the server as it came back
        server.stop()
    assert len(got) >= n + 30 and rx.stats.reconnects == 1 and rx.stats.junk == 0
    # every frame is one of the clip's, to the 6 decimals of the text format, in order
    diff = np.abs(np.stack([f.values for f in got[:20]])[:, None, :] - clip.values[None]).max(axis=2)
    first = diff.argmin(axis=1)
    assert diff.min(axis=1).max() < 1e-5 and (np.diff(first) == 1).all()
    assert math.isnan(got[0].source_time) and got[0].index == 0


# -- the binary variant (UDP 7002) -----------------------------------------------------------

from rehearse.drivers.bvh_broadcast import BvhBinaryReceiver, encode_binary_frame, parse_binary_frame  # noqa: E402


def test_binary_header_bytes_match_the_sdk_layout() -> None:
    data = encode_binary_frame(3, "Avatar00", [1.5, -2.0], with_disp=True, version=(2, 0, 0, 1))
    assert len(data) == 64 + 8
    assert data[:2] == b"\xff\xdd"  # HeaderToken1 0xDDFF, little-endian
    assert data[2:6] == bytes([2, 0, 0, 1])  # DataVersion: build, revision, minor, major
    assert data[6:10] == (2).to_bytes(4, "little")  # DataCount
    assert data[10:14] == (1).to_bytes(4, "little") and data[14:18] == bytes(4)  # bWithDisp, bWithReference
    assert data[18:22] == (3).to_bytes(4, "little") and data[22:54] == b"Avatar00".ljust(32, b"\0")
    assert data[54:62] == bytes(8) and data[62:64] == b"\xff\xee"  # reserved, HeaderToken2 0xEEFF
    assert data[64:] == np.array([1.5, -2.0], "<f4").tobytes()
    assert parse_binary_frame(data, 2)[:2] == (3, "Avatar00")
    with_ref = encode_binary_frame(0, "A", [7.0], reference=np.arange(6))
    avatar, name, values = parse_binary_frame(with_ref, 1)
    assert values.tolist() == [7.0]  # the 6 reference values are not channels


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d[:30], "shorter than its 64-byte header"),
    (lambda d: b"\x00\x00" + d[2:], "header token 0x0000"),
    (lambda d: d[:62] + b"\x00\x00" + d[64:], "end token"),
    (lambda d: d + b"\x00\x00\x00\x00", "DataCount 2 needs 8 bytes"),
    (lambda d: d[:64] + np.array([1.0, np.inf], "<f4").tobytes(), "value 2 is not a finite number"),
])
def test_bad_binary_frames_say_which_field(mutate, message) -> None:
    good = encode_binary_frame(0, "A", [1.0, 2.0])
    with pytest.raises(BvhBroadcastError, match=re.escape(message)):
        parse_binary_frame(mutate(good), 2)
    with pytest.raises(BvhBroadcastError, match="1 values, the reference BVH has 2"):
        parse_binary_frame(encode_binary_frame(0, "A", [1.0]), 2)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200), st.integers(0, 140), st.binary(min_size=1, max_size=4))
def test_fuzz_binary_parser_raises_only_its_error(junk, cut, noise) -> None:
    good = bytearray(encode_binary_frame(0, "A", np.arange(4.0)))
    for i, b in enumerate(noise):
        good[(cut + 3 * i) % len(good)] = b
    for data in (junk, bytes(good), bytes(good[:cut])):
        try:
            avatar, name, values = parse_binary_frame(data, 4)
        except BvhBroadcastError as exc:
            assert "\n" not in str(exc)
        else:
            assert values.shape == (4,) and np.isfinite(values).all()


def test_binary_frames_over_udp_from_the_simulated_studio() -> None:
    from rehearse.motion import read_bvh

    clip = read_bvh(BUNDLED / "bvh" / "cmu_12_01_walk.bvh")
    with BvhBinaryReceiver(clip.skeleton.channel_count, port=0, frame_time=clip.frame_time) as rx:
        server = SimBvhServer(clip.values, clip.frame_time, settings=SimSettings(drop=0.05, seed=3),
                              binary_to=("127.0.0.1", rx.port))
        server.start()
        got: list = []
        deadline = time.monotonic() + 3
        while len(got) < 100 and time.monotonic() < deadline:
            got += rx.poll(0.05)
        server.stop()
    assert len(got) >= 100 and rx.stats.junk == 0
    np.testing.assert_allclose(got[0].values, clip.values[0], rtol=1e-6, atol=1e-5)  # float32 on the wire
    # the header has no frame number: each frame's own number is where its values lie in the clip (longer than
    # the run, so never looped).  Numbers come from arrival times, taken in Python after select(): on an idle
    # machine they are exact, but at 120 Hz a busy one (two test workers, or four busy loops per core) delays a
    # frame by two or three frame times now and then, and a frame delayed just before a loss cannot be told
    # from the lost one by its time alone: the count may be one off, and a frame may sit one slot off its own
    truth = np.array([int(np.argmin(np.abs(clip.values - f.values).max(axis=1))) for f in got])
    assert truth[-1] < len(clip.values) and np.all(np.diff(truth) > 0)
    lost = int(truth[-1] - truth[0] + 1 - len(got))
    assert lost >= 1 and abs(rx.stats.dropped - lost) <= 1  # the losses are counted, delays are not
    live = np.array([f.index for f in got])  # after a delay taken for a drop, numbered ``ahead`` too high
    assert live[-1] - live[0] + 1 - len(got) == rx.stats.dropped + rx._arrivals.ahead
    again = number_in_hindsight(live, np.array([f.receive_time for f in got]), clip.frame_time)
    off = (again - again[0]) - (truth - truth[0])
    assert np.abs(off - np.median(off)).max() <= 1  # in hindsight every frame is within a slot of its own


def test_both_receivers_refuse_a_layout_without_channels_or_frame_time() -> None:
    for make in (lambda: BvhFrameParser(0, 1 / 60), lambda: BvhFrameParser(3, 0.0),
                 lambda: BvhBinaryReceiver(0, port=0), lambda: BvhBinaryReceiver(3, port=0, frame_time=-1.0)):
        with pytest.raises(ValueError, match="channels must be >= 1 and the frame time positive"):
            make()


def test_binary_frames_over_udp_count_a_hiccup_as_no_drop() -> None:
    """Binary BVH over UDP has no frame number: a frame held 1.6 frames by a busy receiver, then a burst, is
    not counted as a drop (the delay is taken back), while a frame really lost still is."""
    from rehearse.drivers.bvh_broadcast import BvhBinaryReceiver, encode_binary_frame
    from tests.drivers.test_osc_mocap_arrival import FT, _arrivals, _hiccup

    t = _hiccup(_arrivals(40, 7), 15, 1.6)
    keep = np.ones(40, bool)
    keep[30] = False  # lost on the way
    with BvhBinaryReceiver(6, port=0, frame_time=FT) as rx:
        out: list = []
        for k, x in zip(np.arange(40)[keep], t[keep], strict=True):
            rx.feed(encode_binary_frame(0, "dancer", np.full(6, float(k))), float(x), out)
    assert len(out) == 39 and rx.stats.dropped == 1 and rx.stats.junk == 0
