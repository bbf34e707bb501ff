"""The control listener's robustness (drivers/osc/control.py): a failing command handler, a failing logger and
floods from refused hosts never stop it; refusal lines are rate-limited per source with bounded memory."""

from __future__ import annotations

import socket

from rehearse.drivers.osc.codec import decode_message, encode_message
from rehearse.drivers.osc.control import ControlPolicy, ControlServer
from rehearse.drivers.osc.transport import RefusalLimiter
from tests.drivers.peers import wait_for


def test_limiter_logs_one_line_per_source_per_interval_with_the_count():
    lim = RefusalLimiter(interval_s=1.0)
    lines = []
    for k in range(1000):  # 1000 packets over 2.5 s (the limiter's clock, not the test's)
        t = k * 0.0025
        line = lim.refuse("10.0.0.9", "not allowed", t)
        if line:
            lines.append((t, line[1]))
    lines += [(2.5, n) for _, n, _ in lim.flush(2.5, force=True)]
    assert [t for t, _ in lines] == [0.0, 1.0, 2.0, 2.5]
    assert [n for _, n in lines] == [1, 400, 400, 199] and sum(n for _, n in lines) == 1000
    assert len(lim) == 0  # flushed sources are forgotten


def test_limiter_memory_is_bounded_under_a_flood_from_many_sources():
    lim = RefusalLimiter(interval_s=1.0, max_sources=64)
    emitted = [lim.refuse(f"10.{k >> 16 & 255}.{k >> 8 & 255}.{k & 255}", "not allowed", 0.5) for k in range(100_000)]
    lines = [e for e in emitted if e]
    assert len(lim) == 65  # 64 sources and one shared entry for the rest
    assert len(lines) == 65 and lines[-1][0] == RefusalLimiter.OTHERS
    [(host, count, _)] = [x for x in lim.flush(2.0) if x[0] == RefusalLimiter.OTHERS]
    assert count == 100_000 - 65  # every packet of the others is still counted
    assert lim.flush(3.1) == [] and len(lim) == 0  # idle sources go


def test_idle_sources_are_forgotten():
    lim = RefusalLimiter(interval_s=1.0)
    assert lim.refuse("a", "r", 0.0) == ("a", 1, "r")
    assert lim.flush(1.5) == [] and len(lim) == 0
    assert lim.refuse("a", "r", 1.6) == ("a", 1, "r")  # a new burst starts with a line at once


def test_a_failing_handler_or_logger_is_answered_and_the_listener_keeps_running():
    calls = []

    def on_command(cmd):
        calls.append(cmd.kind)
        if cmd.kind == "stop":
            raise RuntimeError("the stop button fell off")
        if cmd.kind == "back":
            raise KeyError("back")

    def on_refused(host, reason):
        raise ValueError("the log is full")

    srv = ControlServer(on_command, policy=ControlPolicy(), min_go_interval_s=0.0, on_refused=on_refused).start()
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.settimeout(10)
    try:
        for addr in ("/rehearse/stop", "/rehearse/back", "/nonsense"):
            rx.sendto(encode_message(addr), srv.address)
            address, (what, status, detail) = decode_message(rx.recv(1024))
            assert address == "/rehearse/reply" and status == "error" and detail
        assert "the stop button fell off" in srv.refused[0][2]
        rx.sendto(b"\x00\x01", srv.address)  # not even OSC: answered as an error too
        assert decode_message(rx.recv(1024))[1][:2] == ["?", "error"]
        rx.sendto(encode_message("/rehearse/go"), srv.address)
        assert decode_message(rx.recv(1024))[1][:2] == ["/rehearse/go", "ok"]
        assert srv._thread.is_alive() and calls == ["stop", "back", "go"]
    finally:
        rx.close()
        srv.close()


def test_strangers_get_no_answer_and_a_rate_limited_line():
    lines = []
    srv = ControlServer(lambda c: None, policy=ControlPolicy(("127.0.0.1",)),
                        on_refused_host=lambda h, r, n: lines.append((h, n))).start()
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.2", 0))
    stranger.settimeout(0.3)
    try:
        for _ in range(50):
            stranger.sendto(encode_message("/rehearse/go"), srv.address)
        wait_for(lambda: srv.handled == 50, 10, "the stranger's packets to be handled")
        try:
            stranger.recv(1024)
            answered = True
        except TimeoutError:
            answered = False
    finally:
        stranger.close()
        srv.close()  # flushes the count not yet logged
    assert not answered
    assert lines[0] == ("127.0.0.2", 1) and sum(n for _, n in lines) == 50 and len(lines) <= 3
