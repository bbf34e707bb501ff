"""The Axis Neuron BVH data broadcast: BVH channel values as text frames over TCP.

Axis Neuron (Perception Neuron) serves its "BVH data broadcast" on TCP port
7001 in string format.  Each frame is::

    <avatar index> <avatar name> v1 v2 ... vC ||

(ASCII, fields separated by spaces, frames ended by ``||``, usually with a
newline after it).  The values are the frame's BVH channel values in the order
of the avatar's BVH hierarchy (with "Displacement" on, every joint has three
translations before its three rotations), so the channel layout comes from a
reference BVH header of the same avatar (named in ``config/mocap/axis_neuron.toml``
or given as ``--skeleton``); this module only needs the channel count.  The
stream carries no frame number and no capture time.  TCP loses nothing in
transit, so by default every frame received is the next frame (numbered in
order; a sender that stalls shows as silence, which the recorder reports);
``by_arrival=True`` numbers them by arrival time instead
(:class:`drivers.osc.mocap.ArrivalCounter`), for a sender known to skip frames.

The binary variant goes to UDP port 7002: one datagram per frame, a 64-byte
header then ``DataCount`` little-endian float32 values.  The header, packed
little-endian (the Perception Neuron SDK's ``BvhDataHeader``, ``Pack=1``)::

    u16 HeaderToken1 = 0xDDFF      u8[4] DataVersion (build, revision, minor, major)
    u32 DataCount                  u32 bWithDisp        u32 bWithReference
    u32 AvatarIndex                char[32] AvatarName (NUL-padded)
    u32 Reserved1   u32 Reserved2  u16 HeaderToken2 = 0xEEFF

With ``bWithReference`` the first 6 values are a reference bone (position and
rotation) that is not part of the avatar's channels.  UDP may lose frames and
the header carries no frame number: frames are numbered by arrival
(:class:`drivers.osc.mocap.ArrivalCounter`).

Core (pure): :func:`parse_frame`, :func:`encode_frame`, :class:`BvhFrameParser`,
:func:`parse_binary_frame`, :func:`encode_binary_frame`.  Transport:
:class:`BvhBroadcastReceiver` (a TCP client that reconnects), :class:`BvhBinaryReceiver` (UDP).
"""

from __future__ import annotations

import math
import re
import select
import socket
import struct
import time
from dataclasses import dataclass, field

import numpy as np

from . import DecodeError, Port
from .osc.mocap import ArrivalCounter
from .osc.transport import read_stream

DEFAULT_PORT = 7001
BINARY_PORT = 7002
BINARY_HEADER = struct.Struct("<H4BIIII32sIIH")  # 64 bytes
TOKEN1, TOKEN2 = 0xDDFF, 0xEEFF
REFERENCE_VALUES = 6
FRAME_END = b"||"
_INDEX = re.compile(r"-?[0-9]{1,9}")
# one way only to split the digits (not [0-9]+\.?[0-9]*, which backtracks quadratically: 2.6 s on a 6 kB token)
_NUMBER = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]{1,3})?")
MAX_FRAME_BYTES = 1 << 20  # a frame of 1,000 channels is ~15 kB; more than this without '||' is not a frame


class BvhBroadcastError(DecodeError):
    """A text frame that is not ``<index> <name> v1 ... vC ||`` with the expected number of values."""


@dataclass
class BvhFrame:
    """One frame: ``index`` numbered by arrival, ``receive_time`` (Unix s), ``values`` (C channel values)."""

    index: int
    receive_time: float
    avatar: int
    name: str
    values: np.ndarray
    source_time: float = math.nan


@dataclass
class BvhStreamStats:
    """Counters of a broadcast stream (the same names as the OSC receivers', for the recorder's display)."""

    frames: int = 0
    dropped: int = 0
    junk: int = 0  # frames that did not parse (wrong count, not numbers), or overlong garbage
    other_body: int = 0  # frames of another avatar (only the first is recorded)
    reconnects: int = 0
    unknown_address: int = 0
    unknown_joint: int = 0
    bad_arguments: int = 0
    incomplete: int = 0
    last_error: str = ""
    last_receive: float = field(default=math.nan)


