"""Hostile mocap OSC (drivers/osc/mocap.py, codec.py, framing.py), property-based and small: the suite's share of `make fuzz`'s ``osc``
target (tests/fuzz/targets.py).  tests/drivers/test_osc_mocap.py fuzzes the decoder and assemblers with random
bytes; here the packets are well-formed and their contents hostile, so they get past the decoder: frame
numbers anywhere in int32, timetags at the edges, NaN and huge joint values, joints missing, repeated or
unknown, and real frames of the CMU walk as UDP datagrams and as SLIP and size-prefixed TCP streams."""

from __future__ import annotations

import math
import struct

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers.osc.codec import OscDecodeError, encode_bundle, encode_message
from rehearse.drivers.osc.framing import StreamDecoder, slip_encode
from rehearse.drivers.osc.mocap import FrameAssembler
from tests.fuzz.targets import _frame_bundles, _walk, run_osc

CLIP = _walk()
NAMES = list(CLIP.skeleton.names)
F32 = st.floats(width=32, allow_nan=True, allow_infinity=True)

frames = st.lists(st.tuples(
    st.integers(-(2**31), 2**31 - 1),  # the sender's frame number
    st.sampled_from([1, 0, 2**64 - 1, 2**63, 2**32, 3_974_988_800 << 32]),  # timetag (the last: 2026)
    st.lists(st.sampled_from(NAMES + ["NoSuchJoint", ""]), min_size=0, max_size=8),  # joints sent
    F32,  # one value, put everywhere
    st.floats(0.0, 0.1),  # seconds since the previous packet
), min_size=1, max_size=12)


def _bundle(index: int, timetag: int, joints: list[str], value: float) -> bytes:
    msgs = [encode_message("/rehearse/frame", [index], "i")] + [
        encode_message("/rehearse/j", [n, *([value] * 7)], "sfffffff") for n in joints]
    return encode_bundle(timetag, msgs)


@settings(max_examples=90, deadline=None)
@given(frames)
def test_any_frame_numbers_and_values_come_out_in_order_and_bounded_by_the_clock(stream) -> None:
    """The promise of the receiver's window: delivered numbers are never negative, strictly increasing, every
    frame counted once, and they grow at most twice as fast as the wall clock (plus the window's margin), so
    a forged number cannot stretch a take."""
    asm = FrameAssembler(NAMES, CLIP.frame_time)
    out: list = []
    t = 1_766_000_000.0
    for index, timetag, joints, value, dt in stream:
        t += dt
        asm.feed(_bundle(index, timetag, joints, value), t, out)
    asm.flush(out)
    assert asm.stats.frames == len(out) and asm.stats.junk == 0
    assert all(0 <= a.index < b.index for a, b in zip(out, out[1:]))
    if out:
        assert out[0].index >= 0
        span_s = out[-1].receive_time - out[0].receive_time
        margin = max(8, 0.5 / CLIP.frame_time)  # WINDOW_MIN_FRAMES, WINDOW_AHEAD_S of frames
        assert out[-1].index - out[0].index <= 2 * span_s / CLIP.frame_time + margin * len(out)
    for f in out:
        assert f.positions.shape == (len(NAMES), 3) and f.present.dtype == bool


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(1, 400), min_size=1, max_size=6), st.sampled_from(["slip", "length"]))
def test_real_frames_over_tcp_read_in_any_pieces_are_the_datagrams(cuts, framing) -> None:
    packets = _frame_bundles(range(3))
    if framing == "slip":
        data = b"".join(slip_encode(p) for p in packets)
    else:
        data = b"".join(struct.pack(">i", len(p)) + p for p in packets)
    dec = StreamDecoder()
    got, pos = [], 0
    for c in cuts + [len(data)]:
        got += dec.feed(data[pos:pos + c])
        pos += c
    got += dec.feed(data[pos:])
    assert got == packets and dec.framing == framing and dec.errors == 0


@settings(max_examples=90, deadline=None)
@given(st.sampled_from(range(3)), st.integers(0, 10**6), st.binary(min_size=1, max_size=6),
       st.sampled_from(["slip", "length", "datagram"]))
def test_damaged_real_streams_through_every_assembler_raise_only_the_decode_error(seed, at, noise, framing) -> None:
    """The fuzz target itself on real frames damaged in place: decoded as a datagram and as a TCP stream,
    every packet through the rehearse scheme and each preset's assembler (which assert their own promises)."""
    packets = _frame_bundles(range(seed, seed + 2), capture=bool(seed % 2))
    data = bytearray(b"".join(slip_encode(p) for p in packets) if framing == "slip" else
                     b"".join(struct.pack(">i", len(p)) + p for p in packets) if framing == "length" else packets[0])
    for i, b in enumerate(noise):
        data[(at + 3 * i) % len(data)] = b
    try:
        run_osc(bytes(data))
    except OscDecodeError as exc:
        assert "\n" not in str(exc)


def test_a_nan_frame_number_timetag_and_values_do_not_reach_a_frame_as_numbers_they_are_not() -> None:
    """Values are passed on as sent (NaN marks a missing joint downstream); the capture time of an 'immediately'
    timetag is NaN, never a time in 1900."""
    asm = FrameAssembler(NAMES[:2], CLIP.frame_time)
    out: list = []
    asm.feed(_bundle(5, 1, NAMES[:2], math.nan), 100.0, out)
    [f] = out
    assert math.isnan(f.source_time) and np.isnan(f.positions).all() and f.present.all()
