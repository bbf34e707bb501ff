"""drivers/bvh_broadcast.py: Axis Neuron BVH broadcast text frames, the stream parser, and a take through it."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.bvh_broadcast import (
    BvhBroadcastError,
    BvhBroadcastReceiver,
    BvhFrameParser,
    encode_frame,
    parse_frame,
)
from drivers.sim_studio import SimBvhServer, SimSettings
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
        server.stop()
    assert len(got) >= n + 30 and rx.stats.reconnects == 1 and rx.stats.junk == 0
    # every frame is one of the clip's, to the 6 decimals of the text format, in order
    diff = np.abs(np.stack([f.values for f in got[:20]])[:, None, :] - clip.values[None]).max(axis=2)
    first = diff.argmin(axis=1)
    assert diff.min(axis=1).max() < 1e-5 and (np.diff(first) == 1).all()
    assert math.isnan(got[0].source_time) and got[0].index == 0