def parse_frame(text: str, channels: int | None = None) -> tuple[int, str, np.ndarray]:
    """(avatar index, avatar name, values) of one frame's text (without the ``||``).

    Raises :class:`BvhBroadcastError` naming the field: an index that is not an
    integer, a value that is not a finite number, or ``channels`` values
    expected and another count found.
    """
    tokens = text.split()
    if len(tokens) < 2:
        raise BvhBroadcastError(f"BVH broadcast frame: expected '<index> <name> values... ||', got {text[:40]!r}")
    if not _INDEX.fullmatch(tokens[0]):
        raise BvhBroadcastError(f"BVH broadcast frame: field 1 (avatar index) is {tokens[0][:20]!r}, not an integer")
    if channels is not None and len(tokens) - 2 != channels:
        raise BvhBroadcastError(f"BVH broadcast frame: {len(tokens) - 2} values, the reference BVH has {channels} "
                                "channels (is Displacement set as in the reference?)")
    for i, t in enumerate(tokens[2:]):
        if not _NUMBER.fullmatch(t):  # plain ASCII decimals only: no nan, inf, '1_0' or other scripts' digits
            raise BvhBroadcastError(f"BVH broadcast frame: value {i + 1} is {t[:20]!r}, not a finite number")
    values = np.array([float(t) for t in tokens[2:]], np.float64)
    if not np.isfinite(values).all():  # 1e999
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        raise BvhBroadcastError(f"BVH broadcast frame: value {bad + 1} is {tokens[2 + bad][:20]!r}, out of range")
    return int(tokens[0]), tokens[1], values


def encode_frame(avatar: int, name: str, values: np.ndarray) -> bytes:
    """One frame as Axis Neuron sends it (values with 6 decimals, ``||`` and a newline)."""
    if not name or any(c.isspace() for c in name):
        raise ValueError(f"avatar name {name!r} must be one word")
    body = " ".join(f"{v:.6f}" for v in np.asarray(values, np.float64).ravel())
    return f"{avatar} {name} {body} ||\n".encode("ascii")


class _Frames:
    """What both BVH receivers share: one avatar kept, frames numbered in order (or by arrival), counted."""

    def __init__(self, channels: int, frame_time: float, by_arrival: bool) -> None:
        if channels < 1 or not frame_time > 0:
            raise ValueError("channels must be >= 1 and the frame time positive")
        self.channels = channels
        self.frame_time = frame_time
        self.stats = BvhStreamStats()
        self._arrivals = ArrivalCounter(frame_time) if by_arrival else None
        self._avatar: int | None = None
        self._last_index: int | None = None

    def _deliver(self, avatar: int, name: str, values: np.ndarray, t: float, out: list[BvhFrame]) -> None:
        st = self.stats
        if self._avatar is None:
            self._avatar = avatar
        elif avatar != self._avatar:
            st.other_body += 1
            return
        if self._arrivals is not None:
            index, delays = self._arrivals.number(t)
            st.dropped -= delays
        else:
            index = 0 if self._last_index is None else self._last_index + 1
        if self._last_index is not None:
            st.dropped += index - self._last_index - 1
        self._last_index = index
        st.frames += 1
        st.last_receive = t
        out.append(BvhFrame(index, t, avatar, name, values))


