"""OSC over the network: a UDP sender, and a receiver of packets over UDP or TCP (either framing).

:class:`OscOut` sends messages by UDP to one controller (QLab, Eos, a console),
counting errors instead of raising them.  :class:`OscReceiver` takes packets off a
UDP port, or off TCP connections framed by SLIP or size prefixes
(:mod:`rehearse.drivers.osc.framing`), and hands each one with its receive time to a
``feed`` callable: the mocap receiver (:mod:`rehearse.drivers.osc.mocap`) feeds its frame
assembler so.  A TCP port is open to anyone who can reach it, so the receiver is
bounded: at most ``max_connections`` at once, idle connections closed, refusals
logged at most once a second per host (:class:`RefusalLimiter`, also the control
listener's).  Source URLs: :func:`parse_source_url` (``osc://``, ``osc.udp://``,
``osc.tcp://HOST:PORT?key=value``).
"""

from __future__ import annotations

import logging
import selectors
import socket
import struct
import sys
import time
from collections.abc import Callable, Iterable

from .. import Health, Port, bind
from .codec import encode_message
from .framing import MAX_DATAGRAM, StreamDecoder

_log = logging.getLogger("rehearse.drivers.osc_mocap")  # the name the receiver always logged under

DRAIN_S = 0.05  # s: one receive call reads what is queued for at most this long, then hands back control
# Linux's SO_TIMESTAMPNS (= SCM_TIMESTAMPNS; Python's socket module names neither): the kernel stamps each
# datagram with its arrival (a struct timespec in the ancillary data), however late the process reads it
_SO_TIMESTAMPNS = 35 if sys.platform.startswith("linux") else None
_TIMESPEC = struct.Struct("@qq")
_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size) if hasattr(socket, "CMSG_SPACE") else 0


class RefusalLimiter:
    """Rate-limits the log of refused packets: at most one line per source every ``interval_s`` seconds.

    :meth:`refuse` counts a packet and returns the line to log now, if any: ``(host, count, reason)`` where
    ``count`` is the packets refused from that host since its last line (this one included).  Idle sources
    are forgotten by :meth:`flush`; at most ``max_sources`` are tracked at once, newer ones share one
    ``"(other hosts)"`` entry, so a flood from many (spoofed) addresses cannot grow memory without bound.
    """

    OTHERS = "(other hosts)"

    def __init__(self, interval_s: float = 1.0, max_sources: int = 256) -> None:
        self.interval_s = interval_s
        self.max_sources = max_sources
        self._state: dict[str, list] = {}  # host -> [window start (s), packets not yet logged, last reason]

    def __len__(self) -> int:
        return len(self._state)

    def refuse(self, host: str, reason: str, now: float) -> tuple[str, int, str] | None:
        """Count one refused packet from ``host`` at ``now`` (monotonic s); the line to log now, or None."""
        if host not in self._state and len(self._state) >= self.max_sources:
            host = self.OTHERS
        st = self._state.get(host)
        if st is None:
            self._state[host] = [now, 0, reason]
            return host, 1, reason
        if now - st[0] < self.interval_s:
            st[1] += 1
            st[2] = reason
            return None
        count = st[1] + 1
        st[0], st[1], st[2] = now, 0, reason
        return host, count, reason

    def flush(self, now: float, force: bool = False) -> list[tuple[str, int, str]]:
        """Lines for sources whose interval is over (every source with ``force``); idle sources are dropped."""
        out = []
        for host in list(self._state):
            start, pending, reason = self._state[host]
            if not force and now - start < self.interval_s:
                continue
            if pending:
                out.append((host, pending, reason))
                self._state[host] = [now, 0, reason]
            if force or not pending:
                del self._state[host]
        return out


