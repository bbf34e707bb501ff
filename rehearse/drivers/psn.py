"""PosiStageNet (PSN 2): encode and decode PSN_DATA and PSN_INFO packets, and send them by UDP multicast.

Wire format (PSN 2.0, VYV / MA Lighting; all little-endian): every chunk starts with a
32-bit header, ``id`` in bits 0–15, ``data_len`` (bytes after the header) in bits 16–30
and ``has_subchunks`` in bit 31.

* ``PSN_DATA_PACKET`` 0x6755 { ``PSN_DATA_PACKET_HEADER`` 0x0000 (u64 timestamp µs,
  u8 version high, u8 version low, u8 frame id, u8 frame packet count),
  ``PSN_DATA_TRACKER_LIST`` 0x0001 { tracker chunk, id = tracker id { POS 0x0000,
  SPEED 0x0001, ORI 0x0002, ACCEL 0x0004, TRGTPOS 0x0005 (three f32 each),
  STATUS 0x0003 (f32 validity), TIMESTAMP 0x0006 (u64 µs) } } }
* ``PSN_INFO_PACKET`` 0x6756 { ``PSN_INFO_PACKET_HEADER`` 0x0000 (as above),
  ``PSN_INFO_SYSTEM_NAME`` 0x0001 (UTF-8 bytes, no terminator),
  ``PSN_INFO_TRACKER_LIST`` 0x0002 { tracker chunk { ``PSN_INFO_TRACKER_NAME`` 0x0000 } } }

A frame's trackers are split over as many packets as keep each under 1500 bytes; all of
them carry the same frame id and the packet count.  Servers send data at the tracking rate
and info about once a second to 236.10.10.10:56565.  :class:`PsnSender` sends them,
:class:`PsnReceiver` listens (joins the group, decodes each packet on its own thread and
hands it on with its receive time).  Plain data and sockets only: nothing here imports
rehearse.
"""

from __future__ import annotations

import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from . import DecodeError, Health, Port, bind

DEFAULT_GROUP = "236.10.10.10"
DEFAULT_PORT = 56565
MAX_PACKET = 1500
VERSION = (2, 0)

DATA_PACKET, INFO_PACKET = 0x6755, 0x6756
PACKET_HEADER = 0x0000
DATA_TRACKER_LIST, INFO_SYSTEM_NAME, INFO_TRACKER_LIST = 0x0001, 0x0001, 0x0002
INFO_TRACKER_NAME = 0x0000
POS, SPEED, ORI, STATUS, ACCEL, TRGTPOS, TIMESTAMP = range(7)
_VECTORS = {POS: "pos", SPEED: "speed", ORI: "ori", ACCEL: "accel", TRGTPOS: "target"}
_HEADER = struct.Struct("<QBBBB")
_CHUNK = struct.Struct("<I")
_MAX_LEN = 0x7FFF


class PsnError(DecodeError):
    """A PSN packet that cannot be decoded or encoded; the message says where and what (also a ValueError)."""


@dataclass
class Tracker:
    """One tracker's fields (metres, m/s, radians as PSN defines them); ``None`` fields are not sent."""

    id: int
    pos: tuple[float, float, float] | None = None
    speed: tuple[float, float, float] | None = None
    ori: tuple[float, float, float] | None = None
    accel: tuple[float, float, float] | None = None
    target: tuple[float, float, float] | None = None
    status: float | None = None
    timestamp_us: int | None = None


@dataclass
class Packet:
    """A decoded packet: ``kind`` "data" or "info", its header fields, trackers or system name and tracker names."""

    kind: str
    timestamp_us: int
    version: tuple[int, int]
    frame_id: int
    packet_count: int
    trackers: list[Tracker] = field(default_factory=list)
    system_name: str = ""
    names: dict[int, str] = field(default_factory=dict)


def chunk(chunk_id: int, payload: bytes, has_subchunks: bool = False) -> bytes:
    """One chunk: the 32-bit header then ``payload``."""
    if not 0 <= chunk_id <= 0xFFFF:
        raise PsnError(f"chunk id {chunk_id}: must be 0..65535")
    if len(payload) > _MAX_LEN:
        raise PsnError(f"chunk 0x{chunk_id:04x}: {len(payload)} bytes of data, at most {_MAX_LEN} fit")
    return _CHUNK.pack(chunk_id | (len(payload) << 16) | (int(has_subchunks) << 31)) + payload


def _header(timestamp_us: int, frame_id: int, count: int) -> bytes:
    return chunk(PACKET_HEADER, _HEADER.pack(int(timestamp_us) & 0xFFFFFFFFFFFFFFFF, VERSION[0], VERSION[1],
                                             frame_id & 0xFF, count))


