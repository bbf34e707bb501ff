"""The OSC 1.0 codec: messages and bundles to bytes and back (pure: no sockets, no threads).

One codec for every OSC path of rehearse (control in, QLab / Eos out, mocap in), like
python-osc's ``parsing/osc_types.py``.  OSC 1.0 (opensoundcontrol.org, "OSC Packets"): a
message is a padded address string, a padded type tag string starting with ``,`` and the
arguments, big-endian; strings end with at least one NUL and are padded to 4 bytes; a blob is
an int32 size, the bytes and padding; a bundle is ``#bundle\\0``, a 64-bit NTP timetag and
elements, each an int32 size and a message or bundle.

The decoder is the receive path of 240 Hz x 60-joint mocap (14,400 messages/s, bench/record.py),
so it is tuned: runs of fixed-size arguments are unpacked by one cached :class:`struct.Struct`.

- :func:`encode_message` (types inferred from the Python values, or given as ``tags``),
  :func:`encode_bundle`, :func:`unix_to_timetag` / :func:`timetag_to_unix`;
- :func:`decode_packet` (a message or a bundle, nested bundles flattened; lenient where a
  sender may be: any padding bytes, unknown strings replaced), :func:`decode_message_at`;
- :func:`decode_message`: one message in canonical form only (what the control listener
  accepts: NUL padding, nothing left over, types ``i f s b T F N I``).

Every decoding failure raises :class:`OscDecodeError` (a :class:`~drivers.DecodeError`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Sequence

from .. import DecodeError, DriverError

NTP_UNIX_OFFSET = 2208988800  # seconds from 1900-01-01 (NTP) to 1970-01-01 (Unix)
IMMEDIATELY = 1  # the OSC timetag meaning "now"
BUNDLE_TAG = b"#bundle\0"


class OscError(DriverError):
    """A bad OSC message or parameter."""


class OscDecodeError(DecodeError, OscError):
    """Bytes that are not a well-formed OSC 1.0 packet (the only error the decoders raise)."""


# -- decoding -------------------------------------------------------------------------

# fixed-size argument types: struct code and size in bytes
_FIXED = {"i": ("i", 4), "f": ("f", 4), "h": ("q", 8), "d": ("d", 8), "t": ("Q", 8), "c": ("i", 4),
          "r": ("I", 4), "m": ("4s", 4)}
_NOARG = {"T": True, "F": False, "N": None, "I": math.inf}
_struct_cache: dict[str, struct.Struct] = {}


def _padded_string(data: bytes, pos: int, end: int) -> tuple[bytes, int]:
    """The NUL-terminated string at ``pos`` and the offset after its 4-byte padding."""
    nul = data.find(b"\0", pos, end)
    if nul < 0:
        raise OscDecodeError(f"unterminated OSC string at byte {pos}")
    nxt = (nul + 4) & ~3
    if nxt > end:
        raise OscDecodeError(f"OSC string at byte {pos} runs past the end")
    return data[pos:nul], nxt


def _run_struct(tags: str) -> struct.Struct:
    """A big-endian struct for a run of fixed-size type tags (cached: most streams repeat few tag strings)."""
    s = _struct_cache.get(tags)
    if s is None:
        s = struct.Struct(">" + "".join(_FIXED[t][0] for t in tags))
        if len(_struct_cache) < 1024:  # junk with random tag strings must not grow memory without bound
            _struct_cache[tags] = s
    return s


def decode_message_at(data: bytes, pos: int, end: int) -> tuple[str, str, list]:
    """(address, type tags without the comma, arguments) of the message in ``data[pos:end]``.

    ``pos`` must be 4-aligned.  Arrays (``[`` ``]``) are flattened into the argument list.
    """
    address, tags, pos = _address_and_tags(data, pos, end)
    return address, tags, _decode_args(data, pos, end, tags)


def _address_and_tags(data: bytes, pos: int, end: int) -> tuple[str, str, int]:
    """The message's address, its type tags without the comma ("" when it has no type tag string, which OSC
    1.0 allows from old senders) and the byte its arguments start at."""
    raw_addr, pos = _padded_string(data, pos, end)
    if not raw_addr.startswith(b"/"):
        raise OscDecodeError("OSC address does not start with '/'")
    try:
        address = raw_addr.decode("utf-8")
    except UnicodeDecodeError:
        raise OscDecodeError("OSC address is not UTF-8") from None
    if pos == end:  # no type tag string: no arguments
        return address, "", pos
    raw_tags, pos = _padded_string(data, pos, end)
    if not raw_tags.startswith(b","):
        raise OscDecodeError("OSC type tag string does not start with ','")
    try:
        tags = raw_tags[1:].decode("ascii")
    except UnicodeDecodeError:
        raise OscDecodeError("OSC type tags are not ASCII") from None
    return address, tags, pos


def _decode_args(data: bytes, pos: int, end: int, tags: str) -> list:
    """The arguments ``tags`` describe, from ``data[pos:end]`` (a run of fixed-size ones unpacked at once)."""
    args: list = []
    i, n = 0, len(tags)
    while i < n:
        t = tags[i]
        if t in _FIXED:
            j = i
            while j < n and tags[j] in _FIXED:
                j += 1
            s = _run_struct(tags[i:j])
            if pos + s.size > end:
                raise OscDecodeError(f"OSC arguments ({tags[i:j]}) run past the end")
            args.extend(s.unpack_from(data, pos))
            pos += s.size
            i = j
            continue
        if t == "s" or t == "S":
            raw, pos = _padded_string(data, pos, end)
            args.append(raw.decode("utf-8", "replace"))
        elif t == "b":
            blob, pos = _decode_blob(data, pos, end)
            args.append(blob)
        elif t in _NOARG:
            args.append(_NOARG[t])
        elif t in "[]":
            pass  # array delimiters: the elements are flattened into the argument list
        else:
            raise OscDecodeError(f"unknown OSC type tag {t!r}")
        i += 1
    return args


def _decode_blob(data: bytes, pos: int, end: int) -> tuple[bytes, int]:
    """An OSC blob at ``pos`` (int32 size, bytes, padding to 4) and the position after it."""
    if pos + 4 > end:
        raise OscDecodeError("OSC blob size runs past the end")
    (size,) = struct.unpack_from(">i", data, pos)
    stop = pos + 4 + size
    if size < 0 or stop > end:
        raise OscDecodeError("OSC blob runs past the end")
    after = (stop + 3) & ~3
    if after > end:
        raise OscDecodeError("OSC blob padding runs past the end")
    return data[pos + 4:stop], after


def _decode_into(data: bytes, pos: int, end: int, timetag: int, out: list, depth: int) -> None:
    if data.startswith(BUNDLE_TAG, pos, end):
        if depth > 8:
            raise OscDecodeError("OSC bundles nested too deeply")
        if pos + 16 > end:
            raise OscDecodeError("OSC bundle shorter than its header")
        (tt,) = struct.unpack_from(">Q", data, pos + 8)
        pos += 16
        while pos < end:
            if pos + 4 > end:
                raise OscDecodeError("OSC bundle element size runs past the end")
            (size,) = struct.unpack_from(">i", data, pos)
            pos += 4
            if size <= 0 or size % 4 or pos + size > end:
                raise OscDecodeError(f"OSC bundle element of bad size {size}")
            _decode_into(data, pos, pos + size, tt, out, depth + 1)
            pos += size
        return
    if (end - pos) % 4:
        raise OscDecodeError("OSC message length is not a multiple of 4")
    address, tags, args = decode_message_at(data, pos, end)
    out.append((timetag, address, tags, args))


def decode_packet(data: bytes) -> list[tuple[int, str, str, list]]:
    """The messages of one OSC packet (a message or a bundle, nested bundles flattened).

    Each item is ``(timetag, address, type_tags, args)``: ``timetag`` is the raw
    64-bit NTP timetag of the innermost enclosing bundle (:data:`IMMEDIATELY`
    for a bare message).  Raises only :class:`OscDecodeError`.
    """
    if not data:
        raise OscDecodeError("empty OSC packet")
    out: list = []
    _decode_into(bytes(data), 0, len(data), IMMEDIATELY, out, 0)
    return out


_CANONICAL_TAGS = frozenset("ifsbTFNI")


def decode_message(buf: bytes) -> tuple[str, list]:
    """(address, arguments) of one OSC message in canonical form; :class:`OscDecodeError` for anything else.

    Canonical: a multiple of 4 bytes, not a bundle, NUL padding, UTF-8 strings, types
    ``i f s b T F N I`` only and no bytes after the arguments: exactly what
    :func:`encode_message` writes for the decoded values, which is how it is checked.
    """
    data = bytes(buf)
    if len(data) % 4 or not data:
        raise OscDecodeError(f"osc: a message is a multiple of 4 bytes, got {len(data)}")
    if data.startswith(b"#bundle"):
        raise OscDecodeError("osc: bundles are not accepted for control")
    address, tags, args = decode_message_at(data, 0, len(data))
    bad = set(tags) - _CANONICAL_TAGS
    if bad:
        raise OscDecodeError(f"osc: type tag {min(bad)!r} is not supported")
    try:
        again = encode_message(address, args, tags)
    except (OscError, struct.error):
        again = b""
    if again != data and not (not tags and data == _pad(address.encode("utf-8"))):  # no type tag string at all
        raise OscDecodeError("osc: not a canonical OSC 1.0 message (padding that is not NUL, a string that is "
                             "not UTF-8, or bytes left over after the arguments)")
    return address, args


# -- encoding -------------------------------------------------------------------------


def _pad(b: bytes) -> bytes:
    return b + b"\0" * (4 - len(b) % 4)  # strings always get at least one NUL


def _blob(b: bytes) -> bytes:
    return struct.pack(">i", len(b)) + b + b"\0" * (-len(b) % 4)


def _string(a: object) -> bytes:
    s = str(a)
    if "\0" in s:
        raise OscError("an OSC string cannot contain NUL (it ends the string)")
    return _pad(s.encode("utf-8"))


def _infer(args: Iterable) -> tuple[str, bytes]:
    """Type tags and argument bytes for Python values: int -> i, float -> f, str -> s, bytes -> b, T F N."""
    tags, data = "", []
    for a in args:
        if a is True:
            tags += "T"
        elif a is False:
            tags += "F"
        elif a is None:
            tags += "N"
        elif isinstance(a, int):
            if not -(2**31) <= a < 2**31:
                raise OscError(f"OSC int {a} does not fit 32 bits")
            tags += "i"
            data.append(struct.pack(">i", a))
        elif isinstance(a, float):
            tags += "f"
            data.append(struct.pack(">f", a))
        elif isinstance(a, str):
            tags += "s"
            data.append(_string(a))
        elif isinstance(a, bytes | bytearray):
            tags += "b"
            data.append(_blob(bytes(a)))
        else:
            raise OscError(f"OSC cannot carry {type(a).__name__} {a!r}")
    return tags, b"".join(data)


def _explicit(tags: str, args: Sequence) -> bytes:
    """Argument bytes for ``args`` as the type tags say (one value per tag; T F N I take a placeholder)."""
    if len(tags) != len(args):
        raise OscError(f"OSC type tags {tags!r} need {len(tags)} arguments, got {len(args)}")
    out = []
    for t, a in zip(tags, args):
        if t in _FIXED:
            out.append(struct.pack(">" + _FIXED[t][0], a))
        elif t == "s" or t == "S":
            out.append(_string(a))
        elif t == "b":
            out.append(_blob(bytes(a)))
        elif t not in _NOARG:
            raise OscError(f"OSC type tag {t!r} cannot be encoded")
    return b"".join(out)


def encode_message(address: str, args: Iterable = (), tags: str | None = None) -> bytes:
    """One OSC 1.0 message.

    Without ``tags`` the types follow the values (int -> i, float -> f, str -> s, bytes -> b,
    True/False/None -> T/F/N); with ``tags`` (without the comma, from i f h d t c r m s S b T F N I)
    each value is written as its tag says.  :class:`OscError` for an address that does not start
    with ``/``, a NUL in a string, an int that does not fit, a value OSC cannot carry.
    """
    if not address.startswith("/") or "\0" in address:
        raise OscError(f"OSC address {address!r} must start with '/' and hold no NUL")
    if tags is None:
        tags, data = _infer(args)
    else:
        data = _explicit(tags, args if isinstance(args, Sequence) else list(args))
    return _pad(address.encode("utf-8")) + _pad(("," + tags).encode("ascii")) + data


def encode_bundle(timetag: int, elements: Sequence[bytes]) -> bytes:
    """An OSC bundle of already encoded messages or bundles, timetagged with the raw 64-bit NTP ``timetag``."""
    return BUNDLE_TAG + struct.pack(">Q", timetag) + b"".join(struct.pack(">i", len(e)) + e for e in elements)


# -- timetags -------------------------------------------------------------------------


def timetag_to_unix(timetag: int) -> float:
    """Seconds of the Unix epoch for an NTP timetag; NaN for "immediately".

    The 32-bit seconds wrap on 2036-02-07 06:28:16 UTC.  As RFC 4330 (section 3) reads them, seconds with
    the top bit set count from 1900 (1968-2036) and the others from the wrap (2036-2104)."""
    if timetag == IMMEDIATELY:
        return math.nan
    sec = timetag >> 32
    if sec < 0x80000000:
        sec += 1 << 32  # era 1
    return sec - NTP_UNIX_OFFSET + (timetag & 0xFFFFFFFF) / 4294967296.0


def unix_to_timetag(t: float) -> int:
    """The NTP timetag of ``t`` seconds of the Unix epoch (NaN gives "immediately"); times from 1968 to 2104
    (the two eras :func:`timetag_to_unix` tells apart) come back as they went, others wrap."""
    if math.isnan(t):
        return IMMEDIATELY
    sec = math.floor(t)
    frac = int((t - sec) * 4294967296.0) & 0xFFFFFFFF
    return (((int(sec) + NTP_UNIX_OFFSET) & 0xFFFFFFFF) << 32) | frac


__all__ = ["BUNDLE_TAG", "IMMEDIATELY", "NTP_UNIX_OFFSET", "OscDecodeError", "OscError", "decode_message",
           "decode_message_at", "decode_packet", "encode_bundle", "encode_message", "timetag_to_unix",
           "unix_to_timetag"]
