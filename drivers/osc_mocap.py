"""Mocap joints over OSC: a lean decoder of OSC 1.0 packets and our own frame scheme.

Why our own decoder: python-osc's dispatcher tops out near 15,000 messages/s on
this machine, and 240 Hz x 60 joints as one message per joint is 14,400/s.  The
receive path here reads raw datagrams from a plain non-blocking UDP socket,
drains the socket in a loop per wake-up (Python has no ``recvmmsg``) and parses
with precompiled :mod:`struct` formats.

The rehearse scheme (UDP, OSC 1.0)
----------------------------------
One frame is one OSC bundle whose timetag is the capture time of the frame
(NTP time, i.e. seconds since 1900 as 32.32 fixed point; the "immediately"
timetag ``1`` means "capture time unknown").  The bundle holds, in order::

    /rehearse/frame  ,i         frame index (int32, increasing by 1 per captured frame)
    /rehearse/j      ,sfffffff  joint name, then its local translation x y z
                                (in the parent's frame, stream units, e.g. cm) and
                                its local rotation as a unit quaternion w x y z

one ``/rehearse/j`` per joint.  The same messages sent loose (not bundled, e.g.
one datagram per joint from liblo's ``oscsend``) are accepted too: a
``/rehearse/frame`` message opens a frame and the joints that follow fill it;
the frame is complete when every configured joint has arrived or the next
``/rehearse/frame`` comes.  Loose frames have no source time.

Output: :class:`MocapFrame` (index, receive time and source time in seconds of
the Unix epoch, positions J x 3 and quaternions J x 4 as float32 numpy arrays
in the configured joint order, a mask of the joints present).  Counting, never
printing: frames dropped (gaps in the index), late or duplicate frames,
incomplete frames, junk datagrams (undecodable), unknown addresses and unknown
joint names are counters of :class:`MocapStats`.

Core (pure): :func:`decode_packet`, :func:`encode_message`,
:func:`encode_bundle`, :func:`encode_frame_bundle`, :class:`FrameAssembler`.
Transport: :class:`MocapReceiver` (UDP).
"""

from __future__ import annotations

import math
import select
import socket
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import DecodeError

FRAME_ADDRESS = "/rehearse/frame"
JOINT_ADDRESS = "/rehearse/j"
NTP_UNIX_OFFSET = 2208988800  # seconds from 1900-01-01 (NTP) to 1970-01-01 (Unix)
IMMEDIATELY = 1  # the OSC timetag meaning "now"
BUNDLE_TAG = b"#bundle\0"
MAX_DATAGRAM = 65535


class OscMocapDecodeError(DecodeError):
    """Bytes that are not a well-formed OSC 1.0 packet (the only error the decoder raises)."""


# -- pure core: OSC 1.0 decoding ------------------------------------------------------

_FIXED = {"i": ("i", 4), "f": ("f", 4), "h": ("q", 8), "d": ("d", 8), "t": ("Q", 8), "c": ("i", 4),
          "r": ("I", 4), "m": ("4s", 4)}
_NOARG = {"T": True, "F": False, "N": None, "I": math.inf}
_struct_cache: dict[str, struct.Struct] = {}


def _padded_string(data: bytes, pos: int, end: int) -> tuple[bytes, int]:
    """The NUL-terminated string at ``pos`` and the offset after its 4-byte padding."""
    nul = data.find(b"\0", pos, end)
    if nul < 0:
        raise OscMocapDecodeError(f"unterminated OSC string at byte {pos}")
    nxt = (nul + 4) & ~3
    if nxt > end:
        raise OscMocapDecodeError(f"OSC string at byte {pos} runs past the end")
    return data[pos:nul], nxt


def _run_struct(tags: str) -> struct.Struct:
    """A big-endian struct for a run of fixed-size type tags (cached: most streams repeat few tag strings)."""
    s = _struct_cache.get(tags)
    if s is None:
        s = struct.Struct(">" + "".join(_FIXED[t][0] for t in tags))
        if len(_struct_cache) < 1024:  # junk with random tag strings must not grow memory without bound
            _struct_cache[tags] = s
    return s