def tracker_chunk(t: Tracker) -> bytes:
    """A data tracker chunk (id = tracker id) with the fields that are set, in chunk-id order."""
    parts = []
    for cid, name in sorted(_VECTORS.items()):
        v = getattr(t, name)
        if v is not None:
            parts.append(chunk(cid, struct.pack("<fff", *v)))
        if cid == ORI and t.status is not None:
            parts.append(chunk(STATUS, struct.pack("<f", t.status)))
    if t.timestamp_us is not None:
        parts.append(chunk(TIMESTAMP, struct.pack("<Q", t.timestamp_us)))
    return chunk(t.id, b"".join(parts), True)


def _split(items: list[bytes], room: int) -> list[list[bytes]]:
    """Consecutive groups of ``items`` whose lengths add up to at most ``room`` (at least one group)."""
    groups: list[list[bytes]] = [[]]
    used = 0
    for it in items:
        if len(it) > room:
            raise PsnError(f"a tracker chunk of {len(it)} bytes does not fit in a {MAX_PACKET}-byte packet")
        if used + len(it) > room and groups[-1]:
            groups.append([])
            used = 0
        groups[-1].append(it)
        used += len(it)
    return groups


def encode_data(trackers: list[Tracker], timestamp_us: int, frame_id: int, max_size: int = MAX_PACKET) -> list[bytes]:
    """PSN_DATA packets for one frame (split to stay within ``max_size`` bytes each)."""
    room = max_size - 4 - 16 - 4  # packet header, packet-header chunk, tracker-list header
    groups = _split([tracker_chunk(t) for t in trackers], room)
    if len(groups) > 255:
        raise PsnError(f"{len(trackers)} trackers need {len(groups)} packets; a frame holds at most 255")
    return [chunk(DATA_PACKET, _header(timestamp_us, frame_id, len(groups))
                  + chunk(DATA_TRACKER_LIST, b"".join(g), True), True) for g in groups]


def encode_info(system_name: str, names: dict[int, str], timestamp_us: int, frame_id: int,
                max_size: int = MAX_PACKET) -> list[bytes]:
    """PSN_INFO packets: the system name and every tracker's name (split like :func:`encode_data`)."""
    sysname = chunk(INFO_SYSTEM_NAME, system_name.encode("utf-8"))
    items = [chunk(i, chunk(INFO_TRACKER_NAME, n.encode("utf-8")), True) for i, n in sorted(names.items())]
    groups = _split(items, max_size - 4 - 16 - len(sysname) - 4)
    if len(groups) > 255:
        raise PsnError(f"{len(names)} tracker names need {len(groups)} packets; at most 255")
    return [chunk(INFO_PACKET, _header(timestamp_us, frame_id, len(groups)) + sysname
                  + chunk(INFO_TRACKER_LIST, b"".join(g), True), True) for g in groups]


def _chunks(buf: bytes, where: str) -> list[tuple[int, bool, bytes]]:
    """The chunks laid end to end in ``buf``: (id, has_subchunks, data)."""
    out, i = [], 0
    while i < len(buf):
        if len(buf) - i < 4:
            raise PsnError(f"{where}: {len(buf) - i} stray bytes at offset {i}, expected a 4-byte chunk header")
        (h,) = _CHUNK.unpack_from(buf, i)
        cid, n, sub = h & 0xFFFF, (h >> 16) & _MAX_LEN, bool(h >> 31)
        if i + 4 + n > len(buf):
            raise PsnError(f"{where}: chunk 0x{cid:04x} at offset {i} says {n} data bytes, only {len(buf) - i - 4} left")
        out.append((cid, sub, buf[i + 4:i + 4 + n]))
        i += 4 + n
    return out


def _text(b: bytes, where: str) -> str:
    try:
        return b.decode("utf-8")
    except UnicodeDecodeError:
        raise PsnError(f"{where}: not UTF-8 text") from None


def decode(packet: bytes) -> Packet:
    """A PSN_DATA or PSN_INFO packet; unknown chunks are skipped as the spec asks, malformed ones raise."""
    top = _chunks(bytes(packet), "packet")
    if len(top) != 1 or top[0][0] not in (DATA_PACKET, INFO_PACKET) or not top[0][1]:
        ids = ", ".join(f"0x{c[0]:04x}" for c in top[:3]) or "nothing"
        raise PsnError(f"packet: expected one PSN_DATA (0x6755) or PSN_INFO (0x6756) chunk with sub-chunks, got {ids}")
    kind = "data" if top[0][0] == DATA_PACKET else "info"
    head = None
    out = Packet(kind, 0, (0, 0), 0, 0)
    for cid, _, data in _chunks(top[0][2], kind):
        if cid == PACKET_HEADER:
            if len(data) != _HEADER.size:
                raise PsnError(f"{kind} header: {len(data)} bytes, expected {_HEADER.size}")
            ts, vh, vl, fid, cnt = _HEADER.unpack(data)
            head = True
            out.timestamp_us, out.version, out.frame_id, out.packet_count = ts, (vh, vl), fid, cnt
        elif kind == "data" and cid == DATA_TRACKER_LIST:
            for tid, _, tdata in _chunks(data, "tracker list"):
                out.trackers.append(_tracker(tid, tdata))
        elif kind == "info" and cid == INFO_SYSTEM_NAME:
            out.system_name = _text(data, "system name")
        elif kind == "info" and cid == INFO_TRACKER_LIST:
            for tid, _, tdata in _chunks(data, "tracker list"):
                for nid, _, ndata in _chunks(tdata, f"tracker {tid}"):
                    if nid == INFO_TRACKER_NAME:
                        out.names[tid] = _text(ndata, f"tracker {tid} name")
    if head is None:
        raise PsnError(f"{kind}: no packet header chunk (0x0000)")
    return out


