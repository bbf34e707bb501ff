"""OSC out to QLab/Eos (checked by liblo's oscdump) and OSC control in (allow-list, passcode, double-GO guard).

Specs: OSC 1.0 (opensoundcontrol.org, "OSC Packets"/"OSC Messages": padded
strings, type tag string, big-endian int32/float32, blobs); QLab 5 OSC
dictionary (/go, /cue/{number}/start); ETC Eos "OSC Eos Control"
(/eos/cue/{list}/{cue}/fire, /eos/key/go_0).
"""

from __future__ import annotations

import socket
import subprocess
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehearse.drivers.osc_out import (  # the old path: it must keep working until every importer moves
    ControlPolicy,
    ControlRefused,
    ControlServer,
    OscDecodeError,
    OscError,
    OscOut,
    decode_message,
    encode_message,
    eos,
    parse_control,
    qlab,
)
from tests.conftest import require_program
from tests.drivers.peers import free_port, stop, wait_for


def test_encoding_byte_for_byte():
    # OSC 1.0: "/go" + NUL = 4 bytes; "," + NUL pad to 4
    assert encode_message("/go") == b"/go\x00,\x00\x00\x00"
    assert encode_message("/eos/key/go_0", [1.0]) == b"/eos/key/go_0\x00\x00\x00,f\x00\x00" + bytes.fromhex("3f800000")
    assert encode_message("/a", [1, "hi", b"\x01"]) == (
        b"/a\x00\x00,isb\x00\x00\x00\x00" + b"\x00\x00\x00\x01" + b"hi\x00\x00" + b"\x00\x00\x00\x01\x01\x00\x00\x00"
    )
    assert decode_message(encode_message("/x", [3, 2.5, "s", b"ab", True, False, None])) == (
        "/x",
        [3, 2.5, "s", b"ab", True, False, None],
    )


def test_controller_addresses():
    assert qlab("go") == ("/go", [])
    assert qlab("start", "12.5") == ("/cue/12.5/start", [])
    assert eos("fire", "3", "1") == ("/eos/cue/1/3/fire", [])
    assert eos("go") == ("/eos/key/go_0", [])
    with pytest.raises(OscError):
        qlab("start", "a/b")


@pytest.mark.peer
def test_oscdump_receives_qlab_and_eos_messages():
    require_program("oscdump")
    port = free_port()
    # a bare port: with a host in the URL oscdump would try to join a multicast group
    dump = subprocess.Popen(["oscdump", "-L", str(port)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        time.sleep(0.3)
        out = OscOut("127.0.0.1", port).start()
        for addr, args in [qlab("go"), qlab("start", "7"), eos("fire", "12.5", "2"), eos("go"), ("/t", [1, 0.5, "x"])]:
            out.send(addr, args)
        out.close()
        time.sleep(0.3)
    finally:
        stop(dump)
    lines = [ln.split(" ", 1)[1].strip() for ln in dump.stdout.read().splitlines() if " " in ln]
    assert lines == ["/go", "/cue/7/start", "/eos/cue/2/12.5/fire", "/eos/key/go_0", '/t ifs 1 0.500000 "x"']


# -- control in ----------------------------------------------------------------------


def test_parse_control_commands_and_refusals():
    pol = ControlPolicy(allow=("127.0.0.1", "10.1.0.0/16"), passcode="")
    assert parse_control(encode_message("/rehearse/go"), "127.0.0.1", pol).kind == "go"
    assert parse_control(encode_message("/rehearse/goto", ["12.5"]), "10.1.2.3", pol).cue == "12.5"
    assert parse_control(encode_message("/rehearse/goto", [7]), "10.1.2.3", pol).cue == "7"
    with pytest.raises(ControlRefused, match="allow-list"):
        parse_control(encode_message("/rehearse/go"), "192.168.1.5", pol)
    with pytest.raises(ControlRefused):
        parse_control(encode_message("/rehearse/dance"), "127.0.0.1", pol)
    with pytest.raises(OscDecodeError):
        parse_control(b"/rehearse/go", "127.0.0.1", pol)  # not padded
    secret = ControlPolicy(passcode="s3cret")
    assert parse_control(encode_message("/rehearse/stop", ["s3cret"]), "127.0.0.1", secret).kind == "stop"
    with pytest.raises(ControlRefused, match="passcode"):
        parse_control(encode_message("/rehearse/stop", ["guess"]), "127.0.0.1", secret)


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=120))
def test_control_fuzz_bytes(raw):
    try:
        parse_control(raw, "127.0.0.1", ControlPolicy())
    except (ControlRefused, OscDecodeError):
        pass


osc_arg = st.one_of(st.integers(-(2**31), 2**31 - 1), st.text(max_size=20), st.binary(max_size=10), st.booleans(), st.none())


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(["/rehearse/go", "/rehearse/goto", "/rehearse/stop", "/rehearse/x", "/other"]), st.lists(osc_arg, max_size=3))
def test_control_fuzz_messages(addr, args):
    try:
        msg = encode_message(addr, args)
    except OscError:
        assert any(isinstance(a, str) and "\x00" in a for a in args)
        return
    try:
        cmd = parse_control(msg, "127.0.0.1", ControlPolicy())
    except ControlRefused:
        return
    assert cmd.kind in ("go", "goto", "stop")


def test_flood_of_gos_holds_the_minimum_interval_and_off_list_host_is_refused():
    got, refused = [], []
    srv = ControlServer(
        lambda c: got.append((time.monotonic(), c)),
        port=0,
        policy=ControlPolicy(allow=("127.0.0.1",)),
        min_go_interval_s=0.2,
        on_refused=lambda h, r: refused.append((h, r)),
    ).start()
    try:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        go = encode_message("/rehearse/go")
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:  # ~1000 GOs in a second
            tx.sendto(go, srv.address)
            time.sleep(0.001)
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stranger.bind(("127.0.0.2", 0))  # another loopback address: not on the allow-list
        stranger.sendto(go, srv.address)
        wait_for(lambda: any(h == "127.0.0.2" for h, _ in refused), 2, "the stranger's refusal")
        tx.close()
        stranger.close()
    finally:
        srv.close()
    times = [t for t, c in got if c.kind == "go"]
    assert 4 <= len(times) <= 6  # 1 s / 0.2 s
    assert all(b - a >= 0.2 - 0.005 for a, b in zip(times, times[1:], strict=False))
    assert any("allow-list" in r for h, r in refused if h == "127.0.0.2")
    assert any("of the last GO" in r for _, _, r in srv.refused)