def _decode_message(data: bytes, pos: int, end: int) -> tuple[str, str, list]:
    """(address, type tags without the comma, arguments) of the message in ``data[pos:end]``."""
    raw_addr, pos = _padded_string(data, pos, end)
    if not raw_addr.startswith(b"/"):
        raise OscMocapDecodeError("OSC address does not start with '/'")
    try:
        address = raw_addr.decode("ascii")
    except UnicodeDecodeError:
        raise OscMocapDecodeError("OSC address is not ASCII") from None
    if pos == end:  # OSC 1.0 allows a missing type tag string from old senders: no arguments
        return address, "", []
    raw_tags, pos = _padded_string(data, pos, end)
    if not raw_tags.startswith(b","):
        raise OscMocapDecodeError("OSC type tag string does not start with ','")
    try:
        tags = raw_tags[1:].decode("ascii")
    except UnicodeDecodeError:
        raise OscMocapDecodeError("OSC type tags are not ASCII") from None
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
                raise OscMocapDecodeError(f"OSC arguments ({tags[i:j]}) run past the end")
            args.extend(s.unpack_from(data, pos))
            pos += s.size
            i = j
            continue
        if t == "s" or t == "S":
            raw, pos = _padded_string(data, pos, end)
            args.append(raw.decode("utf-8", "replace"))
        elif t == "b":
            if pos + 4 > end:
                raise OscMocapDecodeError("OSC blob size runs past the end")
            (size,) = struct.unpack_from(">i", data, pos)
            stop = pos + 4 + size
            if size < 0 or stop > end:
                raise OscMocapDecodeError("OSC blob runs past the end")
            args.append(data[pos + 4:stop])
            pos = (stop + 3) & ~3
            if pos > end:
                raise OscMocapDecodeError("OSC blob padding runs past the end")
        elif t in _NOARG:
            args.append(_NOARG[t])
        elif t in "[]":
            pass  # array delimiters: the elements are flattened into the argument list
        else:
            raise OscMocapDecodeError(f"unknown OSC type tag {t!r}")
        i += 1
    return address, tags, args


def _decode_into(data: bytes, pos: int, end: int, timetag: int, out: list, depth: int) -> None:
    if data.startswith(BUNDLE_TAG, pos, end):
        if depth > 8:
            raise OscMocapDecodeError("OSC bundles nested too deeply")
        if pos + 16 > end:
            raise OscMocapDecodeError("OSC bundle shorter than its header")
        (tt,) = struct.unpack_from(">Q", data, pos + 8)
        pos += 16
        while pos < end:
            if pos + 4 > end:
                raise OscMocapDecodeError("OSC bundle element size runs past the end")
            (size,) = struct.unpack_from(">i", data, pos)
            pos += 4
            if size <= 0 or size % 4 or pos + size > end:
                raise OscMocapDecodeError(f"OSC bundle element of bad size {size}")
            _decode_into(data, pos, pos + size, tt, out, depth + 1)
            pos += size
        return
    if (end - pos) % 4:
        raise OscMocapDecodeError("OSC message length is not a multiple of 4")
    address, tags, args = _decode_message(data, pos, end)
    out.append((timetag, address, tags, args))


def decode_packet(data: bytes) -> list[tuple[int, str, str, list]]:
    """The messages of one OSC packet (a message or a bundle, nested bundles flattened).

    Each item is ``(timetag, address, type_tags, args)``: ``timetag`` is the raw
    64-bit NTP timetag of the innermost enclosing bundle (:data:`IMMEDIATELY`
    for a bare message).  Raises only :class:`OscMocapDecodeError`.
    """
    if not data:
        raise OscMocapDecodeError("empty OSC packet")
    out: list = []
    _decode_into(bytes(data), 0, len(data), IMMEDIATELY, out, 0)
    return out


def timetag_to_unix(timetag: int) -> float:
    """Seconds of the Unix epoch for an NTP timetag; NaN for "immediately"."""
    if timetag == IMMEDIATELY:
        return math.nan
    return (timetag >> 32) - NTP_UNIX_OFFSET + (timetag & 0xFFFFFFFF) / 4294967296.0


def unix_to_timetag(t: float) -> int:
    """The NTP timetag of ``t`` seconds of the Unix epoch (NaN gives "immediately")."""
    if math.isnan(t):
        return IMMEDIATELY
    sec = math.floor(t)
    frac = int((t - sec) * 4294967296.0) & 0xFFFFFFFF
    return ((int(sec) + NTP_UNIX_OFFSET) << 32) | frac


