"""DMX over the network: Art-Net 4 ArtDmx (UDP 6454) and sACN / ANSI E1.31 (UDP 5568).

Core (pure): :func:`encode_artdmx` / :func:`decode_artdmx`, :func:`encode_e131` /
:func:`decode_e131`.  Transport: :class:`ArtNetSender` and :class:`SacnSender`,
UDP senders with a refresh thread that repeats the last frame (hold last look);
sACN sends Stream_Terminated only on a deliberate :meth:`SacnSender.close`.

Art-Net 4 (Artistic Licence, "ArtDmx"): ``"Art-Net\\0"``, OpCode 0x5000 little
endian, ProtVer 14 big endian, Sequence (0 = disabled), Physical, SubUni, Net,
Length big endian (even, 2–512), data.  Port-Address = Net(7):SubNet(4):Universe(4).

E1.31-2016 §4–§7: root layer (preamble 0x0010, "ASC-E1.17", vector 0x00000004,
CID), framing layer (vector 0x00000002, source name 64 bytes, priority 0–200,
sync address, sequence, options: bit 7 preview, bit 6 stream terminated,
universe 1–63999), DMP layer (vector 0x02, 0xA1, first address 0, increment 1,
count = 1 + slots, start code, slots).  Multicast group 239.255.hi.lo (§9.3.1).
"""

from __future__ import annotations

import socket
import struct
import threading
import uuid
from collections.abc import Sequence
from dataclasses import dataclass

from . import DecodeError, DriverError, Health, RefreshLoop

ARTNET_PORT = 6454
SACN_PORT = 5568
ARTNET_ID = b"Art-Net\x00"
OP_DMX = 0x5000
PROT_VER = 14
ACN_ID = b"ASC-E1.17\x00\x00\x00"
VECTOR_ROOT_E131_DATA = 0x00000004
VECTOR_E131_DATA_PACKET = 0x00000002
VECTOR_DMP_SET_PROPERTY = 0x02
OPT_PREVIEW = 0x80
OPT_TERMINATED = 0x40


class NetDmxError(DriverError):
    """A bad Art-Net/sACN packet or parameter."""


# -- Art-Net ---------------------------------------------------------------------


@dataclass(frozen=True)
class ArtDmx:
    """A decoded ArtDmx packet: 15-bit Port-Address, sequence, physical port, slots."""

    port_address: int
    sequence: int
    physical: int
    data: bytes


def encode_artdmx(port_address: int, data: Sequence[int] | bytes, sequence: int = 0, physical: int = 0) -> bytes:
    """An ArtDmx packet for ``port_address`` (0–32767); odd lengths are padded to even, minimum 2."""
    slots = bytes(data)
    if not 0 <= port_address <= 0x7FFF:
        raise NetDmxError(f"Art-Net Port-Address {port_address} is outside 0–32767")
    if len(slots) > 512:
        raise NetDmxError(f"{len(slots)} DMX slots; a universe has at most 512")
    if len(slots) < 2:
        slots = slots + bytes(2 - len(slots))
    if len(slots) % 2:
        slots += b"\x00"  # ArtDmx Length must be even
    if not 0 <= sequence <= 255 or not 0 <= physical <= 255:
        raise NetDmxError("Art-Net sequence and physical are bytes")
    return (
        ARTNET_ID
        + struct.pack("<H", OP_DMX)
        + struct.pack(">H", PROT_VER)
        + bytes((sequence, physical, port_address & 0xFF, port_address >> 8))
        + struct.pack(">H", len(slots))
        + slots
    )


def decode_artdmx(packet: bytes) -> ArtDmx:
    """Decode an ArtDmx packet; :class:`~drivers.DecodeError` for anything else."""
    if len(packet) < 18 or packet[:8] != ARTNET_ID:
        raise DecodeError("art-net: not an Art-Net packet (no 'Art-Net\\0' header)")
    (op,) = struct.unpack_from("<H", packet, 8)
    if op != OP_DMX:
        raise DecodeError(f"art-net: OpCode 0x{op:04X} is not ArtDmx (0x5000)")
    (ver,) = struct.unpack_from(">H", packet, 10)
    if ver < PROT_VER:
        raise DecodeError(f"art-net: protocol version {ver} is older than 14")
    (n,) = struct.unpack_from(">H", packet, 16)
    if not 2 <= n <= 512 or len(packet) < 18 + n:
        raise DecodeError(f"art-net: length {n} is outside 2–512 or longer than the packet")
    return ArtDmx(packet[14] | (packet[15] << 8), packet[12], packet[13], bytes(packet[18 : 18 + n]))