class OscOut(Port):
    """OSC messages over UDP to one controller; send errors are counted and reported, never raised."""

    def __init__(self, host: str, port: int, name: str = "osc") -> None:
        self.host, self.port = host, port
        self.health = Health(name)
        self._sock: socket.socket | None = None

    def start(self) -> OscOut:
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.health.set("ok", f"{self.host}:{self.port}")
        return self

    def send(self, address: str, args: Iterable = ()) -> bytes:
        """Send one message (types from the values, see :func:`~drivers.osc.codec.encode_message`); its bytes.

        :class:`~drivers.osc.codec.OscError` for a message OSC cannot carry; a network error only marks the
        output down."""
        pkt = encode_message(address, list(args))
        if self._sock is None:
            self.start()
        sock = self._sock
        assert sock is not None  # start() opened it
        try:
            sock.sendto(pkt, (self.host, self.port))
            self.health.sent += 1
            if self.health.state != "ok":
                self.health.set("ok", f"{self.host}:{self.port}")
        except OSError as exc:
            self.health.errors += 1
            self.health.set("down", str(exc))
        return pkt

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        self.health.set("off", "closed")


def parse_osc_url(url: str) -> tuple[str, int]:
    """``osc://HOST:PORT`` (or ``HOST:PORT``) as (host, port); ValueError with one line if malformed."""
    rest = url[len("osc://"):] if url.startswith("osc://") else url
    rest = rest.split("?", 1)[0].rstrip("/")
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not (0 <= int(port) < 65536):
        raise ValueError(f"bad OSC source {url!r}: expected osc://HOST:PORT")
    return host or "0.0.0.0", int(port)


def parse_source_url(url: str) -> tuple[str, str, int, dict[str, str]]:
    """``osc://`` / ``osc.udp://`` / ``osc.tcp://HOST:PORT[?key=value&...]`` as (transport, host, port, options).

    ``transport`` is ``"udp"`` or ``"tcp"`` (OSC 1.1: SLIP-framed packets); ValueError with one line if malformed.
    """
    scheme, sep, rest = url.partition("://")
    transport = {"osc": "udp", "osc.udp": "udp", "osc.tcp": "tcp"}.get(scheme) if sep else None
    if transport is None:
        raise ValueError(f"bad OSC source {url!r}: expected osc://HOST:PORT or osc.tcp://HOST:PORT")
    host, port = parse_osc_url("osc://" + rest)
    return transport, host, port, parse_url_options(rest.partition("?")[2], url)


def parse_url_options(query: str, url: str, what: str = "OSC source") -> dict[str, str]:
    """The ``key=value&...`` after a source URL's ``?`` as a dict; ValueError naming ``url`` if malformed."""
    options: dict[str, str] = {}
    for item in (q for q in query.split("&") if q):
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise ValueError(f"bad {what} {url!r}: options are ?key=value&key=value")
        options[key] = value
    return options


def read_stream(sock: socket.socket, reads: int = 64) -> tuple[list[tuple[bytes, float]], bool]:
    """What a non-blocking stream socket holds now, as (data, Unix receive time) pieces, and whether the peer
    closed (or the connection failed).  At most ``reads`` reads: one busy connection must not starve the others."""
    chunks: list[tuple[bytes, float]] = []
    for _ in range(reads):
        try:
            data = sock.recv(1 << 20)
        except BlockingIOError:
            return chunks, False
        except OSError:
            data = b""
        if not data:
            return chunks, True
        chunks.append((data, time.time()))
    return chunks, False


PacketFeed = Callable[[bytes, float, list], None]  # (packet, Unix receive time s, out): what a receiver hands on


