"""Hostile BVH broadcast frames (rehearse/drivers/bvh_broadcast.py), property-based and small: the suite's share of
`make fuzz`'s ``bvhstream`` target (tests/fuzz/targets.py).  tests/drivers/test_bvh_broadcast.py fuzzes with
random bytes and text; here the frames are the CMU walk's real channel values with their header fields and
counts hostile, so they reach the checks behind the framing."""

from __future__ import annotations

import struct
import time
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers.bvh_broadcast import (
    BINARY_HEADER,
    BvhBroadcastError,
    BvhFrameParser,
    encode_binary_frame,
    encode_frame,
    parse_binary_frame,
)
from tests.fuzz.targets import _walk, run_bvhstream

CLIP = _walk()
C = CLIP.skeleton.channel_count
U32 = st.sampled_from([0, 1, 2, 5, 6, 7, C - 1, C, C + 1, C + 6, 2**16, 2**31 - 1, 2**31, 2**32 - 1])


@settings(max_examples=200, deadline=None)
@given(frame=st.integers(0, CLIP.frame_count - 1), count=U32, with_ref=U32, avatar=U32,
       tokens=st.sampled_from([(0xDDFF, 0xEEFF), (0xEEFF, 0xDDFF), (0, 0xEEFF), (0xDDFF, 0xFFFF)]),
       payload=st.sampled_from([0, -1, 1, 6, -6, 24]))
def test_any_binary_header_gives_the_frame_or_the_error_naming_its_field(frame, count, with_ref, avatar, tokens,
                                                                         payload) -> None:
    """DataCount, bWithReference, the avatar and both tokens at edge values, with the values as sent (a few
    floats more or fewer): the frame is returned only when its header and payload agree with the rig, and
    then its values are the ones sent."""
    values = CLIP.values[frame]
    good = encode_binary_frame(0, "Avatar00", values)
    raw = np.asarray(values, "<f4").tobytes()
    raw = raw + raw[: 4 * payload] if payload >= 0 else raw[: 4 * payload]
    fields = list(BINARY_HEADER.unpack_from(good))
    fields[0], fields[-1] = tokens
    fields[5], fields[7], fields[8] = count, with_ref, avatar
    data = BINARY_HEADER.pack(*fields) + raw
    try:
        got_avatar, name, got = parse_binary_frame(data, C)
    except BvhBroadcastError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("BVH binary frame: ")
        return
    ref = 6 if with_ref else 0
    assert tokens == (0xDDFF, 0xEEFF) and count == C + ref and len(raw) == 4 * count
    assert got_avatar == avatar and name == "Avatar00"
    np.testing.assert_array_equal(got, np.frombuffer(raw, "<f4")[ref:].astype(np.float64))


VALUE = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                  st.sampled_from(["1e308", "1e999", "-0", "+.5", "1.", ".", "-", "0x10", "1_0", "٣", "9" * 400]))


@settings(max_examples=150, deadline=None)
@given(frames=st.lists(st.tuples(st.integers(0, CLIP.frame_count - 1), st.integers(-3, 3),
                                 st.lists(st.tuples(st.integers(0, C - 1), VALUE), max_size=3),
                                 st.sampled_from(["0", "1", "-1", "999999999", "9999999999", "x"])),
                       min_size=1, max_size=5),
       cuts=st.lists(st.integers(1, 5000), max_size=4))
def test_text_frames_with_hostile_fields_in_any_pieces_give_only_whole_finite_frames(frames, cuts) -> None:
    """The walk's frames as Axis Neuron sends them, a value or three replaced by anything, a value too many or
    too few, another avatar: every frame out has the rig's channel count of finite numbers, the refused ones
    are counted, and how the stream was cut into reads changes nothing."""
    text = []
    for k, extra, edits, avatar in frames:
        v = [f"{x:.6f}" for x in CLIP.values[k]]
        v = v + v[:extra] if extra >= 0 else v[:extra]
        for i, s in edits:
            if i < len(v):
                v[i] = s
        text.append(f"{avatar} Avatar00 {' '.join(v)} ||\n".encode())
    data = b"".join(text)
    whole = BvhFrameParser(C, 1 / 120).feed(data, 0.0)
    p = BvhFrameParser(C, 1 / 120)
    pieces, pos = [], 0
    for c in cuts:
        pieces.append(data[pos:pos + c])
        pos += c
    pieces.append(data[pos:])
    got = [f for piece in pieces for f in p.feed(piece, 0.0)]
    assert [f.values.tolist() for f in got] == [f.values.tolist() for f in whole]
    assert all(f.values.shape == (C,) and np.isfinite(f.values).all() for f in got)
    assert p.stats.frames + p.stats.junk + p.stats.other_body == len(frames)


@pytest.mark.parametrize("data", [
    encode_frame(0, "Avatar00", CLIP.values[0]) * 3,
    encode_binary_frame(0, "Avatar00", CLIP.values[1]),
    encode_binary_frame(1, "Avatar01", CLIP.values[2], reference=np.zeros(6)),
])
def test_the_fuzz_seeds_are_read_whole(data) -> None:
    run_bvhstream(data)  # raises on any refused frame: the seeds are real frames of the rig


def test_a_signalling_nan_is_refused_by_name_not_warned_about() -> None:
    data = bytearray(encode_binary_frame(0, "A", CLIP.values[0]))
    data[64 + 8: 64 + 12] = struct.pack("<I", 0x7F800001)  # a signalling NaN in value 3
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's cast warning was what the fuzzer saw
        with pytest.raises(BvhBroadcastError, match="value 3 is not a finite number"):
            parse_binary_frame(bytes(data), C)


def test_a_long_token_is_refused_in_linear_time() -> None:
    """The value pattern split a run of digits two ways and backtracked quadratically: a 6 kB token took 2.6 s
    (the bvhstream fuzzer's slowest input, 5.5 s under load); 20 kB took half a minute, now well under a ms."""
    text = b"0 Avatar00 " + b"9" * 20_000 + b"x ||"
    p = BvhFrameParser(1, 1 / 120)
    t0 = time.process_time()
    assert p.feed(text, 0.0) == [] and p.stats.junk == 1 and "not a finite number" in p.stats.last_error
    assert time.process_time() - t0 < 1.0
