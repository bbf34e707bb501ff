"""Framing OSC packets on a byte stream (TCP): OSC 1.1's SLIP and OSC 1.0's size prefix (pure: no sockets).

OSC 1.1 frames packets with SLIP (RFC 1055: END 0xC0, ESC 0xDB, ESC_END 0xDC,
ESC_ESC 0xDD), END before and after each packet (:func:`slip_encode`,
:class:`SlipDecoder`); OSC 1.0 (and liblo's ``oscsend osc.tcp://``) prefix each
packet with its size as a big-endian int32 (:func:`size_prefix_encode`,
:class:`LengthPrefixDecoder`).  :class:`StreamDecoder` takes either, told apart
by the first byte of a connection.  The decoders never raise and never hold
more than ``max_packet`` bytes: what they cannot frame is counted in ``errors``.
"""

from __future__ import annotations

import struct

MAX_DATAGRAM = 65535  # the largest UDP payload, and so the largest packet a stream may carry

SLIP_END, SLIP_ESC, SLIP_ESC_END, SLIP_ESC_ESC = 0xC0, 0xDB, 0xDC, 0xDD  # RFC 1055


def slip_encode(packet: bytes) -> bytes:
    """One packet framed for a stream: OSC 1.1's double-ended SLIP (END, escaped bytes, END)."""
    body = bytes(packet).replace(b"\xdb", b"\xdb\xdd").replace(b"\xc0", b"\xdb\xdc")
    return b"\xc0" + body + b"\xc0"


class SlipDecoder:
    """Packets out of a SLIP byte stream, fed in arbitrary pieces.

    A packet longer than ``max_packet`` bytes, or an ESC followed by anything
    but ESC_END / ESC_ESC, is dropped up to the next END and counted in
    ``errors`` (never an exception, never unbounded memory).
    """

    def __init__(self, max_packet: int = MAX_DATAGRAM) -> None:
        self.max_packet = max_packet
        self.errors = 0
        self._buf = bytearray()
        self._bad = False

    def feed(self, data: bytes) -> list[bytes]:
        """The packets completed by ``data``."""
        out: list[bytes] = []
        parts = bytes(data).split(b"\xc0")
        for k, part in enumerate(parts):
            if not self._bad:
                if len(self._buf) + len(part) > self.max_packet:
                    self._bad = True
                    self._buf.clear()
                else:
                    self._buf += part
            if k == len(parts) - 1:
                break  # no END after this piece yet: the packet continues in the next read
            if self._bad:
                self.errors += 1
            elif self._buf:
                packet = self._unescape(bytes(self._buf))
                if packet is None:
                    self.errors += 1
                else:
                    out.append(packet)
            self._buf.clear()
            self._bad = False
        return out

    @staticmethod
    def _unescape(raw: bytes) -> bytes | None:
        if b"\xdb" not in raw:
            return raw
        out = bytearray()
        it = iter(raw)
        for b in it:
            if b == SLIP_ESC:
                nxt = next(it, None)
                if nxt == SLIP_ESC_END:
                    out.append(SLIP_END)
                elif nxt == SLIP_ESC_ESC:
                    out.append(SLIP_ESC)
                else:
                    return None
            else:
                out.append(b)
        return bytes(out)


class LengthPrefixDecoder:
    """Packets out of an OSC 1.0 TCP stream (int32 big-endian size, then the packet), as liblo's oscsend sends.

    A size that is not positive or exceeds ``max_packet`` cannot be resynchronised:
    ``broken`` is set and the rest of the connection is counted in ``errors``.
    """

    def __init__(self, max_packet: int = MAX_DATAGRAM) -> None:
        self.max_packet = max_packet
        self.errors = 0
        self.broken = False
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[bytes]:
        """The packets completed by ``data``."""
        if self.broken:
            return []
        self._buf += data
        out: list[bytes] = []
        pos = 0
        while len(self._buf) - pos >= 4:
            (size,) = struct.unpack_from(">i", self._buf, pos)
            if size <= 0 or size > self.max_packet:
                self.errors += 1
                self.broken = True
                self._buf.clear()
                return out
            if len(self._buf) - pos - 4 < size:
                break
            out.append(bytes(self._buf[pos + 4:pos + 4 + size]))
            pos += 4 + size
        del self._buf[:pos]
        return out


class StreamDecoder:
    """OSC packets from a TCP connection in either framing, told apart by the first byte.

    OSC 1.1 SLIP streams begin with END (0xC0); an OSC 1.0 size prefix cannot
    (that would be a packet of over 3 GB), so a stream starting otherwise is
    length-prefixed.
    """

    def __init__(self) -> None:
        self._dec: SlipDecoder | LengthPrefixDecoder | None = None

    @property
    def framing(self) -> str:
        """``"slip"``, ``"length"``, or ``""`` before the first byte."""
        return "" if self._dec is None else ("slip" if isinstance(self._dec, SlipDecoder) else "length")

    @property
    def errors(self) -> int:
        return 0 if self._dec is None else self._dec.errors

    def feed(self, data: bytes) -> list[bytes]:
        if self._dec is None:
            if not data:
                return []
            self._dec = SlipDecoder() if data[0] == SLIP_END else LengthPrefixDecoder()
        return self._dec.feed(data)



def size_prefix_encode(packet: bytes) -> bytes:
    """One packet framed for a stream as OSC 1.0 and liblo do: its size (int32 big-endian), then the bytes."""
    return struct.pack(">i", len(packet)) + bytes(packet)


__all__ = ["MAX_DATAGRAM", "SLIP_END", "SLIP_ESC", "SLIP_ESC_END", "SLIP_ESC_ESC", "LengthPrefixDecoder", "SlipDecoder",
           "StreamDecoder", "size_prefix_encode", "slip_encode"]
