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

sACN identity and discovery.  E1.31 §5.6 asks a component to keep its CID
(a UUID) for life, so consoles and receivers (olad, the python ``sacn``
library) recognise the same source across restarts: :func:`installation_cid`
keeps one per installation in ``$REHEARSE_SACN_CONFIG``, else
``$XDG_CONFIG_HOME/rehearse/sacn.toml``, else ``~/.config/rehearse/sacn.toml``
(``[sacn] cid = "UUID"``), the search order of the record configuration.
Universe discovery (E1.31 §4.3 / §8, table 4-3): root vector
VECTOR_ROOT_E131_EXTENDED 0x00000008 at 18, CID at 22; framing layer vector
VECTOR_E131_EXTENDED_DISCOVERY 0x00000002 at 40, source name at 44 (64
bytes), reserved 108–111; discovery layer flags/length at 112, vector
VECTOR_UNIVERSE_DISCOVERY_UNIVERSE_LIST 0x00000001 at 114, page at 118, last
page at 119, then up to 512 sorted universes (big endian) from 120.  Sent to
universe 64214's group 239.255.250.214, port 5568, every
E131_UNIVERSE_DISCOVERY_INTERVAL (10 s), listing every universe this process
sends under its CID (:class:`SacnSender` registers with one shared announcer).

