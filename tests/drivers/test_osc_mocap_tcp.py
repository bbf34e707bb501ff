"""drivers/osc (transport.py, receiver.py): the mocap TCP receiver under a connection flood: a limit, idle timeouts, rate-limited refusal
lines, and an event loop (selectors) that does not crash past 1,024 descriptors.  Real loopback sockets."""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np

from rehearse.drivers.osc.mocap import encode_frame_bundle
from rehearse.drivers.osc.receiver import MocapReceiver

JOINTS = ["Hips", "Spine", "Head"]
FLOOD = 1100  # past select()'s 1,024 descriptors: the old receiver died near 1,020 idle connections


def _sized(packet: bytes) -> bytes:
    """OSC 1.0 stream framing (liblo's): a big-endian size, then the packet."""
    return struct.pack(">i", len(packet)) + packet


def _frames(n: int) -> list[bytes]:
    rng = np.random.default_rng(11)
    return [_sized(encode_frame_bundle(i, JOINTS, rng.normal(size=(3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)),
                                       time.time())) for i in range(n)]


def _poll_until(rx: MocapReceiver, done, got: list, timeout: float = 120.0) -> None:
    """Poll (as the recorder does) until ``done()``; fail after a generous ``timeout`` on a loaded machine."""
    deadline = time.monotonic() + timeout
    while not done():
        assert time.monotonic() < deadline, "timed out"
        got += rx.poll(0.01)


def test_a_flood_of_connections_is_refused_and_the_sender_keeps_every_frame() -> None:
    lines: list[str] = []
    with MocapReceiver(JOINTS, transport="tcp", max_connections=16, idle_timeout_s=600,
                       on_refused=lines.append) as rx:
        got: list = []
        sender = socket.create_connection(("127.0.0.1", rx.port))
        _poll_until(rx, lambda: rx.connections == 1, got)  # the real sender holds its slot before the flood
        packets = _frames(300)
        flood: list[socket.socket] = []
        flood_done = threading.Event()
        sent = threading.Event()

        def open_flood() -> None:
            try:
                for _ in range(FLOOD):
                    s = socket.socket()
                    s.settimeout(60)
                    s.connect(("127.0.0.1", rx.port))
                    flood.append(s)  # kept open and idle, as an attacker would
            finally:
                flood_done.set()

        def send() -> None:
            try:
                for p in packets:  # the real stream goes on through the flood
                    sender.sendall(p)
                    time.sleep(0.002)
            finally:
                sent.set()

        threads = [threading.Thread(target=open_flood), threading.Thread(target=send)]
        for t in threads:
            t.start()
        try:
            _poll_until(rx, lambda: flood_done.is_set() and sent.is_set() and len(got) >= 299
                        and rx.connections + rx.refused == FLOOD + 1, got)
            sender.close()
            _poll_until(rx, lambda: rx.open_connections == 15, got)  # the sender's close is read: its last frame
            rx.assembler.flush(got)
        finally:
            for t in threads:
                t.join(60)
            for s in flood:
                s.close()
        assert len(flood) == FLOOD  # every flood connection was taken off the queue, none hung
        assert [f.index for f in got] == list(range(300)) and rx.stats.dropped == 0 and rx.stats.junk == 0
        assert rx.connections == 16 and rx.refused == FLOOD - 15
        n_lines = len(lines)
    # one line per host a second, with the count: the last counts come out when the receiver closes
    assert 1 <= n_lines < 60 and all("refused" in line and "127.0.0.1" in line for line in lines)
    assert sum(int(line.split("refused ")[1].split(" ")[0]) for line in lines) == FLOOD - 15


def test_idle_connections_are_closed_and_free_their_slot() -> None:
    with MocapReceiver(JOINTS, transport="tcp", max_connections=1, idle_timeout_s=0.3,
                       on_refused=lambda line: None) as rx:
        got: list = []
        idle = socket.create_connection(("127.0.0.1", rx.port))
        _poll_until(rx, lambda: rx.connections == 1, got)
        second = socket.create_connection(("127.0.0.1", rx.port))  # the one slot is taken: refused
        _poll_until(rx, lambda: rx.refused == 1, got)
        second.settimeout(30)
        assert second.recv(1) == b""  # closed by the receiver, not left hanging
        _poll_until(rx, lambda: rx.idle_closed == 1, got)
        idle.settimeout(30)
        assert idle.recv(1) == b""
        sender = socket.create_connection(("127.0.0.1", rx.port))
        for p in _frames(5):
            sender.sendall(p)
        _poll_until(rx, lambda: len(got) >= 4, got)
        sender.close()
        _poll_until(rx, lambda: rx.open_connections == 0, got)
        rx.assembler.flush(got)
    assert [f.index for f in got] == list(range(5)) and rx.connections == 2
