"""Reliability: the Enttec's serial port vanishes and returns 10 times mid-show.

The show goes on (every cue fires, not held up by the port, and is logged), the port reconnects
within 1 s of its return, and the first frame after each return carries the
current look (hold last look, resend on reconnect).  A real socat pty pair is
removed and recreated each time; the far end is our widget twin.
"""

from __future__ import annotations

import time

import pytest

from rehearse.cues.clocks import InternalClock
from rehearse.cues.outputs import Output, Outputs
from rehearse.cues.player import Player
from rehearse.drivers.enttec import EnttecPro
from rehearse.drivers.sim import SimEnttecWidget
from rehearse.music.timeline import TempoMap
from rehearse.show.cues import parse_cues
from tests.conftest import require_program
from tests.drivers.peers import PtyPair

TM = TempoMap.constant(240, measures=16)  # a beat every 0.25 s


@pytest.mark.peer
def test_port_drops_ten_times_mid_show(tmp_path):
    require_program("socat")
    n_cues = 26
    cues = parse_cues(
        [
            {"number": str(k + 1), "trigger": {"type": "at", "measure": 1 + k // 4, "beat": 1 + k % 4},
             "actions": [{"type": "look", "channels": {"1": 5 + 9 * k, "2": 255}}]}
            for k in range(n_cues)
        ]
    )  # fmt: skip
    pty = PtyPair(tmp_path).start()
    widget = SimEnttecWidget(pty.b).start()
    outs = Outputs()
    outs.add(Output("dmx", "dmx", EnttecPro(pty.a, rate_hz=40, name="dmx")))
    player = Player(cues, TM, InternalClock(), outs).start()
    returns = []
    try:
        time.sleep(0.3)
        for _ in range(10):
            widget.close()
            pty.drop()
            time.sleep(0.2)
            pty.restore()
            t_back = time.monotonic()
            widget = SimEnttecWidget(pty.b).start()
            assert widget.wait_frames(1, timeout_s=1.5), "no frame after the port came back"
            returns.append((t_back, widget.frames[0]))
            time.sleep(0.25)
        assert player.wait_idle(5)
    finally:
        player.close()
        widget.close()
        pty.drop()
    # the show went on: every cue fired, on time, whatever the port was doing
    assert [r.number for r in player.log] == [str(k + 1) for k in range(n_cues)]
    # not held up by the port: a cue that waited on it (its 100 ms retry, the 200 ms it is gone) would be that late.
    # The bound leaves room for this test process's own threads (the widget twin, socat's spawns) on a loaded CI
    # machine, which made cues 11 and 30 ms late in two full runs; how late cues fire is bench/cues.py's to measure
    assert max(r.late_ms for r in player.log) < 100
    dmx = outs.by_name["dmx"].device
    assert dmx.health.reconnects == 10
    fired = [(player._t_start + r.fired_s, 5 + 9 * int(r.number) - 9) for r in player.log]
    for t_back, (t_frame, sc, slots) in returns:
        assert t_frame - t_back < 1.0  # reconnected within 1 s of the port's return
        assert sc == 0 and slots[1] == 255
        # the resent look is the one on stage then (the last cue fired before the frame, or the one before)
        before = [v for t, v in fired if t <= t_frame]
        assert slots[0] in before[-2:] or (not before and slots[0] == 0)


# -- control in: nothing a sender does stops the listener ---------------------------------------


def malformed_datagrams(seed: int = 15) -> list[bytes]:
    """Every kind of bad control message we could think of, a few thousand distinct ones: random bytes,
    truncations, unknown addresses, wrong argument counts and types, unknown cues, bundles, bad type tags,
    blobs that lie about their size, broken UTF-8 and padding, an oversized datagram.  None of them is a
    valid command that changes the show (no bare /go, /stop, /back, /blackout, no goto to a real cue)."""
    import random
    import struct

    from rehearse.drivers.osc.codec import encode_message

    rnd = random.Random(seed)
    pool: list[bytes] = [b"", b"/", b"\x00" * 4, b"#bundle\x00", b"/\xff\xfe\x00", b"rehearse/go\x00",
                         b"/rehearse/go\x00\x00\x00\x00,\x00\x00", b"/rehearse/go\x00\x00\x00\x00,i\x00\x00",
                         b"/rehearse/go\x00\x01\x00\x00", b"\x00" * 60000, b"/rehearse/goto\x00\x00,b\x00\x00\xff\xff\xff\xff",
                         b"/rehearse/goto\x00\x00,b\x00\x00\x00\x00\x10\x00ab\x00\x00"]  # fmt: skip
    for addr in ("/rehearse/xyz", "/rehearse/", "/rehearse", "/rehearsego", "/REHEARSE/GO", "/rehearse/go/extra",
                 "/cue/1/start", "/eos/key/go_0", "/rehearse/goto/1", "/rehearse/replay", "/rehearse/reply"):
        pool.append(encode_message(addr))
    for kind in ("go", "stop", "back", "blackout"):
        for args in ([1], ["x"], [True], [None], [b"blob"], [1.5], ["", ""]):
            pool.append(encode_message(f"/rehearse/{kind}", args))
    for args in ([], ["1", "2"], [1.5], [b"1"], [True], [None], [""], ["1" * 17], ["\x01"], ["99"], [99], ["3"],
                 ["abc"], ["-1"], ["1e9"], ["1.0001"], ["٣"], ["0"], ["1 "], [" 1"], ["1/2"], [2**31 - 1], [-5]):
        pool.append(encode_message("/rehearse/goto", args))
    bundle = b"#bundle\x00" + struct.pack(">Q", 1) + struct.pack(">i", 16) + encode_message("/rehearse/go")
    pool.append(bundle)
    for tag in "hdSctmr[]x":
        pool.append(b"/rehearse/goto\x00\x00" + f",{tag}".encode() + b"\x00\x00" + b"\x00" * 8)
    valid = encode_message("/rehearse/goto", ["12"])
    pool += [valid[:k] for k in range(len(valid))]
    while len(pool) < 4000:
        n = rnd.choice((rnd.randrange(1, 64), 4 * rnd.randrange(1, 40)))  # a bare /rehearse/go would be a GO
        head = rnd.choice((b"", b"/rehearse/go\x00\x00\x00\x00", b"/rehearse/goto\x00\x00,s\x00\x00", b"/"))
        pool.append(head + bytes(rnd.randrange(256) for _ in range(n)))
    return pool


def two_cue_player(log):
    cues = parse_cues([{"number": "1", "actions": [{"type": "look", "channels": {"1": 100}}]},
                       {"number": "2", "actions": [{"type": "look", "channels": {"1": 200}}]}])
    outs = Outputs()
    from rehearse.drivers.sim import SimDmxUniverse

    outs.add(Output("dmx", "dmx", SimDmxUniverse(name="dmx")))
    return Player(cues, TM, InternalClock(), outs, log_path=log, min_go_interval_s=0.0).start(run_clock=False)


def send_paced(sock, server, datagrams, batch: int = 200) -> None:
    """Send as fast as the listener takes them: a batch, then wait until it has handled all so far, so the
    kernel's receive queue never overflows and every datagram sent is one the listener dealt with."""
    from tests.drivers.peers import wait_for

    target = server.handled
    for k in range(0, len(datagrams), batch):
        chunk = datagrams[k : k + batch]
        for d in chunk:
            sock.sendto(d, server.address)
        target += len(chunk)
        wait_for(lambda t=target: server.handled >= t, 30, f"the listener to handle {target} datagrams", step_s=0.001)


@pytest.mark.peer
def test_control_survives_100k_malformed_messages_then_fires_a_go_within_10_ms(tmp_path):
    import json
    import socket
    import subprocess

    from rehearse.cues.headless import control_server
    from tests.drivers.peers import wait_for

    oscsend = require_program("oscsend")
    log = tmp_path / "log.jsonl"
    player = two_cue_player(log)
    server = control_server(player, "127.0.0.1:0")
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        pool = malformed_datagrams()
        flood = (pool * (100_000 // len(pool) + 1))[:100_000]
        send_paced(tx, server, flood)
        port = str(server.address[1])
        real = [["/rehearse/goto", "s", "99"], ["/rehearse/goto", "i", "99"], ["/rehearse/goto", "f", "1.5"],
                ["/rehearse/goto", "h", "1"], ["/rehearse/goto", "d", "1.0"], ["/rehearse/goto", "ss", "1", "2"],
                ["/rehearse/go", "i", "1"], ["/rehearse/nosuch"], ["/rehearse/goto", "T"], ["/rehearse/back", "N"]]
        for args in real:  # a real OSC implementation's messages, through liblo
            before = server.handled
            subprocess.run([oscsend, "127.0.0.1", port, *args], check=True, timeout=10)
            wait_for(lambda b=before: server.handled > b, 10, f"oscsend {' '.join(args)} to be handled")
        assert server._thread.is_alive() and server.handled == len(flood) + len(real)
        assert player.log == [] and player.playhead == 0  # nothing of it moved the show
        assert server.health.errors == len(flood) + len(real)
        before = server.handled
        subprocess.run([oscsend, "127.0.0.1", port, "/rehearse/go"], check=True, timeout=10)
        wait_for(lambda: server.handled > before, 10, "the GO to be handled")
    finally:
        tx.close()
        server.close()
        player.close()
    [rec] = player.log
    assert rec.number == "1" and rec.how == "go"
    assert rec.late_ms < 10  # from the packet's receive time to the cue fired, on the player's own clock
    fired = [json.loads(x) for x in log.read_text().splitlines() if '"fire"' in x]
    assert fired[0]["source"] == "osc 127.0.0.1" and fired[0]["late_ms"] == rec.late_ms
    refused = [json.loads(x) for x in log.read_text().splitlines() if '"control_refused"' in x]
    assert len(refused) == len(flood) + len(real)  # every refusal from an allowed host is in the log
    assert any("no cue '99'" in e["reason"] for e in refused)


def test_goto_an_unknown_cue_is_answered_and_the_listener_goes_on(tmp_path):
    import socket

    from rehearse.cues.headless import control_server
    from rehearse.drivers.osc.codec import decode_message, encode_message

    player = two_cue_player(tmp_path / "log.jsonl")
    server = control_server(player, "127.0.0.1:0")
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.settimeout(10)
    try:
        rx.sendto(encode_message("/rehearse/goto", ["99"]), server.address)
        assert decode_message(rx.recv(1024)) == ("/rehearse/reply", ["/rehearse/goto", "error",
                                                                      "/rehearse/goto from 127.0.0.1: no cue '99' in the cue list"])
        rx.sendto(encode_message("/rehearse/goto", ["2"]), server.address)
        assert decode_message(rx.recv(1024)) == ("/rehearse/reply", ["/rehearse/goto", "ok", "2"])
        rx.sendto(encode_message("/rehearse/go"), server.address)
        assert decode_message(rx.recv(1024))[1][:2] == ["/rehearse/go", "ok"]
    finally:
        rx.close()
        server.close()
        player.close()
    assert [r.number for r in player.log] == ["2"]


def test_refused_hosts_get_one_log_line_per_second_with_a_count_and_memory_stays_bounded(tmp_path):
    import json
    import socket
    import tracemalloc

    from rehearse.cues.headless import control_server
    from rehearse.drivers.osc.codec import encode_message

    log = tmp_path / "log.jsonl"
    player = two_cue_player(log)
    server = control_server(player, "127.0.0.1:0")
    strangers = []
    for host in ("127.0.0.2", "127.0.0.3"):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((host, 0))
        strangers.append(s)
    go = encode_message("/rehearse/go")
    sent = 0
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.5:
            for s in strangers:
                send_paced(s, server, [go] * 100, batch=100)
                sent += 100
        grown = tracemalloc.get_traced_memory()[0] - base
        span = time.monotonic() - t0
    finally:
        tracemalloc.stop()
        for s in strangers:
            s.close()
        server.close()
        player.close()
    assert player.log == []
    lines = [json.loads(x) for x in log.read_text().splitlines() if '"control_refused"' in x]
    for host in ("127.0.0.2", "127.0.0.3"):
        mine = [e for e in lines if e["host"] == host]
        assert 2 <= len(mine) <= span + 2  # one line a second (and the last count, flushed on close)
        assert sum(e["count"] for e in mine) == sent // 2  # every refused packet is counted in some line
        assert all("allow-list" in e["reason"] for e in mine)
    assert sent >= 2000, sent  # the flood was a flood
    assert len(server.refused) <= server.refused.maxlen and len(server.limiter) <= 2
    assert grown < 1_000_000, grown  # the old listener kept every refusal: ~40 MB for 400 k packets