def _tracker(tid: int, data: bytes) -> Tracker:
    t = Tracker(tid)
    for cid, _, d in _chunks(data, f"tracker {tid}"):
        want = 4 if cid == STATUS else 8 if cid == TIMESTAMP else 12 if cid in _VECTORS else None
        if want is None:
            continue  # a field from a later version: skip it
        if len(d) != want:
            raise PsnError(f"tracker {tid}: field 0x{cid:04x} has {len(d)} bytes, expected {want}")
        if cid == STATUS:
            t.status = struct.unpack("<f", d)[0]
        elif cid == TIMESTAMP:
            t.timestamp_us = struct.unpack("<Q", d)[0]
        else:
            setattr(t, _VECTORS[cid], struct.unpack("<fff", d))
    return t


class PsnSender(Port):
    """Sends PSN packets by UDP to ``group``:``port`` (multicast, TTL ``ttl``; ``interface`` picks the NIC by address)."""

    def __init__(self, system_name: str = "rehearse", group: str = DEFAULT_GROUP, port: int = DEFAULT_PORT,
                 interface: str | None = None, ttl: int = 1) -> None:
        self.system_name, self.address = system_name, (group, int(port))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl)
        self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        if interface:
            self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(interface))
        self._frame = 0
        self._info_frame = 0
        self._info_at: float | None = None

    def send(self, trackers: list[Tracker], timestamp_us: int, names: dict[int, str] | None = None,
             info_every_s: float = 1.0) -> int:
        """One frame of ``trackers``; the info packets too when ``info_every_s`` has passed. Returns packets sent."""
        n = 0
        t = timestamp_us / 1e6
        if names is not None and (self._info_at is None or t - self._info_at >= info_every_s or t < self._info_at):
            for p in encode_info(self.system_name, names, timestamp_us, self._info_frame):
                self.sock.sendto(p, self.address)
                n += 1
            self._info_frame = (self._info_frame + 1) & 0xFF
            self._info_at = t
        for p in encode_data(trackers, timestamp_us, self._frame):
            self.sock.sendto(p, self.address)
            n += 1
        self._frame = (self._frame + 1) & 0xFF
        return n

    def close(self) -> None:
        self.sock.close()


def is_multicast(host: str) -> bool:
    """Whether ``host`` (dotted IPv4) is a multicast group address (224.0.0.0/4)."""
    try:
        return 224 <= socket.inet_aton(host)[0] <= 239
    except OSError:
        return False


class PsnReceiver(Port):
    """Listens for PSN on ``group``:``port`` (a multicast group, joined on ``interface``, or a unicast address
    to bind) and calls ``on_packet(packet, received_s)`` for every packet that decodes (``received_s``:
    ``time.monotonic()`` when it arrived), from its own thread.  Packets that do not decode are counted in
    :attr:`health` (``errors``) and dropped; the listener keeps running."""

    def __init__(self, on_packet: Callable[[Packet, float], None], group: str = DEFAULT_GROUP,
                 port: int = DEFAULT_PORT, interface: str | None = None, name: str = "psn in") -> None:
        self.on_packet = on_packet
        self.group, self.port, self.interface = group, int(port), interface
        self.health = Health(name)
        self.received = 0
        self.last_error = ""
        self._stop = threading.Event()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # several listeners share 56565
        try:
            bind(self.sock, group, self.port, name)  # binding the group address filters out other groups
            if is_multicast(group):
                self.sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                                     socket.inet_aton(group) + socket.inet_aton(interface or "0.0.0.0"))
        except OSError:
            self.sock.close()
            raise
        self.sock.settimeout(0.1)  # how soon close() is noticed
        self.port = self.sock.getsockname()[1]
        self._thread = threading.Thread(target=self._run, name="psn-in", daemon=True)

    def start(self) -> PsnReceiver:
        self.health.set("ok", f"listening on {self.group}:{self.port}")
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError as exc:
                if not self._stop.is_set():
                    self.health.set("down", str(exc))
                return
            now = time.monotonic()
            try:
                packet = decode(data)
            except PsnError as exc:
                self.health.errors += 1
                self.last_error = str(exc)
                continue
            self.received += 1
            self.health.sent += 1  # the screen's count: packets taken in
            try:
                self.on_packet(packet, now)
            except Exception as exc:  # noqa: BLE001 - one packet the consumer chokes on must not end listening
                self.health.errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(2.0)
        self.sock.close()
        self.health.set("off", "closed")