# -- pure core: encoding ----------------------------------------------------------------

def _pad(b: bytes) -> bytes:
    return b + b"\0" * (4 - len(b) % 4)


def encode_message(address: str, tags: str, *args: object) -> bytes:
    """One OSC 1.0 message; ``tags`` without the comma, from i f d h s (enough for our scheme and tests)."""
    out = [_pad(address.encode("ascii")), _pad(("," + tags).encode("ascii"))]
    for t, a in zip(tags, args, strict=True):
        if t == "s":
            out.append(_pad(str(a).encode("utf-8")))
        else:
            out.append(struct.pack(">" + _FIXED[t][0], a))
    return b"".join(out)


def encode_bundle(timetag: int, elements: Sequence[bytes]) -> bytes:
    """An OSC bundle of already encoded messages or bundles."""
    return BUNDLE_TAG + struct.pack(">Q", timetag) + b"".join(struct.pack(">i", len(e)) + e for e in elements)


_JOINT_HEAD = _pad(JOINT_ADDRESS.encode()) + _pad(b",sfffffff")
_SEVEN_FLOATS = struct.Struct(">7f")


def joint_messages(names: Sequence[str], positions: np.ndarray, quats: np.ndarray) -> list[bytes]:
    """The ``/rehearse/j`` messages of one frame (positions J x 3, quaternions J x 4 as w x y z)."""
    vals = np.concatenate([np.asarray(positions, np.float64), np.asarray(quats, np.float64)], axis=1)
    return [_JOINT_HEAD + _pad(n.encode("utf-8")) + _SEVEN_FLOATS.pack(*v) for n, v in zip(names, vals.tolist())]


def encode_frame_bundle(index: int, names: Sequence[str], positions: np.ndarray, quats: np.ndarray,
                        capture_time: float = math.nan) -> bytes:
    """One frame in the rehearse scheme: a bundle timetagged with ``capture_time`` (Unix seconds; NaN = unknown)."""
    return encode_bundle(unix_to_timetag(capture_time),
                         [encode_message(FRAME_ADDRESS, "i", index)] + joint_messages(names, positions, quats))


# -- pure core: frames -----------------------------------------------------------------

@dataclass
class MocapFrame:
    """One captured frame.  Times are seconds of the Unix epoch; ``source_time`` is NaN when the sender gave none.

    ``positions`` (J x 3, stream units) and ``quats`` (J x 4, w x y z) follow the
    receiver's joint order; ``present[j]`` says whether joint j arrived (absent
    joints hold NaN).
    """

    index: int
    receive_time: float
    source_time: float
    positions: np.ndarray
    quats: np.ndarray
    present: np.ndarray

    @property
    def complete(self) -> bool:
        """Every joint arrived."""
        return bool(self.present.all())


@dataclass
class MocapStats:
    """Counters of a receive path (never printed per packet)."""

    datagrams: int = 0
    messages: int = 0
    frames: int = 0
    dropped: int = 0  # frame indices skipped by the sender's count
    late: int = 0  # frames older than one already delivered (reordered or duplicate), discarded
    incomplete: int = 0  # frames delivered with some joints missing
    junk: int = 0  # datagrams that are not OSC
    unknown_address: int = 0
    unknown_joint: int = 0
    bad_arguments: int = 0  # our addresses with the wrong type tags
    last_receive: float = field(default=math.nan)

    def line(self) -> str:
        """One short line for a progress display."""
        return (f"{self.frames} frames, {self.dropped} dropped, {self.incomplete} incomplete, "
                f"{self.junk + self.unknown_address + self.bad_arguments + self.unknown_joint} bad packets")


