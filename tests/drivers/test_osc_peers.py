"""Two-way QLab 5 and Eos (rehearse/drivers/osc_peers.py) against fakes that answer as the published OSC dictionaries
say (tests/drivers/fake_controllers.py), and against liblo's oscdump / oscsend for the bytes themselves."""

from __future__ import annotations

import json
import subprocess
import time

import pytest

from rehearse.drivers.osc.codec import OscDecodeError, OscError
from rehearse.drivers.osc.control import qlab
from rehearse.drivers.osc_peers import (
    EosPeer,
    QLabPeer,
    eos_expectation,
    eos_fired,
    make_peer,
    parse_qlab_reply,
    qlab_address,
)
from tests.conftest import require_program
from tests.drivers.fake_controllers import FakeEos, FakeQLab
from tests.drivers.peers import free_port, stop, wait_for

WS = "243ACE2D-31F6-4615-87B6-BC26ADAA7BF6"
# the detection bound the issue sets: a stopped peer is DOWN on the screen and in the log within 2 s
DOWN_WITHIN_S = 2.0


def kinds(peer, kind: str) -> list[dict]:
    return [f for k, f in list(peer.replies) if k == kind]


# -- pure -------------------------------------------------------------------------------


def test_workspace_addressing_prefixes_workspace_messages_only():
    assert qlab_address("/go", WS) == f"/workspace/{WS}/go"
    assert qlab_address("/cue/5/start", WS) == f"/workspace/{WS}/cue/5/start"
    assert qlab_address("/playhead/5", WS) == f"/workspace/{WS}/playhead/5"
    assert qlab_address("/connect", WS) == f"/workspace/{WS}/connect"
    for app in ("/alwaysReply", "/udpReplyPort", "/version", "/updates"):
        assert qlab_address(app, WS) == app  # application messages are not valid under a workspace
    assert qlab_address("/go") == "/go"  # no workspace: as it was
    assert qlab_address(f"/workspace/{WS}/go", "OTHER") == f"/workspace/{WS}/go"
    assert qlab("playhead", "7") == ("/playhead/7", [])
    with pytest.raises(OscError):
        qlab("playhead")


def test_qlab_replies_as_captured_from_qlab_5():
    # JSON bodies exactly as QLab 5.5.3 sent them (slashes escaped, key order varying)
    rep = parse_qlab_reply("/reply/go", [f'{{"address":"\\/workspace\\/{WS}\\/go","status":"denied","workspace_id":"{WS}"}}'])
    assert (rep.sent, rep.status, rep.data, rep.workspace_id, rep.address) == ("/go", "denied", None, WS, f"/workspace/{WS}/go")
    rep = parse_qlab_reply("/reply/connect", [f'{{"status":"ok","data":"ok:view|edit|control","workspace_id":"{WS}",'
                                               f'"address":"\\/workspace\\/{WS}\\/connect"}}'])  # fmt: skip
    assert rep.data == "ok:view|edit|control"
    assert parse_qlab_reply("/reply/version", ['{"address":"\\/version","status":"ok","data":"5.5.3"}']).workspace_id == ""
    assert parse_qlab_reply(f"/update/workspace/{WS}/dashboard", []) is None
    for bad in ([], ["not json"], ['{"status":"maybe"}'], [1]):
        with pytest.raises(OscDecodeError):
            parse_qlab_reply("/reply/go", bad)


def test_eos_expectations_and_announcements():
    assert eos_expectation("/eos/cue/1/5/fire", []) == ("fire", "1", "5")
    assert eos_expectation("/eos/key/go_0", []) == ("go",)
    assert eos_expectation("/eos/key/go_0", [0.0]) is None  # the key's up edge fires nothing
    assert eos_expectation("/eos/key/stop", []) is None
    assert eos_fired("/eos/out/event/cue/1/2.5/fire") == ("1", "2.5")
    assert eos_fired("/eos/out/event/cue/1/2/stop") is None and eos_fired("/eos/out/ping") is None


def test_spec_options(tmp_path, monkeypatch):
    f = tmp_path / "qlab.pass"
    f.write_text("6997\nsecond line is ignored\n")
    p = make_peer("qlab", "127.0.0.1", 53000, f"workspace={WS}&passcode-file={f}&timeout=1.5", "qlab")
    assert isinstance(p, QLabPeer) and (p.workspace, p.passcode, p.timeout_s, p.reply_port) == (WS, "6997", 1.5, 0)
    monkeypatch.setenv("REHEARSE_QLAB_PASSCODE", "1234")
    assert make_peer("qlab", "127.0.0.1", 53000, "reply", "qlab").passcode == "1234"
    e = make_peer("eos", "127.0.0.1", 8000, "reply", "eos")
    assert isinstance(e, EosPeer) and e.reply_port == 8001  # ETC's suggested OSC UDP TX port
    for query, why in (("passcode=1234", "passcode-file"), ("colour=red", "unknown option"),
                       ("reply-port=x", "port number"), (f"passcode-file={tmp_path / 'none'}", "none"),
                       ("timeout=0", "shorter than the timeout")):  # fmt: skip
        with pytest.raises(OscError, match=why):
            make_peer("qlab", "127.0.0.1", 53000, query, "qlab")
    with pytest.raises(OscError, match="qlab or eos"):
        make_peer("", "127.0.0.1", 9000, "reply", "osc")