class OscReceiver(Port):
    """OSC packets off a UDP port (or TCP connections with ``transport="tcp"``); call :meth:`receive` often.

    ``port=0`` picks a free port (see :attr:`port`).  The UDP socket's receive buffer
    (``rcvbuf`` bytes) is enlarged so a burst while the caller is busy (writing,
    fsyncing) is queued in the kernel instead of dropped.  Over TCP, up to
    ``max_connections`` senders may be connected at once; each connection is
    SLIP-framed (OSC 1.1) or size-prefixed (OSC 1.0, liblo), told apart by its first
    byte (see :class:`~drivers.osc.framing.StreamDecoder`).

    A connection beyond ``max_connections`` is accepted and closed at once (counted in
    :attr:`refused`; ``on_refused(line)`` is told at most once per peer host a second,
    with the count); a connection that sends nothing for ``idle_timeout_s`` seconds is
    closed (:attr:`idle_closed`), so idle connections cannot keep a real sender out for
    long.  The event loop is :mod:`selectors` (epoll on Linux): no limit on file
    descriptor numbers, unlike ``select()``, which crashed near 1,020 connections.
    ``what`` names the receiver in errors and log lines (``"mocap"``).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0, rcvbuf: int = 8 << 20, transport: str = "udp",
                 max_connections: int = 16, idle_timeout_s: float = 10.0,
                 on_refused: Callable[[str], None] | None = None, what: str = "osc") -> None:
        if transport not in ("udp", "tcp"):
            raise ValueError(f"transport must be 'udp' or 'tcp', not {transport!r}")
        if max_connections < 1 or not idle_timeout_s > 0:
            raise ValueError("max_connections must be >= 1 and idle_timeout_s positive")
        self.what = what
        self.health = Health(f"{what} osc")
        self.transport = transport
        self.max_connections = max_connections
        self.idle_timeout_s = float(idle_timeout_s)
        self.on_refused = on_refused or _log.warning
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM if transport == "udp" else socket.SOCK_STREAM)
        try:
            if transport == "tcp":
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        except OSError:
            pass  # the kernel caps it; a smaller buffer still works
        try:
            bind(self.sock, host, port, f"{what} osc ({transport})")
            if transport == "tcp":
                self.sock.listen(128)  # a flood is taken off the queue and refused, not left to time out there
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self.port: int = self.sock.getsockname()[1]
        self.kernel_stamps = False  # receive times are the kernel's arrival stamps (else the read's own clock)
        if transport == "udp" and _SO_TIMESTAMPNS is not None and _ANC_SIZE:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.kernel_stamps = True
            except OSError:
                pass
        self._buf = bytearray(MAX_DATAGRAM)
        self._clients: dict[socket.socket, StreamDecoder] = {}
        self._last_data: dict[socket.socket, float] = {}  # monotonic s of each connection's last bytes
        self._sel = selectors.DefaultSelector()
        self._sel.register(self.sock, selectors.EVENT_READ)
        self._next_idle_check = 0.0
        self._limiter = RefusalLimiter(1.0)
        self.connections = 0  # TCP connections accepted so far
        self.refused = 0  # TCP connections closed at once: max_connections were open
        self.idle_closed = 0  # TCP connections closed for sending nothing for idle_timeout_s
        self.bad = 0  # packets that could not be taken off the wire (socket errors, broken framing)
        self.health.set("ok", f"listening on {host}:{self.port} ({transport})")

    @property
    def open_connections(self) -> int:
        """TCP connections open now (at most ``max_connections``)."""
        return len(self._clients)

    def bad_packets(self, n: int) -> None:
        """Count ``n`` packets lost to socket errors or broken framing (a subclass counts them its own way too)."""
        self.bad += n
        self.health.errors += n

    def receive(self, feed: PacketFeed, out: list, timeout: float = 0.05, max_datagrams: int = 100_000) -> None:
        """Hand the packets waiting now to ``feed(packet, receive_time, out)`` (waits up to ``timeout`` s for one).

        ``receive_time`` is Unix seconds: over UDP on Linux the kernel's arrival stamp, so a datagram read late
        (a busy machine) keeps the time it came.  At most ``max_datagrams`` and :data:`DRAIN_S` seconds of
        reading per call: a receiver only just keeping up with a sender of many datagrams (NatNet: 7,680 a
        second) would otherwise never find the socket empty and not return for seconds, and the caller could
        not flush its log, show progress or end a take on time; what is left stays queued for the next call.
        """
        if self.transport == "tcp":
            self._receive_tcp(feed, out, timeout)
            return
        if not self._sel.select(timeout):
            return
        buf = self._buf
        view = memoryview(buf)
        stamped, recv_into = self.kernel_stamps, self.sock.recv_into
        recvmsg_into = self.sock.recvmsg_into if stamped else None  # Windows sockets have none
        bufs = [buf]
        no_anc: list[tuple[int, int, bytes]] = []
        level, stamp_type, unpack = socket.SOL_SOCKET, _SO_TIMESTAMPNS, _TIMESPEC.unpack_from
        stop_at = time.monotonic() + DRAIN_S
        for i in range(max_datagrams):  # drain the socket: one wake-up, many datagrams
            if i & 63 == 63 and time.monotonic() > stop_at:
                break
            try:
                if recvmsg_into is not None:
                    n, anc, _flags, _addr = recvmsg_into(bufs, _ANC_SIZE)
                else:
                    n, anc = recv_into(buf), no_anc
            except BlockingIOError:
                break
            except OSError:
                self.bad_packets(1)  # e.g. ICMP errors reported on the socket
                continue
            t = 0.0
            for lv, ty, data in anc:
                if lv == level and ty == stamp_type and len(data) >= _TIMESPEC.size:
                    sec, nsec = unpack(data)
                    t = sec + nsec * 1e-9
            feed(bytes(view[:n]), t or time.time(), out)

    def _accept(self, budget: int = 256) -> None:
        """Take waiting connections off the listen queue: keep up to ``max_connections``, refuse the rest."""
        for _ in range(budget):
            try:
                conn, addr = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # e.g. EMFILE: no descriptor left; say so, keep serving who is connected
                self._refuse("?", f"cannot accept: {exc.strerror or exc}")
                return
            if len(self._clients) >= self.max_connections:
                conn.close()
                self.refused += 1
                self._refuse(addr[0], f"{self.max_connections} connections already open")
                continue
            conn.setblocking(False)
            self._clients[conn] = StreamDecoder()
            self._last_data[conn] = time.monotonic()
            self._sel.register(conn, selectors.EVENT_READ)
            self.connections += 1

    def _refuse(self, host: str, reason: str) -> None:
        line = self._limiter.refuse(host, reason, time.monotonic())
        if line is not None:
            self._say_refused(line)

    def _say_refused(self, line: tuple[str, int, str]) -> None:
        host, count, reason = line
        try:
            self.on_refused(f"{self.what} tcp port {self.port}: refused {count} connection(s) from {host}: {reason}")
        except Exception:  # noqa: BLE001 -- a logging callback must not stop the receiver
            pass

    def _drop(self, conn: socket.socket) -> None:
        self._sel.unregister(conn)
        del self._clients[conn]
        del self._last_data[conn]
        conn.close()

    def _receive_tcp(self, feed: PacketFeed, out: list, timeout: float) -> None:
        for key, _ev in self._sel.select(timeout):
            s = key.fileobj
            if s is self.sock:
                self._accept()
                continue
            if not isinstance(s, socket.socket):  # never: only the listener and its connections are registered
                continue
            dec = self._clients.get(s)
            if dec is None:
                continue
            chunks, closed = read_stream(s)
            before = dec.errors
            for data, now in chunks:
                for packet in dec.feed(data):
                    feed(packet, now, out)
            if dec.errors != before:
                self.bad_packets(dec.errors - before)
            if chunks:
                self._last_data[s] = time.monotonic()
            if closed:  # the sender closed: what it sent is kept
                self._drop(s)
        now = time.monotonic()
        if now >= self._next_idle_check:  # twice a second is enough: the timeout is seconds
            self._next_idle_check = now + 0.5
            for conn in [c for c, t in self._last_data.items() if now - t > self.idle_timeout_s]:
                self._drop(conn)
                self.idle_closed += 1
            for line in self._limiter.flush(now):  # the counts of refusals since a host's last line
                self._say_refused(line)

    def close(self) -> None:
        """Release the port (and any TCP connections)."""
        for c in self._clients:
            c.close()
        self._clients.clear()
        self._last_data.clear()
        for line in self._limiter.flush(time.monotonic(), force=True):
            self._say_refused(line)
        self._sel.close()
        self.sock.close()
        self.health.set("off", "closed")


__all__ = ["OscOut", "OscReceiver", "PacketFeed", "RefusalLimiter", "parse_osc_url", "parse_source_url",
           "parse_url_options", "read_stream"]