Art-Net 4 node behaviour.  A node sends from and listens on UDP 6454: every
:class:`ArtNetSender` of a process shares one :class:`ArtNetNode` socket bound
to 6454, which answers ArtPoll (OpCode 0x2000) with one ArtPollReply (OpCode
0x2100, 239 bytes) per universe sent, unicast to the poller's port 6454.  The
port may already belong to a local receiver (olad's Art-Net plugin): the
socket sets neither SO_REUSEADDR nor SO_REUSEPORT, since on Linux sharing a
UDP port hands each unicast datagram to only one of the sharers (measured:
with either option on both sockets, the one bound last got 20 of 20 unicast
datagrams), so a shared 6454 would take ArtDmx away from olad.  Instead the node falls back to an
ephemeral port and says so in the health line (it then cannot be polled).
ArtPollReply (Art-Net 4, "ArtPollReply" table): ID 0, OpCode 8 (LE), IP 10,
Port 14 (LE 0x1936), VersInfo 16 (BE), NetSwitch 18, SubSwitch 19, Oem 20
(BE), Ubea 22, Status1 23, EstaMan 24 (LE), ShortName 26 (18), LongName 44
(64), NodeReport 108 (64), NumPorts 172 (BE), PortTypes 174, GoodInput 178,
GoodOutputA 182, SwIn 186, SwOut 190, AcnPriority 194, SwMacro 195, SwRemote
196, spare 197–199, Style 200, MAC 201, BindIp 207, BindIndex 211, Status2
212, GoodOutputB 213, Status3 217, DefaultRespUID 218, User 224, RefreshRate
226, filler 228–238.  rehearse is a controller sending DMX into the network:
Style StController (0x01), each port PortTypes 0x40 (input to Art-Net, DMX512)
with SwIn the low nibble of its Port-Address.  A sender to ``subscribers``
polls a broadcast address every 2.5 s and unicasts to the nodes whose
ArtPollReply lists an output port (PortTypes bit 7) at its Port-Address.
"""

from __future__ import annotations

import errno
import os
import socket
import struct
import threading
import time
import tomllib
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from . import DecodeError, DriverError, Health, Port, RefreshLoop, user_config_file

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
VECTOR_ROOT_E131_EXTENDED = 0x00000008
VECTOR_E131_EXTENDED_DISCOVERY = 0x00000002
VECTOR_UNIVERSE_DISCOVERY_UNIVERSE_LIST = 0x00000001
SACN_DISCOVERY_UNIVERSE = 64214
SACN_DISCOVERY_GROUP = "239.255.250.214"
SACN_DISCOVERY_INTERVAL_S = 10.0  # E131_UNIVERSE_DISCOVERY_INTERVAL
OP_POLL = 0x2000
OP_POLL_REPLY = 0x2100
ARTPOLLREPLY_SIZE = 239
STYLE_CONTROLLER = 0x01  # StController: a console / show controller
PORT_INPUT_DMX = 0x40  # PortTypes: bit 6 "can input onto the Art-Net network", protocol bits 0 = DMX512
OEM_UNKNOWN = 0x00FF  # Art-Net's OemUnknown: no OEM code registered for rehearse
ESTA_NONE = 0x0000  # no ESTA manufacturer code registered for rehearse
ARTPOLL_INTERVAL_S = 2.5  # Art-Net 4: a controller polls every 2.5-3 s
SUBSCRIBER_TIMEOUT_S = 3 * ARTPOLL_INTERVAL_S + 1.0  # a node that missed three polls is gone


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


@dataclass(frozen=True)
class ArtPoll:
    """A decoded ArtPoll: Flags (TalkToMe), DiagPriority and, in targeted mode (Flags bit 5), the
    Port-Address range asked about."""

    flags: int
    diag_priority: int
    target: tuple[int, int] | None  # (bottom, top) Port-Address, both inclusive

    def wants(self, port_address: int) -> bool:
        """Whether a port with this Port-Address should be described in the reply."""
        return self.target is None or self.target[0] <= port_address <= self.target[1]


def encode_artpoll(flags: int = 0, diag_priority: int = 0, target: tuple[int, int] | None = None) -> bytes:
    """An ArtPoll (14 bytes; 18 with a targeted Port-Address range ``(bottom, top)``, which sets Flags bit 5)."""
    pkt = ARTNET_ID + struct.pack("<H", OP_POLL) + struct.pack(">H", PROT_VER)
    if target is None:
        return pkt + bytes((flags & 0xFF, diag_priority & 0xFF))
    bottom, top = target
    return pkt + bytes(((flags | 0x20) & 0xFF, diag_priority & 0xFF)) + struct.pack(">HH", top, bottom)


def decode_artpoll(packet: bytes) -> ArtPoll:
    """Decode an ArtPoll (Art-Net 4: ID, OpCode 0x2000 LE, ProtVer, Flags, DiagPriority, then optionally
    TargetPortAddressTop and Bottom, big endian); :class:`~drivers.DecodeError` for anything else."""
    if len(packet) < 14 or packet[:8] != ARTNET_ID:
        raise DecodeError("art-net: not an Art-Net packet (no 'Art-Net\\0' header)")
    (op,) = struct.unpack_from("<H", packet, 8)
    if op != OP_POLL:
        raise DecodeError(f"art-net: OpCode 0x{op:04X} is not ArtPoll (0x2000)")
    flags, prio = packet[12], packet[13]
    target = None
    if flags & 0x20 and len(packet) >= 18:
        top, bottom = struct.unpack_from(">HH", packet, 14)
        target = (bottom, top)
    return ArtPoll(flags, prio, target)


def encode_artpollreply(
    ip: str,
    port_address: int,
    *,
    bind_index: int = 1,
    short_name: str = "rehearse",
    long_name: str = "rehearse show control",
    node_report: str = "",
    active: bool = False,
    version: int = 1,
    bind_ip: str | None = None,
) -> bytes:
    """An ArtPollReply (239 bytes) describing one DMX input-to-Art-Net port at ``port_address`` (15 bit).

    ``active``: the port is sending (GoodInput bit 7, "data received" on the port's DMX side).
    ``bind_index`` numbers the replies of one node when it has more ports than one reply describes."""
    if not 0 <= port_address <= 0x7FFF:
        raise NetDmxError(f"Art-Net Port-Address {port_address} is outside 0–32767")
    if not 1 <= bind_index <= 255:
        raise NetDmxError(f"ArtPollReply BindIndex {bind_index} is outside 1–255")
    pkt = bytearray(ARTPOLLREPLY_SIZE)
    pkt[0:8] = ARTNET_ID
    struct.pack_into("<H", pkt, 8, OP_POLL_REPLY)
    pkt[10:14] = socket.inet_aton(ip)
    struct.pack_into("<H", pkt, 14, ARTNET_PORT)  # "always 0x1936", low byte first
    struct.pack_into(">H", pkt, 16, version)
    pkt[18] = (port_address >> 8) & 0x7F  # NetSwitch: Port-Address bits 14-8
    pkt[19] = (port_address >> 4) & 0x0F  # SubSwitch: bits 7-4
    struct.pack_into(">H", pkt, 20, OEM_UNKNOWN)
    pkt[22] = 0  # no UBEA
    pkt[23] = 0xD0  # Status1: indicators normal (11), Port-Addresses set locally (01: our configuration)
    struct.pack_into("<H", pkt, 24, ESTA_NONE)
    pkt[26:44] = short_name.encode("ascii", "replace")[:17].ljust(18, b"\x00")
    pkt[44:108] = long_name.encode("ascii", "replace")[:63].ljust(64, b"\x00")
    pkt[108:172] = node_report.encode("ascii", "replace")[:63].ljust(64, b"\x00")
    struct.pack_into(">H", pkt, 172, 1)  # NumPorts: this reply describes one port
    pkt[174] = PORT_INPUT_DMX
    pkt[178] = 0x80 if active else 0x00  # GoodInput bit 7: data received
    pkt[186] = port_address & 0x0F  # SwIn: bits 3-0
    pkt[200] = STYLE_CONTROLLER
    pkt[207:211] = socket.inet_aton(bind_ip or ip)
    pkt[211] = bind_index
    pkt[212] = 0x08  # Status2 bit 3: 15-bit Port-Addresses (Art-Net 3/4)
    return bytes(pkt)


def artpollreply_outputs(packet: bytes) -> tuple[str, list[int]]:
    """A node's ArtPollReply as (its IP address, the Port-Addresses of its output ports: the universes it
    takes DMX from Art-Net for).  :class:`~drivers.DecodeError` for anything that is not an ArtPollReply."""
    if len(packet) < 207 or packet[:8] != ARTNET_ID or struct.unpack_from("<H", packet, 8)[0] != OP_POLL_REPLY:
        raise DecodeError("art-net: not an ArtPollReply")
    ip = socket.inet_ntoa(packet[10:14])
    base = ((packet[18] & 0x7F) << 8) | ((packet[19] & 0x0F) << 4)
    n = min(4, packet[173])
    outs = [base | (packet[190 + i] & 0x0F) for i in range(n) if packet[174 + i] & 0x80]  # PortTypes bit 7: output
    return ip, outs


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


def encode_e131_discovery(universes: Sequence[int], *, cid: bytes, source_name: str = "rehearse",
                          page: int = 0, last_page: int = 0) -> bytes:  # fmt: skip
    """One E1.31 Universe Discovery packet (120 + 2 bytes per universe; at most 512 universes, sorted)."""
    unis = sorted(universes)
    if len(unis) > 512 or not all(1 <= u <= 63999 for u in unis):
        raise NetDmxError("sACN discovery lists at most 512 universes, each 1–63999")
    if len(cid) != 16:
        raise NetDmxError("sACN CID must be 16 bytes")
    if not 0 <= page <= last_page <= 255:
        raise NetDmxError(f"sACN discovery page {page} of {last_page} is not 0 <= page <= last page <= 255")
    total = 120 + 2 * len(unis)
    name = source_name.encode("utf-8")[:63].ljust(64, b"\x00")
    root = struct.pack(">HH12sHI", 0x0010, 0x0000, ACN_ID, 0x7000 | (total - 16), VECTOR_ROOT_E131_EXTENDED) + cid
    framing = struct.pack(">HI", 0x7000 | (total - 38), VECTOR_E131_EXTENDED_DISCOVERY) + name + bytes(4)
    disc = struct.pack(">HIBB", 0x7000 | (total - 112), VECTOR_UNIVERSE_DISCOVERY_UNIVERSE_LIST, page, last_page)
    return root + framing + disc + b"".join(struct.pack(">H", u) for u in unis)


def e131_discovery_pages(universes: Sequence[int], *, cid: bytes, source_name: str = "rehearse") -> list[bytes]:
    """The whole discovery list as pages of up to 512 universes (an empty list is one empty page)."""
    unis = sorted(set(universes))
    chunks = [unis[i : i + 512] for i in range(0, len(unis), 512)] or [[]]
    return [encode_e131_discovery(c, cid=cid, source_name=source_name, page=i, last_page=len(chunks) - 1)
            for i, c in enumerate(chunks)]  # fmt: skip


def sacn_config_path(path: str | Path | None = None) -> Path:
    """Where this installation's sACN identity is kept: ``path``, else ``$REHEARSE_SACN_CONFIG``, else
    ``$XDG_CONFIG_HOME/rehearse/sacn.toml``, else ``~/.config/rehearse/sacn.toml``."""
    return user_config_file("sacn.toml", "REHEARSE_SACN_CONFIG", path)


def installation_cid(path: str | Path | None = None) -> tuple[bytes, str]:
    """This installation's sACN CID (16 bytes) and a note ("" when it was read or stored as it should be).

    The first call creates the file with a new UUID (atomically: two programs starting together agree on
    one).  A file that cannot be written (a read-only home) gives a CID for this run only, and the note says
    so; a file that exists but holds no valid CID is a :class:`NetDmxError` naming it (never overwritten:
    replacing a CID makes every console see a new source)."""
    p = sacn_config_path(path)
    if p.is_file():
        return _read_cid(p), ""
    cid = uuid.uuid4()
    text = ("# rehearse's sACN identity (E1.31 CID, section 5.6): keep it, consoles know this installation by it\n"
            f'[sacn]\ncid = "{cid}"\n')  # fmt: skip
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
        tmp.write_text(text, encoding="utf-8")
        try:
            os.link(tmp, p)  # create-if-absent: another program's CID, written first, wins
        except FileExistsError:
            return _read_cid(p), ""
        finally:
            tmp.unlink(missing_ok=True)
    except OSError as exc:
        return cid.bytes, f"CID not kept ({p}: {exc.strerror or exc}): a new one every run"
    return cid.bytes, ""


def _read_cid(p: Path) -> bytes:
    try:
        value = tomllib.loads(p.read_text(encoding="utf-8")).get("sacn", {}).get("cid")
        return uuid.UUID(str(value)).bytes
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, ValueError, AttributeError) as exc:
        raise NetDmxError(f"{p}: no valid [sacn] cid = \"UUID\" ({exc}); fix or delete the file") from None


# -- transports ------------------------------------------------------------------


@dataclass
class NotedHealth(Health):
    """A :class:`~drivers.Health` whose line also carries a standing note (a fallback the operator should
    know about, e.g. "from port 40123: 6454 is taken"), said once in the line rather than logged per packet."""

    note: str = ""

    def line(self) -> str:
        base = super().line()
        return f"{base} [{self.note}]" if self.note and self.state != "off" else base


def _check_ipv4(addr: str, what: str) -> str:
    try:
        socket.inet_aton(addr)
    except OSError:
        raise NetDmxError(f"{what} {addr!r} is not an IPv4 address") from None
    return addr


class _UdpDmxSender(Port):
    """Shared: a universe buffer, a UDP socket and a refresh thread repeating the last look."""

    health: NotedHealth  # a Port's health, with the standing note a fallback port or a new CID leaves

    def __init__(self, host: str, port: int, rate_hz: float, channels: int, name: str, bind: str | None) -> None:
        if not 1 <= channels <= 512:
            raise NetDmxError(f"{name}: {channels} channels is outside 1–512")
        self.host, self.port = host, port
        self.health = NotedHealth(name)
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
            s.bind((self._bind, 0))  # port 0: never take 5568 from a local receiver
        self._sock = s

    def _release(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def start(self):
        self._open()
        self.health.set("ok", f"{self.host}:{self.port}")
        self._loop.start()
        return self

    def _packet(self) -> bytes:
        raise NotImplementedError

    def _send(self, pkt: bytes) -> None:
        sock = self._sock
        assert sock is not None  # _open() made it before the refresh loop started
        try:
            sock.sendto(pkt, (self.host, self.port))
        except OSError as exc:  # network down: keep trying, report it
            self.health.errors += 1
            self.health.set("down", f"{exc.__class__.__name__}: {exc}")
            return
        self._sent(f"{self.host}:{self.port}", only_on_change=True)

    def _sent(self, where: str, only_on_change: bool = False) -> None:
        """Count a frame that went out and mark the output ok (a reconnect when it was down)."""
        self.frames_sent += 1
        self.health.sent += 1
        if self.health.state != "ok":
            self.health.reconnects += 1
        elif only_on_change:
            return
        self.health.set("ok", where)

    def _tick(self) -> None:
        self._send(self._packet())

    def close(self) -> None:
        """Stop refreshing after sending the current look once more (it may have changed since the last tick)."""
        self._loop.stop()
        if self._sock is not None:
            self._tick()
            self._release()
        self.health.set("off", "closed")


# -- Art-Net node ------------------------------------------------------------------


def _local_ip_towards(peer: str) -> str:
    """The address of the interface this host would use to reach ``peer`` (no packet is sent)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect((peer, ARTNET_PORT))
            return s.getsockname()[0]
        except OSError:
            return "0.0.0.0"


SUBSCRIBERS = "subscribers"  # ArtNetSender host: unicast to the nodes subscribed to the universe


class ArtNetNode:
    """The Art-Net node of this process on one local address: one UDP socket on port 6454 that every
    :class:`ArtNetSender` bound there sends from, and a thread answering ArtPoll for all of them.

    Get one with :meth:`acquire` (shared per ``(bind, port)``), give it back with :meth:`release`.
    ``port`` is 6454 except in tests; when it is taken (a local receiver such as olad) the socket falls
    back to an ephemeral port and :attr:`note` says so.
    """

    _nodes: dict[tuple[str, int], ArtNetNode] = {}
    _nodes_lock = threading.Lock()

    def __init__(self, bind: str = "", port: int = ARTNET_PORT) -> None:
        self.bind, self.port = bind, port
        self.note = ""
        self.polls_answered = 0
        self.replies_sent = 0
        self.polls_sent = 0
        self._senders: list[ArtNetSender] = []
        self._subscribed: dict[int, dict[str, float]] = {}  # Port-Address -> node IP -> last reply (monotonic)
        self._poll_to: dict[str, int] = {}  # broadcast address -> senders polling it
        self._poller: threading.Thread | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)  # ArtDmx to a broadcast address is allowed
        try:
            s.bind((bind, port))
        except OSError as exc:
            if exc.errno not in (errno.EADDRINUSE, errno.EACCES):
                s.close()
                raise NetDmxError(f"art-net: cannot bind {bind or '*'}:{port}: {exc.strerror}") from None
            s.bind((bind, 0))
            self.note = (f"from port {s.getsockname()[1]}: {port} is taken by a local receiver (olad?), "
                         "so ArtPoll cannot reach rehearse")  # fmt: skip
        self.local_port = s.getsockname()[1]
        s.settimeout(0.2)  # how often the reader looks at the stop flag
        self.sock = s
        self._thread = threading.Thread(target=self._run, name=f"artnet-node {bind or '*'}:{self.local_port}",
                                        daemon=True)  # fmt: skip
        self._thread.start()

    @classmethod
    def acquire(cls, sender: ArtNetSender, bind: str = "", port: int = ARTNET_PORT) -> ArtNetNode:
        """The shared node for ``(bind, port)``, opened on first use; ``sender`` is described in its replies."""
        with cls._nodes_lock:
            node = cls._nodes.get((bind, port))
            if node is None:
                node = cls._nodes[(bind, port)] = cls(bind, port)
            with node._lock:
                node._senders.append(sender)
            return node

    def release(self, sender: ArtNetSender) -> None:
        """``sender`` is done; the last one out closes the socket."""
        with type(self)._nodes_lock:
            with self._lock:
                if sender in self._senders:
                    self._senders.remove(sender)
                last = not self._senders
            if last:
                type(self)._nodes.pop((self.bind, self.port), None)
        if last:
            self._stop.set()
            for t in (self._thread, self._poller):
                if t is not None and t.is_alive() and threading.current_thread() is not t:
                    t.join(2.0)
            self.sock.close()

    def poll_for_subscribers(self, broadcast: str) -> None:
        """Send ArtPoll to ``broadcast`` every 2.5 s (until :meth:`stop_polling`) to learn which nodes
        output which universes; :meth:`subscribers` then lists them."""
        with self._lock:
            self._poll_to[broadcast] = self._poll_to.get(broadcast, 0) + 1
            poller = None
            if self._poller is None:  # the first sender to poll starts the one polling thread
                poller = self._poller = threading.Thread(target=self._poll_loop, name="artnet-poll", daemon=True)
        if poller is not None:
            poller.start()

    def stop_polling(self, broadcast: str) -> None:
        """One sender less polling ``broadcast``."""
        with self._lock:
            left = self._poll_to.get(broadcast, 0) - 1
            if left > 0:
                self._poll_to[broadcast] = left
            else:
                self._poll_to.pop(broadcast, None)

    def subscribers(self, port_address: int) -> list[str]:
        """The nodes (IPv4, sorted) whose ArtPollReply listed an output port at ``port_address`` within the
        last three polls."""
        now = time.monotonic()
        with self._lock:
            seen = self._subscribed.get(port_address, {})
            return sorted(ip for ip, t in seen.items() if now - t <= SUBSCRIBER_TIMEOUT_S)

    def _note_reply(self, pkt: bytes, src_ip: str) -> None:
        try:
            ip, outs = artpollreply_outputs(pkt)
        except DecodeError:
            return
        ip = src_ip if ip == "0.0.0.0" else ip
        now = time.monotonic()
        with self._lock:
            for pa in outs:
                self._subscribed.setdefault(pa, {})[ip] = now

    def _poll_loop(self) -> None:
        poll = encode_artpoll(flags=0x02)  # TalkToMe bit 1: nodes also reply when their ports change
        while not self._stop.is_set():
            with self._lock:
                targets = list(self._poll_to)
            for addr in targets:
                try:
                    self.sock.sendto(poll, (addr, ARTNET_PORT))
                    self.polls_sent += 1
                except OSError:
                    pass  # no route to that broadcast address yet; the senders' health says no node answered
            self._stop.wait(ARTPOLL_INTERVAL_S)

    def replies(self, poll: ArtPoll, poller_ip: str) -> list[bytes]:
        """The ArtPollReply packets answering ``poll``: one per sending universe (BindIndex 1, 2, ...)."""
        ip = self.bind or _local_ip_towards(poller_ip)
        with self._lock:
            senders = list(self._senders)
        out: list[bytes] = []
        for i, snd in enumerate(senders):
            if not poll.wants(snd.universe):
                continue
            report = f"#0001 [{self.replies_sent + len(out) + 1:04d}] {snd.health.name}: {snd.frames_sent} frames"
            out.append(encode_artpollreply(ip, snd.universe, bind_index=i + 1, node_report=report,
                                           long_name=f"rehearse show control: {snd.health.name}",
                                           active=snd.frames_sent > 0))  # fmt: skip
        return out

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                pkt, (src_ip, _src_port) = self.sock.recvfrom(2048)
            except TimeoutError:
                continue
            except OSError:
                return  # closed
            if pkt[8:10] == struct.pack("<H", OP_POLL_REPLY):
                self._note_reply(pkt, src_ip)
                continue
            if pkt[8:10] != struct.pack("<H", OP_POLL):
                continue  # ArtDmx from other controllers, and everything else
            try:
                poll = decode_artpoll(pkt)
            except DecodeError:
                continue
            self.polls_answered += 1
            for reply in self.replies(poll, src_ip):
                try:
                    # Art-Net 4: the reply is unicast to the controller, on the Art-Net port
                    self.sock.sendto(reply, (src_ip, ARTNET_PORT))
                    self.replies_sent += 1
                except OSError:
                    pass  # the poller went away; it will poll again