# -- QLab --------------------------------------------------------------------------------


def qlab_peer(fake: FakeQLab, **kw) -> QLabPeer:
    return QLabPeer("127.0.0.1", fake.port, bind_host="127.0.0.1", **kw).start()


def test_qlab_connects_with_the_passcode_and_every_go_is_confirmed():
    with FakeQLab(passcodes={"6997": "view|edit|control"}, no_passcode="") as fake:
        peer = qlab_peer(fake, workspace=WS, passcode="6997")
        try:
            wait_for(lambda: peer.connected and peer.health.state == "ok", 30, "QLab to accept the connection")
            [conn] = kinds(peer, "osc_connected")
            assert conn["rights"] == "view|edit|control" and conn["workspace_id"] == WS
            sent = [("/go", []), ("/cue/3/start", []), ("/playhead/2", []), ("/go", [])]
            for address, args in sent:
                peer.send(address, args)
                time.sleep(0.12)  # QLab drops a message identical to one less than 0.1 s before
            wait_for(lambda: len(kinds(peer, "osc_confirmed")) == 4, 30, "every GO to be confirmed")
        finally:
            peer.close()
    confirmed = kinds(peer, "osc_confirmed")
    assert [c["address"] for c in confirmed] == [f"/workspace/{WS}{a}" for a, _ in sent]
    assert all(c["status"] == "ok" and 0 < c["rtt_ms"] < 1000 for c in confirmed)
    assert fake.started == ["1", "3", "2"]  # GO, cue 3 started, playhead to 2, GO
    got = [a for a, _ in fake.received]
    assert "/udpReplyPort" in got and "/alwaysReply" in got and f"/workspace/{WS}/thump" in got
    assert (f"/workspace/{WS}/connect", ["6997"]) in fake.received
    assert kinds(peer, "osc_unanswered") == [] and kinds(peer, "osc_refused") == []


def test_qlab_refusals_are_named():
    # two fakes: QLab keeps one reply port per client IP, and both peers here are 127.0.0.1
    with FakeQLab(passcodes={"6997": "view|edit|control"}, no_passcode="") as fake, \
            FakeQLab(passcodes={"6997": "view|edit|control"}, no_passcode="") as other:  # fmt: skip
        peer = qlab_peer(fake, passcode="0000")
        view = qlab_peer(other, workspace="00000000-0000-0000-0000-000000000000", passcode="6997")
        try:
            wait_for(lambda: kinds(peer, "osc_connect_refused"), 30, "the wrong passcode to be refused")
            assert peer.health.state == "down" and "badpass" in peer.health.detail
            peer.send("/go")
            wait_for(lambda: kinds(peer, "osc_refused"), 30, "the GO without rights to be refused")
            assert kinds(peer, "osc_refused")[0]["status"] == "denied" and fake.started == []
            wait_for(lambda: kinds(view, "osc_connect_refused"), 30, "the wrong workspace to be named")
            assert view.health.state == "down" and "is not open in QLab" in view.health.detail
        finally:
            peer.close()
            view.close()


def test_qlab_error_for_a_missing_cue_and_a_stopped_qlab_is_down_within_2_s():
    fake = FakeQLab().start()  # the No Passcode row has every right: /connect without a passcode
    peer = qlab_peer(fake)
    try:
        wait_for(lambda: peer.connected, 30, "QLab to answer")
        peer.send("/cue/99/start")
        wait_for(lambda: kinds(peer, "osc_refused"), 30, "the missing cue to be refused")
        assert kinds(peer, "osc_refused")[0]["status"] == "error"
        last_answer = peer.last_heard
        fake.stop()
        stopped = time.monotonic()
        wait_for(lambda: peer.health.state == "down", 30, "the stopped QLab to be reported down")
        assert peer.health.since - stopped < DOWN_WITHIN_S
        assert peer.health.since - last_answer <= DOWN_WITHIN_S
        assert "no answer" in peer.health.detail and peer.health.line().startswith("qlab DOWN")
        peer.send("/go")
        wait_for(lambda: kinds(peer, "osc_unanswered"), 30, "the GO into silence to be reported")
        assert kinds(peer, "osc_unanswered")[0]["waited_ms"] >= peer.timeout_s * 1000
    finally:
        peer.close()