def port_address(net: int, subnet: int, universe: int) -> int:
    """Art-Net Port-Address from Net (0–127), SubNet (0–15) and Universe (0–15)."""
    if not (0 <= net <= 127 and 0 <= subnet <= 15 and 0 <= universe <= 15):
        raise NetDmxError(f"Art-Net {net}:{subnet}:{universe} is outside 0–127:0–15:0–15")
    return (net << 8) | (subnet << 4) | universe


# -- sACN ------------------------------------------------------------------------


@dataclass(frozen=True)
class E131:
    """A decoded E1.31 data packet."""

    cid: bytes
    source_name: str
    priority: int
    sync_address: int
    sequence: int
    options: int
    universe: int
    start_code: int
    data: bytes

    @property
    def terminated(self) -> bool:
        return bool(self.options & OPT_TERMINATED)


def encode_e131(
    universe: int,
    data: Sequence[int] | bytes,
    *,
    cid: bytes,
    source_name: str = "rehearse",
    priority: int = 100,
    sequence: int = 0,
    options: int = 0,
    start_code: int = 0,
    sync_address: int = 0,
) -> bytes:
    """An E1.31 data packet (638 bytes for 512 slots)."""
    slots = bytes(data)
    if not 1 <= universe <= 63999:
        raise NetDmxError(f"sACN universe {universe} is outside 1–63999")
    if len(slots) > 512:
        raise NetDmxError(f"{len(slots)} DMX slots; a universe has at most 512")
    if len(cid) != 16:
        raise NetDmxError("sACN CID must be 16 bytes")
    if not 0 <= priority <= 200:
        raise NetDmxError(f"sACN priority {priority} is outside 0–200")
    name = source_name.encode("utf-8")[:63].ljust(64, b"\x00")  # null-terminated, 64 bytes
    count = 1 + len(slots)
    total = 126 + len(slots)
    root = struct.pack(">HH12sHI", 0x0010, 0x0000, ACN_ID, 0x7000 | (total - 16), VECTOR_ROOT_E131_DATA) + cid
    framing = (
        struct.pack(">HI", 0x7000 | (total - 38), VECTOR_E131_DATA_PACKET)
        + name
        + struct.pack(">BHBBH", priority, sync_address, sequence & 0xFF, options, universe)
    )
    dmp = struct.pack(">HBBHHH", 0x7000 | (total - 115), VECTOR_DMP_SET_PROPERTY, 0xA1, 0, 1, count)
    return root + framing + dmp + bytes((start_code,)) + slots


def decode_e131(packet: bytes) -> E131:
    """Decode an E1.31 data packet; :class:`~drivers.DecodeError` for anything else."""
    if len(packet) < 126:
        raise DecodeError(f"sacn: {len(packet)} bytes is shorter than a data packet header (126)")
    pre, post, acn, rfl, rvec = struct.unpack_from(">HH12sHI", packet, 0)
    if pre != 0x0010 or acn != ACN_ID:
        raise DecodeError("sacn: not an ACN packet (preamble / 'ASC-E1.17')")
    if rvec != VECTOR_ROOT_E131_DATA:
        raise DecodeError(f"sacn: root vector 0x{rvec:08X} is not E1.31 data")
    if (rfl & 0x0FFF) != len(packet) - 16:
        raise DecodeError("sacn: root layer length does not match the packet")
    ffl, fvec = struct.unpack_from(">HI", packet, 38)
    if fvec != VECTOR_E131_DATA_PACKET or (ffl & 0x0FFF) != len(packet) - 38:
        raise DecodeError("sacn: bad framing layer (vector or length)")
    name = packet[44:108].split(b"\x00", 1)[0].decode("utf-8", "replace")
    prio, sync, seq, opts, uni = struct.unpack_from(">BHBBH", packet, 108)
    dfl, dvec, atype, first, inc, count = struct.unpack_from(">HBBHHH", packet, 115)
    if dvec != VECTOR_DMP_SET_PROPERTY or atype != 0xA1 or first != 0 or inc != 1:
        raise DecodeError("sacn: bad DMP layer (vector, address type, first address or increment)")
    if (dfl & 0x0FFF) != len(packet) - 115 or not 1 <= count <= 513 or len(packet) != 125 + count:
        raise DecodeError("sacn: DMP property count does not match the packet")
    return E131(bytes(packet[22:38]), name, prio, sync, seq, opts, uni, packet[125], bytes(packet[126:]))


def sacn_multicast_group(universe: int) -> str:
    """239.255.hi.lo for a universe (E1.31 §9.3.1)."""
    if not 1 <= universe <= 63999:
        raise NetDmxError(f"sACN universe {universe} is outside 1–63999")
    return f"239.255.{universe >> 8}.{universe & 0xFF}"