class ArtNetSender(_UdpDmxSender):
    """ArtDmx to one node (unicast, or a broadcast address); universe is the 15-bit Port-Address.

    Sent from this process's :class:`ArtNetNode` on ``bind`` (every local address when None), port
    ``local_port`` (6454, the Art-Net port), which also answers ArtPoll for this universe.

    ``host`` :data:`SUBSCRIBERS` sends, as Art-Net 4 asks of a controller, unicast to every node
    that has subscribed to the universe: the node polls ``poll`` (a broadcast address, e.g.
    10.255.255.255) every 2.5 s, and each node whose ArtPollReply lists an output port at this
    Port-Address gets the frames until it misses three polls.  With no such node the health is DOWN
    and says so."""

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
        local_port: int = ARTNET_PORT,
        poll: str = "255.255.255.255",
    ) -> None:
        if not 0 <= universe <= 0x7FFF:
            raise NetDmxError(f"{name}: Art-Net universe {universe} is outside 0–32767")
        if bind:
            _check_ipv4(bind, f"{name}: interface")
        _check_ipv4(poll, f"{name}: poll address")
        super().__init__(host, port, rate_hz, channels, name, bind)
        self.universe = universe
        self.local_port = local_port
        self.poll = poll
        self.node: ArtNetNode | None = None
        self._seq = 0

    @property
    def to_subscribers(self) -> bool:
        """Whether frames go to the nodes subscribed to the universe rather than to ``host``."""
        return self.host == SUBSCRIBERS

    def start(self):
        super().start()
        if self.to_subscribers:
            self.health.set("down", f"no Art-Net node has subscribed to universe {self.universe} yet "
                                    f"(polling {self.poll})")  # fmt: skip
        return self

    def _send(self, pkt: bytes) -> None:
        if not self.to_subscribers:
            super()._send(pkt)
            return
        nodes = self.node.subscribers(self.universe) if self.node is not None else []
        if not nodes:
            self.health.set("down", f"no Art-Net node has subscribed to universe {self.universe} "
                                    f"(polling {self.poll})")  # fmt: skip
            return
        sock = self._sock
        assert sock is not None  # _open() made it before the refresh loop started
        sent = 0
        for ip in nodes:
            try:
                sock.sendto(pkt, (ip, self.port))
                sent += 1
            except OSError as exc:
                self.health.errors += 1
                self.health.set("down", f"{ip}: {exc.__class__.__name__}: {exc}")
        if sent:
            self._sent(f"{', '.join(nodes)}:{self.port}")  # the subscribers change: say them every frame

    def _open(self) -> None:
        self.node = ArtNetNode.acquire(self, self._bind or "", self.local_port)
        self.health.note = self.node.note
        self._sock = self.node.sock
        if self.to_subscribers:
            self.node.poll_for_subscribers(self.poll)

    def _release(self) -> None:
        if self.node is not None:
            if self.to_subscribers:
                self.node.stop_polling(self.poll)
            self.node.release(self)
            self.node = None
        self._sock = None

    def _packet(self) -> bytes:
        self._seq = self._seq % 255 + 1  # 1..255; 0 would switch re-ordering off
        return encode_artdmx(self.universe, self.channels(), sequence=self._seq)