class BvhFrameParser(_Frames):
    """Frames out of the byte stream, fed in arbitrary pieces (pure; counts errors, never raises).

    ``frame_time`` (s) numbers frames by arrival with ``by_arrival``; only the first avatar
    seen is recorded.  More than ``max_frame_bytes`` without a ``||`` is
    dropped as junk (never unbounded memory).
    """

    def __init__(self, channels: int, frame_time: float, max_frame_bytes: int = MAX_FRAME_BYTES,
                 by_arrival: bool = False) -> None:
        super().__init__(channels, frame_time, by_arrival)
        self.max_frame_bytes = max_frame_bytes
        self._buf = bytearray()
        self._skip = False  # inside an overlong piece of garbage: drop up to the next '||'

    def feed(self, data: bytes, receive_time: float) -> list[BvhFrame]:
        """The frames completed by ``data`` (received at ``receive_time``)."""
        out: list[BvhFrame] = []
        self._buf += data
        while True:
            end = self._buf.find(FRAME_END)
            if end < 0:
                if len(self._buf) > self.max_frame_bytes:
                    keep = self._buf[-1:] if self._buf[-1:] == b"|" else b""  # a '||' may be split across reads
                    self._buf = bytearray(keep)
                    if not self._skip:
                        self.stats.junk += 1
                        self._skip = True
                return out
            raw = bytes(self._buf[:end])
            del self._buf[:end + 2]
            if self._skip:
                self._skip = False
                continue
            self._one(raw, receive_time, out)

    def _one(self, raw: bytes, t: float, out: list[BvhFrame]) -> None:
        st = self.stats
        try:
            avatar, name, values = parse_frame(raw.decode("ascii"), self.channels)
        except (BvhBroadcastError, UnicodeDecodeError) as exc:
            st.junk += 1
            st.last_error = str(exc) if isinstance(exc, BvhBroadcastError) else "BVH broadcast frame: not ASCII"
            return
        self._deliver(avatar, name, values, t, out)


class BvhBroadcastReceiver(Port):
    """Connects to a BVH broadcast server (Axis Neuron, or the simulated studio) and reads its frames.

    :meth:`poll` waits at most ``timeout`` s; a lost or refused connection is
    retried every ``retry_s`` (counted in ``stats.reconnects``, the reason in
    ``stats.last_error``), so the recorder keeps what it has and says so.
    """

    def __init__(self, channels: int, host: str = "127.0.0.1", port: int = DEFAULT_PORT, frame_time: float = 1 / 60,
                 retry_s: float = 0.5) -> None:
        self.parser = BvhFrameParser(channels, frame_time)
        self.addr = (host, port)
        self.retry_s = retry_s
        self.sock: socket.socket | None = None
        self._next_try = 0.0

    @property
    def stats(self) -> BvhStreamStats:
        return self.parser.stats

    @property
    def connected(self) -> bool:
        """Whether a connection to the server is open now."""
        return self.sock is not None

    def _connect(self) -> None:
        now = time.monotonic()
        if now < self._next_try:
            return
        self._next_try = now + self.retry_s
        try:
            s = socket.create_connection(self.addr, timeout=0.2)
        except OSError as exc:
            self.stats.last_error = f"bvh://{self.addr[0]}:{self.addr[1]}: {exc.strerror or exc}"
            return
        s.setblocking(False)
        if self.stats.frames:  # _connect runs only without a connection: frames before it mean it was lost
            self.stats.reconnects += 1
        self.sock = s

    def poll(self, timeout: float = 0.05) -> list[BvhFrame]:
        """Frames received now (waits up to ``timeout`` seconds for data)."""
        if self.sock is None:
            self._connect()
            if self.sock is None:
                time.sleep(min(timeout, 0.05))
                return []
        out: list[BvhFrame] = []
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return out
        chunks, closed = read_stream(self.sock)
        for data, t in chunks:
            out += self.parser.feed(data, t)
        if closed:  # the server went away: keep what we have, try again later
            self.sock.close()
            self.sock = None
            self.stats.last_error = f"bvh://{self.addr[0]}:{self.addr[1]}: connection closed"
        return out

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
            self.sock = None


# -- the binary variant (UDP 7002) -------------------------------------------------------