# -- transports ------------------------------------------------------------------


class _UdpDmxSender:
    """Shared: a universe buffer, a UDP socket and a refresh thread repeating the last look."""

    def __init__(self, host: str, port: int, rate_hz: float, channels: int, name: str, bind: str | None) -> None:
        if not 1 <= channels <= 512:
            raise NetDmxError(f"{name}: {channels} channels is outside 1–512")
        self.host, self.port = host, port
        self.health = Health(name)
        self._values = bytearray(channels)
        self._lock = threading.Lock()
        self._bind = bind
        self._sock: socket.socket | None = None
        self._loop = RefreshLoop(rate_hz, self._tick, name=f"{name}-refresh", realtime_priority=10)
        self.frames_sent = 0

    def set_channels(self, values, first: int = 1) -> None:
        """Set channels ``first``.. (1-based) to ``values`` (0–255)."""
        data = bytes(values)
        with self._lock:
            if first < 1 or first - 1 + len(data) > len(self._values):
                raise NetDmxError(f"{self.health.name}: channels {first}..{first + len(data) - 1} are out of range")
            self._values[first - 1 : first - 1 + len(data)] = data
        self._loop.poke()

    def channels(self) -> bytes:
        with self._lock:
            return bytes(self._values)

    def _open(self) -> None:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if self._bind:
            s.bind((self._bind, 0))  # port 0: never take 5568/6454 from a local receiver
        self._sock = s

    def start(self):
        self._open()
        self.health.set("ok", f"{self.host}:{self.port}")
        self._loop.start()
        return self

    def _packet(self) -> bytes:
        raise NotImplementedError

    def _send(self, pkt: bytes) -> None:
        try:
            self._sock.sendto(pkt, (self.host, self.port))  # type: ignore[union-attr]
        except OSError as exc:  # network down: keep trying, report it
            self.health.errors += 1
            self.health.set("down", f"{exc.__class__.__name__}: {exc}")
            return
        self.frames_sent += 1
        self.health.sent += 1
        if self.health.state != "ok":
            self.health.reconnects += 1
            self.health.set("ok", f"{self.host}:{self.port}")

    def _tick(self) -> None:
        self._send(self._packet())

    def close(self) -> None:
        """Stop refreshing after sending the current look once more (it may have changed since the last tick)."""
        self._loop.stop()
        if self._sock is not None:
            self._tick()
            self._sock.close()
            self._sock = None
        self.health.set("off", "closed")

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


class ArtNetSender(_UdpDmxSender):
    """ArtDmx to one node (unicast); universe is the 15-bit Port-Address."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        universe: int = 0,
        *,
        port: int = ARTNET_PORT,
        rate_hz: float = 40.0,
        channels: int = 512,
        name: str = "artnet",
        bind: str | None = None,
    ) -> None:
        if not 0 <= universe <= 0x7FFF:
            raise NetDmxError(f"{name}: Art-Net universe {universe} is outside 0–32767")
        super().__init__(host, port, rate_hz, channels, name, bind)
        self.universe = universe
        self._seq = 0

    def _packet(self) -> bytes:
        self._seq = self._seq % 255 + 1  # 1..255; 0 would switch re-ordering off
        return encode_artdmx(self.universe, self.channels(), sequence=self._seq)


class SacnSender(_UdpDmxSender):
    """E1.31 to a unicast host (or the universe's multicast group when ``host`` is None)."""

    def __init__(
        self,
        host: str | None = None,
        universe: int = 1,
        *,
        port: int = SACN_PORT,
        rate_hz: float = 40.0,
        channels: int = 512,
        priority: int = 100,
        source_name: str = "rehearse",
        cid: bytes | None = None,
        name: str = "sacn",
        bind: str | None = None,
    ) -> None:
        super().__init__(host or sacn_multicast_group(universe), port, rate_hz, channels, name, bind)
        self.universe, self.priority, self.source_name = universe, priority, source_name
        self.cid = cid or uuid.uuid4().bytes
        self._seq = 0

    def _packet(self, options: int = 0) -> bytes:
        self._seq = (self._seq + 1) & 0xFF
        return encode_e131(
            self.universe,
            self.channels(),
            cid=self.cid,
            source_name=self.source_name,
            priority=self.priority,
            sequence=self._seq,
            options=options,
        )

    def close(self) -> None:
        """Deliberate stop: three Stream_Terminated packets (E1.31 §6.2.6), then close."""
        self._loop.stop()
        if self._sock is not None:
            self._tick()
            for _ in range(3):
                self._send(self._packet(OPT_TERMINATED))
            self._sock.close()
            self._sock = None
        self.health.set("off", "closed")