# -- sACN source -----------------------------------------------------------------------


class _DiscoveryAnnouncer:
    """Universe discovery for one CID on one interface: every universe its senders send, every interval."""

    _all: dict[tuple, _DiscoveryAnnouncer] = {}
    _all_lock = threading.Lock()

    def __init__(self, cid: bytes, source_name: str, iface: str | None, port: int, interval_s: float) -> None:
        self.cid, self.source_name, self.iface, self.port, self.interval_s = cid, source_name, iface, port, interval_s
        self.sent = 0
        self.errors = 0
        self._universes: list[int] = []  # one entry per registered sender (two outputs may share one)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if iface:
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(iface))
            self._sock.bind((iface, 0))
        self._thread = threading.Thread(target=self._run, name="sacn-discovery", daemon=True)

    @classmethod
    def register(cls, sender: SacnSender) -> _DiscoveryAnnouncer:
        key = (sender.cid, sender.iface, sender.port, sender.discovery_interval_s)
        with cls._all_lock:
            ann = cls._all.get(key)
            if ann is None:
                assert sender.cid is not None
                ann = cls._all[key] = cls(sender.cid, sender.source_name, sender.iface, sender.port,
                                          sender.discovery_interval_s)  # fmt: skip
                ann._universes.append(sender.universe)
                ann._thread.start()
            else:
                ann._universes.append(sender.universe)
                ann._wake.set()  # announce the new universe now, not at the next interval
            return ann

    def unregister(self, sender: SacnSender) -> None:
        with type(self)._all_lock:
            self._universes.remove(sender.universe)
            last = not self._universes
            if last:
                type(self)._all.pop((self.cid, self.iface, self.port, self.interval_s), None)
        if last:
            self._stop.set()
            self._wake.set()
            if threading.current_thread() is not self._thread:
                self._thread.join(2.0)
            self._sock.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            with type(self)._all_lock:
                unis = list(self._universes)
            for pkt in e131_discovery_pages(unis, cid=self.cid, source_name=self.source_name):
                try:
                    self._sock.sendto(pkt, (SACN_DISCOVERY_GROUP, self.port))
                    self.sent += 1
                except OSError:
                    self.errors += 1  # no multicast route yet: the data packets' health says the rest
            self._wake.wait(self.interval_s)
            self._wake.clear()


