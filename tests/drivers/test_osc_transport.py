"""The OSC receiver's UDP path on a busy machine: it hands back control while a backlog waits, loses none of
it, and a datagram read late keeps the time it arrived."""

from __future__ import annotations

import socket
import sys
import time

import pytest

from rehearse.drivers.osc.codec import encode_message
from rehearse.drivers.osc.transport import DRAIN_S, OscReceiver


def _send(port: int, n: int) -> tuple[float, float]:
    """Send ``n`` numbered messages to ``port``; (Unix time before the first, after the last)."""
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    before = time.time()
    for i in range(n):
        out.sendto(encode_message("/n", [i], "i"), ("127.0.0.1", port))
    after = time.time()
    out.close()
    return before, after


def test_a_backlog_is_read_a_bounded_while_per_call_and_none_of_it_is_lost():
    """A receiver slower than its sender (here 1 ms a packet) returns after about DRAIN_S, not when the socket
    is empty, which a sender that keeps up may never let it be; the rest comes, in order, on the next calls."""
    with OscReceiver() as rx:
        n = 200  # 0.2 s of work queued: four times the drain bound
        _send(rx.port, n)
        got: list[bytes] = []

        def slow_feed(packet: bytes, _t: float, _out: list) -> None:
            time.sleep(0.001)  # a starved process only makes this longer, which the bound is for
            got.append(packet)

        rx.receive(slow_feed, [], timeout=1.0)
        first = len(got)
        assert 0 < first < n and first * 0.001 >= DRAIN_S * 0.9
        for _ in range(n):  # every call returns some: the loop ends long before this bound
            if len(got) == n:
                break
            rx.receive(slow_feed, [], timeout=1.0)
        assert got == [encode_message("/n", [i], "i") for i in range(n)]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the kernel's arrival stamps are Linux's")
def test_a_datagram_read_late_keeps_its_arrival_time():
    """The recorder clocks frames by their receive time: a process busy for 300 ms must not date the frames
    that waited in the socket by when it got to them."""
    with OscReceiver() as rx:
        assert rx.kernel_stamps
        before, after = _send(rx.port, 3)
        time.sleep(0.3)
        times: list[float] = []
        read_at = time.time()
        rx.receive(lambda _p, t, _out: times.append(t), [], timeout=1.0)
        assert len(times) == 3
        for t in times:  # the kernel's clock is time.time()'s; 1 ms for the float seconds of either
            assert before - 1e-3 <= t <= after + 1e-3 < read_at - 0.25, (before, t, after, read_at)