def encode_binary_frame(avatar: int, name: str, values: np.ndarray, with_disp: bool = True,
                        reference: np.ndarray | None = None, version: tuple[int, int, int, int] = (2, 0, 0, 1)) -> bytes:
    """One binary frame: the 64-byte header, then the values (after the 6 reference ones, if given) as float32."""
    vals = np.asarray(values, "<f4").ravel()
    if reference is not None:
        vals = np.concatenate([np.asarray(reference, "<f4").ravel()[:REFERENCE_VALUES], vals])
    raw = name.encode("ascii")
    if len(raw) > 31:
        raise ValueError(f"avatar name {name!r} is longer than 31 bytes")
    header = BINARY_HEADER.pack(TOKEN1, *version, len(vals), int(with_disp), int(reference is not None), avatar,
                                raw, 0, 0, TOKEN2)
    return header + vals.tobytes()


def parse_binary_frame(data: bytes, channels: int | None = None) -> tuple[int, str, np.ndarray]:
    """(avatar index, avatar name, channel values) of one binary datagram; :class:`BvhBroadcastError` naming the field."""
    n = BINARY_HEADER.size
    if len(data) < n:
        raise BvhBroadcastError(f"BVH binary frame: {len(data)} bytes, shorter than its {n}-byte header")
    (t1, _b, _r, _mi, _ma, count, _disp, with_ref, avatar, raw_name, _x, _y, t2) = BINARY_HEADER.unpack_from(data)
    if t1 != TOKEN1:
        raise BvhBroadcastError(f"BVH binary frame: header token 0x{t1:04X}, expected 0xDDFF")
    if t2 != TOKEN2:
        raise BvhBroadcastError(f"BVH binary frame: header end token 0x{t2:04X}, expected 0xEEFF")
    if with_ref not in (0, 1):
        raise BvhBroadcastError(f"BVH binary frame: bWithReference is {with_ref}, expected 0 or 1")
    if len(data) - n != 4 * count:
        raise BvhBroadcastError(f"BVH binary frame: DataCount {count} needs {4 * count} bytes of values, "
                                f"got {len(data) - n}")
    ref = REFERENCE_VALUES if with_ref else 0
    if count < ref or (channels is not None and count - ref != channels):
        raise BvhBroadcastError(f"BVH binary frame: {count - ref} values, the reference BVH has {channels} channels "
                                "(is Displacement set as in the reference?)")
    with np.errstate(invalid="ignore"):  # a signalling NaN on the wire: refused just below, not a warning
        values = np.frombuffer(data, "<f4", count, n)[ref:].astype(np.float64)
    if not np.isfinite(values).all():
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        raise BvhBroadcastError(f"BVH binary frame: value {bad + 1} is not a finite number")
    name = raw_name.split(b"\0", 1)[0].decode("ascii", "replace")
    return avatar, name, values


class BvhBinaryReceiver(_Frames, Port):
    """Receives the binary BVH broadcast on a UDP port (``port=0`` picks one, see :attr:`port`)."""

    def __init__(self, channels: int, host: str = "127.0.0.1", port: int = BINARY_PORT, frame_time: float = 1 / 60,
                 rcvbuf: int = 4 << 20) -> None:
        super().__init__(channels, frame_time, by_arrival=True)  # UDP loses frames, and the header has no frame number
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        except OSError:
            pass
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]

    def feed(self, data: bytes, t: float, out: list[BvhFrame]) -> None:
        """One datagram received at ``t`` (pure; counted, never raised)."""
        st = self.stats
        try:
            avatar, name, values = parse_binary_frame(data, self.channels)
        except BvhBroadcastError as exc:
            st.junk += 1
            st.last_error = str(exc)
            return
        self._deliver(avatar, name, values, t, out)

    def poll(self, timeout: float = 0.05) -> list[BvhFrame]:
        """Frames received now (waits up to ``timeout`` seconds for the first)."""
        out: list[BvhFrame] = []
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return out
        for _ in range(10_000):
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                break
            except OSError:
                self.stats.junk += 1
                continue
            self.feed(data, time.time(), out)
        return out

    def close(self) -> None:
        self.sock.close()