class SacnSender(_UdpDmxSender):
    """E1.31 to a unicast host (or the universe's multicast group when ``host`` is None).

    ``priority`` 0–200 (100 default, E1.31 §6.2.3), ``source_name`` at most 63 bytes of UTF-8,
    ``iface`` the IPv4 address of the interface to send from (multicast goes out there; by default the
    routing table picks), ``cid`` this installation's (see :func:`installation_cid`, read when the sender
    starts; ``cid_path`` picks another file), universe discovery every ``discovery_interval_s`` (10 s)
    unless ``discovery`` is False.  ``port`` 5568 except in tests (the discovery packets go to it too)."""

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
        iface: str | None = None,
        discovery: bool = True,
        discovery_interval_s: float = SACN_DISCOVERY_INTERVAL_S,
        cid_path: str | Path | None = None,
    ) -> None:
        if not 0 <= priority <= 200:
            raise NetDmxError(f"{name}: sACN priority {priority} is outside 0–200")
        if len(source_name.encode("utf-8")) > 63:
            raise NetDmxError(f"{name}: sACN source name {source_name!r} is longer than 63 bytes of UTF-8")
        if cid is not None and len(cid) != 16:
            raise NetDmxError(f"{name}: sACN CID must be 16 bytes")
        if iface:
            _check_ipv4(iface, f"{name}: interface")
        if not 0 < discovery_interval_s <= 3600:
            raise NetDmxError(f"{name}: discovery interval {discovery_interval_s} s is outside (0, 3600]")
        self.multicast = host is None
        super().__init__(host or sacn_multicast_group(universe), port, rate_hz, channels, name, bind or iface)
        self.universe, self.priority, self.source_name = universe, priority, source_name
        self.iface = iface
        self.cid = cid
        self.cid_path = cid_path
        self.discovery = discovery
        self.discovery_interval_s = discovery_interval_s
        self._announcer: _DiscoveryAnnouncer | None = None
        self._seq = 0

    def _open(self) -> None:
        if self.cid is None:
            self.cid, self.health.note = installation_cid(self.cid_path)
        super()._open()
        if self.iface and self._sock is not None:
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(self.iface))
        if self.discovery:
            self._announcer = _DiscoveryAnnouncer.register(self)

    @property
    def discovery_sent(self) -> int:
        """Discovery packets sent so far by this sender's announcer (shared with senders of the same CID)."""
        return self._announcer.sent if self._announcer is not None else 0

    def _packet(self, options: int = 0) -> bytes:
        self._seq = (self._seq + 1) & 0xFF
        assert self.cid is not None  # _open() reads or makes the installation's CID before the first packet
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
        """Deliberate stop: three Stream_Terminated packets (E1.31 §6.2.6), then close; the universe leaves
        the discovery list."""
        self._loop.stop()
        if self._announcer is not None:
            self._announcer.unregister(self)
            self._announcer = None
        if self._sock is not None:
            self._tick()
            for _ in range(3):
                self._send(self._packet(OPT_TERMINATED))
            self._release()
        self.health.set("off", "closed")