def test_a_restarted_qlab_is_connected_again(tmp_path):
    fake = FakeQLab(passcodes={"1234": "view|edit|control"}, no_passcode="").start()
    peer = qlab_peer(fake, passcode="1234")
    try:
        wait_for(lambda: peer.connected, 30, "QLab to answer")
        fake.stop()
        wait_for(lambda: peer.health.state == "down", 30, "QLab to be down")
        again = FakeQLab(passcodes={"1234": "view|edit|control"}, no_passcode="")
        again.sock.close()  # the same port again: QLab came back where it was
        import socket

        again.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        again.sock.bind(("127.0.0.1", fake.port))
        again.sock.settimeout(0.05)
        again.port = fake.port
        with again:
            wait_for(lambda: peer.connected and peer.health.state == "ok", 30, "the connection to be made again")
            peer.send("/go")
            wait_for(lambda: kinds(peer, "osc_confirmed"), 30, "a GO to the restarted QLab to be confirmed")
            assert again.started == ["1"]
    finally:
        peer.close()


# -- Eos ---------------------------------------------------------------------------------


def test_eos_fire_and_go_are_confirmed_and_a_stopped_console_is_down_within_2_s():
    tx = free_port()
    fake = FakeEos(tx).start()
    peer = EosPeer("127.0.0.1", fake.port, reply_port=tx, bind_host="127.0.0.1").start()
    try:
        wait_for(lambda: peer.health.state == "ok", 30, "Eos to answer the ping")
        assert any(a == "/eos/ping" for a, _ in fake.received)
        peer.send("/eos/cue/1/2/fire")
        peer.send("/eos/key/go_0")  # the pending cue after 2: 3
        peer.send("/eos/cue/1/9/fire")  # no such cue: Eos says nothing
        wait_for(lambda: len(kinds(peer, "osc_confirmed")) == 2 and kinds(peer, "osc_unanswered"), 30,
                 "both GOs confirmed and the missing cue unanswered")  # fmt: skip
        confirmed = kinds(peer, "osc_confirmed")
        assert [(c["address"], c["cue"]) for c in confirmed] == [("/eos/cue/1/2/fire", "1/2"), ("/eos/key/go_0", "1/3")]
        assert all(0 < c["rtt_ms"] < 1000 for c in confirmed)
        assert [u["address"] for u in kinds(peer, "osc_unanswered")] == ["/eos/cue/1/9/fire"]
        assert fake.fired == [("1", "2"), ("1", "3")]
        fake.stop()
        stopped = time.monotonic()
        wait_for(lambda: peer.health.state == "down", 30, "the stopped console to be reported down")
        assert peer.health.since - stopped < DOWN_WITHIN_S
    finally:
        peer.close()


def test_eos_reply_port_busy_is_named_and_the_show_goes_on():
    tx = free_port()
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as holder:
        holder.bind(("127.0.0.1", tx))
        peer = EosPeer("127.0.0.1", 9, reply_port=tx, bind_host="127.0.0.1").start()
        try:
            assert peer.health.state == "down" and "port busy" in peer.health.detail
            peer.send("/eos/key/go_0")  # never raises into the show
        finally:
            peer.close()


# -- liblo: the bytes as another OSC implementation reads and writes them ---------------------


@pytest.mark.peer
def test_oscdump_reads_the_qlab_handshake_and_oscsend_replies_confirm_a_go(tmp_path):
    oscdump = require_program("oscdump")
    oscsend = require_program("oscsend")
    port = free_port()
    dump = subprocess.Popen([oscdump, "-L", str(port)], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    peer = QLabPeer("127.0.0.1", port, bind_host="127.0.0.1", workspace=WS, passcode="6997")
    try:
        time.sleep(0.3)
        peer.start()
        peer.send("/go")
        time.sleep(0.5)
        # liblo speaks for QLab: the reply QLab 5 sends for a GO with /alwaysReply 1
        body = json.dumps({"workspace_id": WS, "address": f"/workspace/{WS}/go", "status": "ok"})
        subprocess.run([oscsend, "127.0.0.1", str(peer.reply_port), f"/reply/workspace/{WS}/go", "s", body],
                       check=True, timeout=10)  # fmt: skip
        wait_for(lambda: kinds(peer, "osc_confirmed"), 30, "liblo's reply to confirm the GO")
    finally:
        peer.close()
        stop(dump)
    lines = [ln.split(" ", 1)[1].strip() for ln in dump.stdout.read().splitlines() if " " in ln]
    assert f"/udpReplyPort i {peer.reply_port}" in lines
    assert f'/workspace/{WS}/connect s "6997"' in lines
    assert "/alwaysReply i 1" in lines and f"/workspace/{WS}/thump" in lines
    assert f"/workspace/{WS}/go" in lines
    assert kinds(peer, "osc_confirmed")[0]["address"] == f"/workspace/{WS}/go"
