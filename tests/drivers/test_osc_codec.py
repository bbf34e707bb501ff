"""drivers/osc/codec.py against python-osc, both ways: what we encode python-osc reads back, what python-osc
builds we decode, byte for byte the same for the same values, for messages and bundles.  And the strict
decoder the control listener uses refuses what is not canonical OSC 1.0."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle_builder import OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from rehearse.drivers.osc.codec import (
    IMMEDIATELY,
    OscDecodeError,
    OscError,
    decode_message,
    decode_packet,
    encode_bundle,
    encode_message,
    timetag_to_unix,
    unix_to_timetag,
)

addresses = st.from_regex(r"/[A-Za-z0-9_/.-]{0,24}", fullmatch=True)
texts = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=16)
# one (tag, value) per argument, values exactly representable in their OSC type
typed_args = st.one_of(
    st.tuples(st.just("i"), st.integers(-(2**31), 2**31 - 1)),
    st.tuples(st.just("h"), st.integers(-(2**63), 2**63 - 1)),
    st.tuples(st.just("f"), st.floats(width=32, allow_nan=False)),
    st.tuples(st.just("d"), st.floats(allow_nan=False)),
    st.tuples(st.just("s"), texts),
    st.tuples(st.just("b"), st.binary(min_size=1, max_size=12)),  # python-osc refuses an empty blob; OSC allows it
    st.tuples(st.just("T"), st.just(True)),
    st.tuples(st.just("F"), st.just(False)),
    st.tuples(st.just("N"), st.none()),
)
messages = st.tuples(addresses, st.lists(typed_args, max_size=8))


def python_osc_message(address: str, args: list[tuple[str, object]]) -> bytes:
    b = OscMessageBuilder(address)
    for tag, value in args:
        b.add_arg(value, tag)
    return b.build().dgram


def ours(address: str, args: list[tuple[str, object]]) -> bytes:
    return encode_message(address, [v for _, v in args], "".join(t for t, _ in args))


@settings(max_examples=250, deadline=None)
@given(messages)
def test_a_message_is_byte_for_byte_python_osc_s_and_each_reads_the_other(msg) -> None:
    address, args = msg
    mine, theirs = ours(address, args), python_osc_message(address, args)
    assert mine == theirs
    parsed = OscMessage(mine)
    assert parsed.address == address and list(parsed.params) == [v for _, v in args]
    [(tt, addr, tags, values)] = decode_packet(theirs)
    assert (tt, addr, tags, values) == (IMMEDIATELY, address, "".join(t for t, _ in args), [v for _, v in args])


@settings(max_examples=150, deadline=None)
# python-osc infers int64 for -2**31, so the ints start one above it
@given(addresses, st.lists(st.one_of(st.integers(-(2**31) + 1, 2**31 - 1), st.floats(width=32, allow_nan=False), texts,
                                      st.binary(min_size=1, max_size=8), st.booleans(), st.none()), max_size=6))
def test_types_inferred_from_values_match_python_osc_s_inference(address, values) -> None:
    b = OscMessageBuilder(address)
    for v in values:
        b.add_arg(v)
    assert encode_message(address, values) == b.build().dgram
    assert decode_message(encode_message(address, values)) == (address, values)


bundle_contents = st.lists(messages, min_size=0, max_size=4)
# Unix seconds up to the end of NTP era 0 (2036-02-07), with a fraction python-osc's float carries to a few
# microseconds; python-osc takes 0 for "immediately"
unix_times = st.floats(1, 2**32 - 2208988800 - 1, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(unix_times, bundle_contents, bundle_contents)
def test_bundles_and_nested_bundles_read_both_ways(t, outer, inner) -> None:
    timetag = unix_to_timetag(t)
    inner_bundle = encode_bundle(IMMEDIATELY, [ours(a, x) for a, x in inner])
    mine = encode_bundle(timetag, [ours(a, x) for a, x in outer] + [inner_bundle])
    parsed = OscBundle(mine)
    assert parsed.timestamp == pytest.approx(t, abs=1e-5)
    got = [(m.address, list(m.params)) for m in list(parsed)[:-1]]
    assert got == [(a, [v for _, v in x]) for a, x in outer]
    nested = list(parsed)[-1]
    assert [(m.address, list(m.params)) for m in nested] == [(a, [v for _, v in x]) for a, x in inner]

    builder = OscBundleBuilder(t)
    for a, x in outer:
        builder.add_content(OscMessage(python_osc_message(a, x)))
    theirs = builder.build().dgram
    decoded = decode_packet(theirs)
    assert [(addr, values) for _, addr, _, values in decoded] == [(a, [v for _, v in x]) for a, x in outer]
    (raw_tt,) = struct.unpack_from(">Q", theirs, 8)
    assert all(tt == raw_tt for tt, *_ in decoded)
    assert timetag_to_unix(raw_tt) == pytest.approx(t, abs=1e-5)


def test_immediately_is_timetag_1_as_in_python_osc() -> None:
    theirs = OscBundleBuilder(0).build().dgram  # python-osc's IMMEDIATELY
    assert theirs == encode_bundle(IMMEDIATELY, [])
    assert math.isnan(timetag_to_unix(IMMEDIATELY)) and unix_to_timetag(math.nan) == IMMEDIATELY


def test_the_strict_decoder_refuses_what_is_not_canonical() -> None:
    good = encode_message("/rehearse/goto", ["12"])
    assert decode_message(good) == ("/rehearse/goto", ["12"])
    assert decode_message(b"/go\0") == ("/go", [])  # OSC 1.0: an old sender's message without a type tag string
    junk_padding = good[:-1] + b"x"  # "12\0x": a string padded with something else than NUL
    for bad in (junk_padding, good + b"\0\0\0\0", good[:-4], encode_message("/x", [5], "h"),
                encode_bundle(IMMEDIATELY, [good]), b"/rehearse/go", b"", encode_message("/x", ["\u00e9"])[:-4] +
                b"\xff\xfe\0\0"):
        with pytest.raises(OscDecodeError):
            decode_message(bad)
    assert decode_packet(junk_padding)[0][3] == ["12"]  # the mocap path takes what a sloppy sender pads with


def test_encoding_errors_name_the_problem() -> None:
    with pytest.raises(OscError, match="start with '/'"):
        encode_message("rehearse/go")
    with pytest.raises(OscError, match="NUL"):
        encode_message("/x", ["a\0b"])
    with pytest.raises(OscError, match="32 bits"):
        encode_message("/x", [2**31])
    with pytest.raises(OscError, match="need 2 arguments"):
        encode_message("/x", [1], "ii")
    with pytest.raises(OscError, match="cannot carry"):
        encode_message("/x", [object()])


def test_the_old_mocap_signature_still_encodes_the_same_bytes() -> None:
    from rehearse.drivers import osc_mocap

    assert osc_mocap.encode_message("/rehearse/j", "sfffffff", "Hips", 1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0) == \
        encode_message("/rehearse/j", ["Hips", 1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0], "sfffffff")
    assert osc_mocap.OscMocapDecodeError is OscDecodeError


def test_the_codecs_are_pure() -> None:
    """A codec is bytes <-> plain data: no sockets, threads, selectors or MIDI back-ends in the codec modules
    (the transports are the only place I/O happens), so a codec runs and is tested anywhere."""
    import ast
    from pathlib import Path

    drivers = Path(__file__).resolve().parents[2] / "rehearse" / "drivers"
    pure = ["osc/codec.py", "osc/framing.py", "osc/mocap.py", "osc/presets.py",
            "midi/messages.py", "midi/msc.py", "midi/timecode.py", "midi/clock.py"]
    io = {"socket", "selectors", "threading", "rtmidi", "mido", "serial", "subprocess"}
    found = {}
    for rel in pure:
        tree = ast.parse((drivers / rel).read_text(encoding="utf-8"))
        names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        names |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and not n.level}
        names |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.level and n.module in
                  ("transport", "receiver", "ports", "control")}
        if names & (io | {"transport", "receiver", "ports", "control"}):
            found[rel] = sorted(names & (io | {"transport", "receiver", "ports", "control"}))
    assert found == {}


@pytest.mark.parametrize("t", [2_085_978_495.5, 2_085_978_496.25, 2_208_988_800.0, 4_233_462_143.0])
def test_timetags_after_the_2036_wrap_come_back_as_they_went(t) -> None:
    """NTP seconds are 32 bits and wrap on 2036-02-07 06:28:16 UTC (Unix 2,085,978,496): the seconds are sent
    modulo 2**32, and read back in era 1 when their top bit is clear (RFC 4330, section 3)."""
    tt = unix_to_timetag(t)
    assert tt >> 32 == (math.floor(t) + 2_208_988_800) % 2**32  # what goes on the wire
    assert timetag_to_unix(tt) == pytest.approx(t, abs=1e-6)


def test_the_wrap_is_one_second_after_its_last_era_0_second() -> None:
    last = unix_to_timetag(2_085_978_495.0)
    assert last >> 32 == 0xFFFFFFFF and unix_to_timetag(2_085_978_496.0) >> 32 == 0
    assert timetag_to_unix(unix_to_timetag(2_085_978_496.0)) - timetag_to_unix(last) == 1.0