class FrameAssembler:
    """Turns decoded messages into :class:`MocapFrame` objects and keeps the counters (pure; no I/O)."""

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = tuple(joints)
        if len(set(self.joints)) != len(self.joints) or not self.joints:
            raise ValueError("joint names must be distinct and at least one")
        self._slot = {n: j for j, n in enumerate(self.joints)}
        self.stats = MocapStats()
        self._last_index: int | None = None
        self._cur: list | None = None  # [index, source_time, receive_time, values J x 7, present, count]

    def _open(self, index: int, source_time: float, receive_time: float) -> None:
        vals = np.full((len(self.joints), 7), np.nan, dtype=np.float32)
        self._cur = [index, source_time, receive_time, vals, np.zeros(len(self.joints), bool), 0]

    def _close(self, out: list[MocapFrame]) -> None:
        cur, self._cur = self._cur, None
        if cur is None:
            return
        index, src, rcv, vals, present, _count = cur
        last = self._last_index
        if last is not None and index <= last:
            self.stats.late += 1
            return
        if last is not None and index > last + 1:
            self.stats.dropped += index - last - 1
        self._last_index = index
        if not present.all():
            self.stats.incomplete += 1
        self.stats.frames += 1
        out.append(MocapFrame(index, rcv, src, vals[:, :3], vals[:, 3:], present))

    def feed(self, data: bytes, receive_time: float, out: list[MocapFrame]) -> None:
        """Decode one datagram received at ``receive_time`` and append the frames it completes to ``out``."""
        st = self.stats
        st.datagrams += 1
        st.last_receive = receive_time
        try:
            msgs = decode_packet(data)
        except OscMocapDecodeError:
            st.junk += 1
            return
        bundled = data[:8] == BUNDLE_TAG
        for timetag, address, tags, args in msgs:
            st.messages += 1
            if address == JOINT_ADDRESS:
                if tags != "sfffffff":
                    st.bad_arguments += 1
                    continue
                cur = self._cur
                if cur is None:
                    st.bad_arguments += 1  # a joint with no frame to belong to
                    continue
                j = self._slot.get(args[0])
                if j is None:
                    st.unknown_joint += 1
                    continue
                cur[3][j] = args[1:]
                if not cur[4][j]:
                    cur[4][j] = True
                    cur[5] += 1
                    if cur[5] == len(self.joints) and not bundled:
                        self._close(out)
            elif address == FRAME_ADDRESS:
                if tags != "i":
                    st.bad_arguments += 1
                    continue
                self._close(out)
                self._open(args[0], timetag_to_unix(timetag), receive_time)
            else:
                st.unknown_address += 1
        if bundled:
            self._close(out)  # a bundle is a whole frame

    def flush(self, out: list[MocapFrame]) -> None:
        """Deliver a frame still being filled (end of stream)."""
        self._close(out)


# -- transport -------------------------------------------------------------------------

def parse_osc_url(url: str) -> tuple[str, int]:
    """``osc://HOST:PORT`` (or ``HOST:PORT``) as (host, port); ValueError with one line if malformed."""
    rest = url[len("osc://"):] if url.startswith("osc://") else url
    rest = rest.split("?", 1)[0].rstrip("/")
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not (0 <= int(port) < 65536):
        raise ValueError(f"bad OSC source {url!r}: expected osc://HOST:PORT")
    return host or "0.0.0.0", int(port)


class MocapReceiver:
    """Receives the rehearse scheme on a UDP port; call :meth:`poll` often (it waits at most ``timeout`` s).

    ``port=0`` picks a free port (see :attr:`port`).  The socket's receive buffer
    is enlarged so a burst while the caller is busy (writing, fsyncing) is queued
    in the kernel instead of dropped.
    """

    def __init__(self, joints: Sequence[str], host: str = "127.0.0.1", port: int = 0,
                 rcvbuf: int = 8 << 20) -> None:
        self.assembler = FrameAssembler(joints)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        except OSError:
            pass  # the kernel caps it; a smaller buffer still works
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]
        self._buf = bytearray(MAX_DATAGRAM)

    @property
    def stats(self) -> MocapStats:
        return self.assembler.stats

    def poll(self, timeout: float = 0.05, max_datagrams: int = 100_000) -> list[MocapFrame]:
        """Frames completed by the datagrams waiting now (waits up to ``timeout`` seconds for the first)."""
        out: list[MocapFrame] = []
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return out
        recv_into, buf, feed = self.sock.recv_into, self._buf, self.assembler.feed
        view = memoryview(buf)
        for _ in range(max_datagrams):  # drain the socket: one wake-up, many datagrams
            try:
                n = recv_into(buf)
            except BlockingIOError:
                break
            except OSError:
                self.assembler.stats.junk += 1  # e.g. ICMP errors reported on the socket
                continue
            feed(bytes(view[:n]), time.time(), out)
        return out

    def close(self) -> None:
        """Release the port."""
        self.sock.close()

    def __enter__(self) -> MocapReceiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
